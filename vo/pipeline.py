"""The estimator: front end -> PnP -> keyframes -> windowed bundle adjustment, one frame at a time.

``run_sequence(dataset, config, mode)`` runs a whole sequence and returns a ``VOResult`` (one pose
per input frame, per-frame statistics); ``write_outputs`` writes OUT/SS.txt, OUT/SS_tum.txt and
OUT/SS_stats.json atomically.

Per frame (``Estimator.process``):
1. load the pair and prepare it (pyramids, or ORB features);
2. predict the pose with a constant-velocity model and project the tracked landmarks into the
   prediction (the initial guess of the temporal LK);
3. track the previous good frame's points into this frame (forward-backward checked), match them
   in the right image;
4. PnP RANSAC against their landmarks + motion-only refinement with the stereo observations;
5. keyframe when the tracked fraction drops below ``keyframe_min_tracked_fraction`` of the last
   keyframe's, when fewer than ``keyframe_min_tracks`` remain, or every
   ``keyframe_max_interval_frames``: new corners in empty cells, stereo-matched and triangulated into
   landmarks, then a local bundle adjustment over the window, which culls bad observations/landmarks.

Loss of tracking: a frame whose image cannot be read, or whose pose cannot be estimated (too few PnP
inliers: black frame, textureless view), is flagged ``lost``; its pose is the constant-velocity
prediction from the last good frame (``backend.lost_pose: constant_velocity``) or the last good pose
(``last``). The tracking state of the last good frame is kept, so the next frame is tracked from it
(with the prediction over the gap as the LK guess); when that fails too, tracking re-initialises from
the current stereo pair (new keyframe and map anchored at the predicted pose), so that the trajectory
continues from the last good pose. Every frame gets a pose.

Every frame's pose is stored relative to its reference keyframe and composed with that keyframe's
final (bundle-adjusted) pose when the trajectory is assembled.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from vo.backend.camera import StereoCamera, project
from vo.backend.pnp import estimate_pose
from vo.backend.window import Keyframe, LandmarkMap, SlidingWindow
from vo.config import VOConfig, stereo_every_frame_for
from vo.errors import InputError
from vo.frontend import Tracks
from vo.frontend.stereo import max_depth_for, max_stereo_depth_for, min_depth_for
from vo.geometry import inv_T, nearest_rigid, se3_power, transform_points

log = logging.getLogger(__name__)

MODES = ("stereo", "descriptor", "mono_lidar")
STAGES = ("load", "prepare", "track", "stereo", "pnp", "detect", "ba", "total")


@dataclass(frozen=True)
class FrameStats:
    """What happened at one frame. ``ms`` maps each stage of ``STAGES`` to milliseconds."""

    index: int
    t_s: float
    tracked: int
    new: int
    inliers: int
    lost: bool
    keyframe: bool
    reason: str | None
    ms: dict[str, float]
    unreadable: bool = False
    """The frame's stereo pair could not be read (corrupt, truncated or mis-sized image); it is lost."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "t_s": self.t_s,
            "tracked": self.tracked,
            "new": self.new,
            "inliers": self.inliers,
            "lost": self.lost,
            "keyframe": self.keyframe,
            "reason": self.reason,
            "unreadable": self.unreadable,
            "ms": {k: round(v, 3) for k, v in self.ms.items()},
        }


@dataclass(frozen=True)
class VOResult:
    """A whole run: ``T_c0_ci`` (n, 4, 4) one pose per input frame, stamps and per-frame statistics."""

    T_c0_ci: np.ndarray
    times_s: np.ndarray
    frames: tuple[FrameStats, ...]
    mode: str
    config: VOConfig
    effective: dict[str, Any] = field(default_factory=dict)

    @property
    def lost(self) -> np.ndarray:
        return np.array([f.lost for f in self.frames], dtype=bool)

    def stats_dict(self) -> dict[str, Any]:
        ms = {s: np.array([f.ms.get(s, 0.0) for f in self.frames]) for s in STAGES}
        total_s = float(ms["total"].sum()) / 1e3
        return {
            "mode": self.mode,
            "frames": [f.to_dict() for f in self.frames],
            "totals": {
                "frames": len(self.frames),
                "lost_frames": int(self.lost.sum()),
                "lost_indices": [f.index for f in self.frames if f.lost],
                "unreadable_frames": int(sum(f.unreadable for f in self.frames)),
                "unreadable_indices": [f.index for f in self.frames if f.unreadable],
                "keyframes": int(sum(f.keyframe for f in self.frames)),
                "tracked_mean": float(np.mean([f.tracked for f in self.frames])) if self.frames else 0.0,
                "inliers_mean": float(np.mean([f.inliers for f in self.frames])) if self.frames else 0.0,
                "new_total": int(sum(f.new for f in self.frames)),
                "ms_total": {s: round(float(v.sum()), 3) for s, v in ms.items()},
                "ms_median": {s: round(float(np.median(v)), 3) if v.size else 0.0 for s, v in ms.items()},
                "seconds": round(total_s, 4),
                "frames_per_s": round(len(self.frames) / total_s, 2) if total_s > 0 else None,
            },
            "config": self.config.to_dict(),
            "effective": self.effective,
        }


def effective_settings(mode: str, config: VOConfig, image_size: tuple[int, int]) -> dict[str, Any]:
    """The values that run where the configuration leaves them to the data (``auto``), by section:
    for the flow front end the grid (``vo.frontend.detect.grid_summary``) on ``image_size`` (w, h)."""
    if mode not in ("stereo", "descriptor"):
        return {}
    every = {"backend": {"stereo_every_frame": stereo_every_frame_for(mode, config.backend),
                         "stereo_every_frame_auto": config.backend.stereo_every_frame is None}}
    if mode != "stereo":
        return every
    from vo.frontend.detect import grid_summary

    grid = grid_summary(int(image_size[0]), int(image_size[1]), config.frontend)
    log.info(
        "grid: %d px cells (%s), %d cells on %dx%d",
        grid["grid_cell_px"], "auto" if grid["grid_cell_px_auto"] else "as configured", grid["grid_cells"],
        *grid["image_size_px"],
    )
    return {"frontend": grid, **every}


def make_frontend(mode: str, config: VOConfig, cam: StereoCamera):
    if mode == "stereo":
        from vo.frontend.flow import FlowFrontend

        return FlowFrontend(config, cam)
    if mode == "descriptor":
        from vo.frontend.descriptor import DescriptorFrontend

        return DescriptorFrontend(config, cam)
    if mode == "mono_lidar":
        raise InputError("mode mono_lidar is its own estimator: vo.estimators.mono_lidar.run_mono_lidar "
                         "(vo run --mode mono_lidar dispatches to it)")
    raise InputError(f"--mode {mode!r}: expected one of {', '.join(MODES)}")


@dataclass
class StageTimer:
    """Milliseconds per stage of one frame (``lap``), and its wall time with the wait for its images."""

    ms: dict[str, float] = field(default_factory=dict)
    _t: float = field(default_factory=time.perf_counter)
    _start: float = field(default_factory=time.perf_counter)
    wait_ms: float = 0.0

    def lap(self, stage: str) -> None:
        """Charge the time since the last lap to ``stage``; "total" is the frame's wall time,
        including the wait for its images."""
        now = time.perf_counter()
        if stage == "total":
            self.ms["total"] = self.wait_ms + (now - self._start) * 1e3
        else:
            self.ms[stage] = self.ms.get(stage, 0.0) + (now - self._t) * 1e3
        self._t = now


PREDICT_TIME_TOL = 0.05
"""``KeyframeRelativeTrajectory._predict``: the time since the last good frame counts as whole frame
steps (the last step repeated) unless it is more than this fraction off them: a camera clock's jitter
stays within it (the real snippet's steps are uniform to 1e-14 s, the renders' exactly), a dropped
frame (100 % off) does not."""


class KeyframeRelativeTrajectory:
    """Poses of an estimator's frames, each kept relative to its reference keyframe, so that the
    trajectory picks up the keyframes' final (bundle-adjusted) poses; and the constant-velocity
    prediction from the last good step. Shared by the stereo and the mono + LIDAR estimators, which
    set ``kf_index``, ``window`` and ``stats`` themselves."""

    def _init_trajectory(self) -> None:
        self.T_w_last = np.eye(4)
        self.V = np.eye(4)  # motion of the last good step: inv(T_w_prev) @ T_w_last
        self.V_dt_s = float("nan")  # the time that step took (NaN: timestamps unknown)
        self.t_last_s = float("nan")  # timestamp of the last good frame
        self.last_good = -1
        self.ref: list[int] = []  # per frame: reference keyframe index, or -1 (absolute pose)
        self.T_ref_f: list[np.ndarray] = []

    def _predict(self, index: int, t_s: float = float("nan")) -> np.ndarray:
        """The constant-velocity pose of frame ``index`` (timestamp ``t_s``): the last good step
        repeated once per frame since the last good frame, or, when the timestamps say that the
        time since then is not that many steps' time (a dropped frame, a varying rate: more than
        ``PREDICT_TIME_TOL`` off), the same screw motion scaled to that time (``se3_power``)."""
        if self.last_good < 0:
            return self.T_w_last.copy()
        gap = max(1, index - self.last_good)
        steps = float(t_s - self.t_last_s) / self.V_dt_s if self.V_dt_s > 0 else float("nan")
        if steps > 0 and abs(steps - gap) > PREDICT_TIME_TOL * gap:
            return self.T_w_last @ se3_power(self.V, steps)
        return self.T_w_last @ np.linalg.matrix_power(self.V, gap)

    def _record(self, T_w_c: np.ndarray, stats) -> None:
        if self.kf_index >= 0:
            self.ref.append(self.kf_index)
            self.T_ref_f.append(inv_T(self.window.final_poses[self.kf_index]) @ T_w_c)
        else:
            self.ref.append(-1)
            self.T_ref_f.append(T_w_c.copy())
        self.stats.append(stats)

    def _step_to(self, index: int, T_w_c: np.ndarray, t_s: float = float("nan")) -> None:
        """Frame ``index`` (timestamp ``t_s``) is good at ``T_w_c`` (made rigid): the last good
        pose, and the velocity when it follows the previous good frame."""
        T_w_c = nearest_rigid(T_w_c)
        if self.last_good >= 0 and index - self.last_good == 1:
            self.V = nearest_rigid(inv_T(self.T_w_last) @ T_w_c)
            self.V_dt_s = float(t_s - self.t_last_s)
        self.T_w_last = T_w_c
        self.t_last_s = float(t_s)
        self.last_good = index

    def trajectory(self) -> np.ndarray:
        """T_c0_ci (n, 4, 4) of every processed frame, with the final keyframe poses."""
        T = np.empty((len(self.ref), 4, 4))
        for i, (r, T_rf) in enumerate(zip(self.ref, self.T_ref_f, strict=True)):
            T[i] = T_rf if r < 0 else self.window.final_poses[r] @ T_rf
        T_c0_w = inv_T(T[0]) if len(T) else np.eye(4)
        return T_c0_w @ T


def fuse_disparity_offset(
    mean_px: float, info: float, post_mean_px: float, post_sigma_px: float, keyframes: int,
    fusion: str = "average", max_info: float = math.inf,
) -> tuple[float, float]:
    """The running estimate of the rig's disparity offset after one window: ``(mean_px, info)``.

    ``mean_px, info``: the running estimate and its information (1/sigma^2), the window's prior;
    ``post_mean_px, post_sigma_px``: the window's posterior (prior included); ``keyframes``: the
    window's size. The window's data added ``D = 1/post_sigma^2 - info`` (its own estimate is
    ``(post_info post_mean - info mean) / D``). Consecutive windows share all keyframes but one, so
    each keyframe's data would be counted ``keyframes`` times: the data counts ``D / keyframes``
    (a stand-in for marginalising the keyframe that leaves), and the information never exceeds
    ``max_info`` (so that the estimate keeps following the data).

    ``fusion``: "average" folds the window's own estimate in with that weight, so the running
    estimate is the information-weighted average of every window's data (and the rig prior);
    "window" takes the window's posterior mean as it is (the newest window's data at full weight:
    the earlier windows' errors fade faster, the newest window's noise goes straight through).
    """
    post_info = 1.0 / max(float(post_sigma_px), 1e-9) ** 2
    k = max(int(keyframes), 1)
    w = max(post_info - info, 0.0) / k
    if fusion == "window":
        mean = float(post_mean_px)
    elif w > 0.0:
        mean = float((info * mean_px + (post_info * post_mean_px - info * mean_px) / k) / (info + w))
    else:  # the window added nothing (or only round-off): the prior holds
        mean = float(mean_px)
    return mean, float(min(info + w, max_info))


def _in_view(uv: np.ndarray, view) -> np.ndarray:
    """(n,) bool: which of the predicted positions ``uv`` (n, 2) fall inside ``view``'s left image."""
    from vo.frontend.track import in_image

    h, w = view.frame.left.shape[:2]
    return in_image(uv, w, h)


def _n_in_view(uv: np.ndarray, view) -> int:
    """How many of the predicted positions ``uv`` (n, 2) fall inside ``view``'s left image: the
    tracks the prediction expects to keep (the others leave the view, which is no sign of a wrong
    prediction)."""
    return int(np.count_nonzero(_in_view(uv, view)))


RETRACK_MIN_GAIN = 2.0
"""The tracks found again from the image's shift replace the prediction's only when their PnP
consensus is larger by more than this factor (``Estimator._retrack``): two guesses in the basin of
one motion find nearly the same consensus, and the prediction's (with its patch warps) stays."""


class Estimator(KeyframeRelativeTrajectory):
    """The per-frame state machine of the VO. Feed frames in order with ``process``."""

    def __init__(self, config: VOConfig, cam: StereoCamera, mode: str = "stereo"):
        self.cfg = config
        self.cam = cam
        self.mode = mode
        self.frontend = make_frontend(mode, config, cam)
        self.stereo_every_frame = stereo_every_frame_for(mode, config.backend)
        # Every frame's right image is used (decoded on the prefetch thread, with the left), or
        # only the keyframes' (decoded when a keyframe needs it: ``_detect_stereo``).
        self.every_right_image = self.stereo_every_frame or mode == "descriptor"
        # ``submit(fn) -> Future`` of the caller's prefetch thread, or None: where a keyframe's right
        # image is decoded while its corners are detected.
        self.submit = None
        self.landmarks = LandmarkMap()
        self.window = SlidingWindow(config.backend.window_keyframes)
        self.prev_view = None
        self.tracks: Tracks | None = None
        self._init_trajectory()
        self.kf_index = -1  # frame index of the reference keyframe
        self.kf_tracks = 0  # tracks at the reference keyframe
        self.stats: list[FrameStats] = []
        # Non-keyframes by reference keyframe: [(frame index, inlier tracks)], refined once more
        # when their keyframe becomes the oldest of the window (``_refine_pending``).
        self.pending: dict[int, list[tuple[int, Tracks]]] = {}
        # Disparity offset of the rig (px), subtracted from every measured right-image u where it is
        # used; estimated in the window BA (``_update_disparity_offset``). Tracks and keyframes hold
        # the measured u. ``disparity_offset_info``: the information (1/sigma^2) of the running
        # estimate, the prior of the next window.
        s = config.stereo
        z_min, z_max = min_depth_for(cam, s), max_depth_for(cam, s)
        if not z_min < z_max:
            raise InputError(f"stereo.min_depth_m: {z_min:g} m is not nearer than "
                             f"stereo.max_depth_m ({z_max:g} m) on this rig "
                             f"(fx {cam.fx:g} px, baseline {cam.baseline_m:g} m)")
        self.disparity_offset_px = float(s.disparity_offset_px)
        self.disparity_offset_info = 1.0 / s.disparity_offset_sigma_px**2
        self.disparity_offset_trace: list[tuple[int, float, float]] = []  # (keyframe, px, sigma px)

    # -- helpers -----------------------------------------------------------------------------
    def _rng(self, index: int) -> np.random.Generator:
        """The random stream of frame ``index``: a function of (``seed``, index) only, so that a run
        is reproducible byte for byte, and independent of what other estimators in the process do."""
        return np.random.default_rng([int(self.cfg.seed), int(index)])

    def _lost(self, index: int, t_s: float, T_pred: np.ndarray, reason: str, timer: StageTimer,
              tracked=0, inl=0):
        T = T_pred if self.cfg.backend.lost_pose == "constant_velocity" else self.T_w_last
        timer.lap("total")
        log.info("frame %d lost: %s", index, reason)
        self._record(T, FrameStats(index, t_s, tracked, 0, inl, True, False, reason, timer.ms))

    def _make_keyframe(self, index: int, T_w_c: np.ndarray, tracks: Tracks, new: Tracks, timer: StageTimer):
        """Add landmarks for the new stereo points, push the keyframe, bundle-adjust the window."""
        b = self.cfg.backend
        if len(new):
            from vo.frontend.stereo import triangulate

            pts_w = transform_points(T_w_c, triangulate(self.cam, new.uv, self._corrected(new.u_right)))
            new = self._trusted(replace(new, ids=self.landmarks.add(pts_w)))
        allt = tracks.concat(new)
        self.window.add(Keyframe(index, T_w_c.copy(), allt.ids.copy(), allt.uv.astype(float), allt.u_right,
                                 None if allt.weight is None else allt.weight.copy()))
        self.kf_index = index
        if b.ba_enabled:
            s = self.cfg.stereo
            ws = self.window.optimise(
                self.landmarks, self.cam, huber_px=b.ba_huber_px, max_iters=b.ba_max_iters,
                min_observations=b.cull_min_observations, max_depth_m=max_depth_for(self.cam, s),
                fixed_keyframes=b.window_fixed_keyframes,
                disparity_offset_px=self.disparity_offset_px,
                disparity_offset_sigma_px=(
                    self.disparity_offset_info**-0.5
                    if s.estimate_disparity_offset
                    and len(self.window.keyframes) >= s.disparity_offset_min_keyframes
                    else None
                ),
                disparity_offset_max_disparity_px=(
                    self.cam.fx * self.cam.baseline_m / s.disparity_offset_min_depth_m
                    if s.disparity_offset_min_depth_m > 0 else None
                ),
                disparity_offset_gauge_keyframes=s.disparity_offset_gauge_keyframes or None,
            )
            if ws is not None:
                self._update_disparity_offset(index, ws)
            T_w_c = nearest_rigid(self.window.latest.T_w_c)
            allt = allt.subset(np.isin(allt.ids, self.window.latest.ids))
            self._refine_pending(self.window.keyframes[0].frame_index)
        timer.lap("ba")
        self.kf_tracks = len(allt)
        return T_w_c, allt, len(new)

    def _refine_pending(self, up_to_kf: int | None = None) -> None:
        """Refine the poses of the non-keyframes whose reference keyframe is ``up_to_kf`` or older
        (all with None) against the landmarks as the bundle adjustment has left them, then forget them.

        A frame is localised against the map of its time (the reference keyframe's new landmarks
        straight from one stereo triangulation) and stored relative to that keyframe. The BA then
        moves keyframes and landmarks for as long as they stay in the window, and the frames between
        two keyframes would keep their stale relative pose: measured on rendered half-resolution
        data, every step into a keyframe carried a 5-9 cm or 0.1-0.15 deg jump. Once the reference
        keyframe is the oldest (fixed) one of the window, its pose and most of its landmarks are
        final: the frame is refined then (motion-only, about 1 ms; ``finish`` does the rest).
        """
        from vo.backend.ba import refine_pose

        b = self.cfg.backend
        alive = self.landmarks.alive
        for ref in [r for r in self.pending if up_to_kf is None or r <= up_to_kf]:
            T_kf = self.window.final_poses[ref]
            for index, tr in self.pending.pop(ref):
                sel = alive[tr.ids]
                if sel.sum() < b.min_inliers:
                    continue
                T_new, inl = refine_pose(
                    nearest_rigid(T_kf @ self.T_ref_f[index]), self.landmarks.points_w[tr.ids[sel]],
                    tr.uv[sel].astype(float), self._corrected(tr.u_right[sel]), self.cam,
                    huber_px=b.refine_huber_px, max_iters=b.refine_max_iters,
                    weight=None if tr.weight is None else tr.weight[sel],
                )
                if inl.sum() >= b.min_inliers and np.all(np.isfinite(T_new)):
                    self.T_ref_f[index] = inv_T(T_kf) @ nearest_rigid(T_new)

    def finish(self) -> None:
        """End of the sequence: the last refinement of the frames still waiting for it."""
        self._refine_pending()

    def _stereo(self, view, tracks: Tracks, guess_px: np.ndarray | None) -> Tracks:
        """The front end's measured right-image u of ``tracks`` (``guess_px``: expected disparities
        of the true depths, moved by the offset to the measured ones)."""
        if guess_px is not None:
            guess_px = guess_px - self.disparity_offset_px
        return self.frontend.stereo(view, tracks, guess_px)

    def _corrected(self, u_right: np.ndarray) -> np.ndarray:
        """Measured right-image u corrected by the rig's current disparity offset (NaN stays NaN)."""
        return u_right - self.disparity_offset_px if self.disparity_offset_px else u_right

    def _update_disparity_offset(self, index: int, ws) -> None:
        """Take the window's estimate of the rig's disparity offset (``ws``: its ``WindowStats``).

        The offset is one more unknown of the window BA (``vo.backend.ba``), under a Gaussian prior
        that carries what earlier windows knew: its mean is the running estimate, its information
        ``disparity_offset_info`` starts at ``1 / stereo.disparity_offset_sigma_px^2`` (the rig
        prior). The window's estimate (with ``stereo.disparity_offset_gauge_keyframes``, a
        Gauss-Newton step at its solution with only the oldest keyframe held: the window's data
        alone, not the earlier estimates frozen in its fixed keyframes) is folded in by
        :func:`fuse_disparity_offset`. The running estimate is used from then on wherever a
        right-image u is (PnP and its refinement, triangulation of new landmarks, the next window).
        """
        s = self.cfg.stereo
        if not s.estimate_disparity_offset or ws.disparity_offset_sigma_px is None:
            return
        self.disparity_offset_px, self.disparity_offset_info = fuse_disparity_offset(
            self.disparity_offset_px, self.disparity_offset_info, ws.disparity_offset_px,
            ws.disparity_offset_sigma_px, ws.keyframes, s.disparity_offset_fusion,
            s.disparity_offset_min_sigma_px**-2,
        )
        sigma = self.disparity_offset_info**-0.5
        self.disparity_offset_trace.append((index, self.disparity_offset_px, sigma))
        log.debug("disparity offset %.3f px (sigma %.3f px) at keyframe %d",
                  self.disparity_offset_px, sigma, index)

    def _detect_stereo(self, view, tracks: Tracks, guess_px: np.ndarray | None, timer: StageTimer):
        """New corners (away from ``tracks``) and one stereo matching for tracks and corners together.

        Returns (tracks with right-image u, new stereo points with a valid match). The right image,
        if not decoded yet, is decoded on the prefetch thread (``submit``) during the detection."""
        decoding = None
        if self.submit is not None and not getattr(view.frame, "right_decoded", True):
            decoding = self.submit(lambda: view.frame.right)
        new = self.frontend.detect(view, tracks)
        timer.lap("detect")
        if decoding is not None:
            decoding.result()  # its InputError, if the image fails to decode
        self._right_image(view, timer)
        both = tracks.concat(new)
        guess = np.full(len(both), np.nan)
        if guess_px is not None:
            guess[: len(tracks)] = guess_px
        both = self._stereo(view, both, guess)
        timer.lap("stereo")
        old = both.subset(slice(0, len(tracks)))
        new = both.subset(slice(len(tracks), len(both)))
        return self._trusted(old), new.subset(np.isfinite(new.u_right))

    @staticmethod
    def _right_image(view, timer: StageTimer) -> None:
        """Decode the frame's right image, if it is not yet (``StereoFrame.right``), and charge the
        time since the last stage (the wait for it or its decoding) to "load"."""
        if not getattr(view.frame, "right_decoded", True):
            view.frame.right  # noqa: B018 (decodes it)
        timer.lap("load")

    def _trusted(self, tracks: Tracks) -> Tracks:
        """Tracks whose right-image u is dropped (NaN: mono observation) beyond
        ``stereo.max_stereo_depth_m`` (``descriptor.max_stereo_depth_m`` too in descriptor mode),
        their disparity corrected by the current offset."""
        s = self.cfg.stereo
        z_max = max_stereo_depth_for(self.cam, s)
        if self.mode == "descriptor":
            z_max = min(z_max, self.cfg.descriptor.max_stereo_depth_m)
        if z_max >= max_depth_for(self.cam, s):
            return tracks
        d_min = self.cam.fx * self.cam.baseline_m / z_max
        with np.errstate(invalid="ignore"):
            far = ~(tracks.uv[:, 0] - self._corrected(tracks.u_right) >= d_min)
        if not far.any():
            return tracks
        return replace(tracks, u_right=np.where(far, np.nan, tracks.u_right))

    def _disparity_guess(self, T_w_c: np.ndarray, tracks: Tracks) -> np.ndarray:
        p_c = transform_points(inv_T(T_w_c), self.landmarks.points_w[tracks.ids])
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p_c[:, 2] > 0, self.cam.fx * self.cam.baseline_m / p_c[:, 2], np.nan)

    def _retrack(self, index: int, view, cur: Tracks, T_pred: np.ndarray, uv_guess: np.ndarray) -> Tracks:
        """``cur``, or the tracks found again from a second guess when the prediction lost most of
        those it placed in view (fewer than ``backend.track_retry_fraction`` kept: ``_n_in_view``).

        The constant-velocity prediction fails when the camera swings between two frames (a hand
        turning at a low frame rate, a dropped frame): the tracks' guesses land tens or hundreds of
        pixels off, beyond LK's pyramid, and the frame is lost. The second
        guess is the previous positions moved by the global shift of the image
        (``vo.frontend.track.global_shift``). When that shift is within LK's reach
        (``vo.frontend.track.pyramid_reach_px``) of the prediction's own (the median move of its
        guesses ``uv_guess`` in view), the prediction had the image's motion and lost its tracks to
        something else (at a low rate on a street: looming, occlusion), and nothing is tracked again.
        The second set replaces ``cur`` when it has more tracks
        and a PnP consensus (RANSAC, then refine and re-classify, against the prediction as prior)
        more than ``RETRACK_MIN_GAIN`` times ``cur``'s. Front ends with ``retracks`` only (the flow
        front end)."""
        from vo.frontend.track import global_shift, pyramid_reach_px

        b = self.cfg.backend
        shift = global_shift(self.prev_view.frame.left, view.frame.left)
        if shift is None:
            return cur
        seen = _in_view(uv_guess, view)
        if seen.any():
            predicted = np.median(uv_guess[seen] - self.tracks.uv[seen], axis=0)
            if float(np.hypot(*(shift - predicted))) < pyramid_reach_px(self.cfg.frontend):
                return cur
        alt = self.frontend.track(self.prev_view, view, self.tracks, self.tracks.uv + shift, None)
        more = len(alt) > len(cur) and len(alt) >= b.min_inliers
        consensus = self._consensus
        if more and consensus(index, alt, T_pred) > RETRACK_MIN_GAIN * consensus(index, cur, T_pred):
            log.info("frame %d: the prediction kept %d of %d tracks; tracked again from the image's shift "
                     "(%.0f, %.0f) px: %d", index, len(cur), len(self.tracks), shift[0], shift[1], len(alt))
            return alt
        return cur

    def _consensus(self, index: int, tracks: Tracks, T_pred: np.ndarray) -> int:
        """PnP inliers of ``tracks`` (0 when PnP fails), as the frame's pose estimate finds them."""
        if len(tracks) < self.cfg.backend.min_inliers:
            return 0
        est = estimate_pose(
            self.landmarks.points_w[tracks.ids], tracks.uv, self._corrected(tracks.u_right), self.cam,
            self.cfg.backend, T_pred, rng=self._rng(index), weight=tracks.weight,
        )
        return est.n_inliers if est.ok else 0

    def _accept(self, index: int, view, T_w_c: np.ndarray, tracks: Tracks, t_s: float) -> None:
        self._step_to(index, T_w_c, t_s)
        self.prev_view = view
        self.tracks = tracks

    # -- the step -----------------------------------------------------------------------------
    def process(
        self,
        index: int,
        frame,
        load_error: str | None = None,
        load_ms: float = 0.0,
        t_s: float = float("nan"),
        wait_ms: float | None = None,
    ) -> FrameStats:
        """Process frame ``index`` (a ``StereoFrame``, or None with ``load_error`` when unreadable).

        ``load_ms``: time spent reading the pair; ``wait_ms``: the part of it on this thread's
        critical path (defaults to ``load_ms``), which "total" includes. A frame without a pair is
        lost and its statistics say unreadable; so is one whose right image fails to decode when it
        is first needed (``StereoFrame.right``: before anything of the estimator's state changes),
        as if ``load`` had failed on it.
        """
        try:
            self._process(index, frame, load_error, load_ms, t_s, wait_ms)
        except InputError as e:
            if frame is None or getattr(frame, "right_decoded", True):
                raise
            log.warning("frame %d: %s (flagged lost)", index, e)
            frame = None
            self._process(index, None, str(e), load_ms, t_s, wait_ms)
        if frame is None:
            self.stats[-1] = replace(self.stats[-1], unreadable=True)
        return self.stats[-1]

    def _process(self, index: int, frame, load_error: str | None, load_ms: float, t_s: float,
                 wait_ms: float | None) -> FrameStats:
        timer = StageTimer(wait_ms=load_ms if wait_ms is None else wait_ms)
        timer.ms["load"] = load_ms
        b = self.cfg.backend
        t_s = float(frame.t_s) if frame is not None else float(t_s)
        T_pred = self._predict(index, t_s)
        if frame is None:
            self._lost(index, t_s, T_pred, load_error or "unreadable image", timer)
            return self.stats[-1]
        view = self.frontend.prepare(frame)
        timer.lap("prepare")

        n_tracked = 0
        est = None
        is_kf = False
        new = Tracks.empty(self.frontend.with_desc)
        if self.tracks is not None and len(self.tracks) >= b.min_inliers:
            pts_w = self.landmarks.points_w[self.tracks.ids]
            uv_guess, _ = project(self.cam, transform_points(inv_T(T_pred), pts_w))
            warps = self.frontend.warps(self.tracks.uv, pts_w, self.T_w_last, T_pred)
            cur = self.frontend.track(self.prev_view, view, self.tracks, uv_guess, warps)
            if self.frontend.retracks and len(cur) < b.track_retry_fraction * _n_in_view(uv_guess, view):
                cur = self._retrack(index, view, cur, T_pred, uv_guess)
            n_tracked = len(cur)
            timer.lap("track")
            if n_tracked >= b.min_inliers:
                is_kf = (
                    n_tracked < b.keyframe_min_tracked_fraction * self.kf_tracks
                    or n_tracked < b.keyframe_min_tracks
                    or index - self.kf_index >= b.keyframe_max_interval_frames
                )
                if is_kf:
                    cur, new = self._detect_stereo(view, cur, self._disparity_guess(T_pred, cur), timer)
                elif self.stereo_every_frame:
                    self._right_image(view, timer)
                    cur = self._trusted(self._stereo(view, cur, self._disparity_guess(T_pred, cur)))
                    timer.lap("stereo")
                est = estimate_pose(
                    self.landmarks.points_w[cur.ids], cur.uv, self._corrected(cur.u_right), self.cam, b,
                    T_pred, rng=self._rng(index), weight=cur.weight,
                )
                timer.lap("pnp")

        if est is not None and est.ok:
            cur = cur.subset(est.inlier)
            T_w_c = nearest_rigid(est.T_w_c)
            n_new = 0
            if is_kf:
                T_w_c, cur, n_new = self._make_keyframe(index, T_w_c, cur, new, timer)
            self._accept(index, view, T_w_c, cur, t_s)
            timer.lap("total")
            stats = FrameStats(index, t_s, n_tracked, n_new, est.n_inliers, False, is_kf, None, timer.ms)
            self._record(T_w_c, stats)
            if not is_kf and self.kf_index >= 0:
                self.pending.setdefault(self.kf_index, []).append((index, cur))
            return stats

        # No pose from tracking: (re)initialise from this stereo pair.
        first = self.last_good < 0 and not self.stats
        reason = "first frame" if first else ("too few tracks" if est is None else "too few PnP inliers")
        T_init = T_pred if b.lost_pose == "constant_velocity" or first else self.T_w_last
        _, new = self._detect_stereo(view, Tracks.empty(self.frontend.with_desc), None, timer)
        if len(new) < b.keyframe_min_tracks:
            self._lost(index, t_s, T_pred, f"{reason}; only {len(new)} stereo points to re-initialise", timer,
                       n_tracked, 0 if est is None else est.n_inliers)
            return self.stats[-1]
        # Re-initialise: forget the window and the map, anchor a new keyframe at the prediction.
        self._refine_pending()
        self.landmarks.clear()
        self.window.clear()
        from vo.frontend.stereo import triangulate

        pts_w = transform_points(T_init, triangulate(self.cam, new.uv, self._corrected(new.u_right)))
        new = self._trusted(replace(new, ids=self.landmarks.add(pts_w)))
        self.window.add(Keyframe(index, T_init.copy(), new.ids.copy(), new.uv.astype(float), new.u_right))
        self.kf_index = index
        self.kf_tracks = len(new)
        self.V = self.V if not first else np.eye(4)
        self._accept(index, view, T_init, new, t_s)
        timer.lap("total")
        lost = not first
        if lost:
            log.info("frame %d: %s; tracking re-initialised", index, reason)
        why = None if first else reason
        stats = FrameStats(index, t_s, n_tracked, len(new), 0, lost, True, why, timer.ms)
        self._record(T_init, stats)
        return stats


_BLAS_PREFIXES = ("scipy_openblas_", "openblas_")
_BLAS_SUFFIXES = ("64_", "")


def _openblas_handles() -> list:
    """(set, get) thread-count functions of every OpenBLAS loaded in this process (numpy's and
    scipy's each bundle one). Linux only (reads /proc/self/maps); elsewhere an empty list."""
    import ctypes
    import re

    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return []
    handles = []
    for path in sorted(set(re.findall(r"(/\S+\.so[.\d]*)", maps))):
        if "openblas" not in Path(path).name.lower():
            continue
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in _BLAS_PREFIXES:
            for suffix in _BLAS_SUFFIXES:
                set_fn = getattr(lib, f"{prefix}set_num_threads{suffix}", None)
                get_fn = getattr(lib, f"{prefix}get_num_threads{suffix}", None)
                if set_fn is not None and get_fn is not None:
                    handles.append((set_fn, get_fn))
                    break
            else:
                continue
            break
    return handles


def _load_blas_users() -> None:
    """Import the libraries a run loads lazily that bundle an OpenBLAS (scipy's, OpenCV's), so that
    ``blas_threads`` finds their thread counts before the run instead of their loading in its
    middle. Otherwise the first run in a process used scipy's OpenBLAS (loaded by the first
    ``scipy.spatial.transform`` call) with its default threads and every later run with one: on the
    KITTI snippet the two differed by 4e-14 in the poses from frame 4 on, which the chaotic
    decisions of a long sequence can amplify, so the result of a job depended on whether it was
    the first one of its process (``vo ablate``'s workers run many)."""
    import cv2  # noqa: F401
    import scipy.linalg  # noqa: F401


class blas_threads:
    """Context manager: run with OpenBLAS limited to ``n`` threads, then restore.

    The per-frame linear algebra is small (6x6 to 42x42 systems, einsums over a few thousand rows);
    OpenBLAS's threads only add synchronisation, and on a busy 2-core machine they made the window BA
    15x slower (64 ms instead of 4 ms per keyframe, measured with benchmarks/bench_vo.py).
    """

    def __init__(self, n: int | None = 1):
        self.n = n
        self.saved: list = []

    def __enter__(self):
        if self.n is not None:
            _load_blas_users()
            for set_fn, get_fn in _openblas_handles():
                self.saved.append((set_fn, int(get_fn())))
                set_fn(int(self.n))
        return self

    def __exit__(self, *exc):
        for set_fn, old in self.saved:
            set_fn(old)
        self.saved.clear()
        return False


def _load(dataset, index: int, right: bool = False):
    """(frame, None, ms) or (None, message, ms) when the pair cannot be read; with ``right``, its
    right image decoded too (``StereoFrame.right``)."""
    t0 = time.perf_counter()
    try:
        frame, err = dataset.load(index), None
        if right and not getattr(frame, "right_decoded", True):
            frame.right  # noqa: B018 (decodes it)
    except InputError as e:
        frame, err = None, str(e)
    return frame, err, (time.perf_counter() - t0) * 1e3


def run_sequence(
    dataset,
    config: VOConfig,
    mode: str = "stereo",
    *,
    quiet: bool = True,
    prefetch: bool = True,
    max_blas_threads: int | None = 1,
) -> VOResult:
    """Run VO over every frame of ``dataset`` (a ``vo.dataset.StereoSequence``).

    With ``prefetch`` the next stereo pair is read and decoded in a background thread while the
    current one is processed (OpenCV releases the GIL while decoding PNGs); the "load" stage then
    records the decoding time of that thread, and "total" only the time the estimator waited for it.
    ``max_blas_threads``: OpenBLAS threads during the run (``blas_threads``; None leaves them alone).
    """
    with blas_threads(max_blas_threads):
        return _run_sequence(dataset, config, mode, quiet=quiet, prefetch=prefetch)


def warn_late_start(frames) -> None:
    """A warning when the run's first frames are lost (``frames``: its ``FrameStats``): nothing ties
    the frame where tracking started (its first keyframe) to frame 0's camera, so the trajectory is
    anchored at that frame, not at frame 0 as the output's first pose says."""
    k = next((f.index for f in frames if f.keyframe or not f.lost), None)  # a re-initialisation is lost
    if not k:
        return
    which = "frame 0" if k == 1 else f"frames 0-{k - 1}"
    log.warning("%s lost before tracking started at frame %d: the trajectory is anchored at frame %d "
                "(%s at its pose), not at frame 0", which, k, k, which)


def _run_sequence(dataset, config: VOConfig, mode: str, *, quiet: bool, prefetch: bool) -> VOResult:
    from concurrent.futures import ThreadPoolExecutor

    from vo.cliutil import progress

    est = Estimator(config, dataset.camera, mode)
    size = getattr(dataset, "image_size", None)
    effective = effective_settings(mode, config, size) if size is not None else {}
    n = len(dataset)
    pool = ThreadPoolExecutor(max_workers=1) if prefetch and n > 1 else None
    every = est.every_right_image
    est.submit = pool.submit if pool else None
    try:
        pending = pool.submit(_load, dataset, 0, every) if pool else None
        for i in progress(range(n), total=n, desc=f"vo {mode}", quiet=quiet):
            t0 = time.perf_counter()
            if pool:
                frame, err, load_ms = pending.result()
                if i + 1 < n:
                    pending = pool.submit(_load, dataset, i + 1, every)
                wait_ms = (time.perf_counter() - t0) * 1e3
            else:
                frame, err, load_ms = _load(dataset, i, every)
                wait_ms = load_ms
            if err is not None:
                log.warning("frame %d: %s (flagged lost)", i, err)
            est.process(i, frame, err, load_ms, float(dataset.times_s[i]), wait_ms=wait_ms)
    finally:
        est.submit = None
        if pool:
            pool.shutdown(wait=True)
    est.finish()
    warn_late_start(est.stats)
    rig = est.frontend.effective() if mode != "mono_lidar" else {}
    if rig:
        effective = {**effective, "frontend": {**effective.get("frontend", {}), **rig}}
    if mode != "mono_lidar":
        s = config.stereo
        stereo = {}
        for key, resolve in (("min_depth_m", min_depth_for), ("max_depth_m", max_depth_for),
                             ("max_stereo_depth_m", max_stereo_depth_for)):
            stereo.update({key: round(resolve(est.cam, s), 6), f"{key}_auto": getattr(s, key) is None})
        if s.estimate_disparity_offset:
            stereo.update(
                disparity_offset_px=round(est.disparity_offset_px, 5),
                disparity_offset_sigma_px=round(est.disparity_offset_info**-0.5, 5),
                disparity_offset_estimates=len(est.disparity_offset_trace),
            )
        effective = {**effective, "stereo": stereo}
    stats = tuple(est.stats)
    times = np.asarray(dataset.times_s, dtype=float)
    return VOResult(est.trajectory(), times, stats, mode, config, effective)


def write_outputs(result: VOResult, out_dir: str | Path, sequence: str) -> dict[str, Path]:
    """Write OUT/SS.txt (KITTI), OUT/SS_tum.txt (TUM) and OUT/SS_stats.json, each atomically."""
    import json

    from vo.eval.io import write_kitti_poses, write_text_atomic, write_tum_poses

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{out}: cannot create output folder: {e.strerror}") from None
    paths = {
        "kitti": out / f"{sequence}.txt",
        "tum": out / f"{sequence}_tum.txt",
        "stats": out / f"{sequence}_stats.json",
    }
    write_kitti_poses(paths["kitti"], result.T_c0_ci)
    write_tum_poses(paths["tum"], result.times_s, result.T_c0_ci)
    write_text_atomic(paths["stats"], json.dumps(result.stats_dict(), indent=1) + "\n")
    return paths
