"""``vo eval --plot``: one PNG with the top view of both trajectories (aligned), the position error
along the path and the drift of every segment along the path, one curve per segment length (KITTI
lengths, or 10..50 % of the path when it is shorter than 100 m).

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

    from vo.eval.kitti import KITTI_LENGTHS_M, segment_errors, trajectory_distances_m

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

    if result.kitti.get("t_err_pct") is not None:
        lengths = list(KITTI_LENGTHS_M)
        ax2.set_title("drift of each segment (KITTI lengths)")
    else:
        lengths = [L for L in result.rel["lengths_m"] if L > 0]
        ax2.set_title("drift of each segment (10..50 % of the path)")
    seg = segment_errors(result.T_ref, result.T_est_aligned, lengths) if lengths else None
    if seg is not None and seg.count:
        cmap = plt.get_cmap("viridis")
        for k, L in enumerate(lengths):
            sel = seg.length_m == L
            if sel.any():
                ax2.plot(
                    dist[seg.first[sel]],
                    100.0 * seg.t_err[sel],
                    "-",
                    lw=0.9,
                    color=cmap(k / max(len(lengths) - 1, 1)),
                    label=f"{L:.4g} m: mean {100.0 * seg.t_err[sel].mean():.3g} %",
                )
        ax2.legend(loc="best", fontsize=7)
    else:
        ax2.text(0.5, 0.5, "path too short for segments", ha="center", transform=ax2.transAxes)
    ax2.set_xlabel("distance at the segment start (m)")
    ax2.set_ylabel("translation error / segment length (%)")
    ax2.set_ylim(bottom=0.0)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    log.info("wrote %s", path)
    return path
