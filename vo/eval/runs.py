"""Multi-run summaries: mean and standard deviation over repeated runs, as the literature's tables.

``vo eval --runs DIR... --gt GT``: each DIR is one method (named by the folder); its runs are the
subfolders (sorted) that hold ``SS.txt`` (a ``vo run --out`` folder; ``SS_tum.txt`` when the ground
truth is TUM or EuRoC); DIR itself counts as a single run when it holds that file. Each run is
evaluated against GT with the same alignment and association options as ``vo eval``; the runtime of
a run comes from ``SS_stats.json`` when it has one (see ``runtime_s_from_stats``). The table names the
alignment and has the columns Method, Runs, RMS ATE (m), RMS ATE stddev, Runtime (s), Runtime stddev;
the stddev is the sample standard deviation (ddof=1), 0 for a single run.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vo.errors import InputError

log = logging.getLogger(__name__)

_SECONDS_KEYS = ("runtime_s", "wall_s", "total_s", "elapsed_s", "seconds")
_MS_KEYS = ("runtime_ms", "wall_ms", "total_ms", "elapsed_ms")


def runtime_s_from_stats(stats: dict) -> float | None:
    """The run's wall time in seconds from a ``SS_stats.json`` document, or None.

    ``vo run`` writes it as ``totals.seconds`` (with ``totals.ms_total.total`` in milliseconds);
    ``runtime_s``, ``wall_s``, ``total_s``, ``elapsed_s`` (or the same in ``*_ms``) at the top level
    or under ``totals`` are accepted too, for runs written by other tools.
    """
    totals = stats.get("totals") if isinstance(stats.get("totals"), dict) else {}
    for scope in (stats, totals):
        for k in _SECONDS_KEYS:
            if isinstance(scope.get(k), (int, float)) and not isinstance(scope.get(k), bool):
                return float(scope[k])
        for k in _MS_KEYS:
            if isinstance(scope.get(k), (int, float)) and not isinstance(scope.get(k), bool):
                return float(scope[k]) / 1000.0
    ms_total = totals.get("ms_total")
    if isinstance(ms_total, dict) and isinstance(ms_total.get("total"), (int, float)):
        return float(ms_total["total"]) / 1000.0
    return None


ALIGN_LABELS = {
    "none": "no alignment",
    "se3": "SE(3) alignment (evo_ape -a)",
    "sim3": "Sim(3) alignment (evo_ape -as)",
    "origin": "first poses made equal (evo_ape --align_origin)",
}


def align_label(kind: str, align_frames: int | None = None) -> str:
    """``se3`` -> "SE(3) alignment (evo_ape -a)", with " on the first N poses" when ``align_frames``."""
    label = ALIGN_LABELS.get(kind, kind)
    if align_frames is not None and kind in ("se3", "sim3"):
        label += f" on the first {align_frames} poses"
    return label


@dataclass(frozen=True)
class MethodSummary:
    """One row of the multi-run table; ``metrics`` holds each run's ``Evaluation.as_dict()``."""

    method: str
    runs: tuple[str, ...]
    ate_rmse_m: tuple[float, ...]
    runtime_s: tuple[float, ...]
    metrics: tuple[dict, ...] = ()

    @staticmethod
    def _mean_std(x: tuple[float, ...]) -> tuple[float | None, float | None]:
        if not x:
            return None, None
        a = np.asarray(x, dtype=float)
        return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0

    @property
    def ate(self) -> tuple[float | None, float | None]:
        return self._mean_std(self.ate_rmse_m)

    @property
    def runtime(self) -> tuple[float | None, float | None]:
        return self._mean_std(self.runtime_s)

    def as_dict(self) -> dict:
        (am, asd), (rm, rsd) = self.ate, self.runtime
        return {
            "method": self.method,
            "runs": list(self.runs),
            "ate_rmse_m": list(self.ate_rmse_m),
            "runtime_s": list(self.runtime_s),
            "ate_rmse_mean_m": am,
            "ate_rmse_std_m": asd,
            "runtime_mean_s": rm,
            "runtime_std_s": rsd,
        }


def find_runs(method_dir: str | os.PathLike, sequence: str = "00", est_name: str | None = None) -> list[Path]:
    """Run folders of a method folder: itself when it holds the estimate file ``est_name`` (default
    ``SS.txt``), else its subfolders that do."""
    d = Path(method_dir)
    est_name = est_name or f"{sequence}.txt"
    if not d.is_dir():
        raise InputError(f"{d}: not a folder (--runs takes method folders)")
    if (d / est_name).is_file():
        return [d]
    runs = sorted(p for p in d.iterdir() if p.is_dir() and (p / est_name).is_file())
    if not runs:
        raise InputError(f"{d}: no run folders holding {est_name}")
    return runs


def summarise_runs(
    method_dirs: list[str],
    gt_path: str | os.PathLike,
    *,
    sequence: str = "00",
    fmt: str | None = None,
    align_kind: str = "se3",
    align_frames: int | None = None,
    **load_options,
) -> list[MethodSummary]:
    """Evaluate every run of every method against ``gt_path``; one ``MethodSummary`` per method.

    ``fmt`` (None: detected from ``gt_path``) chooses the estimate file of a run: ``SS.txt`` for
    ``kitti``, ``SS_tum.txt`` (with the stamps) for ``tum`` and ``euroc``. ``load_options`` go to
    ``load_pair`` (stamp association), ``align_kind`` and ``align_frames`` to ``evaluate``.
    """
    from vo.eval.evaluate import detect_format, evaluate, load_pair

    fmt = fmt or detect_format(gt_path)
    est_name = f"{sequence}.txt" if fmt == "kitti" else f"{sequence}_tum.txt"
    rows = []
    for md in method_dirs:
        names, ates, times, metrics = [], [], [], []
        for run in find_runs(md, sequence, est_name):
            pair = load_pair(gt_path, run / est_name, fmt, **load_options)
            result = evaluate(pair.T_ref, pair.T_est, align_kind, align_frames=align_frames)
            ates.append(result.ate.rmse)
            metrics.append(result.as_dict())
            names.append(run.name)
            stats_path = run / f"{sequence}_stats.json"
            if stats_path.is_file():
                try:
                    stats = json.loads(stats_path.read_text())
                except json.JSONDecodeError as e:
                    raise InputError(f"{stats_path}:{e.lineno}: not JSON: {e.msg}") from None
                rt = runtime_s_from_stats(stats) if isinstance(stats, dict) else None
                if rt is None:
                    log.warning("%s: no runtime found", stats_path)
                else:
                    times.append(rt)
        if times and len(times) != len(ates):
            log.warning("%s: runtime known for %d of %d runs", md, len(times), len(ates))
        rows.append(MethodSummary(Path(md).name, tuple(names), tuple(ates), tuple(times), tuple(metrics)))
    return rows


def format_runs_table(rows: list[MethodSummary], align: str | None = None) -> str:
    """The literature's layout: Method | RMS ATE (m) | RMS ATE stddev | Runtime (s) | Runtime stddev,
    after a line naming the alignment (``align_label``) when ``align`` is given."""

    def f(x):
        return "-" if x is None else f"{x:.4f}"

    header = ("Method", "Runs", "RMS ATE (m)", "RMS ATE stddev", "Runtime (s)", "Runtime stddev")
    body = []
    for r in rows:
        (am, asd), (rm, rsd) = r.ate, r.runtime
        body.append((r.method, str(len(r.runs)), f(am), f(asd), f(rm), f(rsd)))
    widths = [max([len(h)] + [len(b[i]) for b in body]) for i, h in enumerate(header)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    caption = [f"RMS ATE of each run after {align}; mean and sample stddev over the runs"] if align else []
    return "\n".join([*caption, line(header), sep, *(line(b) for b in body)])
