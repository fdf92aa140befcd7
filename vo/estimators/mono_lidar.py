"""Mono + LIDAR VO with the Robust Aged Feature Set (``--mode mono_lidar``).

``run_mono_lidar(dataset, config)`` runs a ``vo.dataset.MonoLidarSequence`` and returns a
``vo.pipeline.VOResult`` (same outputs and stats format as the stereo mode, plus per-frame
``stopped`` / ``lidar`` flags). Only image_0, velodyne/ and calib.txt (P0, Tr) are read.

Per frame (``MonoLidarEstimator.process``):

1. track every tracked feature of the aged set from the previous frame with the stereo front end's
   pyramidal LK and forward-backward check (``vo.frontend.track``); the initial guess is the
   projection of its landmark under the constant-velocity prediction, else its last flow. Aging and
   de-aging (``vo.frontend.rafset.track_update``).
2. stop detection: when the mean frame-to-frame flow, as an angle (``mean(e) / fx``, mrad), is below
   ``stop_max_mean_flow_mrad``, the camera is stopped: the pose is held, the reference frame kept,
   nothing is triangulated or added to the map.
3. LIDAR depth of the tracked features from this frame's scan, projected through Tr and P0
   (``vo.lidar_depth``): a depth ``z`` becomes a virtual right-image coordinate
   ``u - fx * b / z`` with the virtual baseline ``lidar_virtual_baseline_m`` (as ORB-SLAM2 does for
   RGB-D), so that PnP refinement and the window bundle adjustment of the stereo back end use it
   unchanged.
4. match after track: the features tracked since the reference keyframe (a frame far enough back
   that the pixel motion is large) are matched to the landmarks made there; their flow since the
   reference goes through the outlier filter ``e <= mean(e) + k std(e)``; 3D-2D PnP RANSAC on the
   LIDAR-backed (and triangulated) landmarks gives the metric pose (``vo.backend.pnp``), the oldest
   ``aged_sample_fraction`` of the features choosing the RANSAC hypothesis (older features weigh
   more) before all inliers refine it. Where no landmark is known (no scan yet, or too few
   inliers), the 2D-2D essential matrix against the reference frame (five-point RANSAC,
   ``recoverPose``) gives the rotation and the direction of motion, the scale carried over from the
   constant-velocity prediction.
5. refill the grid (``vo.frontend.detect.detect_grid``) with the overlap check and reappearance,
   and thin the set (``vo.frontend.rafset``).
6. keyframe when the mean flow since the reference exceeds ``keyframe_min_flow_mrad``, too few
   features survive since it, too few PnP inliers remain or ``keyframe_max_interval_frames`` have
   passed: new landmarks from LIDAR depth, features without depth triangulated between the
   reference and this frame (parallax above ``triangulate_min_parallax_deg``), then the short-window
   refinement of reprojection error with the stereo back end's sliding-window bundle adjustment
   (``vo.backend.window``), and this frame becomes the reference.

A frame whose image cannot be read is lost (constant-velocity pose). A frame whose scan cannot be
read is estimated without LIDAR (PnP on the existing landmarks, or the essential matrix with the
scale carried over), is not made a keyframe unless tracking would otherwise fail, and is flagged
(``lidar: false`` and ``reason``) in the stats.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vo.backend.camera import StereoCamera, project, stereo_camera
from vo.backend.pnp import (
    PoseEstimate,
    estimate_pose,
    inlier_threshold_px,
    prefer_prior_group,
    reprojection_errors_px,
)
from vo.backend.window import Keyframe, LandmarkMap, SlidingWindow
from vo.config import VOConfig
from vo.errors import InputError
from vo.frontend.detect import detect_grid, grid_geometry
from vo.frontend.rafset import (
    FeatureSet,
    RafsetParams,
    flow_inliers,
    mean_flow_mrad,
    predicted_uv,
    refill,
    thin,
    track_update,
)
from vo.frontend.track import build_pyramid, in_image, track_points
from vo.geometry import inv_T, make_T, nearest_rigid, transform_points
from vo.lidar_depth import DepthParams, ProjectedScan, feature_depth, project_scan
from vo.pipeline import (
    FrameStats,
    KeyframeRelativeTrajectory,
    StageTimer,
    VOResult,
    blas_threads,
    warn_late_start,
)

log = logging.getLogger(__name__)

STAGES = ("load", "prepare", "track", "lidar", "pnp", "detect", "ba", "total")


@dataclass(frozen=True)
class MonoLidarFrameStats(FrameStats):
    """``FrameStats`` plus: ``stopped`` (stop detected, pose held), ``lidar`` (a scan was used),
    ``lidar_features`` (tracked features with LIDAR depth) and ``method`` ("pnp", "essential",
    "stop", "hold" or "lost")."""

    stopped: bool = False
    lidar: bool = True
    lidar_features: int = 0
    method: str = "pnp"

    def __post_init__(self) -> None:
        for name in ("lost", "keyframe", "stopped", "lidar"):  # numpy bools are not JSON
            object.__setattr__(self, name, bool(getattr(self, name)))
        for name in ("tracked", "new", "inliers", "lidar_features"):
            object.__setattr__(self, name, int(getattr(self, name)))

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d.update(stopped=self.stopped, lidar=self.lidar, lidar_features=self.lidar_features)
        d["method"] = self.method
        return d


@dataclass(frozen=True)
class MonoLidarResult(VOResult):
    """``VOResult`` whose totals also count stopped frames and frames without LIDAR."""

    def stats_dict(self) -> dict[str, Any]:
        d = super().stats_dict()
        ms = {s: np.array([f.ms.get(s, 0.0) for f in self.frames]) for s in STAGES}
        t = d["totals"]
        t["ms_total"] = {s: round(float(v.sum()), 3) for s, v in ms.items()}
        t["ms_median"] = {s: round(float(np.median(v)), 3) if v.size else 0.0 for s, v in ms.items()}
        t["stopped_frames"] = int(sum(getattr(f, "stopped", False) for f in self.frames))
        no_lidar = [f.index for f in self.frames if not getattr(f, "lidar", True)]
        t["no_lidar_frames"] = len(no_lidar)
        t["no_lidar_indices"] = no_lidar
        t["essential_frames"] = int(sum(getattr(f, "method", "") == "essential" for f in self.frames))
        return d


def rafset_params(config: VOConfig) -> RafsetParams:
    m = config.mono_lidar
    return RafsetParams(
        aging=m.aging_enabled,
        overlap_check=m.overlap_check_enabled,
        overlap_radius_px=m.overlap_radius_px,
        overlap_age_bonus=m.overlap_age_bonus,
        reappearance=m.reappearance_enabled,
        reappear_radius_px=m.reappear_radius_px,
        reappear_max_frames=m.reappear_max_frames,
        max_features=m.max_features,
    )


def depth_params(config: VOConfig, fx_px: float) -> DepthParams:
    """The LIDAR depth parameters, the neighbour radius turned from an angle into pixels."""
    m = config.mono_lidar
    return DepthParams(
        method=m.lidar_depth_method,
        neighbours=m.lidar_neighbours,
        min_neighbours=m.lidar_min_neighbours,
        max_neighbour_px=m.lidar_max_neighbour_mrad * 1e-3 * fx_px,
        plane_max_rms_m=m.lidar_plane_max_rms_m,
        plane_max_rms_rel=m.lidar_plane_max_rms_rel,
        max_depth_m=m.lidar_max_depth_m,
    )


def backproject(K: np.ndarray, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Camera-frame points (n, 3) of pixels ``uv`` (n, 2) at depths ``z`` (n,)."""
    uv = np.asarray(uv, float)
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    return np.column_stack([x * z, y * z, z])


def triangulate_two_view(
    K: np.ndarray, T_w_a: np.ndarray, T_w_b: np.ndarray, uv_a: np.ndarray, uv_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linear (DLT) triangulation of matches between two posed views: world points (n, 3) and
    the parallax angle (n,) in radians between the two rays."""
    import cv2

    P_a = K @ inv_T(T_w_a)[:3]
    P_b = K @ inv_T(T_w_b)[:3]
    X = cv2.triangulatePoints(P_a, P_b, np.asarray(uv_a, float).T, np.asarray(uv_b, float).T)
    with np.errstate(divide="ignore", invalid="ignore"):
        p_w = (X[:3] / X[3]).T
    ra = p_w - T_w_a[:3, 3]
    rb = p_w - T_w_b[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.sum(ra * rb, axis=1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1))
    return p_w, np.arccos(np.clip(c, -1.0, 1.0))


def essential_motion(
    K: np.ndarray, uv_ref: np.ndarray, uv_cur: np.ndarray, threshold_px: float, confidence: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Five-point RANSAC essential matrix and ``recoverPose`` between two views.

    Returns ``T_cur_ref`` with a unit translation and the inlier mask, or None when it fails."""
    import cv2

    if len(uv_ref) < 8:
        return None
    a = np.asarray(uv_ref, np.float64)
    b = np.asarray(uv_cur, np.float64)
    try:
        E, mask = cv2.findEssentialMat(a, b, K, cv2.RANSAC, confidence, threshold_px)
        if E is None or E.shape != (3, 3):
            return None
        n_good, R, t, mask2 = cv2.recoverPose(E, a, b, K, mask=mask)
    except cv2.error as e:
        log.debug("essential matrix failed: %s", e)
        return None
    if n_good < 8:
        return None
    return make_T(R, t.reshape(3)), mask2.reshape(-1) > 0


class MonoLidarEstimator(KeyframeRelativeTrajectory):
    """The per-frame state machine of mono + LIDAR VO. Feed frames in order with ``process``."""

    def __init__(self, config: VOConfig, P0: np.ndarray, image_size: tuple[int, int]):
        import cv2

        self.cfg = config
        self.m = config.mono_lidar
        self.K = np.asarray(P0, float)[:, :3].copy()
        self.width, self.height = image_size
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        self.cam: StereoCamera = stereo_camera(fx, fy, cx, cy, self.m.lidar_virtual_baseline_m)
        self.fb_virtual = fx * self.m.lidar_virtual_baseline_m
        self.params = rafset_params(config)
        self.depth_params = depth_params(config, fx)
        self.cell_px, _ = grid_geometry(self.width, self.height, config.frontend)
        cv2.setRNGSeed(int(config.seed))
        # RANSAC's samples (vo.backend.pnp.estimate_pose shuffles the matches with it): the seed is
        # what makes repeats of a run differ, and the same seed gives the same bytes.
        self.rng = np.random.default_rng(int(config.seed))
        self.fs = FeatureSet.empty()
        self.landmarks = LandmarkMap()
        self.window = SlidingWindow(config.backend.window_keyframes)
        self.prev_pyr = None
        self._init_trajectory()
        self.kf_index = -1
        self.kf_tracked = 0
        # Whether any landmark ever had LIDAR depth: until one has, the essential matrix's translation
        # has no scale to carry over (scans too sparse near the features, or not where Tr puts them).
        self.metric_scale = False
        self.stats: list[MonoLidarFrameStats] = []
        self._depth_cache: tuple[np.ndarray, np.ndarray] = (np.empty(0, np.int64), np.empty(0))

    # -- helpers -------------------------------------------------------------------------------
    def _virtual_u_right(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.isfinite(z) & (z > 0), uv[:, 0] - self.fb_virtual / z, np.nan)

    def _has_landmark(self, landmark: np.ndarray) -> np.ndarray:
        """(n,) bool: which of the landmark ids ``landmark`` (n,; -1 for none) are alive."""
        has = landmark >= 0
        has[has] = self.landmarks.alive[landmark[has]]
        return has

    def _landmark_prediction(self, fs: FeatureSet, T_w_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projection of every feature's landmark under ``T_w_c`` (n, 2) and a validity mask."""
        lm = fs.landmark
        has = self._has_landmark(lm)
        uv = np.full((len(fs), 2), np.nan)
        if has.any():
            p_c = transform_points(inv_T(T_w_c), self.landmarks.points_w[lm[has]])
            uv[has], _ = project(self.cam, p_c)
        ok = has & in_image(uv, self.width, self.height)
        return uv, ok

    def _warp_corrected(self, fs: FeatureSet, act: np.ndarray, uv_t: np.ndarray, ok_t: np.ndarray,
                        T_pred: np.ndarray) -> np.ndarray:
        """The tracks ``uv_t`` of the features ``act`` corrected for their patches' predicted warp
        (``frontend.lk_warp_correction``, as the stereo front end: ``vo.frontend.flow``), with each
        landmark's depth in the previous frame; features without a landmark at infinity."""
        from vo.frontend.flow import landmark_warps, warp_corrected

        lm = fs.landmark[act]
        has = self._has_landmark(lm)
        points_w = np.full((len(act), 3), np.nan)
        points_w[has] = self.landmarks.points_w[lm[has]]
        warps = landmark_warps(self.cam, fs.uv[act], points_w, self.T_w_last, T_pred)
        return warp_corrected(self.prev_pyr.image, fs.uv[act], uv_t, ok_t, warps, self.cfg.frontend)

    def _pose_aged(self, pts_w, uv, u_right, age, T_prior) -> PoseEstimate:
        """PnP RANSAC whose hypothesis the oldest features choose, refined on every inlier."""
        from vo.backend.ba import refine_pose

        b = self.cfg.backend
        n = len(uv)
        n_old = int(np.ceil(self.m.aged_sample_fraction * n))
        if not self.m.aging_enabled or n_old >= n or n_old < max(3 * b.min_inliers, 30):
            return estimate_pose(pts_w, uv, u_right, self.cam, b, T_prior, rng=self.rng)
        order = np.lexsort((np.arange(n), -age))
        old = order[:n_old]
        est = estimate_pose(pts_w[old], uv[old], u_right[old], self.cam, b, T_prior, rng=self.rng)
        if not est.ok:
            return estimate_pose(pts_w, uv, u_right, self.cam, b, T_prior, rng=self.rng)
        err = reprojection_errors_px(est.T_w_c, pts_w, uv, u_right, self.cam)
        inl = err <= inlier_threshold_px(b, True)
        if inl.sum() < b.min_inliers:
            return estimate_pose(pts_w, uv, u_right, self.cam, b, T_prior, rng=self.rng)
        T, _ = refine_pose(
            est.T_w_c, pts_w[inl], uv[inl], u_right[inl], self.cam,
            huber_px=b.refine_huber_px, max_iters=b.refine_max_iters,
        )
        err = reprojection_errors_px(T, pts_w, uv, u_right, self.cam)
        inlier = err <= inlier_threshold_px(b, True)
        if inlier.sum() < b.min_inliers or not np.all(np.isfinite(T)):
            return est
        # The oldest features chose the hypothesis; a moving object that stays in view holds them,
        # so the prior's consensus over every feature is weighed against it (vo.backend.pnp).
        return prefer_prior_group(PoseEstimate(T, inlier, int(inlier.sum()), True), pts_w, uv, u_right,
                                  self.cam, b, T_prior)

    # -- the step ------------------------------------------------------------------------------
    def process(
        self,
        index: int,
        frame,
        scan: ProjectedScan | None,
        *,
        load_error: str | None = None,
        scan_error: str | None = None,
        load_ms: float = 0.0,
        wait_ms: float | None = None,
        t_s: float = float("nan"),
    ) -> MonoLidarFrameStats:
        """Process frame ``index``: ``frame`` a ``MonoLidarFrame`` (None with ``load_error`` when its
        image is unreadable), ``scan`` its projected scan (None with ``scan_error`` when unreadable)."""
        timer = StageTimer(wait_ms=load_ms if wait_ms is None else wait_ms)
        timer.ms["load"] = load_ms
        b = self.cfg.backend
        m = self.m
        t_s = float(frame.t_s) if frame is not None else float(t_s)
        T_pred = self._predict(index, t_s)
        if frame is None:
            T = T_pred if b.lost_pose == "constant_velocity" else self.T_w_last
            timer.lap("total")
            st = MonoLidarFrameStats(index, t_s, 0, 0, 0, True, False, load_error or "unreadable image",
                                     timer.ms, unreadable=True, lidar=False, method="lost")
            self._record(T, st)
            return st
        pyr = build_pyramid(frame.image, self.cfg.frontend)
        timer.lap("prepare")
        reason = None if scan is not None else f"no LIDAR: {scan_error or 'scan unreadable'}"

        # 1. track the aged set
        fs = self.fs
        n_tracked = 0
        frame_flow = np.empty(0)
        if self.prev_pyr is not None and fs.active.any():
            act = np.flatnonzero(fs.active)
            guess = (fs.uv + fs.flow)[act]
            lm_uv, lm_ok = self._landmark_prediction(fs, T_pred)
            guess = np.where(lm_ok[act, None], lm_uv[act], guess)
            uv_t, ok_t = track_points(self.prev_pyr, pyr, fs.uv[act], self.cfg.frontend, guess)
            if self.cfg.frontend.lk_warp_correction and index - self.last_good == 1:
                uv_t = self._warp_corrected(fs, act, uv_t, ok_t, T_pred)
            uv_all = fs.uv.copy()
            ok_all = np.zeros(len(fs), bool)
            uv_all[act] = uv_t
            ok_all[act] = ok_t
            frame_flow = np.linalg.norm(uv_t[ok_t] - fs.uv[act][ok_t], axis=1)
            fs = track_update(fs, uv_all, ok_all, self.params)
            n_tracked = int(ok_t.sum())
        timer.lap("track")

        # 2. stop detection
        first = self.last_good < 0
        stopped = (
            m.stop_detection_enabled
            and not first
            and index - self.last_good == 1
            and frame_flow.size >= b.min_inliers
            and mean_flow_mrad(frame_flow, self.K[0, 0]) < m.stop_max_mean_flow_mrad
        )

        # 3. LIDAR depth of the tracked features
        act = fs.active
        depth = np.full(len(fs), np.nan)
        self._depth_cache = (np.empty(0, np.int64), np.empty(0))
        if scan is not None and act.any() and m.lidar_every_frame and not stopped:
            depth[act] = feature_depth(scan, fs.uv[act], self.K, self.depth_params)
            self._depth_cache = (fs.ids[act], depth[act])  # reused by a keyframe made at this frame
        timer.lap("lidar")

        # 4. motion
        method = "pnp"
        n_inl = 0
        T_w_c = None
        is_kf = False
        if stopped:
            T_w_c, method = self.T_w_last.copy(), "stop"
        elif not first:
            lm = fs.landmark
            use = act & self._has_landmark(lm)
            if m.flow_filter_enabled and use.any():
                e = np.linalg.norm(fs.uv - fs.ref_uv, axis=1)
                has_ref = use & np.isfinite(e)
                if has_ref.sum() >= b.min_inliers:
                    keep = flow_inliers(e[has_ref], m.flow_filter_k_std)
                    use[np.flatnonzero(has_ref)[~keep]] = False
            idx = np.flatnonzero(use)
            est = None
            if len(idx) >= b.min_inliers:
                uv_c = fs.uv[idx].astype(float)
                est = self._pose_aged(
                    self.landmarks.points_w[lm[idx]], uv_c, self._virtual_u_right(uv_c, depth[idx]),
                    fs.age[idx], T_pred,
                )
            if est is not None and est.ok:
                T_w_c = nearest_rigid(est.T_w_c)
                n_inl = est.n_inliers
                # PnP outliers lose their landmark (the feature may get a new one).
                bad = idx[~est.inlier]
                lmk = fs.landmark.copy()
                lmk[bad] = -1
                fs = replace(fs, landmark=lmk)
            else:
                T_w_c = self._essential(fs, T_pred)
                method = "essential" if T_w_c is not None else "lost"
        timer.lap("pnp")

        # 5. refill and thin
        lm_uv, lm_ok = self._landmark_prediction(fs, T_w_c if T_w_c is not None else T_pred)
        pred = np.where(lm_ok[:, None], lm_uv, predicted_uv(fs))
        det = detect_grid(frame.image, None, self.cfg.frontend)
        fs, counts = refill(fs, det, index, self.params, self.cell_px, self.cfg.frontend.corners_per_cell,
                            self.width, lost_prediction=pred)
        fs = thin(fs, self.params)
        n_new = counts["new"]
        timer.lap("detect")
        self.fs = fs

        if first:
            T_w_c = np.eye(4) if self.last_good < 0 and not self.stats else T_pred
            if scan is None:
                # No metric anchor yet: hold until a scan arrives.
                timer.lap("total")
                st = MonoLidarFrameStats(index, t_s, n_tracked, n_new, 0, bool(self.stats), False,
                                         reason or "no LIDAR yet", timer.ms, lidar=False, method="hold")
                self.prev_pyr = pyr
                self._record(T_w_c, st)
                return st
            T_w_c = self._keyframe(index, T_w_c, scan, timer)
            self._accept(index, pyr, T_w_c, t_s)
            timer.lap("total")
            st = MonoLidarFrameStats(index, t_s, n_tracked, n_new, 0, False, True, reason,
                                     timer.ms, lidar=True, lidar_features=int(np.isfinite(depth).sum()),
                                     method="init")
            self._record(T_w_c, st)
            return st

        if T_w_c is None:
            T = T_pred if b.lost_pose == "constant_velocity" else self.T_w_last
            why = "too few PnP inliers and no essential matrix"
            is_kf = False
            if scan is not None:
                # Re-initialise: forget the map and the window, anchor new LIDAR landmarks at T.
                self.landmarks.clear()
                self.window.clear()
                self.fs = replace(self.fs, landmark=np.full(len(self.fs), -1, np.int64))
                T = self._keyframe(index, T, scan, timer)
                self._accept(index, pyr, T, t_s)
                is_kf = True
                why += "; tracking re-initialised"
            else:
                self.prev_pyr = pyr
            timer.lap("total")
            st = MonoLidarFrameStats(index, t_s, n_tracked, n_new, 0, True, is_kf,
                                     f"{reason}; {why}" if reason else why, timer.ms,
                                     lidar=scan is not None, method="lost")
            self._record(T, st)
            return st

        # 6. keyframe
        if not stopped:
            since_ref = np.linalg.norm(fs.uv - fs.ref_uv, axis=1)
            seen = fs.active & np.isfinite(since_ref)
            flow_ref = mean_flow_mrad(since_ref[seen], self.K[0, 0]) if seen.any() else np.inf
            is_kf = (
                flow_ref > m.keyframe_min_flow_mrad
                or seen.sum() < m.keyframe_min_tracked_fraction * self.kf_tracked
                or n_inl < b.keyframe_min_tracks
                or index - self.kf_index >= m.keyframe_max_interval_frames
                or method == "essential"
            )
            # Without a scan, a keyframe would add no metric landmark: wait, unless tracking fails.
            if is_kf and scan is None and n_inl >= 2 * b.min_inliers:
                is_kf = False
        if is_kf:
            T_w_c = self._keyframe(index, T_w_c, scan, timer)
        timer.lap("ba")
        self._accept(index, pyr, T_w_c, t_s)  # a held pose makes the velocity zero
        timer.lap("total")
        unscaled = method == "essential" and not self.metric_scale
        if unscaled:  # a direction of motion without a length: not a pose, whatever the rotation
            why = "no metric scale yet: no feature has had LIDAR depth (scans too sparse, or Tr wrong?)"
            reason = f"{reason}; {why}" if reason else why
        st = MonoLidarFrameStats(
            index, t_s, n_tracked, n_new, n_inl, unscaled, is_kf, reason,
            timer.ms, stopped=bool(stopped), lidar=scan is not None,
            lidar_features=int(np.isfinite(depth).sum()), method=method,
        )
        self._record(T_w_c, st)
        return st

    def _essential(self, fs: FeatureSet, T_pred: np.ndarray) -> np.ndarray | None:
        """Pose from the essential matrix against the reference keyframe, scale carried over."""
        if self.kf_index < 0:
            return None
        m = self.m
        ok = fs.active & np.isfinite(fs.ref_uv).all(axis=1)
        res = essential_motion(
            self.K, fs.ref_uv[ok], fs.uv[ok], m.essential_ransac_px, m.essential_confidence
        )
        if res is None:
            return None
        T_cur_ref, _ = res
        T_w_ref = self.window.final_poses[self.kf_index]
        step = np.linalg.norm((inv_T(T_w_ref) @ T_pred)[:3, 3])
        T_ref_cur = inv_T(T_cur_ref)
        T_ref_cur[:3, 3] *= step
        return nearest_rigid(T_w_ref @ T_ref_cur)

    def _keyframe(self, index: int, T_w_c: np.ndarray, scan: ProjectedScan | None, timer) -> np.ndarray:
        """New landmarks (LIDAR depth, triangulation), window BA; this frame becomes the reference."""
        b, m = self.cfg.backend, self.m
        fs = self.fs
        act = fs.active
        depth = np.full(len(fs), np.nan)
        if scan is not None and act.any():
            # Features whose depth this frame already computed keep it; the new ones get theirs.
            ids_done, z_done = self._depth_cache
            order = np.argsort(ids_done)
            pos = np.clip(np.searchsorted(ids_done[order], fs.ids), 0, max(len(ids_done) - 1, 0))
            done = np.zeros(len(fs), bool)
            if len(ids_done):
                done = ids_done[order][pos] == fs.ids
                depth[done] = z_done[order][pos[done]]
            todo = act & ~done
            if todo.any():
                depth[todo] = feature_depth(scan, fs.uv[todo], self.K, self.depth_params)
        lmk = fs.landmark.copy()
        has = self._has_landmark(lmk)
        lmk[~has] = -1
        need = act & ~has & np.isfinite(depth) & (depth >= m.lidar_min_depth_m)
        if need.any():
            p_w = transform_points(T_w_c, backproject(self.K, fs.uv[need], depth[need]))
            lmk[need] = self.landmarks.add(p_w)
            self.metric_scale = True
        if m.triangulate_enabled and self.kf_index >= 0:
            tri = act & (lmk < 0) & np.isfinite(fs.ref_uv).all(axis=1)
            if tri.any():
                T_w_ref = self.window.final_poses[self.kf_index]
                p_w, par = triangulate_two_view(self.K, T_w_ref, T_w_c, fs.ref_uv[tri], fs.uv[tri])
                z_ref = transform_points(inv_T(T_w_ref), p_w)[:, 2]
                z_cur = transform_points(inv_T(T_w_c), p_w)[:, 2]
                err_cur = np.linalg.norm(self._reproject(T_w_c, p_w) - fs.uv[tri], axis=1)
                err_ref = np.linalg.norm(self._reproject(T_w_ref, p_w) - fs.ref_uv[tri], axis=1)
                good = (
                    np.isfinite(p_w).all(axis=1)
                    & (par >= np.deg2rad(m.triangulate_min_parallax_deg))
                    & (z_ref > m.lidar_min_depth_m) & (z_cur > m.lidar_min_depth_m)
                    & (z_cur < m.lidar_max_depth_m)
                    & (err_cur < b.pnp_ransac_reproj_px) & (err_ref < b.pnp_ransac_reproj_px)
                )
                rows = np.flatnonzero(tri)[good]
                if rows.size:
                    lmk[rows] = self.landmarks.add(p_w[good])
        obs = act & (lmk >= 0)
        uv = fs.uv[obs].astype(float)
        ur = self._virtual_u_right(uv, depth[obs])
        self.window.add(Keyframe(index, T_w_c.copy(), lmk[obs].copy(), uv, ur))
        if b.ba_enabled:
            self.window.optimise(
                self.landmarks, self.cam, huber_px=b.ba_huber_px, max_iters=b.ba_max_iters,
                min_observations=b.cull_min_observations, max_depth_m=m.lidar_max_depth_m,
                fixed_keyframes=b.window_fixed_keyframes,
            )
            T_w_c = nearest_rigid(self.window.latest.T_w_c)
            lmk[~self._has_landmark(lmk)] = -1
        ref_uv = np.where(act[:, None], fs.uv, np.nan).astype(np.float32)
        self.fs = replace(fs, landmark=lmk, ref_uv=ref_uv)
        self.kf_index = index
        self.kf_tracked = int(act.sum())
        return T_w_c

    def _reproject(self, T_w_c: np.ndarray, p_w: np.ndarray) -> np.ndarray:
        return project(self.cam, transform_points(inv_T(T_w_c), p_w))[0]

    def _accept(self, index: int, pyr, T_w_c: np.ndarray, t_s: float) -> None:
        self._step_to(index, T_w_c, t_s)
        self.prev_pyr = pyr


def _load(dataset, index: int, min_depth_m: float):
    """(frame, projected scan, image error, ms): the image and scan read and the scan projected."""
    t0 = time.perf_counter()
    try:
        frame = dataset.load(index)
    except InputError as e:
        return None, None, str(e), (time.perf_counter() - t0) * 1e3
    scan = None
    if frame.scan_xyz is not None:
        w, h = dataset.image_size
        scan = project_scan(frame.scan_xyz, dataset.T_c0_lidar, dataset.P0, w, h, min_depth_m)
        if len(scan) == 0:  # no depth anywhere in the image: as a scan that cannot be read
            n_points = len(frame.scan_xyz)
            frame = replace(frame, scan_xyz=None,
                            scan_error=f"none of the scan's {n_points} points projects into the image")
            scan = None
    return frame, scan, None, (time.perf_counter() - t0) * 1e3


def run_mono_lidar(
    dataset,
    config: VOConfig,
    *,
    quiet: bool = True,
    prefetch: bool = True,
    max_blas_threads: int | None = 1,
) -> MonoLidarResult:
    """Run mono + LIDAR VO over every frame of ``dataset`` (a ``vo.dataset.MonoLidarSequence``).

    With ``prefetch`` the next image and scan are read, and the scan projected, in a background
    thread while the current frame is processed; "load" records that thread's time, "total" only the
    wait for it. ``max_blas_threads`` as in ``vo.pipeline.run_sequence``.
    """
    with blas_threads(max_blas_threads):
        return _run(dataset, config, quiet=quiet, prefetch=prefetch)


def _run(dataset, config: VOConfig, *, quiet: bool, prefetch: bool) -> MonoLidarResult:
    from concurrent.futures import ThreadPoolExecutor

    from vo.cliutil import progress

    est = MonoLidarEstimator(config, dataset.P0, dataset.image_size)
    n = len(dataset)
    zmin = config.mono_lidar.lidar_min_depth_m
    pool = ThreadPoolExecutor(max_workers=1) if prefetch and n > 1 else None
    try:
        pending = pool.submit(_load, dataset, 0, zmin) if pool else None
        for i in progress(range(n), total=n, desc="vo mono_lidar", quiet=quiet):
            t0 = time.perf_counter()
            if pool:
                frame, scan, err, load_ms = pending.result()
                if i + 1 < n:
                    pending = pool.submit(_load, dataset, i + 1, zmin)
                wait_ms = (time.perf_counter() - t0) * 1e3
            else:
                frame, scan, err, load_ms = _load(dataset, i, zmin)
                wait_ms = load_ms
            if err is not None:
                log.warning("frame %d: %s (flagged lost)", i, err)
            scan_err = frame.scan_error if frame is not None else None
            if scan_err is not None:
                log.warning("frame %d: %s (estimated without LIDAR)", i, scan_err)
            est.process(i, frame, scan, load_error=err, scan_error=scan_err, load_ms=load_ms,
                        wait_ms=wait_ms, t_s=float(dataset.times_s[i]))
    finally:
        if pool:
            pool.shutdown(wait=True)
    warn_late_start(est.stats)
    times = np.asarray(dataset.times_s, dtype=float)
    from vo.frontend.detect import grid_summary

    # The grid that ran (the frontend section's auto cell size resolved on this image size).
    w, h = (int(v) for v in dataset.image_size)
    effective = {"frontend": grid_summary(w, h, config.frontend)}
    return MonoLidarResult(est.trajectory(), times, tuple(est.stats), "mono_lidar", config, effective)
