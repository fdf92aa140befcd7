"""The Robust Aged Feature Set (RAFset) of ``--mode mono_lidar``: features that carry an age.

Each feature has a persistent id, a position (the current one while it is tracked, the last one
while it is lost), its last frame-to-frame flow (the prediction of where a lost feature is), its
position at the estimator's reference frame, an age, the number of frames it has failed
(``num_failed``) and, for a lost feature, the frames since it was lost. The functions here are pure:
each takes a ``FeatureSet`` and returns a new one.

The rules (``RafsetParams``; every one can be switched off for ablation):

* Aging: a feature tracked into the new frame ages by 1 (``track_update``). Without aging every
  feature keeps age 1, so that nothing orders them.
* De-aging: a feature that fails to track (LK or the forward-backward check) is lost:
  ``num_failed += 1`` and ``age = saved_age / num_failed``, where ``saved_age`` is its age when it
  was last seen (the division is not compounded over the frames it stays lost; ``num_failed`` counts
  every frame failed in the feature's life, so a feature that keeps failing loses more age each time).
  A lost feature is dropped after ``reappear_max_frames`` frames.
* Overlap check (``refill``): a new detection within ``overlap_radius_px`` of an existing (tracked)
  feature is the same corner found again: that feature ages by ``overlap_age_bonus`` instead of a
  duplicate being added. Without the check the detection becomes a new feature (a duplicate).
* Reappearance (``refill``): a detection that overlaps no tracked feature but lies within
  ``reappear_radius_px`` of where a lost feature is predicted (last position + flow per frame lost,
  or the estimator's projection of its landmark) is that feature found again: it comes back with its
  id, its landmark and its age (``saved_age``).
* Refill: the remaining detections become new features (age 1) in grid cells that hold fewer than
  ``corners_per_cell`` tracked features (the detector is the stereo front end's
  ``vo.frontend.detect.detect_grid``).
* Thinning (``thin``): when two tracked features come within ``overlap_radius_px`` of each other
  the younger one is dropped, and the set is capped at ``max_features`` tracked features, the oldest
  kept first (ties: the earlier born).

Also here, on flows: ``flow_inliers`` (the outlier filter ``e <= mean(e) + k std(e)``, population
std) and ``mean_flow_mrad`` (the stop detector's resolution-independent measure).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class RafsetParams:
    """The aged feature set's rules (from ``vo.config.MonoLidarConfig``)."""

    aging: bool = True
    overlap_check: bool = True
    overlap_radius_px: float = 3.0
    overlap_age_bonus: float = 1.0
    reappearance: bool = True
    reappear_radius_px: float = 3.0
    reappear_max_frames: int = 5
    max_features: int = 2000


@dataclass(frozen=True)
class FeatureSet:
    """Aged features, one row each (see the module docstring).

    ids : (n,) int64 feature id (never reused). uv : (n, 2) float32 pixel. flow : (n, 2) float32 last
    frame-to-frame displacement. ref_uv : (n, 2) float32 position at the reference frame (NaN when
    not seen there). age, saved_age : (n,) float64. num_failed, lost_frames, born : (n,) int64.
    landmark : (n,) int64 landmark id of the estimator's map, -1 for none.
    """

    ids: np.ndarray
    uv: np.ndarray
    flow: np.ndarray
    ref_uv: np.ndarray
    age: np.ndarray
    saved_age: np.ndarray
    num_failed: np.ndarray
    lost_frames: np.ndarray
    born: np.ndarray
    landmark: np.ndarray
    next_id: int = 0

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def active(self) -> np.ndarray:
        """(n,) bool: tracked in the current frame (not lost)."""
        return self.lost_frames == 0

    @staticmethod
    def empty() -> FeatureSet:
        f2 = np.empty((0, 2), np.float32)
        i0 = np.empty(0, np.int64)
        return FeatureSet(i0, f2, f2, f2, np.empty(0), np.empty(0), i0, i0, i0, i0, 0)

    def subset(self, sel) -> FeatureSet:
        return FeatureSet(
            self.ids[sel], self.uv[sel], self.flow[sel], self.ref_uv[sel], self.age[sel],
            self.saved_age[sel], self.num_failed[sel], self.lost_frames[sel], self.born[sel],
            self.landmark[sel], self.next_id,
        )

    def with_new(self, uv: np.ndarray, frame: int) -> FeatureSet:
        """Append new features at ``uv`` (m, 2), age 1, born at ``frame``."""
        uv = np.asarray(uv, np.float32).reshape(-1, 2)
        m = len(uv)
        if m == 0:
            return self
        ids = np.arange(self.next_id, self.next_id + m, dtype=np.int64)
        nan2 = np.full((m, 2), np.nan, np.float32)
        return FeatureSet(
            np.concatenate([self.ids, ids]),
            np.concatenate([self.uv, uv]),
            np.concatenate([self.flow, np.zeros((m, 2), np.float32)]),
            np.concatenate([self.ref_uv, nan2]),
            np.concatenate([self.age, np.ones(m)]),
            np.concatenate([self.saved_age, np.ones(m)]),
            np.concatenate([self.num_failed, np.zeros(m, np.int64)]),
            np.concatenate([self.lost_frames, np.zeros(m, np.int64)]),
            np.concatenate([self.born, np.full(m, frame, np.int64)]),
            np.concatenate([self.landmark, np.full(m, -1, np.int64)]),
            self.next_id + m,
        )


def track_update(fs: FeatureSet, uv_new: np.ndarray, ok: np.ndarray, params: RafsetParams) -> FeatureSet:
    """Apply one frame of tracking: ``uv_new`` (n, 2) and ``ok`` (n,) for every row of ``fs``
    (rows that were already lost must have ``ok`` False). Aging, de-aging, and dropping the lost
    features older than ``reappear_max_frames`` (all of them without reappearance)."""
    ok = np.asarray(ok, bool)
    uv_new = np.asarray(uv_new, np.float32).reshape(-1, 2)
    was_active = fs.active
    tracked = ok & was_active
    newly_lost = was_active & ~ok
    still_lost = ~was_active
    uv = fs.uv.copy()
    flow = fs.flow.copy()
    flow[tracked] = uv_new[tracked] - fs.uv[tracked]
    uv[tracked] = uv_new[tracked]
    age = fs.age.copy()
    saved = fs.saved_age.copy()
    num_failed = fs.num_failed.copy()
    lost_frames = fs.lost_frames.copy()
    if params.aging:
        age[tracked] += 1.0
    saved[tracked] = age[tracked]
    saved[newly_lost] = age[newly_lost]
    failed = newly_lost | still_lost
    num_failed[failed] += 1
    lost_frames[failed] += 1
    if params.aging:
        age[failed] = saved[failed] / num_failed[failed]
    out = replace(
        fs, uv=uv, flow=flow, age=age, saved_age=saved, num_failed=num_failed, lost_frames=lost_frames
    )
    max_lost = params.reappear_max_frames if params.reappearance else 0
    return out.subset(out.lost_frames <= max_lost)


def predicted_uv(fs: FeatureSet) -> np.ndarray:
    """Where each feature is expected in the current frame: tracked ones where they are, lost ones
    at their last position moved by their last flow for every frame they have been lost."""
    return fs.uv + fs.flow * fs.lost_frames[:, None].astype(np.float32)


def _nearest(points: np.ndarray, queries: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """For each query, the index of the nearest point within ``radius`` (-1 when none) and its distance."""
    from scipy.spatial import cKDTree

    if len(points) == 0 or len(queries) == 0 or radius <= 0:
        return np.full(len(queries), -1, np.int64), np.full(len(queries), np.inf)
    d, i = cKDTree(points).query(queries, k=1, distance_upper_bound=radius)
    return np.where(np.isfinite(d), i, -1).astype(np.int64), d


def refill(
    fs: FeatureSet,
    detections: np.ndarray,
    frame: int,
    params: RafsetParams,
    cell_px: float,
    corners_per_cell: int,
    width: int,
    lost_prediction: np.ndarray | None = None,
) -> tuple[FeatureSet, dict[str, int]]:
    """Merge this frame's detections (m, 2) into the set: overlap check, reappearance, refill.

    ``lost_prediction`` (n, 2): predicted pixel of every row (used for the lost ones; default
    ``predicted_uv``). Returns the new set and counts ``{"overlap", "reappeared", "new"}``.
    """
    det = np.asarray(detections, np.float32).reshape(-1, 2)
    counts = {"overlap": 0, "reappeared": 0, "new": 0}
    active = fs.active
    act_idx = np.flatnonzero(active)
    free = np.ones(len(det), bool)
    age = fs.age.copy()
    if params.overlap_check and len(act_idx):
        j, _ = _nearest(fs.uv[act_idx], det, params.overlap_radius_px)
        hit = j >= 0
        if params.aging and hit.any():
            # One bonus per feature, however many detections land on it.
            np.add.at(age, np.unique(act_idx[j[hit]]), params.overlap_age_bonus)
        counts["overlap"] = int(hit.sum())
        free &= ~hit
    fs = replace(fs, age=age, saved_age=np.where(active, age, fs.saved_age))
    if params.reappearance and (~active).any() and free.any():
        lost_idx = np.flatnonzero(~active)
        pred = predicted_uv(fs) if lost_prediction is None else np.asarray(lost_prediction, np.float32)
        fidx = np.flatnonzero(free)
        j, d = _nearest(pred[lost_idx], det[fidx], params.reappear_radius_px)
        hit = j >= 0
        if hit.any():
            # A lost feature is claimed by its nearest detection only.
            order = np.argsort(d[hit])
            rows = lost_idx[j[hit]][order]
            dets = fidx[hit][order]
            _, first = np.unique(rows, return_index=True)
            rows, dets = rows[first], dets[first]
            uv = fs.uv.copy()
            uv[rows] = det[dets]
            age = fs.age.copy()
            age[rows] = fs.saved_age[rows]
            lost = fs.lost_frames.copy()
            lost[rows] = 0
            flow = fs.flow.copy()
            flow[rows] = 0.0
            fs = replace(fs, uv=uv, age=age, lost_frames=lost, flow=flow)
            free[dets] = False
            counts["reappeared"] = int(len(rows))
    # Refill the cells that hold fewer than corners_per_cell tracked features.
    cand = det[free]
    if len(cand):
        n_cols = int(np.ceil(width / cell_px)) + 1

        def cell(p):
            return (np.floor(p[:, 1] / cell_px) * n_cols + np.floor(p[:, 0] / cell_px)).astype(np.int64)

        act = fs.uv[fs.active]
        occ_cells, occ_n = np.unique(cell(act), return_counts=True)
        c = cell(cand)
        have = np.zeros(len(cand), np.int64)
        pos = np.searchsorted(occ_cells, c)
        pos_ok = pos < len(occ_cells)
        match = np.zeros(len(cand), bool)
        match[pos_ok] = occ_cells[pos[pos_ok]] == c[pos_ok]
        have[match] = occ_n[pos[match]]
        # detections arrive strongest first per cell from detect_grid: rank within cell
        order = np.argsort(c, kind="stable")
        cs = c[order]
        start = np.r_[0, np.flatnonzero(np.diff(cs)) + 1]
        rank = np.empty(len(cand), np.int64)
        rank[order] = np.arange(len(cs)) - np.repeat(start, np.diff(np.r_[start, len(cs)]))
        add = rank < corners_per_cell - have
        fs = fs.with_new(cand[add], frame)
        counts["new"] = int(add.sum())
    return fs, counts


def thin(fs: FeatureSet, params: RafsetParams) -> FeatureSet:
    """Drop the younger of two tracked features closer than ``overlap_radius_px`` (when the overlap
    check is on) and cap the tracked features at ``max_features``, oldest first."""
    act = np.flatnonzero(fs.active)
    if len(act) == 0:
        return fs
    # Priority: older first, then earlier born (lower id).
    key = np.lexsort((fs.ids[act], -fs.age[act]))
    order = act[key]
    keep = np.ones(len(fs), bool)
    if params.overlap_check and params.overlap_radius_px > 0 and len(order) > 1:
        from scipy.spatial import cKDTree

        pairs = cKDTree(fs.uv[order]).query_pairs(params.overlap_radius_px, output_type="ndarray")
        if len(pairs):
            # pairs (i, j) in priority ranks; drop the lower-priority one of each pair, greedily.
            rank_drop = np.zeros(len(order), bool)
            pairs = np.sort(pairs, axis=1)
            pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
            for i, j in pairs:
                if not rank_drop[i]:
                    rank_drop[j] = True
            keep[order[rank_drop]] = False
    survivors = order[keep[order]]
    if len(survivors) > params.max_features:
        keep[survivors[params.max_features :]] = False
    return fs.subset(keep)


def flow_inliers(flow_px: np.ndarray, k_std: float = 1.0) -> np.ndarray:
    """Outlier filter on correspondence flow lengths ``flow_px`` (n,): keep ``e <= mean + k * std``
    (population std, ``ddof=0``). An empty input gives an empty mask."""
    e = np.asarray(flow_px, dtype=float)
    if e.size == 0:
        return np.zeros(0, bool)
    return e <= e.mean() + k_std * e.std()


def mean_flow_mrad(flow_px: np.ndarray, fx_px: float) -> float:
    """Mean flow length of correspondences as an angle: ``mean(e) / fx`` in milliradians.

    Dividing by the focal length makes the stop threshold mean the same at another resolution or
    lens (a pixel at 1241 px across is half the angle of one at 620). Empty input gives inf."""
    e = np.asarray(flow_px, dtype=float)
    return float(e.mean() / fx_px * 1e3) if e.size else float("inf")
