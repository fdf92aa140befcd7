"""``vo eval --plot``: one PNG with the top view of both trajectories (aligned), the position error
along the path and the per-segment drift (KITTI lengths, or 10..50 % of the path when it is short).

matplotlib is imported inside the function (Agg backend), so ``vo.eval`` imports without it.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


def top_view_axes(positions_xyz: np.ndarray) -> tuple[int, int]:
    """The two axes of the largest extent (the plane of a mostly planar path), in increasing order.

    For KITTI camera-frame trajectories (y down) that is (x, z); for TUM/EuRoC worlds usually (x, y).
    """
    extent = np.ptp(np.asarray(positions_xyz, dtype=float), axis=0)
    a, b = sorted(np.argsort(extent)[-2:].tolist())
    return a, b


def plot_evaluation(result, path: str | os.PathLike, title: str = "") -> Path:
    """Write the three-panel figure of an ``Evaluation`` to ``path`` (PNG) and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vo.eval.kitti import trajectory_distances_m

    path = Path(path)
    p_ref = result.T_ref[:, :3, 3]
    p_est = result.T_est_aligned[:, :3, 3]
    a, b = top_view_axes(p_ref)
    names = "xyz"
    fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(16, 5), constrained_layout=True)

    ax0.plot(p_ref[:, a], p_ref[:, b], "k-", lw=1.2, label="ground truth")
    ax0.plot(p_est[:, a], p_est[:, b], "C3-", lw=1.0, label=f"estimate ({result.alignment.kind} aligned)")
    ax0.plot(p_ref[0, a], p_ref[0, b], "ko", ms=5)
    ax0.set_xlabel(f"{names[a]} (m)")
    ax0.set_ylabel(f"{names[b]} (m)")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_title("top view")
    ax0.legend(loc="best", fontsize=8)

    dist = trajectory_distances_m(result.T_ref)
    ate = result.ate
    ax1.plot(dist, result.ate_errors_m, "C0-", lw=1.0)
    ax1.axhline(ate.rmse, color="C1", ls="--", lw=1.0, label=f"RMSE {ate.rmse:.4g} m")
    ax1.set_xlabel("distance along the ground truth (m)")
    ax1.set_ylabel("position error (m)")
    ax1.set_title("ATE along the path")
    ax1.legend(loc="best", fontsize=8)

    per = result.kitti.get("per_length") or []
    if result.kitti.get("t_err_pct") is not None:
        lengths = [p["length_m"] for p in per if p["t_err_pct"] is not None]
        t_err = [p["t_err_pct"] for p in per if p["t_err_pct"] is not None]
        ax2.set_title("KITTI drift per segment length")
    else:
        rel = result.rel
        pairs = [(L, t) for L, t in zip(rel["lengths_m"], rel["t_err_pct"], strict=True) if t is not None]
        lengths = [L for L, _ in pairs]
        t_err = [t for _, t in pairs]
        ax2.set_title("drift per segment length (10..50 % of the path)")
    if lengths:
        ax2.plot(lengths, t_err, "C2o-")
    else:
        ax2.text(0.5, 0.5, "path too short for segments", ha="center", transform=ax2.transAxes)
    ax2.set_xlabel("segment length (m)")
    ax2.set_ylabel("translation error (%)")
    ax2.set_ylim(bottom=0.0)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    log.info("wrote %s", path)
    return path
