"""The optical-flow front end (``--mode stereo``): FAST per grid cell, pyramidal LK, stereo LK.

Each image is prepared once (``prepare``; the right one on first use) and serves the temporal
tracking (previous left -> current left), the stereo matching (current left -> current right) and, at
the next frame, the source of the temporal tracking. OpenCV's Python bindings cannot take prebuilt
pyramids, so each LK call builds its own (see ``vo.frontend.track``); the pipeline keeps the number of
calls to two forward/backward pairs per frame instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from vo.backend.camera import StereoCamera, camera_matrix
from vo.config import VOConfig
from vo.dataset import StereoFrame
from vo.frontend import Tracks
from vo.frontend.detect import detect_grid
from vo.frontend.kernels import warp_bias
from vo.frontend.stereo import match_stereo_lk
from vo.frontend.track import (
    MIN_GAIN_POINTS,
    Pyramid,
    build_pyramid,
    patch_gains,
    track_points,
    well_exposed,
)
from vo.geometry import inv_T, transform_points


@dataclass
class FlowView:
    """A frame prepared for flow tracking; the right pyramid is built on first use."""

    frame: StereoFrame
    left: Pyramid
    _right: Pyramid | None = field(default=None, repr=False)

    def right(self, cfg) -> Pyramid:
        if self._right is None:
            self._right = build_pyramid(self.frame.right, cfg)
        return self._right


def fb_weight(fb_px: np.ndarray, scale_px: float) -> np.ndarray | None:
    """Weight of a track's new observation from its forward-backward distance ``fb_px``:
    ``(s / (s + fb))^2`` with ``s = scale_px``, the inverse variance of a track error that grows as
    ``s + fb`` (relative to a perfect track); None (all 1) when ``scale_px`` is 0.

    Measured on the demo render against the ground truth (one-frame tracks, their distance from
    the true epipolar line, median): forward-backward distance 0-0.02 / 0.02-0.05 / 0.05-0.1 /
    0.1-0.2 px, error 0.047 / 0.078 / 0.136 / 0.21 px: about 0.042 px + 1.2 fb."""
    if not scale_px > 0:
        return None
    s = float(scale_px)
    return (s / (s + np.asarray(fb_px, float))) ** 2


def predicted_warps(cam: StereoCamera, uv_prev: np.ndarray, z_prev_m: np.ndarray,
                    T_cur_prev: np.ndarray) -> np.ndarray:
    """(n, 2, 2): the local affine map of the image around each point ``uv_prev`` (n, 2) from the
    previous image to the current one, for a surface through the point parallel to the previous
    image plane at its depth ``z_prev_m`` (n,) (not finite or not positive: at infinity), under the
    camera motion ``T_cur_prev`` (4, 4; previous camera to current).

    That plane maps by the homography ``K (R + t n^T / z) K^-1`` with ``n = (0, 0, 1)``, i.e.
    ``K R K^-1`` plus ``K t / z`` in its third column; the map is its Jacobian at the point. The
    fronto-parallel plane is the assumption SVO makes for its patch warps (Forster et al., ICRA
    2014): it has the growth of a patch as the camera approaches (the depth ratio) and the rotation
    and shear of the camera's own rotation, not the slant of the surface. Rows whose point falls
    behind the camera, or whose map changes the area by more than 4x, are the identity."""
    K = camera_matrix(cam)
    Ki = np.linalg.inv(K)
    uv = np.asarray(uv_prev, float).reshape(-1, 2)
    z = np.asarray(z_prev_m, float).reshape(-1)
    inv_z = np.where(np.isfinite(z) & (z > 0), 1.0 / np.where(z > 0, z, 1.0), 0.0)
    H0 = K @ T_cur_prev[:3, :3] @ Ki  # (3, 3), the homography at infinity
    Kt = K @ T_cur_prev[:3, 3]
    H = np.broadcast_to(H0, (uv.shape[0], 3, 3)).copy()
    H[:, :, 2] += Kt[None, :] * inv_z[:, None]
    x = H[:, :, 0] * uv[:, 0:1] + H[:, :, 1] * uv[:, 1:2] + H[:, :, 2]  # (n, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = x[:, :2] / x[:, 2:3]
        A = (H[:, :2, :2] - u1[:, :, None] * H[:, 2:3, :2]) / x[:, 2, None, None]
        det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    # Behind the camera, or a patch predicted to change its area more than 4x in one frame (a
    # first-order answer means nothing there): no warp, so no correction.
    bad = ~np.isfinite(A).all(axis=(1, 2)) | ~(x[:, 2] > 0) | ~((det > 0.25) & (det < 4.0))
    A[bad] = np.eye(2)
    return A


def landmark_warps(cam: StereoCamera, uv_prev: np.ndarray, points_w: np.ndarray, T_w_prev: np.ndarray,
                   T_w_pred: np.ndarray) -> np.ndarray:
    """``predicted_warps`` of the patches at ``uv_prev`` (n, 2) in the previous image, whose landmarks
    are ``points_w`` (n, 3; a NaN row: no landmark, the patch at infinity), from the previous camera
    pose ``T_w_prev`` to the predicted one ``T_w_pred``: each landmark's depth in the previous frame
    is its plane's."""
    z_prev = transform_points(inv_T(T_w_prev), points_w)[:, 2]
    return predicted_warps(cam, uv_prev, z_prev, inv_T(T_w_pred) @ T_w_prev)


def warp_corrected(src_image: np.ndarray, uv_src: np.ndarray, uv_dst: np.ndarray, ok: np.ndarray,
                   warps: np.ndarray, cfg) -> np.ndarray:
    """``uv_dst`` (n, 2) float32, LK's tracks of ``uv_src`` from ``src_image``, with the rows ``ok``
    moved back by the shift that each patch's predicted warp ``warps`` (n, 2, 2) makes LK take
    (``vo.frontend.kernels.warp_bias`` over ``cfg.lk_window_px``); the other rows as they are."""
    sel = np.flatnonzero(ok)
    if not sel.size:
        return uv_dst
    bias = warp_bias(src_image, np.asarray(uv_src, np.float64)[sel],
                     np.ascontiguousarray(warps[sel], np.float64), cfg.lk_window_px // 2)
    out = np.array(uv_dst, np.float32, copy=True)
    out[sel] = (out[sel] - bias).astype(np.float32)
    return out


RIG_GAIN_MATCHES = 9
"""The rig's right / left gain (``frontend.lk_photometric_stereo: rig``) is the median of the last
this many stereo matches' measurements."""

RIG_DY_SEARCH_PX = 4.0
"""The first stereo match of a run accepts row offsets (right v - left v) up to this, to measure the
rig's row offset; every match after it checks ``stereo.epipolar_max_dy_px`` around that offset."""

RIG_DY_DEADBAND_PX = 0.05
"""A measured row offset within this of 0 is taken as 0 (a rectified pair: the matches are exactly
those of a check centred on 0)."""

RIG_GAIN_POINTS = 50
"""Matched points each stereo match measures the rig's gain at (evenly spread over them): with the
median of ``RIG_GAIN_MATCHES`` matches, 450 patch gains; about 0.6 ms a keyframe at 1241x376."""


def right_cx_shift(cam: StereoCamera) -> dict:
    """``effective.frontend``'s ``right_cx_shift_px`` (the calibration's P1[0, 2] - P0[0, 2], taken
    off every right-image u: ``StereoCamera.right_cx_shift_px``), only where it is not 0."""
    return {"right_cx_shift_px": cam.right_cx_shift_px} if cam.right_cx_shift_px else {}


def rig_gain_of_match(left: Pyramid, right: Pyramid, uv_left: np.ndarray, u_right: np.ndarray,
                      half_px: int) -> float | None:
    """The right / left brightness ratio of one stereo match: the median of ``patch_gains`` (the gain
    solved with a small shift, so that the match's own error does not enter) over at most
    ``RIG_GAIN_POINTS`` of the matched points (finite ``u_right``, evenly spread); None with fewer
    than ``MIN_GAIN_POINTS`` usable patches."""
    sel = np.flatnonzero(np.isfinite(u_right))
    sel = sel[:: max(1, -(-sel.size // RIG_GAIN_POINTS))]
    if sel.size < MIN_GAIN_POINTS:
        return None
    uv_right = np.column_stack([u_right[sel], uv_left[sel, 1]])
    a = patch_gains(left, right, uv_left[sel], uv_right, half_px)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size >= MIN_GAIN_POINTS else None


def image_gain(left: Pyramid, right: Pyramid) -> float:
    """The right / left ratio of the two images' brightness (their eighth-resolution means over the
    pixels well exposed in both): the first guess of a rig's gain, before any match could measure
    it. Most of a rectified pair's content is in both images, so the disparities hardly move it;
    1.0 on (nearly) black or saturated pairs."""
    a, b = left.eighth_mean3, right.eighth_mean3
    good = well_exposed(a, b)
    if good.sum() < MIN_GAIN_POINTS:
        return 1.0
    return float(b[good].sum(dtype=np.float64) / a[good].sum(dtype=np.float64))


class FlowFrontend:
    """FAST per grid cell + pyramidal LK with forward-backward check + stereo LK (``--mode stereo``).

    With ``frontend.lk_photometric_stereo: rig`` the front end keeps the rig's right / left
    brightness ratio: every stereo match measures it (``rig_gain_of_match``), ``rig_gain`` is the
    median of the last ``RIG_GAIN_MATCHES`` measurements, and each match scales the left image by it
    (unless it is within ``frontend.lk_rig_gain_deadband`` of 1, where the images are left as they
    are and the matches are exactly those of ``none``). The first match, with nothing measured yet,
    starts from the ratio of the images' brightness (``image_gain``) and is made again with its own
    measurement when the two differ (outside the deadband): a gain 10 % off leaves too few matches
    to measure on some textures."""

    with_desc = False
    retracks = True  # tracks the prediction lost are tracked again from the image's shift (vo.pipeline)

    def __init__(self, cfg: VOConfig, cam: StereoCamera):
        self.cfg = cfg
        self.cam = cam
        self.rig_gains: list[float] = []  # one per stereo match that could measure it
        self.rig_dys: list[float] = []  # the median row offset of each stereo match with matches

    @property
    def rig_gain(self) -> float | None:
        """The running estimate of the rig's right / left gain; None before the first measurement."""
        if not self.rig_gains:
            return None
        return float(np.median(self.rig_gains[-RIG_GAIN_MATCHES:]))

    def applied_rig_gain(self, guess: float = 1.0) -> float:
        """The gain the next stereo match applies: ``rig_gain`` (``guess`` before the first
        measurement), or 1.0 within the deadband."""
        g = guess if self.rig_gain is None else self.rig_gain
        return 1.0 if abs(g - 1.0) <= self.cfg.frontend.lk_rig_gain_deadband else g

    @property
    def rig_dy(self) -> float | None:
        """The running estimate of the rig's row offset (px, right v - left v of a match): the median
        of the last ``RIG_GAIN_MATCHES`` stereo matches' medians; None before the first."""
        if not self.rig_dys:
            return None
        return float(np.median(self.rig_dys[-RIG_GAIN_MATCHES:]))

    def applied_rig_dy(self) -> float:
        """The row offset the next stereo match is checked around: ``rig_dy``, or 0.0 within
        ``RIG_DY_DEADBAND_PX`` of 0 (or before the first measurement)."""
        dy = self.rig_dy
        return 0.0 if dy is None or abs(dy) <= RIG_DY_DEADBAND_PX else dy

    def effective(self) -> dict:
        """What the front end measured of the rig, for ``effective.frontend`` of the stats
        (docs/formats.md): the gain (``lk_photometric_stereo: rig``) and the row offset, where a
        stereo match measured them."""
        out: dict = {}
        if self.rig_gain is not None:
            out.update(rig_gain=round(self.rig_gain, 5), rig_gain_applied=self.applied_rig_gain() != 1.0,
                       rig_gain_measurements=len(self.rig_gains))
        if self.rig_dy is not None:
            out.update(rig_dy_px=round(self.rig_dy, 4), rig_dy_applied=self.applied_rig_dy() != 0.0)
        return {**out, **right_cx_shift(self.cam)}

    def prepare(self, frame: StereoFrame) -> FlowView:
        return FlowView(frame, build_pyramid(frame.left, self.cfg.frontend))

    def warps(self, uv_prev: np.ndarray, points_w: np.ndarray, T_w_prev: np.ndarray,
              T_w_pred: np.ndarray) -> np.ndarray | None:
        """The predicted warps (``landmark_warps``) of the patches at ``uv_prev`` (n, 2) in the
        previous image, whose landmarks are ``points_w`` (n, 3), from the previous pose to the
        predicted one; None with ``frontend.lk_warp_correction`` off."""
        if not self.cfg.frontend.lk_warp_correction:
            return None
        return landmark_warps(self.cam, uv_prev, points_w, T_w_prev, T_w_pred)

    def track(self, prev: FlowView, cur: FlowView, tracks: Tracks, guess_uv: np.ndarray | None,
              warps: np.ndarray | None = None) -> Tracks:
        """Track ``tracks`` from ``prev`` into ``cur``. ``warps`` (n, 2, 2, optional): each patch's
        predicted affine map (``predicted_warps``); with ``frontend.lk_warp_correction`` the tracked
        positions are corrected by the shift that map causes translation-only LK to make
        (``vo.frontend.kernels.warp_bias``), after the forward-backward check (which does not see
        it: the backward track makes the opposite shift)."""
        f = self.cfg.frontend
        uv, ok, fb = track_points(prev.left, cur.left, tracks.uv, f, guess_uv, with_fb=True)
        if warps is not None and f.lk_warp_correction:
            uv = warp_corrected(prev.left.image, tracks.uv, uv, ok, warps, f)
        out = tracks.subset(ok)
        return replace(out, uv=uv[ok], u_right=np.full(int(ok.sum()), np.nan),
                       weight=fb_weight(fb[ok], f.fb_weight_px))

    def stereo(self, cur: FlowView, tracks: Tracks, disparity_guess_px: np.ndarray | None) -> Tracks:
        """The right-image u of ``tracks`` (NaN where no valid match), matched with the rig's
        running row offset and (``lk_photometric_stereo: rig``) gain, both measured again here.

        The first match of a run accepts row offsets up to ``RIG_DY_SEARCH_PX`` and then keeps the
        matches within ``stereo.epipolar_max_dy_px`` of their median: a pair rectified one or two
        pixels off (the right image a row lower) keeps its stereo points instead of losing them all
        to the epipolar check. Each point's LK runs alone, so on a rectified pair the first match
        keeps exactly the points a check around 0 would have."""
        f, s = self.cfg.frontend, self.cfg.stereo
        right = cur.right(f)
        rig = f.lk_photometric_stereo == "rig"

        def match(gain: float | None, dy: float, scfg) -> tuple[np.ndarray, np.ndarray]:
            return match_stereo_lk(cur.left, right, tracks.uv, self.cam, f, scfg, disparity_guess_px,
                                   gain, dy, with_dy=True)

        def measure_gain(u_right: np.ndarray) -> None:
            if rig:  # the patches where the matches lie in the right image
                g = rig_gain_of_match(cur.left, right, tracks.uv, u_right + self.cam.right_cx_shift_px,
                                      f.lk_window_px // 2)
                if g is not None:
                    self.rig_gains.append(g)

        def measure_dy(dy: np.ndarray) -> None:
            if np.isfinite(dy).any():
                self.rig_dys.append(float(np.nanmedian(dy)))

        if self.rig_dys:
            gain = self.applied_rig_gain() if rig else None
            u_right, dy = match(gain, self.applied_rig_dy(), s)
            measure_dy(dy)
            measure_gain(u_right)
            return replace(tracks, u_right=u_right)

        wide = replace(s, epipolar_max_dy_px=max(s.epipolar_max_dy_px, RIG_DY_SEARCH_PX))

        def first_match(gain: float | None) -> np.ndarray:
            u_right, dy = match(gain, 0.0, wide)
            if not self.rig_dys:
                measure_dy(dy)
            keep = np.abs(dy - self.applied_rig_dy()) <= s.epipolar_max_dy_px
            return np.where(keep, u_right, np.nan)

        gain = self.applied_rig_gain(image_gain(cur.left, right)) if rig else None
        u_right = first_match(gain)
        measure_gain(u_right)
        if rig and self.rig_gains and self.applied_rig_gain() != gain:
            u_right = first_match(self.applied_rig_gain())
        return replace(tracks, u_right=u_right)

    def detect(self, cur: FlowView, tracks: Tracks) -> Tracks:
        """New corners in empty grid cells (ids -1, no right-image match yet)."""
        uv = detect_grid(cur.frame.left, tracks.uv, self.cfg.frontend)
        return Tracks(np.full(len(uv), -1, np.int64), uv, np.full(len(uv), np.nan))
