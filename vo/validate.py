"""``vo validate``: render (cached), run, evaluate against the exact ground truth, judge.

``validate_scenes`` renders each scene file into a cache (``render_cached``: keyed by a content hash
of the resolved scene, its texture files, the ``--set`` overrides and the project version, so a
second call renders nothing), runs each mode (``vo.pipeline.run_sequence``), evaluates the estimate
against the rendered ground truth (``vo.eval.evaluate``) and checks the thresholds; ``validate_dataset``
does the same on an existing dataset with ground truth (``poses/SS.txt``), real KITTI included.
Both return a ``Report`` whose ``table()`` is what ``vo validate`` prints and ``vo.testing.assert_vo``
fails with.

Columns: ATE (m) is the RMS of the aligned position errors; drift (%) the mean translation error over
segments of 10..50 % of the path length (the KITTI devkit protocol scaled to the path, ``rel.mean``
of ``vo eval --json``); scale (%) the scale error of the estimate, ``100 (1 / s - 1)`` with ``s`` the
scale of its Sim(3) alignment to the ground truth (+5: the estimate is 5 % too large); lost the
frames flagged lost; inliers (%) the mean over tracked frames of the share of tracked features the
pose estimate kept; fps the frames per second of the VO alone
(``SS_stats.json``'s ``totals.frames_per_s``).

Thresholds come from the scene file's ``validate:`` section (see scenes/README.md) and from the
command line, which replaces them key by key. This module sits at the end of both flows (scene ->
render, dataset -> VO -> eval); it imports ``synth`` lazily and only to render, and the estimator
never sees the ground truth: it reads the dataset through ``vo.dataset`` as ``vo run`` does.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vo import __version__
from vo.errors import InputError

log = logging.getLogger(__name__)

THRESHOLD_KEYS = ("max_ate_m", "max_drift_pct", "max_scale_err_pct", "max_lost", "min_inlier_pct")


# --------------------------------------------------------------------------------------------------
# Thresholds


@dataclass(frozen=True)
class Thresholds:
    """Pass/fail limits of one (scene, mode); None: no limit."""

    max_ate_m: float | None = None
    max_drift_pct: float | None = None
    max_scale_err_pct: float | None = None
    max_lost: int | None = None
    min_inlier_pct: float | None = None

    def __post_init__(self) -> None:
        for key in THRESHOLD_KEYS:
            v = getattr(self, key)
            if v is not None and not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"--{key.replace('_', '-')}: expected a number >= 0, got {v!r}")
        if self.min_inlier_pct is not None and self.min_inlier_pct > 100:
            raise InputError(f"--min-inlier-pct: expected 0..100, got {self.min_inlier_pct!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> Thresholds:
        data = data or {}
        return cls(**{k: data.get(k) for k in THRESHOLD_KEYS})

    def replaced_by(self, other: Thresholds) -> Thresholds:
        """These thresholds with every limit that ``other`` sets replaced by ``other``'s."""
        return dataclasses.replace(
            self, **{k: getattr(other, k) for k in THRESHOLD_KEYS if getattr(other, k) is not None}
        )

    @property
    def any(self) -> bool:
        return any(getattr(self, k) is not None for k in THRESHOLD_KEYS)

    def failures(self, m: RunMetrics) -> list[str]:
        """One phrase per limit that ``m`` passes, naming the figure and the threshold."""
        out = []
        if self.max_ate_m is not None and not (m.ate_m <= self.max_ate_m):
            out.append(f"ATE {m.ate_m:.4f} m > {self.max_ate_m:g} m")
        if self.max_drift_pct is not None:
            if m.drift_pct is None:
                out.append(f"drift unknown (path too short) with max {self.max_drift_pct:g} %")
            elif not m.drift_pct <= self.max_drift_pct:
                out.append(f"drift {m.drift_pct:.3f} % > {self.max_drift_pct:g} %")
        if self.max_scale_err_pct is not None:
            if m.scale_err_pct is None:
                out.append("scale error unknown (the estimate does not move) with max "
                           f"{self.max_scale_err_pct:g} %")
            elif not abs(m.scale_err_pct) <= self.max_scale_err_pct:
                out.append(f"scale error {m.scale_err_pct:+.2f} % beyond +/-{self.max_scale_err_pct:g} %")
        if self.max_lost is not None and m.lost > self.max_lost:
            out.append(f"lost {m.lost} > {self.max_lost}")
        if self.min_inlier_pct is not None and not (m.inlier_pct >= self.min_inlier_pct):
            out.append(f"inliers {m.inlier_pct:.1f} % < {self.min_inlier_pct:g} %")
        return out


# --------------------------------------------------------------------------------------------------
# --set: scene keys and VO keys


def split_assignments(assignments: Sequence[str], *, scenes: bool = True) -> tuple[list[str], list[str]]:
    """Split ``--set`` assignments into (scene, VO configuration) ones by their first key.

    ``scene.KEY=V`` and ``vo.KEY=V`` name the side explicitly; otherwise the first part of the key
    decides (``rig.baseline_m`` -> scene, ``frontend.grid_cell_px`` -> VO). ``seed`` exists on both
    sides and must be prefixed. With ``scenes=False`` (``--dataset``) a scene key is an error.
    """
    from synth.scene import DEFAULTS
    from vo.config import VOConfig
    from vo.overrides import parse_assignment

    vo_keys = set(VOConfig().to_dict())
    scene_keys = set(DEFAULTS) | {"world", "trajectory"}
    scene_sets: list[str] = []
    vo_sets: list[str] = []
    for text in assignments:
        key, _ = parse_assignment(text)
        head, _, rest = key.partition(".")
        if head in ("scene", "vo") and rest:
            side, stripped = head, text.split(".", 1)[1]
        elif head in vo_keys and head in scene_keys:
            raise InputError(f"--set {key}: both a scene and a VO key; write scene.{key} or vo.{key}")
        elif head in vo_keys:
            side, stripped = "vo", text
        elif head in scene_keys:
            side, stripped = "scene", text
        else:
            raise InputError(
                f"--set {key}: unknown key {head!r} (scene keys: {', '.join(sorted(scene_keys))}; "
                f"VO keys: {', '.join(sorted(vo_keys))})"
            )
        if side == "scene" and not scenes:
            raise InputError(f"--set {key}: a scene key, but --dataset renders nothing")
        (scene_sets if side == "scene" else vo_sets).append(stripped)
    return scene_sets, vo_sets


# --------------------------------------------------------------------------------------------------
# Render cache


def default_cache_dir() -> Path:
    """``$SYNTHVO_CACHE``, else ``$XDG_CACHE_HOME/synthvo``, else ``~/.cache/synthvo``; plus ``/validate``."""
    base = os.environ.get("SYNTHVO_CACHE") or os.environ.get("XDG_CACHE_HOME")
    root = Path(base) if base else Path.home() / ".cache"
    return (root if os.environ.get("SYNTHVO_CACHE") else root / "synthvo") / "validate"


def renderer_code_hash() -> str:
    """SHA-256 of the renderer's source (``synth/*.py`` and the KITTI writers in
    ``vo/kitti_format.py``): a render cached by an older renderer of the same version is not reused."""
    import synth
    import vo.kitti_format

    h = hashlib.sha256()
    files = sorted(Path(synth.__file__).parent.glob("*.py")) + [Path(vo.kitti_format.__file__)]
    for p in files:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def scene_cache_key(scene, overrides: Sequence[str] = ()) -> str:
    """Content hash of what a render depends on: the resolved scene (without its ``validate:``
    section, which the renderer does not read), the bytes of every texture file it names, the
    ``--set`` overrides, the project version and the renderer's source (``renderer_code_hash``).
    16 hex digits of SHA-256."""
    from synth.writer import sha256_file

    resolved = {k: v for k, v in scene.resolved.items() if k != "validate"}
    textures = {}
    for name, path in sorted((resolved.get("world", {}).get("texture_files") or {}).items()):
        p = Path(path).expanduser()
        textures[name] = sha256_file(p) if p.is_file() else f"missing:{p}"
    doc = {"scene": resolved, "textures": textures, "overrides": list(overrides), "version": __version__,
           "renderer": renderer_code_hash()}
    text = json.dumps(doc, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


@dataclass(frozen=True)
class CachedRender:
    """A dataset root in the cache; ``rendered`` says whether this call rendered it."""

    root: Path
    key: str
    rendered: bool


def cached_root(cache_dir: str | os.PathLike, scene, overrides: Sequence[str] = ()) -> Path:
    """Where ``render_cached`` keeps this scene: ``CACHE/NAME-KEY``."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in scene.name)[:40] or "scene"
    return Path(cache_dir) / f"{safe}-{scene_cache_key(scene, overrides)}"


def render_cached(
    scene, cache_dir: str | os.PathLike, overrides: Sequence[str] = (), *, sequence: str = "00",
    quiet: bool = True, workers: int = 1,
) -> CachedRender:
    """Render ``scene`` into the cache unless it is there already (a complete render has its
    ``manifest.json``). The render goes to a private temporary folder that is renamed into place
    when finished, so an interrupted render leaves nothing that looks complete, and two processes
    rendering the same scene at once both end with one complete copy."""
    from synth.writer import render_sequence

    root = cached_root(cache_dir, scene, overrides)
    key = root.name.rsplit("-", 1)[-1]
    if (root / "manifest.json").is_file():
        log.info("%s: cached render %s", scene.source, root)
        return CachedRender(root, key, False)
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"--cache {root.parent}: cannot create: {e.strerror}") from None
    tmp = root.parent / f".{root.name}.{os.getpid()}.{time.monotonic_ns()}.tmp"
    log.info("%s: rendering %d frames into %s", scene.source, scene.frames, root)
    try:
        render_sequence(scene, tmp, sequence, quiet=quiet, workers=workers)
        if root.exists():  # an incomplete leftover (no manifest) or a render finished meanwhile
            if (root / "manifest.json").is_file():
                return CachedRender(root, key, True)
            shutil.rmtree(root, ignore_errors=True)
        try:
            os.rename(tmp, root)
        except OSError:
            if not (root / "manifest.json").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return CachedRender(root, key, True)


# --------------------------------------------------------------------------------------------------
# One run


@dataclass(frozen=True)
class RunMetrics:
    """What one VO run on one sequence gave, evaluated against its ground truth."""

    ate_m: float
    drift_pct: float | None
    scale_err_pct: float | None  # None: the estimate does not move (no scale to compare)
    lost: int
    frames: int
    inlier_pct: float
    fps: float | None
    runtime_s: float
    stats: dict[str, Any] = field(repr=False, compare=False)


def inlier_pct(stats: Mapping[str, Any]) -> float:
    """Mean over frames with tracked features of 100 * inliers / tracked (``SS_stats.json``)."""
    r = [f["inliers"] / f["tracked"] for f in stats["frames"] if f.get("tracked", 0) > 0]
    return 100.0 * float(np.mean(r)) if r else 0.0


def run_and_evaluate(
    root: str | os.PathLike, sequence: str, mode: str, config, *, faults=None, align: str = "se3",
    quiet: bool = True, frame_cache=None, prefetch: bool = True, cameras: tuple[int, int] = (0, 1),
) -> RunMetrics:
    """Run ``mode`` on ``ROOT/sequences/SS`` (through ``faults``, if any) and evaluate against
    ``ROOT/poses/SS.txt``. ``config``: a ``VOConfig`` (the faults' configuration assignments are the
    caller's business: ``effective_config``). ``frame_cache`` (``vo.dataset.FrameCache``) and
    ``prefetch`` (the estimators' background loading) change how the input is read, never the result.
    ``cameras``: the KITTI cameras to run on (``vo run --cameras``; mono_lidar takes the left one), the
    estimate moved to camera 0 as ``vo run`` writes it."""
    from vo.eval.align import DegenerateAlignment, sim3_scale
    from vo.eval.evaluate import evaluate
    from vo.eval.io import read_kitti_poses
    from vo.faults import apply_faults

    gt_path = Path(root) / "poses" / f"{sequence}.txt"
    if not gt_path.is_file():
        raise InputError(f"{gt_path}: no ground truth (vo validate needs poses/{sequence}.txt)")
    T_gt = read_kitti_poses(gt_path)
    # The estimator each mode runs, as `vo run` chooses it; it reads the dataset, never poses/.
    if mode == "mono_lidar":
        from vo.dataset import open_mono_lidar
        from vo.estimators.mono_lidar import run_mono_lidar

        opened = open_mono_lidar(root, sequence, frame_cache, camera=cameras[0])
        dataset = apply_faults(opened, faults)

        def run(ds):
            return run_mono_lidar(ds, config, quiet=quiet, prefetch=prefetch)
    else:
        from vo.dataset import open_sequence
        from vo.pipeline import run_sequence

        opened = open_sequence(root, sequence, frame_cache, cameras=tuple(cameras))
        dataset = apply_faults(opened, faults)

        def run(ds):
            return run_sequence(ds, config, mode, quiet=quiet, prefetch=prefetch)
    if len(T_gt) != len(dataset):
        raise InputError(f"{gt_path}: {len(T_gt)} poses for {len(dataset)} frames")
    t0 = time.perf_counter()
    result = run(dataset)
    wall_s = time.perf_counter() - t0
    stats = result.stats_dict()
    from vo.dataset import trajectory_in_camera_0

    T_est = trajectory_in_camera_0(opened, result.T_c0_ci)  # as vo run writes it
    try:
        ev = evaluate(T_gt, T_est, align)
    except DegenerateAlignment as e:
        # eval's advice names its own flags; vo validate has --align none (or the scene's validate.align)
        raise InputError(f"{gt_path}: {e.reason}; --align {align} needs a path that turns: "
                         "vo validate --align none (or validate: {align: none} in the scene file)") from None
    scale = sim3_scale(T_est[:, :3, 3], T_gt[:, :3, 3])
    totals = stats["totals"]
    return RunMetrics(
        ate_m=float(ev.ate.rmse),
        drift_pct=ev.rel["mean"]["t_err_pct"],
        scale_err_pct=None if not scale else 100.0 * (1.0 / scale - 1.0),
        lost=int(totals["lost_frames"]),
        frames=int(totals["frames"]),
        inlier_pct=inlier_pct(stats),
        fps=totals["frames_per_s"],
        runtime_s=float(totals["seconds"]) if totals.get("seconds") else wall_s,
        stats=stats,
    )


def effective_config(config_path, vo_sets: Sequence[str], faults=None):
    """The ``VOConfig`` of ``--config`` and ``--set``, then the faults' configuration assignments."""
    from vo.config import load_config

    extra = list(faults.config_assignments) if faults is not None else []
    return load_config(config_path, [*vo_sets, *extra])


# --------------------------------------------------------------------------------------------------
# Reports


@dataclass(frozen=True)
class CaseResult:
    """One row of the table: a (scene or dataset sequence, mode) and its verdict."""

    scene: str
    sequence: str
    mode: str
    thresholds: Thresholds
    metrics: RunMetrics | None
    failures: tuple[str, ...]
    error: str | None = None

    @property
    def passed(self) -> bool:
        return not self.failures and self.error is None


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown pipe table with padded columns (readable as plain text too)."""
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(header)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), sep, *(line(r) for r in rows)])


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


@dataclass(frozen=True)
class Report:
    results: tuple[CaseResult, ...]

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results)

    def table(self) -> str:
        header = ("scene", "seq", "mode", "ATE (m)", "drift (%)", "scale (%)", "lost", "inliers (%)", "fps",
                  "result")
        rows = []
        for r in self.results:
            m = r.metrics
            if r.error is not None:
                verdict = f"FAIL: error: {r.error}"
            elif r.failures:
                verdict = "FAIL: " + "; ".join(r.failures)
            else:
                verdict = "pass" if r.thresholds.any else "pass (no thresholds)"
            rows.append((
                r.scene, r.sequence, r.mode,
                _fmt(m and m.ate_m, ".4f"), _fmt(m and m.drift_pct, ".3f"),
                _fmt(m and m.scale_err_pct, "+.2f"),
                "-" if m is None else f"{m.lost}/{m.frames}",
                _fmt(m and m.inlier_pct, ".1f"), _fmt(m and m.fps, ".1f"), verdict,
            ))
        return markdown_table(header, rows)

    def summary_line(self) -> str:
        failed = sum(not r.passed for r in self.results)
        if not failed:
            return f"vo validate: all {len(self.results)} passed"
        return f"vo validate: {failed} of {len(self.results)} failed"


def _judge(scene: str, root, sequence: str, mode: str, thresholds: Thresholds, config, **kw) -> CaseResult:
    """Run ``mode`` on ``root``/``sequence`` (``run_and_evaluate`` with ``kw``) and judge it. Bad
    input (``InputError``) propagates (exit 2); any other exception is the VO breaking, recorded as
    this row's error."""
    try:
        m = run_and_evaluate(root, sequence, mode, config, **kw)
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - a crash of the estimator is a validation failure
        log.exception("%s %s: the run failed", scene, mode)
        return CaseResult(scene, sequence, mode, thresholds, None, (), f"{type(e).__name__}: {e}")
    return CaseResult(scene, sequence, mode, thresholds, m, tuple(thresholds.failures(m)))


@dataclass(frozen=True)
class ScenePlan:
    """A scene file resolved for validation: the scene, its overrides, modes, alignment, thresholds."""

    scene: Any
    overrides: tuple[str, ...]
    modes: tuple[str, ...]
    align: str
    thresholds: dict[str, Thresholds]


def plan_scene(
    path: str | os.PathLike, scene_sets: Sequence[str] = (), *, modes: Sequence[str] | None = None,
    cli_thresholds: Thresholds = Thresholds(), seed: int | None = None, frames: int | None = None,
) -> ScenePlan:
    """Load and validate a scene file (``InputError`` on any problem) and resolve what to run."""
    from synth.scene import load_scene

    scene = load_scene(path, list(scene_sets), seed=seed, frames=frames)
    section = scene.resolved.get("validate") or {}
    chosen = tuple(modes) if modes else tuple(section.get("modes") or ("stereo",))
    base = Thresholds.from_mapping(section)
    per_mode = section.get("per_mode") or {}
    thresholds = {
        m: base.replaced_by(Thresholds.from_mapping(per_mode.get(m))).replaced_by(cli_thresholds)
        for m in chosen
    }
    return ScenePlan(scene, tuple(scene_sets), chosen, section.get("align", "se3"), thresholds)


def validate_scenes(
    paths: Sequence[str | os.PathLike],
    *,
    modes: Sequence[str] | None = None,
    config_path=None,
    assignments: Sequence[str] = (),
    thresholds: Thresholds = Thresholds(),
    cache_dir: str | os.PathLike | None = None,
    faults=None,
    align: str | None = None,
    quiet: bool = True,
) -> Report:
    """Render (cached), run and judge every scene file in every mode. Every scene file and the
    configuration are checked before anything is rendered."""
    scene_sets, vo_sets = split_assignments(assignments)
    config = effective_config(config_path, vo_sets, faults)
    plans = [plan_scene(p, scene_sets, modes=modes, cli_thresholds=thresholds) for p in paths]
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    results = []
    for plan in plans:
        root = render_cached(plan.scene, cache, plan.overrides, quiet=quiet).root
        for mode in plan.modes:
            results.append(_judge(
                plan.scene.name, root, "00", mode, plan.thresholds[mode], config,
                faults=faults, align=align or plan.align, quiet=quiet,
            ))
    return Report(tuple(results))


def dataset_sequences(root: str | os.PathLike) -> list[str]:
    """The sequences of a dataset root that have ground truth (``poses/SS.txt``), sorted."""
    seq_root = Path(root) / "sequences"
    if not seq_root.is_dir():
        raise InputError(f"--dataset {root}: no sequences/ folder (KITTI odometry layout expected)")
    found = sorted(
        p.name for p in seq_root.iterdir()
        if p.is_dir() and (Path(root) / "poses" / f"{p.name}.txt").is_file()
    )
    if not found:
        raise InputError(f"--dataset {root}: no sequence has ground truth (poses/SS.txt)")
    return found


def validate_dataset(
    root: str | os.PathLike,
    *,
    sequences: Sequence[str] | None = None,
    modes: Sequence[str] = ("stereo",),
    config_path=None,
    assignments: Sequence[str] = (),
    thresholds: Thresholds = Thresholds(),
    faults=None,
    align: str = "se3",
    quiet: bool = True,
    cameras: tuple[int, int] = (0, 1),
) -> Report:
    """Run and judge an existing dataset (rendered or real KITTI) in every mode; thresholds from
    the command line only. ``cameras``: the KITTI cameras to run on (``run_and_evaluate``)."""
    from vo.kitti_format import check_sequence_name

    _, vo_sets = split_assignments(assignments, scenes=False)
    config = effective_config(config_path, vo_sets, faults)
    seqs = [check_sequence_name(s) for s in sequences] if sequences else dataset_sequences(root)
    name = Path(root).resolve().name
    results = []
    for seq in seqs:
        for mode in modes:
            results.append(_judge(
                name, root, seq, mode, thresholds, config, faults=faults, align=align, quiet=quiet,
                cameras=cameras,
            ))
    return Report(tuple(results))
