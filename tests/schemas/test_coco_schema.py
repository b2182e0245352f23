import pytest

from truebox.schemas import coco as C


def test_categories_have_unique_fixed_ids_and_names():
    ids = [c["id"] for c in C.CATEGORIES]
    names = [c["name"] for c in C.CATEGORIES]
    assert len(set(ids)) == len(ids) and len(set(names)) == len(names) and min(ids) == 1
    assert C.CATEGORY_IDS["car"] == 1 and C.CATEGORY_IDS["truck"] == 2


def test_keypoints_are_the_cuboid_corners_in_design_order():
    assert C.NUM_KEYPOINTS == 8
    assert C.KEYPOINT_NAMES[0] == "bottom_front_left" and C.KEYPOINT_NAMES[4] == "top_front_left"
    flat = {k for e in C.SKELETON for k in e}
    assert flat == set(range(1, 9)) and len(C.SKELETON) == 12  # the 12 edges of a box
    cats = C.coco_categories()
    assert all(c["keypoints"] == list(C.KEYPOINT_NAMES) for c in cats)


def test_unknown_class_is_explained():
    with pytest.raises(ValueError, match="unknown vehicle class 'tram'.*car, truck"):
        C.category_id("tram")
