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


# -- reduced-resolution decode -------------------------------------------------------


@pytest.mark.parametrize("s", [2, 4])
def test_downscaled_decode_scales_labels_exactly_like_full_decode_and_v2_resize(dataset_dir, s):
    from torchvision.transforms import v2

    from truebox.loaders import QuadsFromPoints

    folder, rows = dataset_dir
    full = FrameDataset(folder, "train")
    small = FrameDataset(folder, "train", downscale=s)
    h, w = rows[0][F.HEIGHT] // s, rows[0][F.WIDTH] // s
    resize = v2.Compose([v2.Resize((h, w), antialias=True), QuadsFromPoints()])
    checked = 0
    for i in range(0, len(rows), 3):
        im_ref, t_ref = resize(*full[i])
        im, t = small[i]
        assert isinstance(im, tv_tensors.Image) and im.shape == im_ref.shape == (3, h, w)
        # output pixel j is (close to) the mean of stored pixels [s j, s j + s), so labels / s fit it
        block_mean = torch.nn.functional.avg_pool2d(full[i][0].float()[None], s)[0]
        assert (im.float() - block_mean).abs().mean() < 2.5
        for key in ("boxes", "quads", "quad_points", "cuboids"):
            assert type(t[key]) is type(t_ref[key]) and t[key].canvas_size == t_ref[key].canvas_size == (h, w), key
            assert torch.equal(t[key].as_subclass(torch.Tensor), t_ref[key].as_subclass(torch.Tensor)), key
        assert torch.equal(t["labels"], t_ref["labels"]) and torch.equal(t["speed_mps"], t_ref["speed_mps"])
        K, K_full = t["camera_K"].numpy(), t_ref["camera_K"].numpy()
        np.testing.assert_array_equal(K, np.diag([1 / s, 1 / s, 1]) @ K_full)
        checked += len(t["boxes"])
    assert checked > 5


def _square_jpeg(height, width, box):
    from torchvision.io import encode_jpeg

    img = torch.full((3, height, width), 20, dtype=torch.uint8)
    x0, y0, x1, y1 = box
    img[:, y0:y1, x0:x1] = 235
    return encode_jpeg(img, quality=100)


@pytest.mark.parametrize("s", [2, 4, 8])
def test_scaled_decode_keeps_pixel_coordinates_divided_by_the_scale(s):
    from truebox.loaders.frames import decode_jpeg_scaled

    # odd frame size: the last output column/row covers a partial block
    height, width, box = 99, 173, (48, 32, 112, 64)
    im = decode_jpeg_scaled(_square_jpeg(height, width, box), s)
    assert im.shape == (3, -(-height // s), -(-width // s)) and im.dtype == torch.uint8
    bright = im[0] > 128
    ys, xs = np.nonzero(bright.numpy())
    assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == tuple(c // s for c in box)
    gray = decode_jpeg_scaled(_square_jpeg(height, width, box), s, "GRAY")
    assert gray.shape == (1, *im.shape[1:]) and (gray[0].float() - im[0].float()).abs().max() < 8


def test_downscale_rejects_bad_settings_and_non_jpeg_frames(dataset_copy):
    import pyarrow as pa
    import pyarrow.parquet as pq
    from torchvision.io import encode_png

    from truebox.loaders.frames import decode_jpeg_scaled

    folder, rows = dataset_copy
    with pytest.raises(ValueError, match=r"downscale 3: expected one of \(1, 2, 4, 8\)"):
        FrameDataset(folder, "train", downscale=3)
    with pytest.raises(ValueError, match="downscale decodes at reduced resolution"):
        FrameDataset(folder, "train", downscale=2, decode=False)
    with pytest.raises(ValueError, match="expected a JPEG, got PNG"):
        decode_jpeg_scaled(encode_png(torch.zeros(3, 16, 16, dtype=torch.uint8)), 2)
    with pytest.raises(ValueError, match="cannot be decoded at 1/8"):
        decode_jpeg_scaled(_square_jpeg(4, 64, (0, 0, 2, 2)), 8)
    # a shard whose first frame is a PNG: the error names the shard, row and frame
    path = sorted((folder / "data").glob("*.parquet"))[0]
    table = pq.read_table(path)
    images = table.column(F.IMAGE).combine_chunks()
    png = encode_png(torch.zeros(3, 96, 128, dtype=torch.uint8)).numpy().tobytes()
    data = [png] + [images.field(F.IMAGE_BYTES)[i].as_py() for i in range(1, len(images))]
    fixed = pa.StructArray.from_arrays([pa.array(data, pa.binary()), images.field(F.IMAGE_PATH)], fields=list(images.type))
    pq.write_table(table.set_column(table.schema.get_field_index(F.IMAGE), F.IMAGE, fixed), path, row_group_size=5)
    with pytest.raises(ValueError, match=r"row group 0, row 0 \(frame 0\): cannot decode the JPEG \(expected a JPEG"):
        FrameDataset(folder, "train", downscale=2)[0]


def test_encoded_bytes_are_read_without_a_copy_and_handed_out_as_one(dataset_dir):
    folder, _ = dataset_dir
    ds = FrameDataset(folder, "train", decode=False)
    first = ds[1][0]
    block = ds.block(0)
    data = block.jpeg[0]
    assert data.base is not None and data.flags.writeable  # a view of the Arrow buffer
    first[:] = 0
    assert ds[1][0].any()  # the block was not changed through the sample


def test_a_row_read_again_gets_its_own_copy_of_every_tensor(dataset_dir):
    folder, rows = dataset_dir
    ds = FrameDataset(folder, "train", images=False)
    i = next(k for k, row in enumerate(rows) if len(row[F.OBJECTS]) >= 2)
    first = ds[i][1]
    saved = {k: v.clone() for k, v in first.items() if isinstance(v, torch.Tensor)}
    for v in saved:
        first[v].as_subclass(torch.Tensor).zero_()  # a caller editing its target in place
    second = ds[i][1]
    for k, v in saved.items():
        assert torch.equal(second[k].as_subclass(torch.Tensor), v), k
        assert second[k].untyped_storage().data_ptr() != first[k].untyped_storage().data_ptr(), k
    np.testing.assert_allclose(second["boxes"].numpy(), _expected(rows[i][F.OBJECTS], F.OBJ_BBOX_XYXY), rtol=1e-6)
