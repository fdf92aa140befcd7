"""Landmarks, keyframes and the sliding window of keyframes optimised by local bundle adjustment.

A landmark is created when a new track is matched in the right image of a keyframe; its id is the
track's id for the whole life of the track. Each keyframe stores the observations of the landmarks
it sees (left pixel, right-image u or NaN). The window keeps the last ``window_keyframes`` keyframes;
its oldest keyframe(s) are held fixed (gauge), the others and every landmark they see are refined. After
each optimisation the observations that fail the optimiser's chi-square test are removed, and
landmarks are culled when they end up with fewer than ``cull_min_observations`` observations in the
window, lie behind a camera that sees them, or beyond ``max_depth_m``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from dataclasses import dataclass

import numpy as np

from vo.backend.camera import StereoCamera
from vo.geometry import inv_T

log = logging.getLogger(__name__)


class LandmarkMap:
    """Landmark positions in the world frame, indexed by integer id (ids are never reused)."""

    def __init__(self, capacity: int = 4096):
        self.points_w = np.full((capacity, 3), np.nan)
        self.alive = np.zeros(capacity, dtype=bool)
        self.next_id = 0

    def add(self, points_w: np.ndarray) -> np.ndarray:
        """Store new landmarks (n, 3); returns their ids (n,)."""
        points_w = np.asarray(points_w, dtype=float).reshape(-1, 3)
        n = points_w.shape[0]
        need = self.next_id + n
        if need > self.points_w.shape[0]:
            cap = max(need, 2 * self.points_w.shape[0])
            self.points_w = np.vstack([self.points_w, np.full((cap - self.points_w.shape[0], 3), np.nan)])
            self.alive = np.concatenate([self.alive, np.zeros(cap - self.alive.shape[0], bool)])
        ids = np.arange(self.next_id, need, dtype=np.int64)
        self.points_w[ids] = points_w
        self.alive[ids] = True
        self.next_id = need
        return ids

    def kill(self, ids: np.ndarray) -> None:
        self.alive[np.asarray(ids, dtype=np.int64)] = False

    def clear(self) -> None:
        self.alive[:] = False


@dataclass(frozen=True)
class Keyframe:
    """A keyframe: its frame index, pose and the landmarks it observes.

    ids : (n,) int landmark ids. uv : (n, 2) left pixels. u_right : (n,) right-image u, NaN if mono.
    weight : (n,) weight of each observation in the bundle adjustment, or None (all 1).
    """

    frame_index: int
    T_w_c: np.ndarray
    ids: np.ndarray
    uv: np.ndarray
    u_right: np.ndarray
    weight: np.ndarray | None = None

    def weights(self) -> np.ndarray:
        return np.ones(len(self.ids)) if self.weight is None else np.asarray(self.weight, float)


@dataclass(frozen=True)
class WindowStats:
    keyframes: int
    landmarks: int
    observations: int
    outliers: int
    culled: int
    cost_initial: float
    cost_final: float
    disparity_offset_px: float = 0.0
    disparity_offset_sigma_px: float | None = None


class SlidingWindow:
    """The last ``size`` keyframes; ``final_poses`` keeps every keyframe's latest pose."""

    def __init__(self, size: int):
        self.size = size
        self.keyframes: deque[Keyframe] = deque()
        self.final_poses: dict[int, np.ndarray] = {}

    def add(self, kf: Keyframe) -> None:
        self.keyframes.append(kf)
        self.final_poses[kf.frame_index] = kf.T_w_c.copy()
        while len(self.keyframes) > self.size:
            self.keyframes.popleft()

    def clear(self) -> None:
        """Forget the window (after a tracking loss); finished keyframe poses are kept."""
        self.keyframes.clear()

    @property
    def latest(self) -> Keyframe | None:
        return self.keyframes[-1] if self.keyframes else None

    def observed_ids(self) -> np.ndarray:
        if not self.keyframes:
            return np.empty(0, np.int64)
        return np.unique(np.concatenate([kf.ids for kf in self.keyframes]))

    def optimise(
        self,
        landmarks: LandmarkMap,
        cam: StereoCamera,
        *,
        huber_px: float,
        max_iters: int,
        min_observations: int,
        max_depth_m: float,
        fixed_keyframes: int = 1,
        disparity_offset_px: float = 0.0,
        disparity_offset_sigma_px: float | None = None,
        disparity_offset_max_disparity_px: float | None = None,
        disparity_offset_gauge_keyframes: int | None = None,
    ) -> WindowStats | None:
        """Bundle-adjust the window in place; returns statistics, or None with fewer than 2 keyframes.

        The ``fixed_keyframes`` oldest keyframes are held fixed (gauge; at least one, and the newest
        is always free). The keyframes hold the measured right-image u; ``disparity_offset_px`` is the
        rig's disparity offset subtracted from them, and with ``disparity_offset_sigma_px`` it is
        estimated with the window under that prior (``vo.backend.ba.bundle_adjust``, with
        ``disparity_offset_gauge_keyframes`` of its keyframes held for the estimate): the estimate
        and its sigma are in the statistics (the input offset and None when it was not estimated)."""
        from vo.backend.ba import bundle_adjust

        kfs = list(self.keyframes)
        if len(kfs) < 2:
            return None
        newest = len(kfs) - 1
        # Observations of live landmarks, window-wide.
        sel = [landmarks.alive[kf.ids] for kf in kfs]
        all_ids = np.concatenate([kf.ids[s] for kf, s in zip(kfs, sel, strict=True)])
        if all_ids.size == 0:
            return None
        uniq, obs_pt = np.unique(all_ids, return_inverse=True)
        obs_kf = np.concatenate([np.full(int(s.sum()), k, np.int64) for k, s in enumerate(sel)])
        obs_uv = np.concatenate([kf.uv[s] for kf, s in zip(kfs, sel, strict=True)])
        obs_ur = np.concatenate([kf.u_right[s] for kf, s in zip(kfs, sel, strict=True)])
        weighted = any(kf.weight is not None for kf in kfs)
        obs_w = (np.concatenate([kf.weights()[s] for kf, s in zip(kfs, sel, strict=True)])
                 if weighted else None)
        # A landmark seen by one keyframe only does not tie poses together (its position just fits
        # its own measurements): it stays out of the optimisation, which keeps the problem small.
        n_kf = np.bincount(obs_pt, minlength=uniq.size)
        in_ba = n_kf[obs_pt] >= 2
        pt_ba = np.unique(obs_pt[in_ba])
        remap = np.full(uniq.size, -1, np.int64)
        remap[pt_ba] = np.arange(pt_ba.size)
        T = np.stack([kf.T_w_c for kf in kfs])
        fixed = np.zeros(len(kfs), bool)
        fixed[: max(1, min(fixed_keyframes, len(kfs) - 1))] = True
        inlier = np.ones(obs_kf.size, bool)
        offset, offset_sigma = float(disparity_offset_px), None
        T_new = T.copy()
        cost0 = cost1 = 0.0
        if pt_ba.size:
            res = bundle_adjust(
                T,
                fixed,
                landmarks.points_w[uniq[pt_ba]],
                obs_kf[in_ba],
                remap[obs_pt[in_ba]],
                obs_uv[in_ba],
                obs_ur[in_ba],
                cam,
                huber_px=huber_px,
                max_iters=max_iters,
                disparity_offset_px=disparity_offset_px,
                disparity_offset_sigma_px=disparity_offset_sigma_px,
                disparity_offset_max_disparity_px=disparity_offset_max_disparity_px,
                disparity_offset_gauge_keyframes=disparity_offset_gauge_keyframes,
                obs_weight=None if obs_w is None else obs_w[in_ba],
            )
            offset, offset_sigma = res.disparity_offset_px, res.disparity_offset_sigma_px
            landmarks.points_w[uniq[pt_ba]] = res.points_w
            T_new = res.T_w_c
            inlier[in_ba] = res.inlier
            cost0, cost1 = float(res.cost_initial), float(res.cost_final)
        # A landmark seen by one keyframe only was triangulated in that keyframe's frame: it moves
        # rigidly with the keyframe's correction. Left in place, the new landmarks of the newest
        # keyframe stay anchored to its pre-BA (PnP) pose, and the next frame, localised against them,
        # inherits the whole BA correction of the keyframe as a spurious motion (measured on the KITTI
        # snippet: forward errors alternating +0.07 / -0.08 m between frames and keyframes).
        single = np.flatnonzero(~in_ba)
        if single.size:
            k_s = obs_kf[single]
            delta = T_new[k_s] @ inv_T(T[k_s])
            ids_s = uniq[obs_pt[single]]
            p = landmarks.points_w[ids_s]
            landmarks.points_w[ids_s] = np.einsum("nij,nj->ni", delta[:, :3, :3], p) + delta[:, :3, 3]
        # Culling: behind or too far in a camera that sees it, no inlier observation left, or seen by
        # fewer than ``min_observations`` keyframes once its track has ended (not in the newest one).
        T_c_w = inv_T(T_new)
        p_w = landmarks.points_w[all_ids]
        p_c = np.einsum("oij,oj->oi", T_c_w[obs_kf, :3, :3], p_w) + T_c_w[obs_kf, :3, 3]
        bad_geom = (p_c[:, 2] <= 0) | (p_c[:, 2] > max_depth_m)
        inlier &= ~bad_geom
        n_inl = np.bincount(obs_pt, weights=inlier, minlength=uniq.size)
        in_newest = np.zeros(uniq.size, bool)
        in_newest[obs_pt[inlier & (obs_kf == newest)]] = True
        bad_lm = (
            (n_inl < 1)
            | (np.bincount(obs_pt, weights=bad_geom, minlength=uniq.size) > 0)
            | ((n_inl < min_observations) & ~in_newest)
        )
        landmarks.kill(uniq[bad_lm])
        keep_obs = inlier & ~bad_lm[obs_pt]
        new_kfs = []
        start = 0
        for k, (kf, s) in enumerate(zip(kfs, sel, strict=True)):
            n_k = int(s.sum())
            keep = keep_obs[start : start + n_k]
            start += n_k
            idx = np.flatnonzero(s)[keep]
            new = dataclasses.replace(
                kf, T_w_c=T_new[k].copy(), ids=kf.ids[idx], uv=kf.uv[idx], u_right=kf.u_right[idx],
                weight=None if kf.weight is None else kf.weight[idx],
            )
            new_kfs.append(new)
            self.final_poses[kf.frame_index] = new.T_w_c.copy()
        self.keyframes = deque(new_kfs)
        return WindowStats(
            keyframes=len(kfs),
            landmarks=int(pt_ba.size),
            observations=int(in_ba.sum()),
            outliers=int((~keep_obs).sum()),
            culled=int(bad_lm.sum()),
            cost_initial=cost0,
            cost_final=cost1,
            disparity_offset_px=float(offset),
            disparity_offset_sigma_px=offset_sigma,
        )
