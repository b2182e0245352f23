"""GroundMap: control-point homography (incl. a tilted plate), plain scale, errors naming the points."""

from __future__ import annotations

import numpy as np
import pytest

from truebox.generator.geometry import apply_homography
from truebox.generator.groundmap import GroundMap, GroundMapError

# A plate of a tilted camera: ground metres -> plate pixels with perspective.
H_PLATE_FROM_GROUND = np.array([[36.0, 1.5, 1920.0], [0.8, -35.0, 1080.0], [1.2e-4, 2.0e-4, 1.0]])


def _control_points(n: int = 8, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-40, 40, size=(n, 2))
    uv = apply_homography(H_PLATE_FROM_GROUND, xy)
    return np.hstack([uv, xy])


def test_tilted_plate_is_exact_not_a_scale() -> None:
    gm = GroundMap.from_control_points(_control_points())
    assert gm.residuals_m.max() < 1e-6
    probe = np.array([[3.0, -7.0], [25.0, 30.0]])
    np.testing.assert_allclose(gm.to_ground(apply_homography(H_PLATE_FROM_GROUND, probe)), probe, atol=1e-6)
    np.testing.assert_allclose(gm.to_plate(probe), apply_homography(H_PLATE_FROM_GROUND, probe), atol=1e-5)
    s = gm.metres_per_pixel(gm.to_plate(probe))
    assert s.shape == (2,) and abs(s[0] - s[1]) > 1e-5  # perspective: scale varies across the plate


def test_scale_map_flips_v_to_north() -> None:
    gm = GroundMap.from_scale(28.0, origin_px=(100.0, 200.0))
    np.testing.assert_allclose(gm.to_ground([[128.0, 172.0]]), [[1.0, 1.0]])
    np.testing.assert_allclose(gm.metres_per_pixel([[0.0, 0.0]]), [1 / 28.0])


def test_errors_name_the_points() -> None:
    cp = _control_points(6)
    with pytest.raises(GroundMapError, match="at least 4 control points, got 3"):
        GroundMap.from_control_points(cp[:3])
    dup = cp.copy()
    dup[4] = dup[1]
    with pytest.raises(GroundMapError, match=r"repeated pixel positions at rows \[1\]"):
        GroundMap.from_control_points(dup)
    line = np.array([[0, 0, 0, 0], [1, 1, 1, 1], [2, 2, 2, 2], [3, 3, 3, 3.0]])
    with pytest.raises(GroundMapError, match="collinear"):
        GroundMap.from_control_points(line)
    bad = cp.copy()
    bad[2, 2] += 3.0  # a mis-typed ground coordinate
    with pytest.raises(GroundMapError, match=r"residual above 0.25 m at .*\[2\]"):
        GroundMap.from_control_points(bad)
