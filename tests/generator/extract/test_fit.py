"""OrientedBoxFitter pieces on images made here: coarse rectangles, sub-pixel body, alignment, shadows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from truebox.generator.extract.fit import BodyGeometry, OrientedBoxFitter, _Template, body_from_coverage, coarse_boxes, merge_fragments, to_gray
from truebox.generator.extract.track import Tracker
from truebox.generator.extract.types import Blobs


def rect_mask(h, w, center, angle, L, W, k=8):
    """Area-exact mask of a rotated rectangle (supersampled k x)."""
    big = np.zeros((h * k, w * k), np.uint8)
    c, s = np.cos(angle), np.sin(angle)
    f, p = np.array([c, s]), np.array([-s, c])
    pts = np.array([center + f * L / 2 + p * W / 2, center + f * L / 2 - p * W / 2, center - f * L / 2 - p * W / 2, center - f * L / 2 + p * W / 2])
    cv2.fillPoly(big, [np.round(((pts + 0.5) * k - 0.5) * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
    return cv2.resize(big.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)


def one_blob(mask: np.ndarray, frame: int = 0) -> Blobs:
    vv, uu = np.nonzero(mask)
    box = np.array([[uu.min(), vv.min(), uu.max() + 1, vv.max() + 1]], float)
    m = mask[vv.min() : vv.max() + 1, uu.min() : uu.max() + 1]
    z = np.zeros(1)
    return Blobs(frame, frame / 30.0, box, (m,), z, z, z, np.zeros(1, bool), np.array([[uu.mean(), vv.mean()]]))


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, -64.0, 90.0])
def test_coarse_box_follows_the_long_axis(angle_deg):
    a = np.deg2rad(angle_deg)
    mask = rect_mask(120, 160, np.array([80.3, 60.7]), a, 70.0, 30.0) >= 0.5
    box = coarse_boxes(one_blob(mask))
    assert box.center_px[0] == pytest.approx([80.3, 60.7], abs=0.5)
    f = box.forward_px[0]
    assert abs(f[0] * np.sin(a) - f[1] * np.cos(a)) < np.sin(np.deg2rad(2.0))
    assert box.length_px[0] == pytest.approx(70.0, abs=2.0) and box.width_px[0] == pytest.approx(30.0, abs=2.0)


def test_body_from_soft_coverage_is_sub_pixel():
    cov = rect_mask(60, 120, np.array([58.37, 29.81]), np.deg2rad(1.3), 80.0, 33.0)
    body = body_from_coverage(cov)
    # the test's own rasterisation grows the rectangle by about 1/16 px a side
    assert body.offset_px == pytest.approx([58.37, 29.81], abs=0.1)
    assert np.rad2deg(body.angle_rad) == pytest.approx(1.3, abs=0.15)
    assert body.length_px == pytest.approx(80.0, abs=0.2) and body.width_px == pytest.approx(33.0, abs=0.2)


@pytest.mark.parametrize("step_px", [0.25, 0.5, 0.75])
def test_body_from_coverage_is_the_same_at_a_coarser_resampling(step_px):
    """A fine plate's maps are resampled at a coarser step: the body, its edges in the image and its shadow cut stay put."""
    h, w, c, a = 90, 170, np.array([86.4, 44.7]), np.deg2rad(-0.8)
    cov = rect_mask(h, w, c, a, 120.0, 48.0)
    shadow_cov = rect_mask(h, w, c + [0.0, 9.0], a, 120.0, 48.0)
    grown = np.maximum(cv2.dilate(cov, np.ones((7, 7), np.float32)), shadow_cov)  # masks grown past the body, with its shadow
    shadow = (shadow_cov >= 0.5) & (cov < 0.5)
    image = (60.0 + 120.0 * cov - 40.0 * (shadow_cov * (1 - cov))).astype(np.float32)
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    body = body_from_coverage(grown, a, image, search_px=6.0, shadow=shadow, edge_slack_px=6.0, step_px=step_px)
    assert body.length_px == pytest.approx(120.0, abs=0.3) and body.width_px == pytest.approx(48.0, abs=0.3)
    centre = body.offset_px
    assert centre == pytest.approx(c, abs=0.2)


def test_an_edge_on_the_search_windows_last_sample_counts_where_the_gradient_falls_beyond_it():
    from truebox.generator.extract.fit import _edge_near

    t = np.arange(-20.0, 20.0, 0.25)
    step = 1.0 / (1.0 + np.exp(-(t - 3.0) / 0.4))  # an edge 3 px from where the search starts
    assert _edge_near(t, 100.0 * step, 0.0, 3.0) == pytest.approx(3.0, abs=0.1)  # its peak on the window's end
    ramp = 100.0 / (1.0 + np.exp(-(t - 5.0) / 0.4))  # an edge beyond the window: the gradient still rises at its end
    assert _edge_near(t, ramp, 0.0, 3.0) == 0.0


def test_a_weaker_edge_inside_the_search_window_counts_where_the_strongest_gradient_rises_past_its_end():
    from truebox.generator.extract.fit import _edge_near

    t = np.arange(-20.0, 20.0, 0.25)
    body = 20.0 / (1.0 + np.exp(-(t - 1.0) / 0.4))  # the body's faint edge 1 px out
    ramp = 500.0 / (1.0 + np.exp(-(t - 6.0) / 1.0))  # a soft shadow's outer edge beyond the window, stronger at its end
    # the body's edge (its rising neighbour's slope pulls it out a little), not the coverage edge nor the window's end
    assert 0.8 < _edge_near(t, body + ramp, 0.0, 3.0) < 1.5
    assert _edge_near(t, ramp, 0.0, 3.0) == 0.0  # no peak inside: the coverage edge stands


def test_a_colour_profile_steps_where_the_hue_changes_though_the_grey_does_not():
    from truebox.generator.extract.fit import _edge_near

    t = np.arange(-20.0, 20.0, 0.25)
    s0 = 1.0 / (1.0 + np.exp(-t / 0.4))  # red body -> grey shadow at 0
    s1 = 1.0 / (1.0 + np.exp(-(t - 4.0) / 0.4))  # shadow -> lit ground at 4
    body, shade, ground = np.array([30.0, 30.0, 128.0]), np.array([44.0, 44.0, 45.0]), np.array([84.0, 84.0, 84.0])  # BGR
    colour = body + s0[:, None] * (shade - body) + s1[:, None] * (ground - shade)
    grey = colour @ np.array([0.114, 0.587, 0.299])  # the body and its shadow differ by 15 grey levels, the shadow's edge by 40
    assert _edge_near(t, grey, 2.0, 3.0) == pytest.approx(4.0, abs=0.15)
    assert _edge_near(t, colour, 2.0, 3.0) == pytest.approx(0.0, abs=0.15)
    # and a body's end from its colour, where the grey image steps only at the shadow's outer edge beyond it
    h, w = 40, 120
    cover = np.zeros((h, w))
    cover[10:30, 20:83] = 1.0  # the masks took in a 3 px shadow past the end at column 80
    img_c = np.zeros((h, w, 3))
    img_c[:] = ground
    img_c[10:30, 20:80] = body
    img_c[10:30, 80:83] = shade
    img_c = cv2.GaussianBlur(img_c, (0, 0), 0.7)
    img_g = img_c @ np.array([0.114, 0.587, 0.299])
    assert body_from_coverage(cover, 0.0, img_g).length_px == pytest.approx(63.0, abs=0.5)
    assert body_from_coverage(cover, 0.0, img_g, colour=img_c).length_px == pytest.approx(60.0, abs=0.5)


def test_on_a_side_no_shadow_lies_on_the_outermost_clear_step_is_the_outline_not_a_stronger_one_inside():
    from truebox.generator.extract.fit import _edge_near

    t = np.arange(-20.0, 20.0, 0.25)
    sig = lambda x0: 1.0 / (1.0 + np.exp(-(t - x0) / 0.4))  # noqa: E731
    # ground 90 | body 120 from t = -2 | a dark window band 40 from t = +1 (the body lies at larger t)
    profile = 90.0 + 30.0 * sig(-2.0) - 80.0 * sig(1.0)
    assert _edge_near(t, profile, 0.0, 4.0) == pytest.approx(1.0, abs=0.1)  # the strongest step: the window's
    assert _edge_near(t, profile, 0.0, 4.0, outermost=0.3) == pytest.approx(-2.0, abs=0.1)  # the outline
    assert _edge_near(t, profile, 0.0, 4.0, outermost=0.7) == pytest.approx(1.0, abs=0.1)  # too faint a step to count
    # and a body's side by its outline where the sun rules a shadow out there
    h, w = 50, 100
    cover = np.zeros((h, w))
    cover[10:40, 20:80] = 1.0  # the masks grew a pixel past the sides (rows 11-38 are the body)
    img = np.full((h, w), 40.0)  # dark ground
    img[11:39, 20:80] = 115.0
    img[13:37, 24:76] = 30.0  # a dark glass roof 2 px inside the sides, stepping more than the outline
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    lit = body_from_coverage(cover, 0.0, img, shadow_sides=(True, True, False, False))
    assert lit.width_px == pytest.approx(28.0, abs=0.4)
    assert body_from_coverage(cover, 0.0, img).width_px == pytest.approx(24.0, abs=0.4)  # a shadow may lie anywhere: the strongest step


def test_inside_a_cut_shadow_the_end_is_the_bumpers_outline_not_the_windscreens_stronger_step():
    h, w = 50, 140
    cover = np.zeros((h, w))
    cover[13:37, 20:112] = 1.0  # the body (columns 20-99) and the 12 px shadow ahead of it
    img = np.full((h, w), 90.0)
    img[13:37, 20:92] = 200.0  # a white box
    img[13:37, 92:97] = 35.0  # its dark windscreen
    img[13:37, 97:100] = 75.0  # the bumper's lighter rim: the outline at 99.5
    img[11:39, 100:112] = 45.0  # the cast shadow ahead
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    shadow = np.zeros((h, w), bool)
    shadow[11:39, 100:112] = True
    got = body_from_coverage(cover, 0.0, img, shadow=shadow, shadow_sides=(False, True, False, False))
    assert got.length_px == pytest.approx(80.0, abs=0.3) and got.offset_px[0] == pytest.approx(59.5, abs=0.2)
    strongest = body_from_coverage(cover, 0.0, img, shadow=shadow, shadow_sides=(False, True, False, False), outline_share=1.0)
    assert strongest.length_px == pytest.approx(77.0, abs=0.3)  # the windscreen's inner step


def _soft_box(h, w, c, a, L, W, blur=0.8):
    """A rotated rectangle's coverage blurred by a Gaussian of ``blur`` px: straight edges at any angle."""
    from scipy.special import ndtr

    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    u = np.cos(a) * (xx - c[0]) + np.sin(a) * (yy - c[1])
    v = -np.sin(a) * (xx - c[0]) + np.cos(a) * (yy - c[1])
    return ndtr((L / 2 - np.abs(u)) / blur) * ndtr((W / 2 - np.abs(v)) / blur)


@pytest.mark.parametrize("tilt_deg", [0.5, 1.0, 2.0])
def test_an_edge_by_its_area_keeps_a_slow_tilt_that_the_gradient_peak_locks_to_the_pixels(tilt_deg):
    from truebox.generator.extract.fit import _area_edge

    h, w = 40, 80
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    from scipy.special import ndtr

    img = (120.0 - 90.0 * ndtr((yy - 20.0 - (xx - 40.0) * np.tan(np.deg2rad(tilt_deg))) / 0.9)).astype(np.float32)
    t = np.arange(0.0, h - 1.0, 0.25)
    cols = np.arange(15, 65)
    edges = []
    for c in cols:
        profile = cv2.remap(img, np.full((t.size, 1), float(c), np.float32), t[:, None].astype(np.float32), cv2.INTER_LINEAR)[:, 0]
        edges.append(_area_edge(t, profile, 20.0 + (c - 40.0) * np.tan(np.deg2rad(tilt_deg)), 2.0))
    slope = np.degrees(np.arctan(np.polyfit(cols, edges, 1)[0]))
    assert slope == pytest.approx(tilt_deg, abs=0.08)
    assert _area_edge(t, np.full(t.size, 50.0), 20.0, 2.0) is None  # no step


@pytest.mark.parametrize("tilt_deg,shadow_off", [(1.5, (-5, 3)), (1.5, (-3, -3)), (-2.0, (4, -3)), (1.0, (-4, 4)), (2.5, (5, 4))])
def test_a_standing_dark_body_on_its_shadow_gets_its_axis_from_its_straight_sides(monkeypatch, tilt_deg, shadow_off):
    from truebox.generator.extract import fit as F

    h, w, c, a = 60, 110, np.array([54.5, 29.5]), np.deg2rad(tilt_deg)
    body = _soft_box(h, w, c, a, 56.0, 22.0)
    shadow = _soft_box(h, w, c + np.array(shadow_off, float), a, 56.0, 22.0) * (1 - body)  # the body's own outline cast aside
    img = (120.0 - 90.0 * body - 75.0 * shadow + np.random.default_rng(0).normal(0, 1.5, (h, w))).astype(np.float32)
    cover = np.clip(body + shadow, 0, 1)
    got = F.body_from_coverage(cover, None, img, stood=True, shadow=shadow > 0.5)
    err = np.degrees(got.angle_rad) - tilt_deg
    monkeypatch.setattr(F, "_side_lean", lambda *args, **kw: None)
    mirror_only = np.degrees(F.body_from_coverage(cover, None, img, stood=True, shadow=shadow > 0.5).angle_rad) - tilt_deg
    assert abs(err) <= 0.5
    assert abs(err) < 0.5 * abs(mirror_only)  # the mirror alone leans toward the shadow


def test_merge_fragments_joins_a_cut_vehicle_but_not_two_side_by_side():
    whole = rect_mask(80, 120, np.array([60.0, 40.0]), 0.0, 70.0, 28.0) >= 0.5
    cut = whole.copy()
    cut[:, 58:60] = False  # the detector lost a band across the roof
    parts = []
    for sl in (np.s_[:, :59], np.s_[:, 59:]):
        m = np.zeros_like(cut)
        m[sl] = cut[sl]
        parts.append(m)
    blobs = Blobs(0, 0.0, np.array([[b[1].min(), b[0].min(), b[1].max() + 1, b[0].max() + 1] for b in (np.nonzero(p) for p in parts)], float),
                  tuple(p[np.nonzero(p)[0].min() : np.nonzero(p)[0].max() + 1, np.nonzero(p)[1].min() : np.nonzero(p)[1].max() + 1] for p in parts),
                  np.ones(2), np.zeros(2), np.zeros(2), np.zeros(2, bool), np.zeros((2, 2)))  # fmt: skip
    assert len(merge_fragments(blobs, 100.0, 40.0)) == 1
    assert len(merge_fragments(blobs, 100.0, 20.0)) == 2  # a union wider than any vehicle stays apart


def textured(rng, h, w, amp=30.0, base=120.0):
    n = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 1.5)
    return n / n.std() * amp + base


@pytest.mark.parametrize("align_pixels", [6000, 300])  # every mask pixel; a sub-grid of the mask
def test_alignment_recovers_sub_pixel_pose_and_yaw_sign(align_pixels):
    """A textured body moved by a known sub-pixel shift and a 2 degree turn: a translation-only or mirrored fit fails this."""
    rng = np.random.default_rng(0)
    H, W = 160, 240
    plate = textured(rng, H, W)
    body = textured(rng, H, W, amp=40, base=200)
    fitter = OrientedBoxFitter(align_pixels=align_pixels)
    tracker = Tracker(min_hits=1)
    poses = [(np.array([100.0 + 3.1 * k, 80.0 + 0.7 * k]), np.deg2rad(10.0 + 0.5 * k)) for k in range(6)]
    got = []
    for k, (c, a) in enumerate(poses):
        m = rect_mask(H, W, c, a, 60.0, 26.0)
        # the body's texture moves with it: sample it in body coordinates
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        A = np.hstack([R.T, (np.array([W / 2, H / 2]) - R.T @ c)[:, None]])  # plate -> body texture
        tex = cv2.warpAffine(body, A, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        img = m * tex + (1 - m) * plate + rng.normal(0, 1.0, (H, W))
        blobs = one_blob(m >= 0.5, k)
        boxes = fitter.fit(np.clip(img, 0, 255).astype(np.uint8), blobs, tracker.predict(k / 30.0))
        st = tracker.update(boxes, k / 30.0)
        if fitter.has_template(int(st.track_id[0])):
            got.append((k, st.center_px[0].copy(), st.angle_rad[0]))
    tpl = fitter._templates[int(st.track_id[0])]
    assert (tpl.srr.size < tpl.rr.size / 4) == (align_pixels == 300)  # the sub-grid is used where asked for
    assert len(got) >= 3
    k0, c0, a0 = got[0]
    for k, c, a in got[1:]:
        dc_true = poses[k][0] - poses[k0][0]
        da_true = poses[k][1] - poses[k0][1]
        # template frame moves rigidly with the body: compare motions (the frame's offset cancels)
        R = lambda t: np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])  # noqa: E731
        off = R(a0).T @ (c0 - poses[k0][0])
        pred = poses[k][0] + R(a) @ off
        assert np.linalg.norm(c - pred) < 0.1
        assert np.rad2deg(abs(np.angle(np.exp(1j * (a - a0 - da_true))))) < 0.1
        assert np.linalg.norm((c - c0) - dc_true) < 0.5


def test_fit_rejects_bad_valid_mask_shape():
    fitter = OrientedBoxFitter()
    with pytest.raises(ValueError, match="valid_mask"):
        fitter.fit(np.zeros((20, 30), np.uint8), Blobs.empty(0, 0.0), None, valid_mask=np.ones((5, 5), bool))


def test_follows_ground_marks_shadow_not_body():
    from truebox.generator.extract.fit import _follows_ground

    rng = np.random.default_rng(3)
    n, h, w = 30, 6, 12
    sums = np.zeros((5, h, w))
    body = rng.uniform(40, 200, (h, w))  # the body's own appearance, carried along
    for _ in range(n):
        back = rng.uniform(60, 140, (h, w))  # the ground sliding under the template
        img = body + rng.normal(0, 1.5, (h, w))
        img[:, 8:] = 0.55 * back[:, 8:] + rng.normal(0, 1.5, (h, 4))  # cast shadow: a scaled copy of the ground
        img[:, :2] = back[:, :2]  # ground around the vehicle
        sums += np.stack([img, back, img * img, back * back, img * back])
    ground = _follows_ground(sums, n, min_std=2.0, min_corr=0.5)
    assert ground[:, 8:].all() and ground[:, :2].all()
    assert not ground[:, 2:8].any()
    # a flat, unchanging ground tells nothing: no pixel is marked
    flat = sums.copy()
    flat[3] = flat[1] ** 2 / n
    assert not _follows_ground(flat, n, min_std=2.0, min_corr=0.5).any()


def test_cast_shadow_is_cut_from_its_end_and_side_but_a_rim_all_round_is_kept():
    from truebox.generator.extract.fit import _trim_cast_shadow

    h, w = 40, 80
    body = np.zeros((h, w), bool)
    body[10:30, 10:60] = True  # the body: 50 x 20
    shadow_like = np.zeros((h, w), bool)
    # a dark rim of 2 px on every side of the body (the body's own paint)
    shadow_like[10:30, 10:60] = True
    shadow_like[12:28, 12:58] = False
    # a cast shadow of 6 px beyond the high-column end and 4 px beyond the high-row side
    cov = body.astype(float)
    cov[10:34, 60:66] = 1.0
    cov[30:34, 10:66] = 1.0
    shadow_like[10:34, 60:66] = True
    shadow_like[30:34, 10:66] = True
    out, trimmed = _trim_cast_shadow(cov, shadow_like, skip=2)
    assert trimmed == (False, True, False, True)
    on = out >= 0.5
    cols = np.flatnonzero(on[20])
    rows = np.flatnonzero(on[:, 35])
    assert (cols[0], cols[-1]) == (10, 59)  # the shadowed end comes back to the body, the rimmed end is kept
    assert (rows[0], rows[-1]) == (10, 29)
    # a rim alone is no shadow
    rim_only, t2 = _trim_cast_shadow(body.astype(float), shadow_like & body, skip=2)
    assert t2 == (False, False, False, False) and np.array_equal(rim_only >= 0.5, body)


def test_ground_gain_makes_a_shadow_under_a_cloud_look_like_one_in_the_sun():
    from truebox.generator.extract.fit import _ground_gain, _shadow_pixels

    rng = np.random.default_rng(3)
    back = rng.uniform(90, 130, (40, 60)).astype(np.float32)
    fg = np.zeros((40, 60))
    fg[10:30, 15:45] = 1.0
    img = back * 0.6  # a cloud over the whole chip
    img[10:30, 34:45] *= 0.5  # and a cast shadow in the blob
    gain = _ground_gain(img, back, fg)
    assert gain == pytest.approx(0.6, abs=1e-3)
    cand, ratio = _shadow_pixels(img, back, (0.3, 0.95), gain)
    assert np.allclose(ratio[12:28, 37:42], 0.5, atol=0.02)
    assert np.allclose(ratio[12:28, 17:30], 1.0, atol=0.02)  # the cloud alone is not a shadow
    assert not cand[12:28, 17:30].any() and cand[13:27, 37:42].all()


def _mirror_symmetric_top_view(centre: np.ndarray, tilt_deg: float, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle seen from above, asymmetric along and symmetric across its axis: ``(image, body mask)``.

    An 80 x 30 px body in a 120 x 60 px chip, every size times ``scale``.
    """
    h, w = int(60 * scale), int(120 * scale)
    a = np.deg2rad(tilt_deg)
    img = np.full((h, w), 100.0, np.float32)
    # body, windscreen, rear window, a roof stripe
    for L, W, val, dx in ((80, 30, 170, 0), (12, 22, 60, 14), (8, 20, 70, -22), (30, 4, 220, -2)):
        m = rect_mask(h, w, centre + scale * dx * np.array([np.cos(a), np.sin(a)]), a, scale * L, scale * W)
        img = img * (1 - m) + val * m
    return cv2.GaussianBlur(img, (0, 0), 0.8 * scale), rect_mask(h, w, centre, a, 80 * scale, 30 * scale) > 0.5


@pytest.mark.parametrize("tilt_deg", [-2.5, 1.2])
def test_symmetry_axis_finds_the_axis_of_a_mirror_symmetric_vehicle(tilt_deg):
    from truebox.generator.extract.fit import _symmetry_axis

    centre = np.array([59.5, 29.5])
    img, mask = _mirror_symmetric_top_view(centre, tilt_deg)
    found = _symmetry_axis(img, mask, tuple(centre), 0.0)
    assert found is not None and found[1] > 0.9
    assert np.rad2deg(found[0]) == pytest.approx(tilt_deg, abs=0.1)


def test_cast_shadow_is_cut_only_on_the_sides_facing_away_from_the_sun():
    from truebox.generator.extract.fit import _trim_cast_shadow

    cov = np.zeros((40, 80))
    cov[10:30, 10:66] = 1.0  # a 50 px body with 6 px of shadow-like band at the high-column end
    shadow = np.zeros((40, 80), bool)
    shadow[10:30, 60:66] = True
    cut, trimmed = _trim_cast_shadow(cov, shadow, skip=2, sides=(True, True, True, True))
    assert trimmed[1] and np.flatnonzero(cut[20] >= 0.5)[-1] == 59
    # the sun is behind that end: the dark band is the vehicle's own, it stays
    kept, trimmed = _trim_cast_shadow(cov, shadow, skip=2, sides=(True, False, True, True))
    assert trimmed == (False, False, False, False) and np.array_equal(kept, cov)


def _textured_car_scene(rng: np.random.Generator, H: int = 120, W: int = 200):
    """``frame(c, a) -> (image, mask)``: a textured 60 x 26 px body at pose (c, a) on a textured plate."""
    plate = textured(rng, H, W)
    body = textured(rng, H, W, amp=40, base=200)

    def frame(c, a):
        m = rect_mask(H, W, c, a, 60.0, 26.0)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        A = np.hstack([R.T, (np.array([W / 2, H / 2]) - R.T @ c)[:, None]])
        tex = cv2.warpAffine(body, A, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        return np.clip(m * tex + (1 - m) * plate, 0, 255).astype(np.uint8), m >= 0.5

    return frame


def test_alignment_at_a_fixed_heading_moves_only_the_centre():
    """The fall-back alignment for a vehicle the ground pulls aside: the heading stays, the shift is found."""
    scene = _textured_car_scene(np.random.default_rng(4))
    c_true, a_true = np.array([100.0, 60.0]), np.deg2rad(12.0)

    def frame(c):
        return scene(c, a_true)

    fitter = OrientedBoxFitter()
    img0, m0 = frame(c_true)
    fitter.fit(img0, one_blob(m0, 0))  # no prior: nothing to align yet
    from truebox.generator.extract.fit import _Template, BodyGeometry, to_gray

    chip_w, chip_h = 81, 41
    probe = _Template(np.zeros((chip_h, chip_w), np.float32), np.ones((chip_h, chip_w), bool), BodyGeometry(np.zeros(2), 0.0, 60, 26, 0), ())
    A = probe.affine(c_true, a_true)
    chip = cv2.warpAffine(to_gray(img0), A, (chip_w, chip_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    tpl = _Template(chip, np.ones((chip_h, chip_w), bool), BodyGeometry(np.zeros(2), 0.0, 60, 26, 0), (2.0, 0.0))
    img1, _ = frame(c_true + [1.3, -0.6])
    res = fitter._align(to_gray(img1), tpl, c_true, a_true + np.deg2rad(1.5), None, fix_angle=True)
    assert res is not None
    c, a = res[0], res[1]
    assert a == pytest.approx(a_true + np.deg2rad(1.5), abs=1e-12)  # the heading was not touched
    assert np.linalg.norm(c - (c_true + [1.3, -0.6])) < 0.6  # the shift was found despite the wrong heading
    free = fitter._align(to_gray(img1), tpl, c_true, a_true + np.deg2rad(1.5), None)
    assert abs(np.rad2deg(free[1] - a_true)) < 0.1  # while the free alignment turns back to the true heading


def test_a_vehicle_that_began_to_turn_while_mismatched_is_aligned_at_its_turn_not_at_the_prediction():
    """The fall-back for a partly mismatched vehicle searches the turn the motion allows."""
    H, W = 120, 200
    scene = _textured_car_scene(np.random.default_rng(5), H, W)
    c_true, a_pred = np.array([100.0, 60.0]), np.deg2rad(12.0)

    def frame(c, a):
        return scene(c, a)[0]

    from truebox.generator.extract.fit import _Template, BodyGeometry, to_gray

    fitter = OrientedBoxFitter()
    chip_w, chip_h = 81, 41
    probe = _Template(np.zeros((chip_h, chip_w), np.float32), np.ones((chip_h, chip_w), bool), BodyGeometry(np.zeros(2), 0.0, 60, 26, 0), ())
    chip = cv2.warpAffine(to_gray(frame(c_true, a_pred)), probe.affine(c_true, a_pred), (chip_w, chip_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    body_mask = rect_mask(chip_h, chip_w, np.array([(chip_w - 1) / 2, (chip_h - 1) / 2]), 0.0, 58.0, 24.0) >= 0.5  # the body alone
    tpl = _Template(chip, body_mask, BodyGeometry(np.zeros(2), 0.0, 60, 26, 0), (2.0, 0.0))
    fitter.fit(frame(c_true, a_pred), one_blob(rect_mask(H, W, c_true, a_pred, 60, 26) >= 0.5, 0))  # sets up the canvas
    # it has turned by 2 deg since, and bright stripes cross its rear half
    a_true = a_pred + np.deg2rad(2.0)
    img = to_gray(frame(c_true, a_true)).copy()
    img[:, 70:100][:, ::6] = 250
    res = fitter._held_angle_align(img, tpl, tpl, c_true, a_pred, None)
    assert res is not None
    assert abs(np.rad2deg(res[1] - a_true)) < 0.15  # its turn, not the predicted heading 2 deg behind
    assert np.linalg.norm(res[0] - c_true) < 0.3
    # a turn beyond what the motion allows is not followed
    far = fitter._held_angle_align(to_gray(frame(c_true, a_pred + np.deg2rad(8.0))), tpl, tpl, c_true, a_pred, None)
    assert far is None or abs(np.rad2deg(far[1] - a_pred)) <= fitter.hidden_max_turn_deg + 1e-9


def test_deviant_fills_a_standing_body_the_masks_missed_but_not_the_ground():
    from truebox.generator.extract.fit import _deviant

    rng = np.random.default_rng(3)
    h, w, n = 40, 80, 30
    back = rng.uniform(70, 110, (h, w))  # textured ground, the same under a standing vehicle in every frame
    body = np.zeros((h, w), bool)
    body[12:28, 16:64] = True
    sums = np.zeros((5, h, w))
    for _ in range(n):
        img = back + rng.normal(0, 2.0, (h, w))
        img[body] = 60.0 + rng.normal(0, 2.0, body.sum())  # paint darker than most of the ground
        sums += np.stack([img, back, img * img, back * back, img * back])
    coverage = np.zeros((h, w))
    coverage[12:28, 16:64] = 1.0
    coverage[14:26, 40:56] = 0.2  # a part of the body the masks missed in most frames
    got = _deviant(sums, n, coverage)
    hole = np.zeros((h, w), bool)
    hole[15:25, 41:55] = True
    # where the paint differs from the ground it is found; outside the body's hull nothing is
    differs = np.abs(60.0 - back) / back > 0.12
    assert got[hole & differs].mean() > 0.9
    assert not got[~body].any()


def test_shadow_band_behind_a_ground_rim_is_cut_when_the_rim_is_known():
    from truebox.generator.extract.fit import _trim_cast_shadow

    h, w = 40, 100
    cov = np.zeros((h, w))
    cov[8:32, 10:80] = 1.0  # the map: body 10..59, shadow band 60..71, mask grown over the ground 72..79
    shadow = np.zeros((h, w), bool)
    shadow[8:32, 60:72] = True
    rim = np.zeros((h, w), bool)
    rim[8:32, 72:80] = True
    # the band starts 8 px inside the map's edge, beyond the allowed 2: without the rim nothing is cut
    kept, t0 = _trim_cast_shadow(cov, shadow, skip=2)
    assert t0 == (False, False, False, False) and np.array_equal(kept, cov)
    out, t1 = _trim_cast_shadow(cov, shadow, skip=2, lead=rim)
    assert t1 == (False, True, False, False)
    cols = np.flatnonzero(out[20] >= 0.5)
    assert (cols[0], cols[-1]) == (10, 59)  # the band and the rim outside it go; the body stays
    # a rim with no band behind it cuts nothing
    plain, t2 = _trim_cast_shadow(cov, np.zeros((h, w), bool), skip=2, lead=rim)
    assert t2 == (False, False, False, False) and np.array_equal(plain, cov)


def test_ground_rim_marks_grown_ground_but_not_a_shadow_or_the_body():
    from truebox.generator.extract.fit import _ground_rim

    rng = np.random.default_rng(5)
    h, w, n = 40, 100, 30
    sums = np.zeros((5, h, w))
    for _ in range(n):
        back = rng.uniform(80, 120, (h, w))  # the ground sliding under a moving vehicle
        img = 0.8 * back + rng.normal(0, 2.0, (h, w))  # exposure: the ground at 0.8 of the plate
        img[8:32, 10:60] = 50.0 + rng.normal(0, 2.0, (24, 50))  # body
        img[8:32, 60:72] *= 0.5  # its cast shadow
        sums += np.stack([img, back, img * img, back * back, img * back])
    cov = np.zeros((h, w))
    cov[8:32, 10:80] = 1.0  # masks grown over 8 px of ground beyond the shadow
    rim = _ground_rim(sums, n, cov, depth_px=10.0)
    assert rim[10:30, 73:79].mean() > 0.95
    assert not rim[:, 10:71].any()


def test_ground_rim_keeps_paint_as_bright_as_the_ground_but_of_another_hue():
    from truebox.generator.extract.fit import _deviant, _ground_rim, to_gray

    rng = np.random.default_rng(7)
    h, w, n = 40, 100, 30
    sums, colour = np.zeros((5, h, w)), np.zeros((6, h, w))
    paint = np.array([60.0, 128.0, 74.0])  # BGR green, its grey level that of the grey ground
    for _ in range(n):
        back = np.repeat(rng.uniform(95, 105, (h, w))[..., None], 3, axis=2)
        img = back + rng.normal(0, 1.5, (h, w, 3))
        img[8:32, 10:60] = paint + rng.normal(0, 1.5, (24, 50, 3))  # the body
        gi, gb = (to_gray(x.astype(np.float32)).astype(np.float64) for x in (img, back))
        sums += np.stack([gi, gb, gi * gi, gb * gb, gi * gb])
        colour += np.concatenate([img, back], axis=2).transpose(2, 0, 1)
    cov = np.zeros((h, w))
    cov[8:32, 10:66] = 1.0  # masks grown over 6 px of ground past the body's end
    grey = _ground_rim(sums, n, cov, depth_px=10.0)
    assert grey[12:28, 12:20].mean() > 0.9  # in grey alone the body's end passes for ground
    rim = _ground_rim(sums, n, cov, depth_px=10.0, colour=colour)
    assert rim[10:30, 61:65].mean() > 0.95  # the grown ground still is rim
    assert not rim[:, 10:60].any()
    # a standing vehicle's body the masks missed stands out in colour too
    assert _deviant(sums, n, cov, colour=colour)[12:28, 15:55].mean() > 0.95
    assert _deviant(sums, n, cov)[12:28, 15:55].mean() < 0.2


def test_body_takes_in_a_part_the_masks_covered_less_often_when_coverage_links_it():
    h, w = 40, 120
    cov = np.zeros((h, w))
    cov[10:30, 10:70] = 0.9  # a trailer the masks held on most frames
    cov[10:30, 70:76] = 0.3  # the dark gap to the cab, in the masks on some frames
    cov[10:30, 76:96] = 0.6  # the cab, cut off on many frames
    cov[10:30, 80:84] = 0.45  # and patchy: its core is not one piece
    body = body_from_coverage(cov, 0.0)
    assert body is not None and body.length_px == pytest.approx(86.0, abs=1.0)  # 10..96
    # a blob that nothing links (another vehicle in the chip on a few frames) stays out
    cov[10:30, 70:76] = 0.0
    apart = body_from_coverage(cov, 0.0)
    assert apart.length_px == pytest.approx(60.0, abs=1.0)


@pytest.mark.parametrize("tilt_deg", [-3.0, 2.0])
def test_edge_axis_of_a_sharp_box_and_its_shadow(tilt_deg):
    from truebox.generator.extract.fit import _edge_axis

    rng = np.random.default_rng(7)
    h, w, k = 120, 220, 8  # drawn k times finer, then averaged down: edges as a camera sees them
    fine = np.full((h * k, w * k), 110.0, np.float32)
    centre = (110.0 * k, 60.0 * k)
    shadow = cv2.boxPoints(((centre[0] + 6 * k, centre[1] - 14 * k), (150 * k, 60 * k), tilt_deg))
    body = cv2.boxPoints((centre, (150 * k, 60 * k), tilt_deg))
    cv2.fillConvexPoly(fine, shadow.astype(np.int32), 55.0)  # the cast shadow: the body moved along the sun
    cv2.fillConvexPoly(fine, body.astype(np.int32), 70.0)
    img = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA) + rng.normal(0, 1.5, (h, w)).astype(np.float32)
    core = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(core, (body / k).astype(np.int32), 1)
    got = _edge_axis(img, core.astype(bool), 0.0)
    assert got is not None and got[1] > 0.85
    # OpenCV's box angle turns clockwise on screen, as the template's angles do
    assert np.rad2deg(got[0]) == pytest.approx(tilt_deg, abs=0.3)


def test_the_plate_is_converted_to_grey_once_while_the_same_array_comes():
    rng = np.random.default_rng(3)
    plate = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
    fitter = OrientedBoxFitter()
    first = fitter._background_gray(plate)
    assert fitter._background_gray(plate) is first
    assert np.allclose(first, cv2.cvtColor(plate, cv2.COLOR_BGR2GRAY))
    other = plate[::-1].copy()  # another plate: converted afresh
    assert np.allclose(fitter._background_gray(other), cv2.cvtColor(other, cv2.COLOR_BGR2GRAY))
    assert fitter._background_gray(None) is None


def _edge_run(line: np.ndarray, skip: int, lead: np.ndarray | None = None) -> int:
    """The band-depth rule for one line, written out plainly (the fitter's line-by-line form before it was vectorised)."""
    on = np.flatnonzero(line)
    start = skip if lead is None else skip + _edge_run(lead, skip)
    if on.size == 0 or on[0] > start:
        return 0
    jumps = np.flatnonzero(np.diff(on) > skip + 1)
    last = on[jumps[0]] if jumps.size else on[-1]
    return int(last) + 1


def test_edge_runs_of_many_lines_equal_the_run_of_each_line():
    """The vectorised band depth used by the shadow cut gives, line by line, what the one-line rule gives."""
    from truebox.generator.extract.fit import _edge_runs, _extent

    rng = np.random.default_rng(4)
    for trial in range(400):
        n, L = int(rng.integers(1, 10)), int(rng.integers(1, 30))
        lines = rng.uniform(size=(n, L)) < rng.uniform(0.1, 0.95)
        core = rng.uniform(size=(n, L)) < rng.uniform(0.2, 1.0)
        lead = (rng.uniform(size=(n, L)) < 0.5) if trial % 2 else None
        skip = int(rng.integers(0, 5))
        first, last = _extent(core)
        for reverse in (False, True):
            got = _edge_runs(lines, first, last, skip, lead, reverse=reverse)
            for i in range(n):
                on = np.flatnonzero(core[i])
                if on.size == 0:
                    assert got[i] == 0
                    continue
                seg = lines[i, on[0] : on[-1] + 1]
                lseg = None if lead is None else lead[i, on[0] : on[-1] + 1]
                if reverse:
                    seg, lseg = seg[::-1], None if lseg is None else lseg[::-1]
                assert got[i] == _edge_run(seg, skip, lseg), (trial, i, reverse)


@pytest.mark.parametrize("tilt_deg", [-0.6, 0.4])
def test_symmetry_axis_off_the_given_centre_by_a_quarter_pixel(tilt_deg):
    from truebox.generator.extract.fit import _symmetry_axis

    # the mirror line between two half-pixel shifts: a coarse slide leans the axis to fit it at one end
    img, mask = _mirror_symmetric_top_view(np.array([59.5, 29.75]), tilt_deg)
    found = _symmetry_axis(img, mask, (59.5, 29.5), 0.0)
    assert found is not None
    assert np.rad2deg(found[0]) == pytest.approx(tilt_deg, abs=0.1)


def test_a_light_body_part_beside_the_shadow_band_is_not_shadow_but_its_penumbra_rim_is():
    from types import SimpleNamespace

    from truebox.generator.extract.fit import _SHADOW_BINS

    h, w, n = 44, 100, 20
    fitter = OrientedBoxFitter()
    fitter._shadow_hist[np.searchsorted(_SHADOW_BINS, 0.5)] = 10 * fitter.min_shadow_pixels  # the capture's shadow: ratio 0.5
    cover = np.zeros((h, w))
    cover[6:38, 10:90] = 1.0  # body rows 6-27, shadow band rows 28-37 below it
    ratio = np.ones((h, w))
    ratio[28:36, 10:90] = 0.5  # umbra
    ratio[36:38, 10:90] = 0.8  # penumbra: the band's soft rim on the lit ground
    ratio[6:28, 10:24] = 0.75  # the body's dark bonnet, touching the band
    cand = (ratio < 0.95) & (cover > 0)
    tpl = SimpleNamespace(fg_sum=cover * n, fg_count=n, cand_sum=cand * float(n), ratio_sum=np.where(cand, ratio, 0.0) * n,
                          travel=0.0, follow=np.zeros((5, h, w)))  # fmt: skip
    _, shadow = fitter._shadow_maps(tpl)
    assert shadow[28:38, 30:80].all()  # umbra and penumbra
    # the bonnet stays body, but for the penumbra's width at the map's edge
    assert not shadow[6 + 3 : 28, 10 + 3 : 24].any()


@pytest.mark.parametrize("tilt_deg", [-1.5, 0.8])
def test_symmetry_axis_reaches_a_centre_line_a_shadow_band_moved_the_centre_off(tilt_deg):
    from truebox.generator.extract.fit import _symmetry_axis

    # a big chip (a 4K vehicle): its map's centre, pulled by a shadow band, lies 4.5 px off the centre line
    centre = np.array([119.5, 59.5])
    img, mask = _mirror_symmetric_top_view(centre, tilt_deg, scale=2.0)
    found = _symmetry_axis(img, mask, (119.5, 64.0), 0.0)
    assert found is not None and found[1] > 0.9
    assert np.rad2deg(found[0]) == pytest.approx(tilt_deg, abs=0.15)


def test_mirror_axis_of_a_body_between_its_cast_shadow_and_lit_ground():
    from truebox.generator.extract.fit import _mirror_axis

    # across-axis profile of a standing car on the body-aligned grid (quarter-pixel rows): its shadow
    # band (darker than the paint) on one side, lit ground (brighter) on the other, the mask grown
    # 3 px over the ground but cut 2 px into the shadow band: the core's middle lies 0.5 px off
    ys = np.arange(-24.0, 24.25, 0.25)
    y = ys[:, None] * np.ones((1, 40))
    img = np.full(y.shape, 61.0)
    img[(y >= -16) & (y < -11)] = 29.0  # cast shadow
    body = np.abs(y) <= 11
    img[body] = 38.0
    img[np.abs(y) < 6.5] = 46.0  # the roof between the side windows
    img[np.abs(y) < 1.5] = 52.0  # a roof stripe
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 3.2)  # 0.8 px
    core = (y >= -13) & (y <= 14)
    xsel = np.ones(40, bool)
    axis = _mirror_axis(img, core, ys, xsel, 0.5, 4.0)
    assert axis is not None and axis == pytest.approx(0.0, abs=0.15)


def test_mirror_axis_of_a_flat_roof_comes_from_the_outline():
    from truebox.generator.extract.fit import _mirror_axis

    # a box truck's roof: nothing across it to mirror but noise, the outline against the ground must do
    rng = np.random.default_rng(3)
    ys = np.arange(-24.0, 24.25, 0.25)
    y = ys[:, None] * np.ones((1, 40))
    img = np.where(np.abs(y) <= 11, 170.0, 100.0)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 3.2) + rng.normal(0, 0.5, y.shape).astype(np.float32)
    core = np.abs(y) <= 12
    axis = _mirror_axis(img, core, ys, np.ones(40, bool), 1.5, 4.0)
    assert axis is not None and axis == pytest.approx(0.0, abs=0.15)


def test_ground_the_masks_grew_over_at_an_end_is_cleared_but_a_deeper_grey_part_is_kept():
    from truebox.generator.extract.fit import _trim_ground_ends

    cov = np.zeros((40, 100))
    cov[10:30, 10:90] = 1.0  # body columns 10-84, and 5 columns of plain ground the masks grew over
    rim = np.zeros((40, 100), bool)
    rim[10:30, 85:90] = True
    out = _trim_ground_ends(cov, rim, slack=8.0, trimmed=(False, False, False, False))
    assert np.flatnonzero(out[20] >= 0.5)[-1] == 84  # the end of a central line moves in
    assert np.array_equal(out[10], cov[10]) and np.array_equal(out[29], cov[29])  # the side lines stay
    assert np.array_equal(out[:, :85], cov[:, :85])  # the other end and the body stay
    # deeper than a mask grows: a body part as grey as the road (a cab), kept
    deep = rim.copy()
    deep[10:30, 70:90] = True
    assert np.array_equal(_trim_ground_ends(cov, deep, slack=8.0, trimmed=(False,) * 4), cov)
    # an end a shadow was cut from is left to that cut
    assert np.array_equal(_trim_ground_ends(cov, rim, slack=8.0, trimmed=(False, True, False, False)), cov)


def _shadowed_frame(body, plate, c, a, L, Wd, sun, rng):
    """``body``'s texture as an ``L`` x ``Wd`` px box at pose ``(c, a)`` on ``plate``, its cast shadow the footprint moved by ``sun`` (half the light).

    Returns the grey frame (1 grey level of noise) and the blob's mask (body and shadow).
    """
    H, W = plate.shape
    m = rect_mask(H, W, c, a, L, Wd)
    s = rect_mask(H, W, c + sun, a, L, Wd)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    A = np.hstack([R.T, (np.array([W / 2, H / 2]) - R.T @ c)[:, None]])
    tex = cv2.warpAffine(body, A, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    img = m * tex + (1 - m) * plate * (1 - 0.5 * s) + rng.normal(0, 1.0, (H, W))
    return to_gray(np.clip(img, 0, 255).astype(np.uint8)), (m >= 0.5) | (s >= 0.5)


def test_turned_vehicle_is_aligned_without_the_shadow_its_template_holds():
    """A template cut with the cast shadow on its right: 30 degrees of turn later the shadow lies elsewhere round the body."""
    rng = np.random.default_rng(6)
    H, W = 160, 220
    plate = textured(rng, H, W, amp=1.5, base=120.0)
    body = textured(rng, H, W, amp=4.0, base=140.0)
    body[H // 2 - 7 : H // 2 + 7, W // 2 + 4 : W // 2 + 14] -= 60.0  # a windscreen
    L, Wd, sun = 60.0, 26.0, np.array([0.0, 8.0])  # plate px from the body to its cast shadow

    def frame(c, a):
        return _shadowed_frame(body, plate, c, a, L, Wd, sun, rng)

    c0 = np.array([110.0, 80.0])
    g0, blob0 = frame(c0, 0.0)
    chip_w, chip_h = 81, 51
    probe = _Template(np.zeros((chip_h, chip_w), np.float32), np.ones((chip_h, chip_w), bool), BodyGeometry(np.zeros(2), 0.0, L, Wd, 0), ())
    A = probe.affine(c0, 0.0)
    chip = cv2.warpAffine(g0, A, (chip_w, chip_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    mask = cv2.warpAffine(blob0.astype(np.uint8), A, (chip_w, chip_h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP) > 0
    fitter = OrientedBoxFitter()
    fitter.fit(g0, one_blob(blob0, 0))  # no prior: nothing aligned, the frame's canvas is set
    tpl = _Template(chip, mask, BodyGeometry(np.zeros(2), 0.0, L + 8, Wd + 8, 0), fitter.sigmas)
    tpl.chip_heading, tpl.fg_count = np.exp(0j), fitter.mask_refine_at[0]
    known = BodyGeometry(np.zeros(2), 0.0, L, Wd, tpl.fg_count)  # the body, as its coverage gives it
    fitter._estimate_body = lambda t, angle_rad=None: known
    fitter.shadow_direction = lambda: sun / np.linalg.norm(sun)
    assert fitter._body_view(tpl, np.deg2rad(2.0)) is tpl  # hardly turned: the whole template
    for deg in (30.0, -30.0):
        a = np.deg2rad(deg)
        c = c0 + [3.0, -2.0]
        g, _ = frame(c, a)
        view = fitter._body_view(tpl, a)
        assert view is not tpl and view.mask.sum() < tpl.mask.sum()
        full = fitter._align(g, tpl, c, a, None)
        got = fitter._align(g, view, c, a, None)
        full_deg, got_deg = abs(np.rad2deg(full[1] - a)), abs(np.rad2deg(got[1] - a))
        full_px, got_px = np.linalg.norm(full[0] - c), np.linalg.norm(got[0] - c)
        assert got_deg < 0.12 and got_px < 0.15, (deg, got_deg, got_px)
        # the old shadow in the whole template pulls it off by more than twice that
        assert full_deg > 2 * got_deg and full_px > 2 * got_px, (deg, full_deg, full_px)


def test_holds_still_marks_a_dark_body_part_over_textured_ground_but_not_its_shadow():
    from truebox.generator.extract.fit import _holds_still

    rng = np.random.default_rng(11)
    n, h, w = 40, 6, 16
    sums = np.zeros((5, h, w))
    for i in range(n):
        # crossing stripes slide under the template: the background under each pixel swings
        back = np.where(((np.arange(w) + 2 * i) // 4) % 2, 180.0, 90.0)[None, :].repeat(h, 0) + rng.normal(0, 2, (h, w))
        img = np.empty((h, w))
        img[:, :4] = 30.0 + rng.normal(0, 3, (h, 4))  # a dark windscreen: ratio ~0.23, like a deep shadow
        img[:, 4:8] = 0.3 * back[:, 4:8] + rng.normal(0, 3, (h, 4))  # the cast shadow beyond it
        img[:, 8:12] = 210.0 + rng.normal(0, 6, (h, 4))  # a bright roof, noisier
        img[:, 12:] = back[:, 12:]  # lit ground
        sums += np.stack([img, back, img * img, back * back, img * back])
    still = _holds_still(sums, n, min_swing=6.0)
    assert still[:, :4].all() and still[:, 8:12].all()
    assert not still[:, 4:8].any() and not still[:, 12:].any()
    # over flat ground no shadow would have swung: nothing can be told, nothing is marked
    flat = sums.copy()
    flat[1] = 120.0 * n
    flat[3] = 120.0**2 * n + 4.0 * n  # background std 2
    flat[4] = flat[0] * 120.0
    assert not _holds_still(flat, n, min_swing=6.0).any()


def test_a_windscreen_at_the_shadow_end_is_no_shadow_where_textured_ground_slid_under_it():
    from types import SimpleNamespace

    from truebox.generator.extract.fit import _SHADOW_BINS

    rng = np.random.default_rng(4)
    h, w, n = 30, 90, 30
    fitter = OrientedBoxFitter()
    fitter._shadow_hist[np.searchsorted(_SHADOW_BINS, 0.4)] = 10 * fitter.min_shadow_pixels  # the capture's shadow: ratio 0.4
    cover = np.zeros((h, w))
    cover[5:25, 10:80] = 1.0  # body columns 10-69, windscreen 64-69, cast shadow 70-79 ahead of it
    follow = np.zeros((5, h, w))
    ratio_sum = np.zeros((h, w))
    cand_sum = np.zeros((h, w))
    for i in range(n):
        back = np.where(((np.arange(w) + 3 * i) // 5) % 2, 170.0, 80.0)[None, :].repeat(h, 0) + rng.normal(0, 2, (h, w))
        img = back.copy()
        img[5:25, 10:64] = 200.0 + rng.normal(0, 4, (20, 54))
        img[5:25, 64:70] = 0.4 * 125.0 + rng.normal(0, 3, (20, 6))  # as dark as the shadow, on average
        img[5:25, 70:80] = 0.4 * back[5:25, 70:80] + rng.normal(0, 3, (20, 10))
        r = img / back
        cand = (r > 0.2) & (r < 0.6)
        cand_sum += cand
        ratio_sum += np.where(cand, r, 0.0)
        follow += np.stack([img, back, img * img, back * back, img * back])
    tpl = SimpleNamespace(fg_sum=cover * n, fg_count=n, cand_sum=cand_sum, ratio_sum=ratio_sum, travel=0.0, follow=follow)
    _, shadow = fitter._shadow_maps(tpl)
    assert shadow[8:22, 72:78].all()  # the cast shadow
    assert not shadow[5:25, 64:70].any()  # the windscreen, as dark, held still while the stripes slid by


def test_an_end_as_dark_as_what_lies_beyond_keeps_the_coverage_edge_not_a_faint_step_inside():
    h, w = 40, 120
    cover = np.zeros((h, w))
    cover[10:30, 20:80] = 1.0  # the body: columns 20-79
    img = np.full((h, w), 100.0)  # lit ground
    img[10:30, 20:70] = 200.0  # a white box
    img[10:30, 70:80] = 30.0  # the cab's dark glass at the front ...
    img[10:30, 77:80] = 33.0  # ... with a faint step inside it (a frame, compression)
    img[8:32, 80:92] = 31.0  # and its cast shadow beyond, as dark
    body = body_from_coverage(cover, 0.0, img)
    assert body.length_px == pytest.approx(60.0, abs=0.5)
    assert body.offset_px[0] == pytest.approx(49.5, abs=0.3)


def test_on_a_fine_plate_the_body_edge_is_found_where_the_masks_grew_past_it_by_more_than_four_pixels():
    from types import SimpleNamespace

    h, w, n = 60, 160, 20
    fitter = OrientedBoxFitter(px_per_m=28.0)  # the masks may grow 0.4 m = 11 px past a body
    cover = np.zeros((h, w))
    cover[18:42, 20:125] = 1.0  # the body is columns 20-119: its masks reached 5 px further at the front
    chip = np.full((h, w), 100.0, np.float32)
    chip[18:42, 20:120] = 200.0
    tpl = SimpleNamespace(fg_sum=cover * n, fg_count=n, cand_sum=np.zeros((h, w)), ratio_sum=np.zeros((h, w)), travel=0.0,
                          follow=np.zeros((5, h, w)), colour_sum=None, turned=0.0, heading_sum=1 + 0j, chip=chip,
                          cx=(w - 1) / 2, cy=(h - 1) / 2, coarse=None)  # fmt: skip
    body = fitter._estimate_body(tpl, angle_rad=0.0)
    assert body.length_px == pytest.approx(100.0, abs=0.5)
    assert body.width_px == pytest.approx(24.0, abs=0.5)


def test_a_dark_side_window_inside_a_light_body_is_not_taken_for_its_side_where_the_ground_is_known():
    h, w = 50, 110
    cover = np.zeros((h, w))
    cover[13:37, 19:91] = 1.0  # the masks grew 1 px past the body (rows 14-35: 22 px; columns 20-89)
    img = np.full((h, w), 94.0, np.float32)  # grey ground
    img[14:36, 20:90] = 111.0  # a light body, its outline a weak step ...
    img[16:34, 35:75] = 120.0  # ... its roof lighter still ...
    img[16:18, 35:75] = 70.0  # ... between dark side windows, much stronger steps 2 px inside
    img[32:34, 35:75] = 70.0
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    no_ground = np.zeros((h, w), bool)  # moving over known ground: no plain ground inside the masks
    body = body_from_coverage(cover, 0.0, img, search_px=4.0, rim=no_ground, edge_blur_px=1.5)
    assert body.width_px == pytest.approx(22.0, abs=1.0)
    assert body.offset_px[1] == pytest.approx(24.5, abs=0.3)
    # without the ground known, the strongest step near the masks' edge is the window's
    assert body_from_coverage(cover, 0.0, img, search_px=4.0, rim=no_ground).width_px < 19.0
    # where the masks grew over plain ground (the rim, 4 px on one side), the side's edge is looked for past it
    grown = cover.copy()
    grown[9:13, 19:91] = 1.0
    rim = np.zeros((h, w), bool)
    rim[9:13, 19:91] = True
    body = body_from_coverage(grown, 0.0, img, search_px=5.0, rim=rim, edge_blur_px=1.5)
    assert body.width_px == pytest.approx(22.0, abs=1.0)
    assert body.offset_px[1] == pytest.approx(24.5, abs=0.5)


def test_a_side_edge_is_found_past_a_rim_deeper_than_the_search_and_not_on_a_lane_line_beyond_the_map():
    # a 4K plate: the masks of a moving van grew 9 px past both its sides over plain ground (the rim),
    # more than the 7 px the edge is otherwise looked for, and a white lane line runs 2 px beyond the map
    h, w = 80, 140
    cover = np.zeros((h, w))
    cover[11:53, 20:100] = 1.0  # the body is rows 20-43 (24 px), columns 20-99
    img = np.full((h, w), 106.0, np.float32)
    img[20:44, 20:100] = 70.0  # dark paint
    img[26:38, 35:85] = 80.0  # its roof
    img[55:58, :] = 168.0  # the lane line
    img = cv2.GaussianBlur(img, (0, 0), 1.2)
    rim = np.zeros((h, w), bool)
    rim[11:20, 20:100] = True
    rim[44:53, 20:100] = True
    body = body_from_coverage(cover, 0.0, img, search_px=7.0, rim=rim, edge_blur_px=3.6)
    assert body.width_px == pytest.approx(24.0, abs=1.0)
    assert body.offset_px[1] == pytest.approx(31.5, abs=0.5)


def test_a_standing_dark_car_does_not_outvote_a_moving_vehicle_on_the_sun():
    from types import SimpleNamespace

    fitter = OrientedBoxFitter(px_per_m=12.0)
    fitter.shadow_ratio_estimate = lambda: 0.5
    votes = {}

    def track(tid, travel, vote):
        votes[tid] = np.asarray(vote, float)
        # (frames, shadow ratio, vote, read off a band's slant) as the fitter's own vote caches it
        return SimpleNamespace(tid=tid, fg_count=30, turned=0.0, travel=travel, vote=(30, 0.5, votes[tid], True))

    def sun(*tracks):
        fitter._templates = {t.tid: t for t in tracks}
        fitter._learned += 1  # what was learned changed: vote again
        return fitter.shadow_direction()

    fitter._shadow_vote = lambda tpl: votes[tpl.tid]
    moving = track(1, 200.0, [0.0, 1.0])
    standing = track(2, 0.1, [0.0, -1.0])  # a dark car's paint reads as a shadow on its far side
    assert np.allclose(sun(moving, standing), [0.0, 1.0])
    assert sun(moving) is None and sun(standing) is None  # one track alone decides nothing
    assert sun(standing, track(3, 0.0, [0.1, -1.0]))[1] < -0.9  # where none moved, the standing ones vote


def test_a_standing_dark_body_is_centred_on_its_mirror_line_beside_a_shadow_the_masks_took_in():
    h, w = 120, 200
    cover = np.zeros((h, w))
    cover[30:91, 40:160] = 1.0  # a dark body (rows 30-69) and its cast shadow below it (rows 70-90)
    img = np.full((h, w), 60.0, np.float32)
    img[70:91, 40:160] = 30.0  # the shadow: half the ground
    img[30:70, 40:160] = 20.0  # the body, darker still ...
    img[38:62, 70:130] = 38.0  # ... with its lighter glass about its centre line (row 49.5)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    body = body_from_coverage(cover, None, img, search_px=4.0, stood=True)  # no heading from motion
    assert body.width_px == pytest.approx(40.0, abs=0.5)
    assert body.offset_px[1] == pytest.approx(49.5, abs=0.3)
    # a body that moved (its masks told from its shadow by the ground sliding under it) has its mirror line
    # looked for near its edges' midpoint only
    assert body_from_coverage(cover, None, img, search_px=4.0).width_px > 55.0


def _moving_body_sums(rng: np.random.Generator, h: int, w: int, centre, L: float, W: float, n: int = 30, texture=30.0, shadow_rows: int = 6):
    """Template-frame sums of a body keeping its look while textured ground slides under it, its cast shadow below.

    ``texture``: the ground's std, a number or one per row. Returns the ``(5, h, w)``
    sums, the mean image and the shadow's pixels.
    """
    a = rect_mask(h, w, np.asarray(centre, float), 0.0, L, W)  # each pixel's share of the body
    shade = np.zeros((h, w))
    top = int(np.ceil(centre[1] + W / 2))
    shade[top : top + shadow_rows, int(centre[0] - L / 2) : int(centre[0] + L / 2)] = 1.0
    shade = np.clip(shade - a, 0.0, 1.0)
    field = cv2.GaussianBlur(rng.normal(0, 1, (h, w + 3 * n)), (0, 0), 1.5)
    field = 120.0 + np.broadcast_to(np.asarray(texture, float).reshape(-1, 1), (h, 1)) * field / field.std()
    body = 150.0 + 25.0 * (np.abs(np.arange(h)[:, None] - centre[1]) < W / 4) + np.zeros((h, w))  # a lighter roof
    sums, mean = np.zeros((5, h, w)), np.zeros((h, w))
    for i in range(n):
        back = field[:, 3 * i : 3 * i + w]  # the ground slides 3 px a frame
        img = a * (body + rng.normal(0, 1.5, (h, w))) + (1 - a) * back * (1.0 - 0.5 * shade) + rng.normal(0, 1.0, (h, w))
        sums += np.stack([img, back, img * img, back * back, img * back])
        mean += img / n
    return sums, mean, shade > 0.5


def _motion_maps(sums: np.ndarray, n: int = 30):
    from truebox.generator.extract.fit import _follows_ground, _holds_still

    return _holds_still(sums, n, 4.0, margin=2.0), _follows_ground(sums, n, 2.0, 0.5)


@pytest.mark.parametrize("with_shadow_map", [False, True])
def test_a_moving_body_gets_its_edges_where_it_held_still_and_the_ground_slid_by(with_shadow_map):
    h, w, c, L, W = 48, 120, np.array([60.3, 23.6]), 70.4, 20.6
    sums, mean, shade = _moving_body_sums(np.random.default_rng(3), h, w, c, L, W)
    # the masks missed 4 px of the shadow side (paint like the road) and grew 3 px past each end
    cover = rect_mask(h, w, c - [0.0, 2.0], 0.0, L + 6.0, W - 4.0)
    shadow = shade if with_shadow_map else None
    body = body_from_coverage(cover, 0.0, mean, shadow=shadow, motion=_motion_maps(sums))
    assert body.length_px == pytest.approx(L, abs=0.3)
    assert body.width_px == pytest.approx(W, abs=0.3)
    assert np.abs(body.offset_px - c).max() <= 0.3
    masks_only = body_from_coverage(cover, 0.0, mean, shadow=shadow)
    assert abs(masks_only.width_px - W) > 3.0  # what the masks and the image alone give


def test_over_plain_ground_no_edge_is_witnessed_and_without_a_shadow_map_one_side_is_not_taken_alone():
    h, w, c, L, W = 48, 120, np.array([60.3, 23.6]), 70.4, 20.6
    cover = rect_mask(h, w, c - [0.0, 2.0], 0.0, L + 6.0, W - 4.0)
    flat, mean, _ = _moving_body_sums(np.random.default_rng(3), h, w, c, L, W, texture=0.5)
    still, ground = _motion_maps(flat)
    assert not still.any() and not ground.any()
    a, b = body_from_coverage(cover, 0.0, mean, motion=(still, ground)), body_from_coverage(cover, 0.0, mean)
    assert (a.length_px, a.width_px, *a.offset_px) == (b.length_px, b.width_px, *b.offset_px)
    # textured ground only below the body (its shadow side): that side alone is witnessed
    rows = np.where(np.arange(h) > c[1], 30.0, 0.5)
    sums, mean, shade = _moving_body_sums(np.random.default_rng(3), h, w, c, L, W, texture=rows)
    motion = _motion_maps(sums)

    def side_errors(body):
        return body.offset_px[1] + body.width_px / 2 - (c[1] + W / 2), body.offset_px[1] - body.width_px / 2 - (c[1] - W / 2)

    # the witnessed side, and the other one where the mirror line puts it
    assert np.abs(side_errors(body_from_coverage(cover, 0.0, mean, shadow=shade, motion=motion))).max() <= 0.5
    assert np.abs(side_errors(body_from_coverage(cover, 0.0, mean, shadow=shade))).min() > 3.0  # the masks and the image alone
    # no shadow map: the masks' upper edge may hold a shadow no map tells apart, so the lower side waits for it
    assert body_from_coverage(cover, 0.0, mean, motion=motion).width_px == body_from_coverage(cover, 0.0, mean).width_px


def test_a_moving_car_whose_mask_lies_across_its_motion_gets_its_template_along_the_motion():
    """A light car's mask in pieces (only a band across it): its template is cut on the way it moves, not on the band."""
    from truebox.generator.extract.fit import _rectangle_along

    scene = _textured_car_scene(np.random.default_rng(2), H=120, W=260)
    fitter, tracker = OrientedBoxFitter(), Tracker(min_hits=1)
    tid = None
    for k in range(10):
        c = np.array([60.0 + 6.0 * k, 60.0])  # drives right at 6 px a frame
        img, _ = scene(c, 0.0)
        band = rect_mask(120, 260, c + [18.0, 0.0], 0.0, 12.0, 26.0) >= 0.5  # 12 px along, 26 across
        st = tracker.update(fitter.fit(img, one_blob(band, k), tracker.predict(k / 30.0)), k / 30.0)
        tid = int(st.track_id[0])
        if k < 2:
            assert not fitter.has_template(tid)  # no motion known yet, or no stable blob
    assert fitter.has_template(tid)
    heading = float(np.angle(fitter._templates[tid].chip_heading))
    assert abs(np.cos(heading)) > 0.99  # along the motion, not across it
    # the rectangle along a given direction holds the band's pixel corners
    centre, fwd, L, W = _rectangle_along(band, np.zeros(2), np.array([1.0, 0.0]))
    rows, cols = np.nonzero(band)
    assert (L, W) == (float(np.ptp(cols) + 1), float(np.ptp(rows) + 1)) and L < W
    assert np.allclose(centre, [0.5 * (cols.min() + cols.max()), 0.5 * (rows.min() + rows.max())])


def test_a_drifted_prediction_of_a_moving_vehicle_is_brought_back_to_its_slip_bound():
    """A hidden vehicle's prediction that turned away from the way it moves is held within the slip's bound of its motion."""
    fitter = OrientedBoxFitter(max_slip_deg=10.0)

    def bounded(angle_deg, velocity, width=20.0):
        f = np.array([np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))])
        g = fitter._within_slip(f, np.asarray(velocity, float), width)
        return float(np.rad2deg(np.arctan2(g[1], g[0])))

    assert bounded(40.0, [120.0, 0.0]) == pytest.approx(10.0)  # drifted: back to the bound, on its side
    assert bounded(45.0, [0.0, 120.0]) == pytest.approx(80.0)  # moving down the plate
    assert bounded(6.0, [120.0, 0.0]) == pytest.approx(6.0)  # a slip within the bound stays
    assert bounded(150.0, [120.0, 0.0]) == pytest.approx(170.0)  # driving backwards: the same axis
    assert bounded(40.0, [15.0, 0.0]) == pytest.approx(40.0)  # too slow to tell: as predicted
    # in the fitter, a car aligned from a prediction turned 40 deg off its motion comes out on its heading
    from truebox.generator.extract.track import TrackStates

    scene = _textured_car_scene(np.random.default_rng(6), H=120, W=260)
    tracker = Tracker(min_hits=1)
    for k in range(8):
        img, m = scene(np.array([60.0 + 4.0 * k, 60.0]), 0.0)  # drives right at 4 px a frame
        st = tracker.update(fitter.fit(img, one_blob(m, k), tracker.predict(k / 30.0)), k / 30.0)
    assert fitter.has_template(int(st.track_id[0]))
    img, m = scene(np.array([92.0, 60.0]), 0.0)
    pred = tracker.predict(8 / 30.0)
    turned = np.deg2rad(40.0)
    drifted = TrackStates(**{**pred.__dict__, "forward_px": np.array([[np.cos(turned), np.sin(turned)]]), "angle_rad": np.array([turned])})
    boxes = fitter.fit(img, one_blob(m, 8), drifted)
    assert abs(np.rad2deg(np.arctan2(boxes.forward_px[0, 1], boxes.forward_px[0, 0]))) < 0.5


def test_the_shadow_ratio_is_the_shadows_peak_not_the_rise_of_lit_ground_at_the_tests_upper_bound():
    from truebox.generator.extract.fit import _SHADOW_BINS

    # the candidates of a capture: a cast shadow's sharp peak at 0.49, dark paint spread
    # over every ratio, and lit ground that is barely dimmed piling up towards the test's
    # upper bound (0.95), past which no candidate can lie
    fitter = OrientedBoxFitter()
    lo, hi = fitter.shadow_ratio
    r = _SHADOW_BINS
    h = 5000.0 * np.exp(-0.5 * ((r - 0.49) / 0.035) ** 2) + 1500.0 + 3500.0 * np.clip((r - 0.84) / 0.09, 0.0, 1.0)
    h[(r < lo - 0.005) | (r > hi + 0.005)] = 0.0
    fitter._shadow_hist[:] = np.round(h).astype(np.int64)
    assert fitter.shadow_ratio_estimate() == pytest.approx(0.495, abs=0.011)
    # with no shadow in the capture the lit ground's rise is no shadow ratio
    fitter._shadow_hist[:] = np.round(np.where(r < 0.6, 1500.0, h)).astype(np.int64)
    assert fitter.shadow_ratio_estimate() is None


def _shadow_scene(angle_deg: float, sun_deg: float, offset_px: float, L=60.0, W=24.0, size=(140, 180), k=0.5, glass_px=0.0, rng=None):
    """A ratio map (mean image / background): lit ground 1, a light body, its box shadow swept along the sun.

    The shadow is the hull of the footprint and the footprint moved ``offset_px`` towards
    ``sun_deg`` (map angle), drawn at ratio ``k`` and blurred like a penumbra; ``glass_px``
    adds a windscreen as dark as the shadow at the body's front, inside its outline.
    Returns ``(ratio, BodyGeometry of the body without the glass, centre)``.
    """
    h, w = size
    c = np.array([w / 2.0, h / 2.0])
    a = np.deg2rad(angle_deg)
    ax, ay = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    foot = np.array([c + sx * L / 2 * ax + sy * W / 2 * ay for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))])
    d = offset_px * np.array([np.cos(np.deg2rad(sun_deg)), np.sin(np.deg2rad(sun_deg))])
    hull = cv2.convexHull(np.concatenate([foot, foot + d]).astype(np.float32))
    S = 8  # drawn at 8x and averaged down: sub-pixel edges
    big = np.ones((h * S, w * S), np.float32)
    cv2.fillConvexPoly(big, np.round((hull.reshape(-1, 2) + 0.5) * S - 0.5).astype(np.int32), k)
    cv2.fillConvexPoly(big, np.round((foot + 0.5) * S - 0.5).astype(np.int32), 1.6)
    ratio = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    ratio = cv2.GaussianBlur(ratio, (0, 0), 1.0)
    front = L / 2
    if glass_px > 0:  # the glass at the nose: the body's outline as the fitter may judge it ends behind it
        rr, cc = np.indices((h, w))
        along, across = (cc - c[0]) * ax[0] + (rr - c[1]) * ax[1], (cc - c[0]) * ay[0] + (rr - c[1]) * ay[1]
        ratio[(along > L / 2 - glass_px) & (along < L / 2) & (np.abs(across) < W / 2 - 1)] = 0.42
        front = L / 2 - glass_px
    if rng is not None:
        ratio = ratio + rng.normal(0, 0.02, ratio.shape)
    mid = 0.5 * (front - L / 2)
    body = BodyGeometry(mid * ax + c - [(w - 1) / 2.0, (h - 1) / 2.0], float(a), front + L / 2, W, 30)
    return ratio.astype(np.float64), body, ((w - 1) / 2.0, (h - 1) / 2.0)


def _angle_between(v, deg):
    return abs(np.degrees(np.angle(np.exp(1j * (np.arctan2(v[1], v[0]) - np.deg2rad(deg))))))


@pytest.mark.parametrize("angle_deg, sun_deg", [(0.0, 80.0), (0.0, 100.0), (12.0, -70.0), (-30.0, 10.0), (90.0, 200.0), (45.0, 45.0 + 155.0)])
def test_the_shadow_band_gives_the_sun_off_the_body_axes(angle_deg, sun_deg):
    from truebox.generator.extract.fit import shadow_band_direction

    # a sun 10-25 degrees off a body's side or end: the band on that side is as deep as the shadow's
    # offset across it; its slant, not its depth, tells how far the sun leans along the body
    ratio, body, centre = _shadow_scene(angle_deg, sun_deg, 14.0, rng=np.random.default_rng(3))
    v, depth = shadow_band_direction(ratio, body, centre, 0.5, 0.1)
    assert _angle_between(v, sun_deg) < 3.0, (v, sun_deg)
    assert 8.0 < depth < 16.0


def test_a_dark_windscreen_at_the_nose_does_not_turn_the_sun_towards_the_front():
    from truebox.generator.extract.fit import shadow_band_direction

    # a truck in a sun from its side: its windscreen, as dark as the shadow, lies beyond the outline the
    # masks and shadow cut gave it; the side band is deeper than the glass and its slant keeps the sun
    ratio, body, centre = _shadow_scene(0.0, 95.0, 16.0, L=110.0, W=28.0, size=(120, 200), glass_px=7.0)
    v, depth = shadow_band_direction(ratio, body, centre, 0.5, 0.1)
    assert _angle_between(v, 95.0) < 3.0, v
    assert depth > 12.0  # the side band's, not the glass's 7 px


def test_no_shadow_band_gives_no_direction():
    from truebox.generator.extract.fit import shadow_band_direction

    ratio, body, centre = _shadow_scene(20.0, 60.0, 0.0)
    assert shadow_band_direction(ratio, body, centre, 0.5, 0.1) is None


def test_ground_pixels_of_a_template_are_left_out_where_the_vehicle_drove_onto_other_ground():
    """A car learned over a plain road with its shadow and a rim of road in its mask, now with a zebra crossing under its front half."""
    rng = np.random.default_rng(11)
    H, W = 160, 220
    L, Wd, sun = 60.0, 26.0, np.array([0.0, 9.0])  # plate px from the body to its cast shadow
    body = textured(rng, H, W, amp=6.0, base=75.0)  # a dark car
    body[H // 2 - 8 : H // 2 + 8, W // 2 + 8 : W // 2 + 18] -= 30.0  # its windscreen
    body[H // 2 - 3 : H // 2 + 3, W // 2 - 25 : W // 2 + 25] += 100.0  # a light roof stripe

    def frame(c, a, plate):
        return _shadowed_frame(body, plate, c, a, L, Wd, sun, rng)

    road = textured(rng, H, W, amp=1.5, base=110.0)
    crossing = road.copy()
    rows = np.arange(H)[:, None] + np.zeros((1, W))
    cols = np.zeros((H, 1)) + np.arange(W)[None]
    crossing[((rows // 5) % 2 == 0) & (cols >= 112)] = 225.0  # white stripes along the car's axis, under its front half
    c0 = np.array([110.0, 80.0])
    g0, blob0 = frame(c0, 0.0, road)
    chip_w, chip_h = 91, 61
    probe = _Template(np.zeros((chip_h, chip_w), np.float32), np.ones((chip_h, chip_w), bool), BodyGeometry(np.zeros(2), 0.0, L, Wd, 0), ())
    A = probe.affine(c0, 0.0)
    chip = cv2.warpAffine(g0, A, (chip_w, chip_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    grown = cv2.dilate(blob0.astype(np.uint8), np.ones((5, 5), np.uint8))  # the masks grew a rim of road round it
    mask = cv2.warpAffine(grown, A, (chip_w, chip_h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP) > 0
    fitter = OrientedBoxFitter()
    fitter.fit(g0, one_blob(blob0, 0))  # no prior: nothing aligned, the frame's canvas is set
    tpl = _Template(chip, mask, BodyGeometry(np.zeros(2), 0.0, L + 8, Wd + 8, 0), fitter.sigmas)
    # what the learning frames saw, driving along the plain road
    n = fitter.mask_refine_at[0]
    for k in range(n):
        c = c0 + [2.0 * k - n, 0.0]
        g, _ = frame(c, 0.0, road)
        Ak = tpl.affine(c, 0.0)
        im = cv2.warpAffine(g, Ak, (chip_w, chip_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP).astype(np.float64)
        bk = cv2.warpAffine(road.astype(np.float32), Ak, (chip_w, chip_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP).astype(np.float64)
        tpl.follow += np.stack([im, bk, im * im, bk * bk, im * bk])
    tpl.fg_count = n - 1
    assert fitter._on_learned_ground(tpl, tpl, crossing.astype(np.float32), c0, 0.0) is tpl  # too few frames to know its ground
    tpl.fg_count = n
    # on the road it was learned on, the template stays whole
    g, _ = frame(c0, 0.0, road)
    assert fitter._on_learned_ground(tpl, tpl, road.astype(np.float32), c0, 0.0) is tpl
    a_true, c_true = np.deg2rad(0.5), c0 + [1.2, -0.7]
    g, _ = frame(c_true, a_true, crossing)
    view = fitter._on_learned_ground(tpl, tpl, crossing.astype(np.float32), c0, 0.0)
    assert view is not tpl and view.on_changed_ground
    left = tpl.mask & ~view.mask
    # ground and shadow are left out where the stripes lie; of the body only what looked like
    # a shadow on the plain road (a dark car's paint): nothing lighter than the road
    on_body = rect_mask(chip_h, chip_w, np.array([tpl.cx, tpl.cy]), 0.0, L - 2, Wd - 2) >= 0.5
    paint = on_body & (chip > 1.1 * 110.0)
    assert left.sum() > 100 and paint.sum() > 100 and not (left & paint).any()
    assert not left[:, : int(tpl.cx) - 3].any()
    full = fitter._align(g, tpl, c0, 0.0, None)
    got = fitter._align(g, view, c0, 0.0, None)
    full_deg, got_deg = abs(np.rad2deg(full[1] - a_true)), abs(np.rad2deg(got[1] - a_true))
    full_px, got_px = np.linalg.norm(full[0] - c_true), np.linalg.norm(got[0] - c_true)
    assert got_deg < 0.25 and got_px < 0.15, (got_deg, got_px)
    # the whole template's shadow and rim read the stripes and pull it off
    assert full_deg > 2 * got_deg and full_px > 2 * got_px, (full_deg, got_deg, full_px, got_px)


def test_a_template_view_on_part_of_its_mask_aligns_as_a_template_cut_with_that_mask():
    """A view shares its template's gradients: its levels equal those of a template built anew on the smaller mask."""
    rng = np.random.default_rng(12)
    chip = textured(rng, 41, 81, amp=30.0, base=120.0).astype(np.float32)
    mask = np.ones(chip.shape, bool)
    part = mask.copy()
    part[:, 50:] = False
    body = BodyGeometry(np.zeros(2), 0.0, 60, 26, 0)
    for max_pixels in (0, 500):  # every pixel; a sub-grid
        tpl = _Template(chip, mask, body, (2.0, 0.0), max_pixels)
        view = tpl.view(part, (0.0,))
        fresh = _Template(chip, part, body, (0.0,), max_pixels)
        assert view.mask is part and tpl.mask is mask and len(tpl.levels) == 2
        assert np.array_equal(view.srr, fresh.srr) and np.array_equal(view.scc, fresh.scc)
        assert len(view.levels) == 1 and view.levels[0].sigma == 0.0
        np.testing.assert_allclose(view.levels[0].tn, fresh.levels[0].tn, atol=1e-9)
        np.testing.assert_allclose(view.levels[0].sd_t, fresh.levels[0].sd_t, atol=1e-9)
    # a level the template does not align on comes from its chip
    coarse = _Template(chip, mask, body, (0.0,)).view(part, (2.0,))
    np.testing.assert_allclose(coarse.levels[0].tn, _Template(chip, part, body, (2.0,)).levels[0].tn, atol=1e-9)


def _painted_scene(rng, with_body: bool, H: int = 160, W: int = 220):
    """Frames of a standing plain dark-red body and its cast shadow on textured ground, with their colour plate and blob."""
    plate = textured(rng, H, W, amp=40.0, base=120.0)
    c, a, L, Wd = np.array([100.0, 60.0]), np.deg2rad(12.0), 60.0, 26.0
    m = rect_mask(H, W, c, a, L, Wd) if with_body else np.zeros((H, W), np.float32)
    s = rect_mask(H, W, c + np.array([20.0, 28.0]), a, L, Wd)
    paint = np.array([10.0, 35.0, 130.0])  # BGR: in grey about as dark as the shadow, and plain
    background = np.repeat(np.clip(plate, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)
    blob = (m >= 0.5) | (s >= 0.5)
    frames = []
    for _ in range(4):
        img = m[:, :, None] * paint + (1 - m[:, :, None]) * (plate * (1 - 0.5 * s))[:, :, None] + rng.normal(0, 1.0, (H, W, 3))
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return frames, background, blob


@pytest.mark.parametrize("with_body", [True, False])
def test_a_plain_body_beside_a_large_shadow_is_not_taken_for_the_plate_but_a_shadow_alone_is(with_body):
    """The plate test of a new template reads the blob off its cast shadow, a dimmed copy of the plate.

    Over the whole blob the shadow's texture correlates with the plate by about 0.7
    (above the 0.6 that marks a blob as the plate itself), and a standing car with a
    large shadow never got a template; a blob that is only shadow must still get none.
    """
    frames, background, blob = _painted_scene(np.random.default_rng(3), with_body)
    fitter = OrientedBoxFitter()
    tracker = Tracker(min_hits=1)
    for k, img in enumerate(frames):
        st = tracker.update(fitter.fit(img, one_blob(blob, k), tracker.predict(k / 30.0), background=background), k / 30.0)
    assert fitter.has_template(int(st.track_id[0])) == with_body
