"""The descriptor front end (``--mode descriptor``): ORB features matched by descriptor.

Every frame gets ORB features in both images. Stereo: each left feature is matched to the right
features that satisfy the rectified epipolar constraint (``|dy| <= epipolar_max_dy_px``, disparity
within the depth limits), with Lowe's ratio test and a Hamming bound. Temporal: each track
(carrying the descriptor of its last observation) is matched to the current left features within
``search_radius_px`` of its predicted position, with the same tests and one track per feature.
The two nearest neighbours come from one masked ``cv2.batchDistance`` call per matching.

It feeds the same back end as the optical-flow front end, for the flow-vs-descriptor comparison.

Weak texture: ORB's FAST threshold is ``frontend.fast_threshold``. An image where that finds fewer
than ``frontend.weak_min_corners`` keypoints is detected again at ``descriptor.weak_fast_threshold``,
and the grid cells (``vo.frontend.detect.grid_geometry``) that hold no keypoint of the first pass
take those of the second (ORB-SLAM lowers its FAST threshold per cell the same way, 20 -> 7) whose
patch localises well: predicted Lucas-Kanade standard deviation at most
``frontend.weak_max_track_std_px`` at the keypoint's pyramid level (``vo.frontend.detect``). An
image with enough keypoints at the first threshold is detected as it was without this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vo.backend.camera import StereoCamera
from vo.config import VOConfig
from vo.dataset import StereoFrame
from vo.frontend import Tracks
from vo.frontend.stereo import disparity_bounds_px, refine_disparity_sad


def check_stereo_u(uv_left: np.ndarray, u_right: np.ndarray, cam: StereoCamera, cfg) -> np.ndarray:
    """Disparity within the depth limits (rows already agree by construction)."""
    lo, hi = disparity_bounds_px(cam, cfg)
    d = uv_left[:, 0] - u_right
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d >= lo) & (d <= hi)


@dataclass
class DescriptorView:
    """ORB features of one stereo pair, the stereo match of each left feature, and which are used."""

    frame: StereoFrame
    uv: np.ndarray  # (n, 2) float32 left keypoints
    desc: np.ndarray  # (n, 32) uint8
    u_right: np.ndarray  # (n,) right-image u of the stereo match, NaN if none
    used: np.ndarray  # (n,) bool, feature already continues a track


def orb_features(
    image: np.ndarray, orb, weak_orb=None, cfg: VOConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """ORB keypoints (n, 2) float32 and descriptors (n, 32) uint8 of ``image``; with ``weak_orb``
    (an ORB at a lower FAST threshold) and ``cfg``, weak keypoints where ``orb`` finds too few
    (``weak_keypoints``)."""
    import cv2

    if weak_orb is None:
        kps, desc = orb.detectAndCompute(image, None)
    else:
        kps = list(orb.detect(image, None))
        if len(kps) < cfg.frontend.weak_min_corners:
            kps += weak_keypoints(image, kps, weak_orb.detect(image, None), orb, cfg)
        kps, desc = orb.compute(image, kps)
    if desc is None or not kps:
        return np.empty((0, 2), np.float32), np.empty((0, 32), np.uint8)
    return cv2.KeyPoint_convert(kps).reshape(-1, 2).astype(np.float32), desc


def weak_keypoints(image: np.ndarray, strong: list, weak: list, orb, cfg: VOConfig) -> list:
    """The keypoints of ``weak`` (a detection at a lower FAST threshold) in grid cells that hold no
    keypoint of ``strong``, whose predicted LK standard deviation at their pyramid level (the
    ``frontend.lk_window_px`` window, the image's noise scaled by the level's averaging) is at most
    ``frontend.weak_max_track_std_px`` (in that level's pixels); the best-conditioned first, no more
    than ``orb_features`` in all."""
    import cv2

    from vo.frontend.detect import (
        QUANTISATION_NOISE_DN,
        cell_index,
        grid_shape,
        noise_sigma_dn,
        track_std_px,
        weak_grid_geometry,
    )

    if not weak:
        return []
    f = cfg.frontend
    h, w = image.shape[:2]
    cell, _ = weak_grid_geometry(w, h, f)
    n_cols, n_cells = grid_shape(w, h, cell)
    held = np.zeros(n_cells, bool)
    if strong:
        held[cell_index(cv2.KeyPoint_convert(strong).reshape(-1, 2), cell, n_cols)] = True
    uv = cv2.KeyPoint_convert(weak).reshape(-1, 2)
    octave = np.array([k.octave & 0xFF for k in weak])
    cand = np.flatnonzero(~held[cell_index(uv, cell, n_cols)])
    std = np.full(len(weak), np.inf)
    sigma = noise_sigma_dn(image)
    scale = orb.getScaleFactor()
    for lv in np.unique(octave[cand]):
        idx = cand[octave[cand] == lv]
        s = scale**lv
        level = image if lv == 0 else cv2.resize(
            image, (round(w / s), round(h / s)), interpolation=cv2.INTER_LINEAR
        )
        # Resampling by s averages about s x s pixels: white noise's deviation over s (never below
        # the rounding noise of the 8-bit level).
        std[idx] = track_std_px(level, uv[idx] / s, f.lk_window_px, max(sigma / s, QUANTISATION_NOISE_DN))
    ok = np.flatnonzero(std <= f.weak_max_track_std_px)
    ok = ok[np.argsort(std[ok], kind="stable")][: max(0, orb.getMaxFeatures() - len(strong))]
    return [weak[i] for i in ok]


def ratio_match(
    desc_a: np.ndarray, desc_b: np.ndarray, allowed: np.ndarray, ratio: float, max_hamming: int
) -> np.ndarray:
    """For each row of ``desc_a``, the index of its best allowed match in ``desc_b`` or -1.

    ``allowed`` (n, m) bool restricts the candidates. A match must pass Lowe's ratio test against the
    second-best allowed candidate and the Hamming bound; a column claimed by several rows goes to the
    closest one only. The two nearest neighbours come from one ``cv2.batchDistance`` call (masked).
    """
    import cv2

    n, m = desc_a.shape[0], desc_b.shape[0]
    out = np.full(n, -1, np.int64)
    if n == 0 or m == 0:
        return out
    k = min(2, m)
    dist, nidx = cv2.batchDistance(
        desc_a, desc_b, cv2.CV_32S, normType=cv2.NORM_HAMMING, K=k, mask=allowed.astype(np.uint8)
    )
    d1 = dist[:, 0].astype(np.int64)
    best = nidx[:, 0].astype(np.int64)
    if k == 2:
        has2 = nidx[:, 1] >= 0
        d2 = np.where(has2, dist[:, 1], np.iinfo(np.int64).max).astype(np.int64)
    else:
        d2 = np.full(n, np.iinfo(np.int64).max)
    ok = (best >= 0) & (d1 <= max_hamming) & ((d2 == np.iinfo(np.int64).max) | (d1 < ratio * d2))
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return out
    order = np.lexsort((d1[rows], best[rows]))
    rows = rows[order]
    cols = best[rows]
    first_of_col = np.r_[True, cols[1:] != cols[:-1]]
    out[rows[first_of_col]] = cols[first_of_col]
    return out


class DescriptorFrontend:
    """ORB features matched by descriptor, temporally and in stereo (``--mode descriptor``)."""

    with_desc = True
    # No second guess from the image's shift (vo.pipeline, backend.track_retry_fraction): it halved
    # the frames lost with 25 % of fast_rotation_blur's frames dropped, but the ATE went 0.2841 ->
    # 0.4047 m (median of 4 seeds; docs/vo_config.md, "Swings between frames").
    retracks = False

    def __init__(self, cfg: VOConfig, cam: StereoCamera):
        import cv2

        self.cfg = cfg
        self.cam = cam
        d = cfg.descriptor
        self.orb = cv2.ORB_create(
            nfeatures=d.orb_features, scaleFactor=d.orb_scale_factor, nlevels=d.orb_levels,
            edgeThreshold=max(15, cfg.frontend.border_px), fastThreshold=cfg.frontend.fast_threshold,
        )
        self.weak_orb = None
        if cfg.frontend.weak_min_corners > 0 and d.weak_fast_threshold < cfg.frontend.fast_threshold:
            self.weak_orb = cv2.ORB_create(
                nfeatures=d.orb_features, scaleFactor=d.orb_scale_factor, nlevels=d.orb_levels,
                edgeThreshold=max(15, cfg.frontend.border_px), fastThreshold=d.weak_fast_threshold,
            )

    def prepare(self, frame: StereoFrame) -> DescriptorView:
        uv_l, desc_l = orb_features(frame.left, self.orb, self.weak_orb, self.cfg)
        uv_r, desc_r = orb_features(frame.right, self.orb, self.weak_orb, self.cfg)
        u_right = np.full(uv_l.shape[0], np.nan)
        if uv_l.shape[0] and uv_r.shape[0]:
            lo, hi = disparity_bounds_px(self.cam, self.cfg.stereo)
            shift = self.cam.right_cx_shift_px  # right u minus it: the disparity fx b / z
            disp = uv_l[:, None, 0] - (uv_r[None, :, 0] - shift)
            allowed = (
                (np.abs(uv_l[:, None, 1] - uv_r[None, :, 1]) <= self.cfg.stereo.epipolar_max_dy_px)
                & (disp >= lo)
                & (disp <= hi)
            )
            dc = self.cfg.descriptor
            j = ratio_match(desc_l, desc_r, allowed, dc.ratio, dc.max_hamming)
            ok = j >= 0
            if dc.stereo_sad_half_px > 0:
                u_right[ok] = refine_disparity_sad(
                    frame.left, frame.right, uv_l[ok], uv_r[j[ok], 0], dc.stereo_sad_half_px
                ) - shift
            else:
                u_right[ok] = uv_r[j[ok], 0] - shift
            u_right[~check_stereo_u(uv_l, u_right, self.cam, self.cfg.stereo)] = np.nan
        return DescriptorView(frame, uv_l, desc_l, u_right, np.zeros(uv_l.shape[0], bool))

    def effective(self) -> dict:
        """Nothing measured of the rig (the flow front end's gain and row offset are not made here);
        the calibration's right principal point shift where it is not 0."""
        from vo.frontend.flow import right_cx_shift

        return right_cx_shift(self.cam)

    def warps(self, uv_prev, points_w, T_w_prev, T_w_pred) -> None:
        """No patch warps: a matched keypoint is where ORB found it, not where a patch was aligned."""
        return None

    def track(self, prev: DescriptorView, cur: DescriptorView, tracks: Tracks, guess_uv,
              warps=None) -> Tracks:
        """Match ``tracks`` in ``cur`` by descriptor within ``descriptor.search_radius_px`` of
        ``guess_uv``. ``warps`` is always None here (``warps``)."""
        guess = tracks.uv if guess_uv is None else np.where(np.isfinite(guess_uv), guess_uv, tracks.uv)
        r = self.cfg.descriptor.search_radius_px
        near = np.sum((guess[:, None, :] - cur.uv[None, :, :]) ** 2, axis=2) <= r * r
        dc = self.cfg.descriptor
        j = ratio_match(tracks.desc, cur.desc, near, dc.ratio, dc.max_hamming)
        ok = j >= 0
        jj = j[ok]
        cur.used[jj] = True
        return Tracks(tracks.ids[ok], cur.uv[jj], cur.u_right[jj].copy(), cur.desc[jj])

    def stereo(self, cur: DescriptorView, tracks: Tracks, disparity_guess_px) -> Tracks:
        return tracks  # matched in prepare(); track() already carries each feature's right u

    def detect(self, cur: DescriptorView, tracks: Tracks) -> Tracks:
        """Unused features with a stereo match, away from existing tracks (ids -1)."""
        ok = ~cur.used & np.isfinite(cur.u_right)
        md = self.cfg.frontend.min_track_distance_px
        if len(tracks) and ok.any() and md > 0:
            from scipy.spatial import cKDTree

            d, _ = cKDTree(tracks.uv).query(cur.uv[ok], k=1, distance_upper_bound=md)
            idx = np.flatnonzero(ok)
            ok[idx[np.isfinite(d)]] = False
        return Tracks(np.full(int(ok.sum()), -1, np.int64), cur.uv[ok], cur.u_right[ok], cur.desc[ok])
