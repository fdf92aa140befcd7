"""``vo eval --plot``: one PNG with the top view of both trajectories (aligned), the position error
along the path and the drift of every segment along the path, one curve per segment length (KITTI
lengths, or 10..50 % of the path when it is shorter than 100 m); with ``--runs``, a box plot of the
RMS ATE of each method over its runs (as rpg_trajectory_evaluation draws repeated trials).

The top view is the ground plane of the first ground-truth camera: x (right) across, z (forward) up,
OpenCV axes, so a drive straight ahead goes up the page whatever its length. For EuRoC ground truth,
whose poses are of the body (IMU) frame rather than a camera, the plane of largest extent is drawn.
Figures in legends are rounded to two significant digits.

matplotlib is imported inside the functions (Agg backend), so ``vo.eval`` imports without it.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

TOP_VIEWS = ("camera0", "extent")
MAX_SEGMENT_MARKERS = 60
"""A segment length with at most this many segments is drawn with a marker at each (else a line)."""


def top_view_axes(positions_xyz: np.ndarray) -> tuple[int, int]:
    """The two axes of the largest extent (the plane of a mostly planar path), in increasing order."""
    extent = np.ptp(np.asarray(positions_xyz, dtype=float), axis=0)
    a, b = sorted(np.argsort(extent)[-2:].tolist())
    return a, b


def in_first_camera(T_ref: np.ndarray, positions_xyz: np.ndarray) -> np.ndarray:
    """Positions (n, 3) expressed in the frame of the first reference pose: ``inv(T_ref[0]) @ p``."""
    R, t = T_ref[0, :3, :3], T_ref[0, :3, 3]
    return (np.asarray(positions_xyz, dtype=float) - t) @ R


def round_figure(x: float, digits: int = 2) -> str:
    """``x`` rounded to ``digits`` significant digits, without an exponent for everyday sizes:
    0.02853 -> "0.029", 376.4 -> "380", 3.7843 -> "3.8"."""
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{round(x, digits - 1 - math.floor(math.log10(abs(x)))):g}"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def evaluation_figure(result, title: str = "", top_view: str = "camera0"):
    """The three-panel matplotlib figure of an ``Evaluation`` (the caller closes it)."""
    from vo.eval.kitti import KITTI_LENGTHS_M, segment_errors, trajectory_distances_m

    if top_view not in TOP_VIEWS:
        raise ValueError(f"top_view {top_view!r}: expected one of {TOP_VIEWS}")
    plt = _pyplot()
    p_ref = result.T_ref[:, :3, 3]
    p_est = result.T_est_aligned[:, :3, 3]
    if top_view == "camera0":
        p_ref, p_est = in_first_camera(result.T_ref, p_ref), in_first_camera(result.T_ref, p_est)
        (a, b), xlabel, ylabel = (0, 2), "x of camera 0, right (m)", "z of camera 0, forward (m)"
    else:
        a, b = top_view_axes(p_ref)
        xlabel, ylabel = f"{'xyz'[a]} (m)", f"{'xyz'[b]} (m)"
    fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(16, 5), constrained_layout=True)

    ax0.plot(p_ref[:, a], p_ref[:, b], "k-", lw=1.2, label="ground truth")
    ax0.plot(p_est[:, a], p_est[:, b], "C3-", lw=1.0, label=f"estimate ({result.alignment.kind} aligned)")
    ax0.plot(p_ref[0, a], p_ref[0, b], "ko", ms=5)
    ax0.set_xlabel(xlabel)
    ax0.set_ylabel(ylabel)
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_title("top view")
    ax0.legend(loc="best", fontsize=8)

    dist = trajectory_distances_m(result.T_ref)
    ate = result.ate
    ax1.plot(dist, result.ate_errors_m, "C0-", lw=1.0)
    ax1.axhline(ate.rmse, color="C1", ls="--", lw=1.0, label=f"RMSE {round_figure(ate.rmse)} m")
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
            if sel.any():  # points where they are few: a length with a single segment is one point
                ax2.plot(
                    dist[seg.first[sel]],
                    100.0 * seg.t_err[sel],
                    "o-" if sel.sum() <= MAX_SEGMENT_MARKERS else "-",
                    ms=3,
                    lw=0.9,
                    color=cmap(k / max(len(lengths) - 1, 1)),
                    label=f"{round_figure(L)} m: mean {round_figure(100.0 * seg.t_err[sel].mean())} %",
                )
        ax2.legend(loc="best", fontsize=7)
    else:
        ax2.text(0.5, 0.5, "path too short for segments", ha="center", transform=ax2.transAxes)
    ax2.set_xlim(-0.02 * dist[-1], 1.02 * dist[-1])  # the whole path, even for one segment start
    ax2.set_xlabel("distance at the segment start (m)")
    ax2.set_ylabel("translation error / segment length (%)")
    ax2.set_ylim(bottom=0.0)
    if title:
        fig.suptitle(title, fontsize=9)
    return fig


def plot_formats() -> set[str]:
    """The file suffixes (without the dot, lower case) matplotlib's Agg canvas writes: png, pdf, svg..."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return set(FigureCanvasAgg(Figure()).get_supported_filetypes())


def check_plot_path(path: str | os.PathLike) -> None:
    """``InputError`` unless ``path`` ends in a suffix of a format ``plot_formats`` has: checked
    before any work (with ``vo eval``'s check that it is no folder), so that a bad ``--plot`` costs
    no run and leaves nothing written."""
    from vo.errors import InputError

    path = Path(path)
    kinds = plot_formats()
    if path.suffix[1:].lower() not in kinds:
        raise InputError(f"--plot {path}: expected a file name ending in one of "
                         f"{', '.join('.' + k for k in sorted(kinds))}")


def _save(fig, path: str | os.PathLike) -> Path:
    """Write ``fig`` to ``path`` in the format its suffix names, atomically (``write_bytes_atomic``)."""
    import io

    from vo.eval.io import write_bytes_atomic

    path = Path(path)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, dpi=100, format=path.suffix[1:].lower())
    finally:
        _pyplot().close(fig)
    write_bytes_atomic(path, buf.getvalue())
    log.info("wrote %s", path)
    return path


def plot_evaluation(result, path: str | os.PathLike, title: str = "", top_view: str = "camera0") -> Path:
    """Write the three-panel figure of an ``Evaluation`` to ``path`` (PNG) and return the path.

    ``top_view``: ``camera0`` (x-z plane of the first ground-truth camera) or ``extent`` (the two
    axes of largest extent, for poses that are not of a camera)."""
    return _save(evaluation_figure(result, title, top_view), path)


def runs_figure(rows, title: str = ""):
    """Box plot of the RMS ATE of each method's runs (``vo.eval.runs.MethodSummary`` rows), with
    every run drawn as a point over its box (the caller closes the figure)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(4.0, 1.4 * len(rows) + 2.0), 4.5), constrained_layout=True)
    values = [np.asarray(r.ate_rmse_m, dtype=float) for r in rows]
    ax.boxplot(values, tick_labels=[f"{r.method}\n({len(r.runs)} runs)" for r in rows], widths=0.5)
    for k, v in enumerate(values, start=1):
        jitter = np.linspace(-0.1, 0.1, v.size) if v.size > 1 else np.zeros(1)
        ax.plot(k + jitter, v, "o", color="C0", ms=4, alpha=0.8, gid="runs")
    ax.set_ylabel("RMS ATE of a run (m)")
    ax.set_ylim(bottom=0.0)
    ax.set_title(title or "RMS ATE over runs", fontsize=9)
    return fig


def plot_runs(rows, path: str | os.PathLike, title: str = "") -> Path:
    """Write ``runs_figure(rows, title)`` to ``path`` (PNG) and return the path."""
    return _save(runs_figure(rows, title), path)
