"""Timestamp association, as evo's ``core/sync.py`` does by default (``SyncMethod.nearest_time``).

The trajectory with fewer poses drives: each of its stamps is paired with the nearest stamp of the
other within ``t_max_diff_s`` (ties go to the earlier stamp), after adding ``t_offset_s`` to the
estimate's stamps. This is ``evo.core.sync.associate_trajectories``, vectorised.
"""

from __future__ import annotations

import numpy as np

from vo.errors import InputError

T_MAX_DIFF_S = 0.01
"""evo's default ``--t_max_diff``."""


def matching_time_indices(
    stamps_1_s: np.ndarray, stamps_2_s: np.ndarray, max_diff_s: float, offset_2_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i1, i2)`` pairing each stamp of ``stamps_1_s`` with its nearest in ``stamps_2_s + offset``.

    ``stamps_2_s`` must be sorted (non-decreasing). Same result as evo's ``matching_time_indices``.
    """
    s1 = np.asarray(stamps_1_s, dtype=float)
    s2 = np.asarray(stamps_2_s, dtype=float) + offset_2_s
    if s2.size == 0 or s1.size == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    if np.any(np.diff(s2) < 0):
        raise ValueError("stamps_2_s must be sorted")
    inside = (s1 >= s2[0] - max_diff_s) & (s1 <= s2[-1] + max_diff_s)
    idx = np.minimum(np.searchsorted(s2, s1, side="right"), s2.size - 1)
    diff_ub = s2[idx] - s1
    diff_lb = np.where(idx > 0, s1 - s2[np.maximum(idx - 1, 0)], np.inf)
    take_ub = (diff_ub <= max_diff_s) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_diff_s) & (diff_lb <= diff_ub)
    ok = inside & (take_ub | take_lb)
    i2 = np.where(take_ub, idx, idx - 1)
    return np.flatnonzero(ok), i2[ok]


def _stamps_hint(ref: np.ndarray, est: np.ndarray) -> str:
    """Why two stamp lists do not meet, for the error line: one in other units (the magnitudes a
    power of 1000 apart), or spans that do not overlap (an offset between the clocks)."""
    if ref.size == 0 or est.size == 0:
        return ""
    a, b = float(np.median(np.abs(ref))), float(np.median(np.abs(est)))
    if a > 0 and b > 0:
        ratio = max(a, b) / min(a, b)
        for k, unit in ((1e9, "nanoseconds"), (1e6, "microseconds"), (1e3, "milliseconds")):
            if 0.2 * k <= ratio <= 5 * k:
                which = "ground truth" if a > b else "estimate"
                return (f"; the {which}'s stamps are about {k:.0e} times the other's: in {unit}? "
                        "(seconds expected)")
    if ref.max() < est.min() or est.max() < ref.min():
        return (f"; the ground truth spans {ref.min():.3f}..{ref.max():.3f} s, the estimate {est.min():.3f}.."
                f"{est.max():.3f} s: another clock (--t-offset)?")
    return ""


def associate(
    stamps_ref_s: np.ndarray,
    stamps_est_s: np.ndarray,
    t_max_diff_s: float = T_MAX_DIFF_S,
    t_offset_s: float = 0.0,
    *,
    names: tuple[str, str] = ("reference", "estimate"),
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_ref, i_est)`` of associated poses, as ``evo.core.sync.associate_trajectories``.

    ``t_offset_s`` is added to the estimate's stamps. Raises ``InputError`` when nothing associates.
    """
    ref = np.asarray(stamps_ref_s, dtype=float)
    est = np.asarray(stamps_est_s, dtype=float)
    if t_max_diff_s < 0:
        raise InputError(f"--t-max-diff {t_max_diff_s}: must not be negative")
    second_longer = est.size > ref.size
    if second_longer:
        i_ref, i_est = matching_time_indices(ref, est, t_max_diff_s, t_offset_s)
    else:
        i_est, i_ref = matching_time_indices(est, ref, t_max_diff_s, -t_offset_s)
    if i_ref.size == 0:
        raise InputError(
            f"no matching timestamps between {names[0]} and {names[1]} with max. time difference "
            f"{t_max_diff_s} s and time offset {t_offset_s} s{_stamps_hint(ref, est + t_offset_s)}"
        )
    return i_ref, i_est
