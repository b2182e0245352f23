"""Stabilizer: frame -> plate homography for every drone frame.

Two steps. A coarse homography comes from the previous frame's (a hovering drone
moves little between frames) or, when there is none or it fails, from binary
features matched on a downscaled frame against the plate and a robust fit
(MAGSAC++). It is then refined to sub-pixel accuracy at full resolution:
Shi-Tomasi corners picked once on the plate are matched into the frame by
Lucas-Kanade on zero-mean, unit-variance patches sampled through the coarse
prediction (one batched product with each template's rows a step), and the
homography is re-fitted robustly on those pairs (``refine="klt"``); or by ECC on a downscaled
pyramid level (``refine="ecc"``). Points on moving objects (the previous
detections, in plate pixels) are left out. A frame whose fit is poor comes back
with ``ok=False`` and the reason.
"""

from __future__ import annotations

import cv2
import numpy as np

from truebox.generator.extract.types import Frame, Registration
from truebox.generator.geometry import apply_homography

__all__ = ["Stabilizer", "warp_to_plate", "valid_mask_for", "to_gray"]

METHODS = ("orb", "akaze", "sift")
REFINES = ("klt", "ecc", None)


def to_gray(image: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` BGR or ``(H, W)`` uint8 -> ``(H, W)`` uint8 grey."""
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise ValueError(f"image: expected (H, W) or (H, W, 3), got shape {image.shape}")


def _scale(s: float) -> np.ndarray:
    return np.diag([s, s, 1.0])


def _detector(method: str, n_features: int):
    if method == "orb":
        return cv2.ORB_create(nfeatures=n_features, scaleFactor=1.2, nlevels=6, fastThreshold=10), cv2.NORM_HAMMING
    if method == "akaze":
        if not hasattr(cv2, "AKAZE_create"):
            raise ValueError("method='akaze' needs an OpenCV build with AKAZE (opencv-contrib); use 'orb' or 'sift'")
        return cv2.AKAZE_create(threshold=5e-4), cv2.NORM_HAMMING
    if method == "sift":
        return cv2.SIFT_create(nfeatures=n_features), cv2.NORM_L2
    raise ValueError(f"method: expected one of {METHODS}, got {method!r}")


def _roi_mask(shape: tuple[int, int], roi: tuple[int, int, int, int] | None) -> np.ndarray | None:
    if roi is None:
        return None
    x, y, w, h = roi
    m = np.zeros(shape, np.uint8)
    m[max(0, y) : y + h, max(0, x) : x + w] = 255
    return m


_NEXT = np.array([1, 2, 3, 0])  # the next corner of a quad


def _plausible(H: np.ndarray, frame_size: tuple[int, int]) -> str:
    """Empty string when H maps the frame to a convex, non-degenerate quad; else why not."""
    if H is None or not np.all(np.isfinite(H)):
        return "no finite homography"
    w, h = frame_size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    denom = corners @ H[2, :2] + H[2, 2]
    if np.any(denom <= 0):
        return "homography sends part of the frame behind the camera"
    hom = corners @ H[:2, :2].T + H[:2, 2]
    q = hom / denom[:, None]
    nxt = q[_NEXT]
    e = nxt - q
    en = e[_NEXT]
    cross = e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0]
    if not (np.all(cross > 0) or np.all(cross < 0)):
        return "homography folds the frame (non-convex quad)"
    area = 0.5 * abs(float(np.sum(q[:, 0] * nxt[:, 1] - nxt[:, 0] * q[:, 1])))
    if not 0.25 < area / float(w * h) < 4.0:
        return f"homography scales the frame area by {area / float(w * h):.2f}"
    return ""


class Stabilizer:
    """Registers drone frames to a background plate.

    Args:
        plate_bgr: ``(Hp, Wp, 3)`` uint8 BGR (or ``(Hp, Wp)`` grey) background plate.
        roi: ``(x, y, w, h)`` plate pixels: the road area used for registration.
        method: features for the coarse step: ``"orb"``, ``"akaze"`` or ``"sift"``.
        downscale: scale of the frame and plate for the coarse step (default: long side
            about 1280 px).
        refine: ``"klt"`` (full-resolution corner tracking, default), ``"ecc"`` (ECC on
            the plate at ``ecc_scale``) or None (coarse fit only).
        max_residual_px: a frame whose refined inlier RMS exceeds this (plate pixels)
            is not registered.
        min_inliers: fewest supporting points for a registered frame.
        n_features: features per image for the coarse step.
        n_points: plate corners matched by the KLT refinement (fewer cost registration
            accuracy and save time in proportion; scripts/bench_extract.py prints both).
        window_px: side of the square patch matched around each corner, plate pixels.
        min_ncc: a corner whose patch correlates less than this after matching is dropped.
        refine_passes: re-sample and re-fit rounds of the KLT refinement.
        match_iters: most Lucas-Kanade iterations of a corner's match in one round.
        match_tol_px: a corner's match stops once its step is below this, plate pixels
            (0.03: the registration of 0.02 within 2 % on a low-texture replay, 0.05 was 7 %
            off there, at about a sixth less time than 0.02 on 4K captures).
        refine_downscale: integer reduction of plate and frame for the KLT refinement
            (default 1: full resolution; 2 is faster and less accurate).
        use_prior: start from the previous frame's homography when it was good.
        ecc_scale: pyramid scale of the ECC refinement.
    """

    def __init__(
        self,
        plate_bgr: np.ndarray,
        *,
        roi: tuple[int, int, int, int] | None = None,
        method: str = "orb",
        downscale: float | None = None,
        refine: str | None = "klt",
        max_residual_px: float = 1.0,
        min_inliers: int = 40,
        n_features: int = 4000,
        n_points: int = 320,
        use_prior: bool = True,
        ecc_scale: float = 0.5,
        window_px: int = 19,
        min_ncc: float = 0.7,
        refine_passes: int = 3,
        match_iters: int = 8,
        match_tol_px: float = 0.03,
        refine_downscale: int | None = None,
    ):
        if refine not in REFINES:
            raise ValueError(f"refine: expected one of {REFINES}, got {refine!r}")
        plate = np.asarray(plate_bgr)
        if plate.dtype != np.uint8 or plate.ndim not in (2, 3):
            raise ValueError(f"plate: expected a uint8 (H, W) or (H, W, 3) image, got {plate.dtype} {plate.shape}")
        self.plate_gray = to_gray(plate)
        hp, wp = self.plate_gray.shape
        self.plate_size = (wp, hp)
        self.roi = roi
        self.method = method
        self.refine = refine
        self.max_residual_px = float(max_residual_px)
        self.min_inliers = int(min_inliers)
        self.use_prior = use_prior
        self.ecc_scale = float(ecc_scale)
        self.downscale = float(downscale) if downscale else min(1.0, 1280.0 / max(wp, hp))
        self._detector, norm = _detector(method, n_features)
        self._matcher = cv2.BFMatcher(norm)
        roi_full = _roi_mask((hp, wp), roi)
        small = cv2.resize(self.plate_gray, None, fx=self.downscale, fy=self.downscale, interpolation=cv2.INTER_AREA)
        roi_small = None if roi_full is None else cv2.resize(roi_full, (small.shape[1], small.shape[0]), interpolation=cv2.INTER_NEAREST)
        kp, des = self._detector.detectAndCompute(small, roi_small)
        if des is None or len(kp) < 8:
            raise ValueError(f"plate: only {0 if des is None else len(kp)} features found; the plate is too plain to register against")
        self._plate_kp = np.float32([k.pt for k in kp])
        self._plate_des = des
        # Corners for the sub-pixel step, spread evenly over the road area, on the
        # plate reduced by an integer factor k (1 by default: on rendered 4K captures
        # k = 2 measured 0.14 px RMS against 0.03 px at full resolution).
        k = int(refine_downscale) if refine_downscale else 1
        if k < 1:
            raise ValueError(f"refine_downscale: expected an integer >= 1, got {refine_downscale!r}")
        self._k = k
        plate_k = self.plate_gray if k == 1 else cv2.resize(self.plate_gray, (wp // k, hp // k), interpolation=cv2.INTER_AREA)
        roi_k = None if roi_full is None or k == 1 else cv2.resize(roi_full, (wp // k, hp // k), interpolation=cv2.INTER_NEAREST)
        spacing = max(8.0, np.sqrt(plate_k.size / float(n_points)) * 0.7)
        pts = cv2.goodFeaturesToTrack(plate_k, maxCorners=n_points, qualityLevel=0.005, minDistance=spacing, mask=roi_full if k == 1 else roi_k, blockSize=7)
        pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2).astype(np.float32)
        if pts.shape[0] < self.min_inliers:
            raise ValueError(f"plate: only {pts.shape[0]} corners found in the road area; it is too plain to register against")
        self._templates = _PatchTemplates(plate_k, pts, int(window_px))
        # full-resolution pixel centre of reduced pixel r: k * r + (k - 1) / 2
        self._T_k = np.array([[1.0 / k, 0, -(k - 1) / (2.0 * k)], [0, 1.0 / k, -(k - 1) / (2.0 * k)], [0, 0, 1.0]])
        self.min_ncc = float(min_ncc)
        self.refine_passes = int(refine_passes)
        self.match_iters = int(match_iters)
        self.match_tol_px = float(match_tol_px)
        if refine == "ecc":
            self._ecc_plate = cv2.resize(self.plate_gray, None, fx=ecc_scale, fy=ecc_scale, interpolation=cv2.INTER_AREA)
            self._ecc_mask = None if roi_full is None else cv2.resize(roi_full, (self._ecc_plate.shape[1], self._ecc_plate.shape[0]), interpolation=cv2.INTER_NEAREST)
        self._prev: np.ndarray | None = None
        self._prev2: np.ndarray | None = None
        self._last_size = self.plate_size

    # -- the verb ------------------------------------------------------------

    @property
    def refine_downscale(self) -> int:
        """The integer reduction of frames for the KLT refinement."""
        return self._k

    def estimate(self, frame: Frame, moving_mask_plate: np.ndarray | None = None, reduced: np.ndarray | None = None) -> Registration:
        """Frame -> plate homography of one frame.

        Args:
            frame: the decoded frame (BGR or grey).
            moving_mask_plate: optional ``(Hp, Wp)`` bool/uint8 mask, plate pixels, of
                moving objects (the previous frame's detections), or a downscaled copy
                of it (same aspect); no point there is used.
            reduced: optionally the frame already reduced by ``refine_downscale`` with
                area averaging (``(H // k, W // k[, 3])``), to save doing it again.

        Returns:
            Registration with ``H_plate_from_frame``; ``ok=False`` with a reason when
            the frame cannot be registered (the previous good H stays the prior).
        """
        image = np.asarray(frame.image)
        if image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise ValueError(f"frame {frame.index}: expected a uint8 (H, W) or (H, W, 3) image, got {image.dtype} {image.shape}")
        size = (image.shape[1], image.shape[0])
        self._last_size = size
        sel = self._usable_points(moving_mask_plate)
        reasons = []
        if self.use_prior and self._prev is not None and self.refine is not None:
            reg = self._refine(image, self._predict(), sel, reduced)
            if reg.ok:
                self._remember(reg.H_plate_from_frame)
                return reg
            reasons.append(f"from the previous frame: {reg.reason}")
        H0, n0, rms0, why = self._coarse(image)
        if H0 is None:
            reasons.append(f"coarse features: {why}")
            return Registration(np.full((3, 3), np.nan), n0, float("nan"), False, "; ".join(reasons))
        if self.refine is None:
            bad = _plausible(H0, size)
            if bad:
                return Registration(H0, n0, rms0, False, "; ".join(reasons + [bad]))
            self._remember(H0)
            return Registration(H0, n0, rms0, True)
        reg = self._refine(image, H0, sel, reduced)
        if reg.ok:
            self._remember(reg.H_plate_from_frame)
            return reg
        reasons.append(f"refinement: {reg.reason}")
        return Registration(reg.H_plate_from_frame, reg.inliers, reg.residual_px, False, "; ".join(reasons))

    def reset(self) -> None:
        """Forget the previous frames' homographies (e.g. after a seek)."""
        self._prev = None
        self._prev2 = None

    def _remember(self, H: np.ndarray) -> None:
        self._prev2 = self._prev
        self._prev = H

    def _predict(self) -> np.ndarray:
        """Constant-velocity guess: the last frame-to-frame motion applied once more."""
        if self._prev2 is None:
            return self._prev
        step = np.linalg.inv(self._prev2) @ self._prev  # frame t-1 -> frame t-2
        H = self._prev @ step
        return H / H[2, 2] if not _plausible(H, self._last_size) else self._prev

    # -- steps ---------------------------------------------------------------

    @staticmethod
    def _frame_probe(size: tuple[int, int]) -> np.ndarray:
        w, h = size
        return np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], float)

    def _usable_points(self, moving: np.ndarray | None) -> np.ndarray:
        n = self._templates.points.shape[0]
        if moving is None:
            return np.ones(n, bool)
        m = np.asarray(moving)
        hp, wp = self.plate_gray.shape
        if m.ndim != 2 or abs(m.shape[1] / m.shape[0] - wp / hp) > 0.02 * wp / hp or m.shape[0] > hp:
            raise ValueError(f"moving_mask_plate: expected shape {self.plate_gray.shape} (or a downscaled copy), got {m.shape}")
        pts = apply_homography(np.linalg.inv(self._T_k), self._templates.points)
        iu = np.clip(np.floor(pts[:, 0] * m.shape[1] / wp).astype(int), 0, m.shape[1] - 1)
        iv = np.clip(np.floor(pts[:, 1] * m.shape[0] / hp).astype(int), 0, m.shape[0] - 1)
        return ~m[iv, iu].astype(bool)

    def _coarse(self, image: np.ndarray) -> tuple[np.ndarray | None, int, float, str]:
        s = self.downscale
        small = cv2.resize(image, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s != 1.0 else image
        kp, des = self._detector.detectAndCompute(to_gray(small), None)
        if des is None or len(kp) < 8:
            return None, 0, float("nan"), f"only {0 if des is None else len(kp)} features in the frame"
        knn = self._matcher.knnMatch(des, self._plate_des, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
        need = max(8, self.min_inliers // 2)
        if len(good) < need:
            return None, len(good), float("nan"), f"only {len(good)} distinctive matches with the plate"
        src = np.float32([kp[m.queryIdx].pt for m in good])
        dst = self._plate_kp[[m.trainIdx for m in good]]
        H, inl = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, 3.0, maxIters=5000, confidence=0.999)
        if H is None:
            return None, 0, float("nan"), "no homography supported by the matches"
        inl = inl.ravel() > 0
        n = int(inl.sum())
        if n < need:
            return None, n, float("nan"), f"only {n} matches agree on a homography"
        rms = float(np.sqrt(np.mean(np.sum((apply_homography(H, src[inl]) - dst[inl]) ** 2, axis=1)))) / s
        return _scale(1.0 / s) @ H @ _scale(s), n, rms, ""

    def _refine(self, image: np.ndarray, H0: np.ndarray, sel: np.ndarray, reduced: np.ndarray | None = None) -> Registration:
        size = (image.shape[1], image.shape[0])
        bad = _plausible(H0, size)
        if bad:
            return Registration(H0, 0, float("nan"), False, bad)
        if self.refine == "ecc":
            return self._refine_ecc(image, H0)
        k = self._k
        if k == 1:
            gray = to_gray(image)
        elif reduced is not None and reduced.shape[:2] == (image.shape[0] // k, image.shape[1] // k):
            gray = to_gray(reduced)
        else:
            gray = to_gray(cv2.resize(image, (image.shape[1] // k, image.shape[0] // k), interpolation=cv2.INTER_AREA))
        T, Ti = self._T_k, np.linalg.inv(self._T_k)
        H = H0
        for _ in range(self.refine_passes):
            if k == 1:
                src, dst = self._templates.track(gray, H, sel, self.min_ncc, self.match_iters, self.match_tol_px)
            else:
                src, dst = self._templates.track(gray, T @ H @ Ti, sel, self.min_ncc, self.match_iters, self.match_tol_px)
                src, dst = apply_homography(Ti, src), apply_homography(Ti, dst)  # back to full-resolution pixels
            if src.shape[0] < self.min_inliers:
                return Registration(H0, int(src.shape[0]), float("nan"), False, f"only {src.shape[0]} plate corners found in the frame")
            H_fit, inl = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, 1.0, maxIters=2000, confidence=0.999)
            if H_fit is None:
                return Registration(H0, 0, float("nan"), False, "no homography supported by the tracked corners")
            inl = inl.ravel() > 0
            if inl.sum() >= 8:
                H_ls, _ = cv2.findHomography(src[inl], dst[inl], 0)
                H_fit = H_ls if H_ls is not None else H_fit
            H_fit = H_fit / H_fit[2, 2]
            reshaped = _shape_change_px(H, H_fit, self._frame_probe(size), self._templates.radius)
            H = H_fit
            if reshaped < 0.02:  # the patches were sampled through a good enough warp already
                break
        n = int(inl.sum())
        res = apply_homography(H, src[inl]) - dst[inl]
        rms = float(np.sqrt(np.mean(np.sum(res**2, axis=1)))) if n else float("nan")
        bad = _plausible(H, size)
        if bad:
            return Registration(H, n, rms, False, bad)
        if n < self.min_inliers:
            return Registration(H, n, rms, False, f"only {n} tracked corners agree (need {self.min_inliers})")
        if not rms <= self.max_residual_px:
            return Registration(H, n, rms, False, f"residual {rms:.2f} px above max_residual_px={self.max_residual_px}")
        return Registration(H, n, rms, True)

    def _refine_ecc(self, image: np.ndarray, H0: np.ndarray) -> Registration:
        s = self.ecc_scale
        gray = to_gray(image)
        small = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        W = (_scale(s) @ np.linalg.inv(H0) @ _scale(1.0 / s)).astype(np.float32)
        W /= W[2, 2]
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-5)
        try:
            cc, W = cv2.findTransformECC(self._ecc_plate, small, W, cv2.MOTION_HOMOGRAPHY, crit, self._ecc_mask, 5)
        except cv2.error as exc:
            return Registration(H0, 0, float("nan"), False, f"ECC did not converge ({str(exc).strip().splitlines()[-1]})")
        H = _scale(1.0 / s) @ np.linalg.inv(W.astype(np.float64)) @ _scale(s)
        H /= H[2, 2]
        bad = _plausible(H, (gray.shape[1], gray.shape[0]))
        n = int(np.count_nonzero(self._ecc_mask)) if self._ecc_mask is not None else int(self._ecc_plate.size)
        # ECC has no point residual; report 1 - correlation scaled to pixels as a quality proxy.
        q = float(1.0 - cc)
        if bad:
            return Registration(H, n, q, False, bad)
        if cc < 0.5:
            return Registration(H, n, q, False, f"ECC correlation {cc:.2f} below 0.5")
        return Registration(H, n, q, True)


def _shape_change_px(H_a: np.ndarray, H_b: np.ndarray, probes: np.ndarray, radius: float) -> float:
    """Largest change, over the probes, of a patch's shape (not position) between two homographies.

    The local affine (Jacobian) of each at every probe is compared; the difference
    times the patch radius is how far a patch corner would move relative to its centre.
    """

    def jacobians(H: np.ndarray) -> np.ndarray:
        c = apply_homography(H, probes)
        return np.stack([apply_homography(H, probes + [1.0, 0.0]) - c, apply_homography(H, probes + [0.0, 1.0]) - c], -1)

    return float(np.abs(jacobians(H_b) - jacobians(H_a)).sum(axis=2).max()) * radius


class _PatchTemplates:
    """Square plate patches around fixed corners, matched into frames to sub-pixel accuracy.

    Each frame patch is sampled through the current homography (so rotation, scale and
    tilt between frame and plate are undone before matching) and a translation per
    patch is solved by inverse-compositional Lucas-Kanade on zero-mean, unit-variance
    patches (insensitive to gain and offset changes such as cloud shadow).
    """

    def __init__(self, plate_gray: np.ndarray, points: np.ndarray, window_px: int):
        r = max(3, int(window_px) // 2)
        hp, wp = plate_gray.shape
        p = np.round(points).astype(np.int64)
        inside = (p[:, 0] >= r + 1) & (p[:, 1] >= r + 1) & (p[:, 0] < wp - r - 1) & (p[:, 1] < hp - r - 1)
        p = p[inside]
        k = np.arange(-r - 1, r + 2)
        big = plate_gray[p[:, 1, None, None] + k[None, :, None], p[:, 0, None, None] + k[None, None, :]].astype(np.float32)
        t = big[:, 1:-1, 1:-1]
        mean = t.mean(axis=(1, 2), keepdims=True)
        std = t.std(axis=(1, 2), keepdims=True)
        textured = std.ravel() > 2.0
        p, big, t, mean, std = p[textured], big[textured], t[textured], mean[textured], std[textured]
        gx = (big[:, 1:-1, 2:] - big[:, 1:-1, :-2]) / 2.0 / std
        gy = (big[:, 2:, 1:-1] - big[:, :-2, 1:-1]) / 2.0 / std
        n = p.shape[0]
        self.radius = r
        self.points = p.astype(np.float64)
        self.tn = ((t - mean) / std).reshape(n, -1).astype(np.float32)
        self.gx = gx.reshape(n, -1).astype(np.float32)
        self.gy = gy.reshape(n, -1).astype(np.float32)
        hxx = (self.gx**2).sum(1)
        hxy = (self.gx * self.gy).sum(1)
        hyy = (self.gy**2).sum(1)
        det = hxx * hyy - hxy**2
        well = det > 1e-6 * (hxx + hyy) ** 2
        self.inv_hess = np.zeros((n, 2, 2))
        self.inv_hess[well] = np.stack([np.stack([hyy, -hxy], -1), np.stack([-hxy, hxx], -1)], -2)[well] / det[well, None, None]
        self.well = well
        g = np.arange(-r, r + 1, dtype=np.float32)
        gu, gv = np.meshgrid(g, g)
        self.offsets = np.stack([gu.ravel(), gv.ravel()], -1)
        # Rows [1, gx, gy, tn] of every template: one batched product with a sampled
        # patch gives all the sums an iteration needs (its mean, the two gradient
        # projections, the correlation), with no per-pixel temporaries.
        self.basis = np.ascontiguousarray(np.stack([np.ones_like(self.gx), self.gx, self.gy, self.tn], 1))
        self.basis_sums = self.basis.sum(axis=2, dtype=np.float64)  # (n, 4): [N, sum gx, sum gy, sum tn]
        self.tn_sq = (self.tn.astype(np.float64) ** 2).mean(1)
        self._gt = np.stack([(self.gx * self.tn).sum(1, dtype=np.float64), (self.gy * self.tn).sum(1, dtype=np.float64)], -1)

    @staticmethod
    def _sample(gray: np.ndarray, base_x: np.ndarray, base_y: np.ndarray, jac: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """Frame patches ``(n, win*win)`` float32: the fixed sampling grids moved by ``shift`` plate pixels."""
        sx = jac[:, 0, 0] * shift[:, 0] + jac[:, 0, 1] * shift[:, 1]
        sy = jac[:, 1, 0] * shift[:, 0] + jac[:, 1, 1] * shift[:, 1]
        return cv2.remap(gray, base_x + sx[:, None], base_y + sy[:, None], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)

    def track(self, gray: np.ndarray, H_plate_from_frame: np.ndarray, sel: np.ndarray, min_ncc: float, iters: int = 8, tol_px: float = 0.03):
        """Matched pairs ``(frame_px (m, 2), plate_px (m, 2))`` for the usable corners of a grey frame.

        Each iteration solves, per patch, the Gauss-Newton step of the sum of squared
        differences between the frame patch normalised to zero mean and unit variance
        and the template. With ``p`` the sampled patch (``N`` pixels), ``m`` its mean and
        ``s`` its standard deviation, every sum it needs is a dot product of ``p`` with a
        fixed row of the template: ``sum g (p - m) / s - sum g t`` for the gradients
        ``g`` and ``NCC = (t . p - m sum t) / (N s)``. A patch stops after ``iters`` steps
        or once its step is below ``tol_px`` (plate pixels).
        """
        keep = sel[: self.points.shape[0]] & self.well
        idx = np.flatnonzero(keep)
        p = self.points[idx]
        Hinv = np.linalg.inv(H_plate_from_frame)
        h, w = gray.shape[:2]
        # Local affine of plate -> frame at every corner (patches are small, the
        # second-order perspective term is far below the matching noise).
        c = apply_homography(Hinv, p)
        eps = 1.0
        jac = np.stack([apply_homography(Hinv, p + [eps, 0.0]) - c, apply_homography(Hinv, p + [0.0, eps]) - c], -1) / eps
        reach = np.abs(jac).sum(2).max(1) * (self.radius + 2)
        inside = (c[:, 0] - reach >= 0) & (c[:, 1] - reach >= 0) & (c[:, 0] + reach <= w - 1) & (c[:, 1] + reach <= h - 1)
        idx, c, jac, p = idx[inside], c[inside], jac[inside], p[inside]
        basis, sums, tsq, gt, ih = self.basis[idx], self.basis_sums[idx], self.tn_sq[idx], self._gt[idx], self.inv_hess[idx]
        npx = float(basis.shape[2])
        jac32 = jac.astype(np.float32)
        g = self.offsets
        c32 = c.astype(np.float32)
        base_x = c32[:, 0, None] + jac32[:, 0, 0, None] * g[None, :, 0] + jac32[:, 0, 1, None] * g[None, :, 1]
        base_y = c32[:, 1, None] + jac32[:, 1, 0, None] * g[None, :, 0] + jac32[:, 1, 1, None] * g[None, :, 1]
        d = np.zeros(p.shape, np.float32)
        ncc = np.full(p.shape[0], -1.0)
        # The patches still moving, as compact arrays (shrunk as patches converge, so an
        # iteration costs what its moving patches cost).
        pos = np.arange(p.shape[0])
        work = [base_x, base_y, jac32, basis, sums, tsq, gt, ih]
        dw = d.copy()
        # Done when at most a twentieth still moves: those are the least stable matches
        # (low texture, a vehicle in the patch), and the robust fit leaves them out anyway.
        few = p.shape[0] // 20
        for _ in range(iters):
            if pos.size <= few or pos.size == 0:
                break
            bx, by, jw, bw, sw, tw, gw, hw = work
            patch = self._sample(gray, bx, by, jw, dw)
            dots = np.matmul(bw, patch[:, :, None])[:, :, 0].astype(np.float64)  # (m, 4): sum p, gx.p, gy.p, t.p
            sq = np.einsum("nj,nj->n", patch, patch, dtype=np.float64)
            mean = dots[:, 0] / npx
            var = np.maximum(sq / npx - mean * mean, 0.0)
            sd = np.sqrt(var) + 1e-6
            b = (dots[:, 1:3] - mean[:, None] * sw[:, 1:3]) / sd[:, None] - gw
            corr = (dots[:, 3] - mean * sw[:, 3]) / (npx * sd)
            ncc[pos] = 1.0 - 0.5 * (var / (sd * sd) - 2.0 * corr + tw)
            step = np.einsum("nij,nj->ni", hw, b).astype(np.float32)
            dw -= step
            d[pos] = dw
            moving = np.abs(step).max(1) > tol_px
            if not moving.all():
                pos, dw = pos[moving], dw[moving]
                work = [x[moving] for x in work]
        good = (ncc >= min_ncc) & (np.abs(d).max(1) < self.radius) & np.isfinite(d).all(1)
        return apply_homography(Hinv, p[good] + d[good]), p[good]


def warp_to_plate(
    image: np.ndarray, registration: Registration, plate_size: tuple[int, int], region: tuple[int, int, int, int] | None = None
) -> np.ndarray:
    """Resample a frame onto the plate grid, whole or one rectangle of it.

    Args:
        image: ``(H, W[, C])`` frame pixels.
        registration: its registration (``ok`` must be True).
        plate_size: ``(width, height)`` of the plate, pixels.
        region: ``(x0, y0, x1, y1)`` plate pixels (x1, y1 exclusive, inside the plate):
            only that rectangle is resampled (the same samples as that crop of the whole).

    Returns:
        ``(Hp, Wp[, C])``, or ``(y1 - y0, x1 - x0[, C])`` with ``region``; same dtype;
        plate pixels the frame does not cover are 0.
    """
    if not registration.ok:
        raise ValueError(f"cannot warp an unregistered frame ({registration.reason})")
    H = registration.H_plate_from_frame
    size = tuple(int(x) for x in plate_size)
    if region is not None:
        x0, y0, x1, y1 = (int(x) for x in region)
        if not (0 <= x0 < x1 <= size[0] and 0 <= y0 < y1 <= size[1]):
            raise ValueError(f"region {region} is not a non-empty rectangle inside the {size[0]}x{size[1]} plate")
        H = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ H
        size = (x1 - x0, y1 - y0)
    return cv2.warpPerspective(image, H, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def valid_mask_for(registration: Registration, frame_size: tuple[int, int], plate_size: tuple[int, int], margin_px: int = 2) -> np.ndarray:
    """``(Hp, Wp)`` bool: plate pixels covered by the warped frame, ``margin_px`` in from its edge."""
    w, h = frame_size
    m = float(margin_px)
    corners = np.array([[m, m], [w - 1 - m, m], [w - 1 - m, h - 1 - m], [m, h - 1 - m]], float)
    q = apply_homography(registration.H_plate_from_frame, corners)
    out = np.zeros((int(plate_size[1]), int(plate_size[0])), np.uint8)
    cv2.fillConvexPoly(out, np.round(q * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    return out.astype(bool)
