import numpy as np

from truebox.generator.roadside.lens import LensModel
from truebox.generator.roadside.occlusion import CameraBoxes, OcclusionRaster

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
AXES = np.eye(3)  # box axes along the camera axes


def _boxes(centres, halves):
    c = np.asarray(centres, float)
    h = np.asarray(halves, float)
    return CameraBoxes(center_m=c, axes=np.broadcast_to(AXES, (len(c), 3, 3)).copy(), half_size_m=h,
                       window_px=np.tile([0.0, 0.0, 640.0, 480.0], (len(c), 1)))  # fmt: skip


def test_box_behind_a_bigger_box_is_hidden():
    raster = OcclusionRaster(LensModel(K, np.zeros(5)), (640, 480), stride_px=2.0)
    frac, cells = raster.visible_fractions(_boxes([[0, 0, 10], [0, 0, 20]], [[2, 1, 1], [1, 0.5, 0.5]]))
    assert frac[0] == 1.0 and frac[1] == 0.0 and cells.min() > 100


def test_half_covered_box():
    raster = OcclusionRaster(LensModel(K, np.zeros(5)), (640, 480), stride_px=1.0)
    # The front box spans x/z in [-0.1, 0]: the left half of the rear box's [-0.1, 0.1] view.
    frac, _ = raster.visible_fractions(_boxes([[-0.5, 0, 10], [0, 0, 20]], [[0.5, 1, 0.1], [2, 2, 0.1]]))
    assert frac[0] == 1.0
    assert 0.47 < frac[1] < 0.53


def test_tiny_box_falls_back_to_its_centre_ray():
    raster = OcclusionRaster(LensModel(K, np.zeros(5)), (640, 480), stride_px=8.0)
    frac, cells = raster.visible_fractions(_boxes([[0, 0, 10], [0.0, 0, 60]], [[1, 1, 1], [0.01, 0.01, 0.01]]))
    assert cells[1] < 4 and frac[1] == 0.0
