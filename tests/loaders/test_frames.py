import numpy as np
import pytest
import torch
from torchvision import tv_tensors

from truebox.loaders.datasets import FrameDataset
from truebox.loaders.frames import ObjectFilter
from truebox.schemas import coco as C
from truebox.schemas import frames as F


def _expected(objs, name):
    return np.asarray([o[name] for o in objs], dtype=np.float64)


def test_round_trip_every_object_and_frame_field(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train")
    assert len(ds) == len(rows)
    n_objects = 0
    for i, row in enumerate(rows):
        image, t = ds[i]
        objs = row[F.OBJECTS]
        n = len(objs)
        n_objects += n
        assert isinstance(image, tv_tensors.Image) and image.dtype == torch.uint8
        assert tuple(image.shape) == (3, row[F.HEIGHT], row[F.WIDTH])
        assert int(t[F.FRAME]) == row[F.FRAME] and float(t[F.TIME_S]) == pytest.approx(row[F.TIME_S])
        assert t[F.CAPTURE_ID] == row[F.CAPTURE_ID]
        assert t["boxes"].format == tv_tensors.BoundingBoxFormat.XYXY and t["boxes"].canvas_size == (row[F.HEIGHT], row[F.WIDTH])
        assert t["quads"].format == tv_tensors.BoundingBoxFormat.XYXYXYXY
        assert isinstance(t["cuboids"], tv_tensors.KeyPoints) and t["cuboids"].shape == (n, 8, 2)
        if n == 0:
            assert t["boxes"].shape == (0, 4) and t["labels"].shape == (0,)
            continue
        np.testing.assert_allclose(t["boxes"].numpy(), _expected(objs, F.OBJ_BBOX_XYXY), rtol=1e-6)
        np.testing.assert_allclose(t["quads"].numpy(), _expected(objs, F.OBJ_QUAD_PX).reshape(n, 8), rtol=1e-6)
        np.testing.assert_allclose(t["cuboids"].numpy(), _expected(objs, F.OBJ_CUBOID_PX), rtol=1e-6)
        assert t["labels"].tolist() == [C.category_id(o[F.OBJ_CLASS]) for o in objs]
        assert t["labels"].dtype == torch.int64
        assert t["track_ids"].tolist() == [o[F.OBJ_TRACK_ID] for o in objs]
        assert t[F.OBJ_OCCLUSION_LEVEL].tolist() == [o[F.OBJ_OCCLUSION_LEVEL] for o in objs]
        for name in (F.OBJ_TRUNCATION, F.OBJ_VISIBLE_FRACTION, F.OBJ_CENTER_CAM_M, F.OBJ_SIZE_LWH_M,
                     F.OBJ_YAW_CAM_RAD, F.OBJ_DISTANCE_M, *F.KINEMATIC_COLUMNS):  # fmt: skip
            np.testing.assert_allclose(t[name].numpy(), _expected(objs, name), rtol=1e-6, atol=1e-6, err_msg=name)
        cam = row[F.CAMERA]
        np.testing.assert_array_equal(t["camera_K"].numpy(), np.reshape(cam[F.CAMERA_K], (3, 3)))
        np.testing.assert_array_equal(t["camera_t"].numpy(), cam[F.CAMERA_T])
        np.testing.assert_array_equal(t["camera_distortion"].numpy(), cam[F.CAMERA_DISTORTION])
    assert n_objects > 40


def test_image_is_the_written_jpeg(dataset_dir):
    folder, rows = dataset_dir
    from torchvision.io import decode_jpeg

    image, _ = FrameDataset(folder, "train")[11]
    ref = decode_jpeg(torch.frombuffer(bytearray(rows[11][F.IMAGE][F.IMAGE_BYTES]), dtype=torch.uint8))
    assert torch.equal(image.as_subclass(torch.Tensor), ref)
    encoded, _ = FrameDataset(folder, "train", decode=False)[11]
    assert encoded.dtype == torch.uint8 and encoded.dim() == 1
    assert encoded.numpy().tobytes() == rows[11][F.IMAGE][F.IMAGE_BYTES]


@pytest.mark.parametrize(
    "flt, keep",
    [
        (ObjectFilter(classes=("truck",)), lambda o: o[F.OBJ_CLASS] == "truck"),
        (ObjectFilter(min_visible_fraction=0.5), lambda o: o[F.OBJ_VISIBLE_FRACTION] >= 0.5),
        (ObjectFilter(max_occlusion_level=1), lambda o: o[F.OBJ_OCCLUSION_LEVEL] <= 1),
        (ObjectFilter(min_box_px=20.0), lambda o: min(o[F.OBJ_BBOX_XYXY][2] - o[F.OBJ_BBOX_XYXY][0],
                                                      o[F.OBJ_BBOX_XYXY][3] - o[F.OBJ_BBOX_XYXY][1]) >= 20.0),
        (ObjectFilter(classes=("car", "bus"), max_occlusion_level=2, min_visible_fraction=0.2),
         lambda o: o[F.OBJ_CLASS] in ("car", "bus") and o[F.OBJ_OCCLUSION_LEVEL] <= 2 and o[F.OBJ_VISIBLE_FRACTION] >= 0.2),
    ],
)  # fmt: skip
def test_filters_apply_to_every_object_field(dataset_dir, flt, keep):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train", images=False, object_filter=flt)
    dropped = kept = 0
    for i, row in enumerate(rows):
        _, t = ds[i]
        objs = [o for o in row[F.OBJECTS] if keep(o)]
        dropped += len(row[F.OBJECTS]) - len(objs)
        kept += len(objs)
        assert t["track_ids"].tolist() == [o[F.OBJ_TRACK_ID] for o in objs]
        assert t["labels"].tolist() == [C.category_id(o[F.OBJ_CLASS]) for o in objs]
        for key, name in (("boxes", F.OBJ_BBOX_XYXY), ("cuboids", F.OBJ_CUBOID_PX), (F.OBJ_SPEED_MPS, F.OBJ_SPEED_MPS),
                          (F.OBJ_CENTER_CAM_M, F.OBJ_CENTER_CAM_M)):  # fmt: skip
            assert t[key].shape[0] == len(objs)
            if objs:
                np.testing.assert_allclose(t[key].numpy(), _expected(objs, name), rtol=1e-6, atol=1e-6)
    assert dropped > 0 and kept > 0


def test_filter_rejects_unknown_class():
    with pytest.raises(ValueError, match="unknown vehicle class 'tank'"):
        ObjectFilter(classes=("tank",))
