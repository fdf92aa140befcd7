"""The KITTI odometry devkit protocol (``evaluate_odometry.cpp``), vectorised, and its relative variant.

For every first frame ``0, 10, 20, ...`` and every segment length ``L``, the last frame is the first
whose ground-truth path distance from the first frame exceeds ``L`` (``lastFrameFromSegmentLength``:
strictly greater); segments that run past the end are skipped. The error of a segment is
``E = inv(inv(P_first) P_last) inv(Q_first) Q_last`` (P estimate, Q ground truth) and
``t_err = |t(E)| / L``, ``r_err = acos(clip((trace R(E) - 1) / 2)) / L``. The averages over all
segments are reported as ``t_err_pct`` (percent) and ``r_err_deg_per_100m``, the KITTI table units.
The devkit computes in float32; this computes in float64.

``rel`` runs the same protocol with lengths of 10, 20, 30, 40 and 50 % of the ground-truth path
length (as rpg_trajectory_evaluation picks sub-trajectory lengths), for sequences shorter than 100 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KITTI_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_STEP_FRAMES = 10
REL_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5)


@dataclass(frozen=True)
class Segments:
    """All evaluated segments, one entry each: (m,) arrays."""

    first: np.ndarray
    last: np.ndarray
    length_m: np.ndarray
    t_err: np.ndarray
    """Translation error divided by the segment length (a ratio, 0.01 = 1 %)."""
    r_err_rad_per_m: np.ndarray

    @property
    def count(self) -> int:
        return int(self.first.size)


def trajectory_distances_m(T_gt: np.ndarray) -> np.ndarray:
    """``trajectoryDistances``: cumulative ground-truth path length (n,) in metres."""
    steps = np.linalg.norm(np.diff(np.asarray(T_gt)[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def segment_errors(
    T_gt: np.ndarray,
    T_est: np.ndarray,
    lengths_m: tuple[float, ...] | np.ndarray = KITTI_LENGTHS_M,
    step_frames: int = KITTI_STEP_FRAMES,
) -> Segments:
    """``calcSequenceErrors``: the error of every segment (first frames every ``step_frames``)."""
    T_gt = np.asarray(T_gt, dtype=float)
    T_est = np.asarray(T_est, dtype=float)
    if T_gt.shape != T_est.shape:
        raise ValueError(f"{T_gt.shape[0]} ground-truth poses for {T_est.shape[0]} estimated poses")
    dist = trajectory_distances_m(T_gt)
    n = dist.size
    lengths = np.asarray(lengths_m, dtype=float)
    firsts = np.arange(0, n, step_frames)
    # (first, length) grid in the devkit's loop order: first frame outer, length inner.
    first = np.repeat(firsts, lengths.size)
    length = np.tile(lengths, firsts.size)
    # dist is non-decreasing, so the first i with dist[i] > dist[first] + L is a binary search.
    last = np.searchsorted(dist, dist[first] + length, side="right")
    ok = last < n
    first, last, length = first[ok], last[ok], length[ok]
    inv = np.linalg.inv
    delta_gt = inv(T_gt[first]) @ T_gt[last]
    delta_est = inv(T_est[first]) @ T_est[last]
    E = inv(delta_est) @ delta_gt
    t_err = np.linalg.norm(E[:, :3, 3], axis=1) / length
    d = 0.5 * (E[:, 0, 0] + E[:, 1, 1] + E[:, 2, 2] - 1.0)
    r_err = np.arccos(np.clip(d, -1.0, 1.0)) / length
    return Segments(first, last, length, t_err, r_err)


def _mean_or_none(x: np.ndarray, scale: float) -> float | None:
    return float(np.mean(x) * scale) if x.size else None


def kitti_metrics(T_gt: np.ndarray, T_est: np.ndarray) -> dict:
    """The devkit averages over all segments of 100..800 m; ``None`` when the path is shorter than 100 m.

    Keys: ``t_err_pct``, ``r_err_deg_per_100m``, ``segments`` (the number of segments) and
    ``per_length`` (the same averages for each length, as the devkit's per-length plots).
    """
    seg = segment_errors(T_gt, T_est, KITTI_LENGTHS_M)
    r_scale = np.rad2deg(1.0) * 100.0
    per_length = []
    for L in KITTI_LENGTHS_M:
        sel = seg.length_m == L
        per_length.append(
            {
                "length_m": L,
                "t_err_pct": _mean_or_none(seg.t_err[sel], 100.0),
                "r_err_deg_per_100m": _mean_or_none(seg.r_err_rad_per_m[sel], r_scale),
                "segments": int(sel.sum()),
            }
        )
    return {
        "t_err_pct": _mean_or_none(seg.t_err, 100.0),
        "r_err_deg_per_100m": _mean_or_none(seg.r_err_rad_per_m, r_scale),
        "segments": seg.count,
        "per_length": per_length,
    }


def rel_metrics(T_gt: np.ndarray, T_est: np.ndarray, fractions=REL_FRACTIONS) -> dict:
    """The devkit protocol over lengths of 10..50 % of the ground-truth path length.

    Keys: ``lengths_m``, ``t_err_pct`` and ``r_err_deg_per_m`` (lists, one per length, ``None`` where
    no segment fits), ``segments`` (per length) and ``mean`` (over all segments of all lengths).
    """
    total_m = float(trajectory_distances_m(T_gt)[-1])
    lengths = [f * total_m for f in fractions]
    if total_m <= 0.0:
        none = [None] * len(lengths)
        return {
            "lengths_m": lengths,
            "t_err_pct": none,
            "r_err_deg_per_m": none,
            "segments": [0] * len(lengths),
            "mean": {"t_err_pct": None, "r_err_deg_per_m": None},
        }
    seg = segment_errors(T_gt, T_est, lengths)
    r_scale = np.rad2deg(1.0)
    t_list, r_list, counts = [], [], []
    for L in lengths:
        sel = seg.length_m == L
        t_list.append(_mean_or_none(seg.t_err[sel], 100.0))
        r_list.append(_mean_or_none(seg.r_err_rad_per_m[sel], r_scale))
        counts.append(int(sel.sum()))
    return {
        "lengths_m": lengths,
        "t_err_pct": t_list,
        "r_err_deg_per_m": r_list,
        "segments": counts,
        "mean": {
            "t_err_pct": _mean_or_none(seg.t_err, 100.0),
            "r_err_deg_per_m": _mean_or_none(seg.r_err_rad_per_m, r_scale),
        },
    }
