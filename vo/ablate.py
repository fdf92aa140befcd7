"""``vo ablate``: parameter sweeps over scenes, scene seeds, modes and repeats, on Dask distributed.

A spec (YAML, docs/validate.md) names scenes, scene seeds, modes, repeats and a grid of VO
configuration keys. ``plan_sweep`` checks all of it (every scene, every configuration of the grid)
before anything runs and expands it into ``Run``s; ``run_sweep`` renders each (scene, seed) once as
a task on the cluster (into a render cache that every worker sees, ``vo.validate.render_cached``),
runs every ``Run`` as a task that depends on its render, and records each result as it arrives:

- ``DIR/runs.jsonl``: the journal, one JSON line per finished run, appended and flushed to the
  operating system as it arrives (so Ctrl-C, a crash or a kill of the process loses nothing
  finished; not fsync'd: on a busy disk each fsync cost up to a second, more than a short run); a
  re-run skips the runs it holds without an error and runs the others again;
- ``DIR/runs.csv``: the journal as a table (one row per run, the latest row of a run), rewritten
  atomically during the sweep (at most every ``CSV_REWRITE_S``) and at its end;
- ``DIR/summary.md``: per scene, mean and sample standard deviation per parameter set in the
  literature's layout (Method, RMS ATE (m), RMS ATE stddev, Runtime (s), Runtime stddev);
- ``DIR/plots/``: per scene, box plots of ATE and runtime per method (every sweep); ATE against each
  swept parameter (mean and standard deviation over the runs), and a heat map of the mean ATE for
  two-parameter grids.

Repeats differ in the VO's seed (``seed`` = the repeat index) and, with ``input_noise_dn > 0`` (the
default, +-1 gray level), in seeded integer noise added to the images (``vo.faults``, the
perturbation of the stability benchmark), so that the spread of the repeats says how much the result
depends on a pixel. With ``input_noise_dn: 0`` only the VO seed differs.

The swept columns hold the values that ran: the effective value the run's ``SS_stats.json``
records (its ``effective`` section, e.g. the grid cell side that ran), else the configured one; the
requested value is kept beside it (``KEY.requested``).
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import logging
import math
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vo.errors import InputError

log = logging.getLogger(__name__)

SPEC_KEYS = ("name", "scenes", "datasets", "seeds", "modes", "repeats", "config", "set", "grid", "align",
             "input_noise_dn", "sequence")
SCENE_KEYS = ("path", "name", "set")
DATASET_KEYS = ("path", "name")
MODES = ("stereo", "descriptor", "mono_lidar")
METRIC_COLUMNS = ("ate_rmse_m", "drift_pct", "scale_err_pct", "lost_frames", "frames", "inlier_pct",
                  "runtime_s", "error")


# --------------------------------------------------------------------------------------------------
# The spec


@dataclass(frozen=True)
class SceneEntry:
    label: str
    path: str
    overrides: tuple[str, ...]


@dataclass(frozen=True)
class DatasetEntry:
    """An existing dataset root (rendered or real KITTI, with ground truth) the sweep runs on as it is."""

    label: str
    path: str


@dataclass(frozen=True)
class Run:
    """One VO run of the sweep; ``run_id`` names it in the journal."""

    run_id: str
    scene: str
    seed: int | None  # None: a dataset's run (nothing is rendered)
    mode: str
    params: tuple[tuple[str, Any], ...]
    repeat: int

    @property
    def method(self) -> str:
        """The parameter set as the summary names it: the mode and the swept values."""
        return " ".join([self.mode, *(f"{k.rsplit('.', 1)[-1]}={_text(v)}" for k, v in self.params)])


@dataclass(frozen=True)
class Sweep:
    """A checked, expanded spec."""

    name: str
    spec_path: Path
    scenes: tuple[SceneEntry, ...]
    seeds: dict[str, tuple[int, ...]]
    modes: tuple[str, ...]
    repeats: int
    config_path: str | None
    assignments: tuple[str, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    align: str
    input_noise_dn: int
    sequence: str
    scene_objects: dict[tuple[str, int], Any] = field(repr=False, compare=False, default_factory=dict)
    runs: tuple[Run, ...] = ()
    datasets: tuple[DatasetEntry, ...] = ()

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    def fingerprint(self) -> dict[str, Any]:
        """What a results folder belongs to (spec.json): everything that changes a run's result."""
        from vo.validate import scene_cache_key

        return {
            "name": self.name,
            "scenes": {f"{label}/seed={seed}": scene_cache_key(sc, self._overrides(label))
                       for (label, seed), sc in sorted(self.scene_objects.items())},
            "datasets": {d.label: dataset_fingerprint(d.path, self.sequence) for d in self.datasets},
            "modes": list(self.modes),
            "repeats": self.repeats,
            "config": self.base_config_dict(),
            "grid": [[k, list(v)] for k, v in self.grid],
            "align": self.align,
            "input_noise_dn": self.input_noise_dn,
            "sequence": self.sequence,
        }

    def _overrides(self, label: str) -> tuple[str, ...]:
        return next(s.overrides for s in self.scenes if s.label == label)

    def base_config_dict(self) -> dict[str, Any]:
        from vo.config import load_config

        return load_config(self.config_path, list(self.assignments)).to_dict()

    def run_assignments(self, run: Run) -> list[str]:
        """The ``--set`` assignments of one run: the spec's, the grid point's, the repeat's VO seed."""
        return [*self.assignments, *(f"{k}={_yaml_value(v)}" for k, v in run.params), f"seed={run.repeat}"]


def _text(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


def _yaml_value(v: Any) -> str:
    """A value as ``--set`` parses it back (YAML flow style)."""
    import yaml

    return yaml.safe_dump(v, default_flow_style=True, width=10**6).strip().removesuffix("...").strip()


MAX_RUNS = 100_000
"""The most runs one spec may plan (every run is journaled, and its row kept in memory)."""


def _need(cond: bool, source: str, key: str, what: str) -> None:
    if not cond:
        raise InputError(f"{source}: {key}: {what}")


def load_spec(path: str | os.PathLike) -> Sweep:
    """Read and check an ablation spec; every scene is loaded (with each seed) and every
    configuration of the grid built, so that a bad key fails now (exit 2), not mid-sweep."""
    from synth.scene import _read_yaml, load_scene  # the scene files' strict reader (no key twice)
    from vo.config import load_config
    from vo.validate import split_assignments

    p = Path(path)
    src = str(p)
    doc = _read_yaml(p, "", src)
    for k in doc:
        _need(k in SPEC_KEYS, src, str(k), f"unknown key (known: {', '.join(SPEC_KEYS)})")
    for k in ("scenes", "datasets"):
        _need(doc.get(k) is None or isinstance(doc[k], list), src, k, "expected a list")
    _need(bool(doc.get("scenes")) or bool(doc.get("datasets")), src, "scenes",
          "expected a non-empty list (or datasets: existing dataset roots)")

    def rel(x: str) -> str:
        q = Path(x).expanduser()
        return str(q if q.is_absolute() else p.parent / q)

    def entries(section: str, known: tuple[str, ...], what: str):
        """(key, item) of each entry of ``section``: a path, or a mapping of ``known`` keys with one."""
        for i, item in enumerate(doc.get(section) or []):
            key = f"{section}[{i}]"
            if isinstance(item, str):
                item = {"path": item}
            _need(isinstance(item, dict) and isinstance(item.get("path"), str), src, key, f"expected {what}")
            for k in item:
                _need(k in known, src, f"{key}.{k}", f"unknown key (known: {', '.join(known)})")
            yield key, item

    scenes: list[SceneEntry] = []
    for key, item in entries("scenes", SCENE_KEYS, "a scene file or {path, name, set}"):
        sets = item.get("set", [])
        _need(isinstance(sets, list) and all(isinstance(s, str) for s in sets), src, f"{key}.set",
              "expected a list of KEY=VALUE strings")
        scenes.append(SceneEntry(str(item.get("name") or ""), rel(item["path"]), tuple(sets)))
    datasets: list[DatasetEntry] = []
    for _, item in entries("datasets", DATASET_KEYS, "a dataset root or {path, name}"):
        path = rel(item["path"])
        datasets.append(DatasetEntry(str(item.get("name") or Path(path).resolve().name), path))

    seeds_doc = doc.get("seeds")
    if seeds_doc is not None:
        _need(isinstance(seeds_doc, list) and seeds_doc and all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_doc),
            src, "seeds", "expected a non-empty list of integers >= 0")
        _need(len(set(seeds_doc)) == len(seeds_doc), src, "seeds", "a seed is listed twice")
    modes = doc.get("modes", ["stereo"])
    _need(isinstance(modes, list) and modes and all(m in MODES for m in modes), src, "modes",
          f"expected a non-empty list of {', '.join(MODES)}")
    repeats = doc.get("repeats", 5)
    _need(isinstance(repeats, int) and not isinstance(repeats, bool) and repeats >= 1, src, "repeats",
          "expected an integer >= 1")
    noise = doc.get("input_noise_dn", 1)
    _need(isinstance(noise, int) and not isinstance(noise, bool) and 0 <= noise <= 64, src,
          "input_noise_dn", "expected an integer in 0..64 (gray levels)")
    align = doc.get("align", "se3")
    _need(align in ("se3", "sim3", "none"), src, "align", "expected se3, sim3 or none")
    sequence = doc.get("sequence", "00")
    _need(isinstance(sequence, str) and len(sequence) == 2 and sequence.isdigit(), src, "sequence",
          f"expected two digits in quotes such as \"00\", got {sequence!r}")
    config_path = rel(doc["config"]) if doc.get("config") is not None else None
    assignments = doc.get("set", [])
    _need(isinstance(assignments, list) and all(isinstance(s, str) for s in assignments), src, "set",
          "expected a list of KEY=VALUE strings (VO configuration)")
    grid_doc = doc.get("grid") or {}
    _need(isinstance(grid_doc, dict), src, "grid", "expected a mapping of VO key -> list of values")
    grid = []
    for k, values in grid_doc.items():
        _need(isinstance(values, list) and values, src, f"grid.{k}", "expected a non-empty list of values")
        texts = [_text(v) for v in values]
        twice = [t for t in texts if texts.count(t) > 1]
        _need(not twice, src, f"grid.{k}", f"value {twice[0] if twice else ''} listed twice (a run is named "
              "by its values)")
        grid.append((str(k), tuple(values)))
    # VO side: every point of the grid must give a valid configuration.
    scene_sets, _ = split_assignments(list(assignments))
    if scene_sets:
        key = scene_sets[0].split("=", 1)[0]
        raise InputError(f"{src}: set: {key!r} is a scene key: put it in scenes[i].set")
    for point in itertools.product(*(v for _, v in grid)):
        extra = [f"{k}={_yaml_value(v)}" for (k, _), v in zip(grid, point, strict=True)]
        try:
            load_config(config_path, [*assignments, *extra])
        except InputError as e:
            raise InputError(f"{src}: grid point {', '.join(extra) or '(none)'}: {e}") from None

    # Scene side: each (scene, seed) loaded and validated now.
    scene_objects: dict[tuple[str, int], Any] = {}
    seeds: dict[str, tuple[int, ...]] = {}
    labelled: list[SceneEntry] = []
    for entry in scenes:
        first = load_scene(entry.path, list(entry.overrides))
        label = entry.label or first.name
        _need(label not in seeds, src, "scenes", f"two scenes are labelled {label!r}; give them names")
        _need(label not in {d.label for d in datasets}, src, "datasets",
              f"a dataset and a scene are labelled {label!r}; give them names")
        entry = SceneEntry(label, entry.path, entry.overrides)
        labelled.append(entry)
        seeds[label] = tuple(seeds_doc) if seeds_doc is not None else (first.seed,)
        for s in seeds[label]:
            scene_objects[(label, s)] = first if s == first.seed else load_scene(
                entry.path, list(entry.overrides), seed=s)

    labels = [d.label for d in datasets]
    twice = [x for x in labels if labels.count(x) > 1]
    _need(not twice, src, "datasets",
          f"two datasets are labelled {twice[0] if twice else ''!r}; give them names")
    for i, d in enumerate(datasets):
        check_dataset(d.path, sequence, tuple(dict.fromkeys(modes)), f"{src}: datasets[{i}]")

    sweep = Sweep(
        name=str(doc.get("name") or p.stem), spec_path=p, scenes=tuple(labelled), seeds=seeds,
        modes=tuple(dict.fromkeys(modes)), repeats=repeats, config_path=config_path,
        assignments=tuple(assignments), grid=tuple(grid), align=align, input_noise_dn=int(noise),
        sequence=sequence, scene_objects=scene_objects, datasets=tuple(datasets),
    )
    # What the runs run on: each (scene, seed), named with its seed, then each dataset, as it is.
    sources = [(e.label, seed, f"{e.label}/seed={seed}")
               for e in sweep.scenes for seed in sweep.seeds[e.label]]
    sources += [(d.label, None, d.label) for d in sweep.datasets]
    n_points = math.prod(len(v) for _, v in grid)
    total = len(sources) * len(sweep.modes) * n_points * repeats
    _need(total <= MAX_RUNS, src, "repeats and grid",
          f"the plan has {total} runs ((scenes x seeds + datasets) x modes x grid points x repeats "
          f"{repeats}), more than {MAX_RUNS}: split the sweep")
    runs = []
    for label, seed, prefix in sources:
        for mode in sweep.modes:
            for point in itertools.product(*(v for _, v in grid)):
                params = tuple((k, v) for (k, _), v in zip(grid, point, strict=True))
                pstr = ",".join(f"{k}={_text(v)}" for k, v in params)
                for r in range(repeats):
                    runs.append(Run(f"{prefix}/{mode}/{pstr or '-'}/r{r}", label, seed, mode, params, r))
    return _with_runs(sweep, tuple(runs))


def check_dataset(root: str, sequence: str, modes: Sequence[str], where: str) -> None:
    """``InputError`` (exit 2, naming ``where``) unless ``root`` opens for every mode and has ground
    truth: a spec's dataset fails now, not on every run."""
    from vo.dataset import open_mono_lidar, open_sequence

    gt = Path(root) / "poses" / f"{sequence}.txt"
    try:
        if not gt.is_file():
            raise InputError(f"{gt}: no ground truth (an ablation scores every run against it)")
        if any(m != "mono_lidar" for m in modes):
            open_sequence(root, sequence)
        if "mono_lidar" in modes:
            open_mono_lidar(root, sequence)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


def dataset_fingerprint(root: str, sequence: str) -> dict[str, Any]:
    """What identifies a spec's dataset in spec.json: its folder, and the SHA-256 of its ground truth,
    calib.txt and times.txt (the images are not hashed: a sweep over thousands of frames would read
    them all first)."""
    seq = Path(root).resolve() / "sequences" / sequence
    files = {"poses": Path(root).resolve() / "poses" / f"{sequence}.txt", "calib": seq / "calib.txt",
             "times": seq / "times.txt"}
    sha = {k: hashlib.sha256(f.read_bytes()).hexdigest() if f.is_file() else None for k, f in files.items()}
    return {"path": str(Path(root).resolve()), **sha}


def _with_runs(sweep: Sweep, runs: tuple[Run, ...]) -> Sweep:
    import dataclasses

    return dataclasses.replace(sweep, runs=runs)


# --------------------------------------------------------------------------------------------------
# Tasks (run on the workers)


def render_task(scene, overrides: Sequence[str], cache_dir: str, sequence: str) -> str:
    """Render one (scene, seed) into the shared cache (nothing when it is there); its root.

    The render runs in a child process (``python -m vo.ablate render``): OpenGL rendering holds the
    GIL for long stretches, and a worker whose event loop cannot answer the scheduler's heartbeats
    for 5 minutes is restarted, its render lost (seen with 150 full-resolution frames on a loaded
    machine). The child reads the resolved scene (``scene.yaml``), which gives the same scene.
    """
    import subprocess
    import sys
    import tempfile

    from synth.scene import dump_resolved
    from vo.validate import cached_root

    root = cached_root(cache_dir, scene, overrides)
    if (root / "manifest.json").is_file():
        return str(root)
    with tempfile.TemporaryDirectory(prefix="vo_ablate_render_") as tmp:
        path = Path(tmp) / "scene.yaml"
        path.write_text(dump_resolved(scene))
        cmd = [sys.executable, "-m", "vo.ablate", "render", str(path), cache_dir, json.dumps(list(overrides)),
               sequence]
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not (root / "manifest.json").is_file():
        lines = (proc.stderr or proc.stdout or "").strip().splitlines()
        why = lines[-1] if lines else f"exit code {proc.returncode}"
        raise RuntimeError(f"rendering {scene.name} (seed {scene.seed}) failed: {why}")
    return str(root)


def _render_main(argv: Sequence[str]) -> int:
    """``python -m vo.ablate render SCENE.yaml CACHE OVERRIDES_JSON SEQUENCE`` (``render_task``'s child)."""
    from synth.scene import load_scene
    from vo.validate import render_cached

    scene_path, cache_dir, overrides, sequence = argv
    render_cached(load_scene(scene_path), cache_dir, json.loads(overrides), sequence=sequence, quiet=True)
    return 0


def lookup(doc: Mapping[str, Any], dotted: str) -> Any:
    node: Any = doc
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def effective_value(stats: Mapping[str, Any], key: str) -> Any:
    """The value of a dotted configuration key that ran: the stats' ``effective`` section when it
    records the key, else the resolved configuration."""
    v = lookup(stats.get("effective") or {}, key)
    return v if v is not None else lookup(stats.get("config") or {}, key)


@dataclass(frozen=True)
class RunSettings:
    """How one run uses its process; never what it computes (the poses are the same byte for byte).

    ``cv_threads``: OpenCV's threads (None: OpenCV's default, the CPU count); ``prefetch``: the next
    frame is read in a background thread beside the estimator (as ``vo run`` does); ``frame_cache``:
    decoded images and scans come from this process's ``FrameCache`` (``FRAME_CACHE_MB``), shared by
    the runs of a (scene, seed) that land on the same worker.
    """

    cv_threads: int | None = None
    prefetch: bool = True
    frame_cache: bool = False


VO_RUN = RunSettings()
"""What ``vo run`` does: OpenCV's default threads, background loading, every file decoded per run."""

FRAME_CACHE_MB = 512
"""The frame cache of one worker process (MiB; at most a quarter of the worker's memory limit): a
40-frame half-KITTI stereo sequence takes 9 MiB, 150 full-resolution frames 140 MiB, a 124k-point
LIDAR scan 2 MiB per frame."""

_frame_cache = None


def process_frame_cache():
    """This process's ``vo.dataset.FrameCache`` (created on first use)."""
    global _frame_cache
    if _frame_cache is None:
        from vo.dataset import FrameCache

        budget = FRAME_CACHE_MB * 2**20
        try:
            from distributed import get_worker

            limit = get_worker().memory_manager.memory_limit
            if limit:
                budget = min(budget, int(limit) // 4)
        except (ImportError, ValueError, AttributeError):
            pass
        _frame_cache = FrameCache(budget)
    return _frame_cache


def settings_for(cores: int, busy: int) -> RunSettings:
    """A worker's settings on a host of ``cores`` cores where the workers run ``busy`` threads in
    all: OpenCV gets cores // busy threads (at least 1); the background loading thread only when a
    core is left over (else it competes with the other workers' estimators for the same cores);
    decoded frames cached (every run of a (scene, seed) reads the same files)."""
    busy = max(1, int(busy))
    return RunSettings(cv_threads=max(1, cores // busy), prefetch=cores > busy, frame_cache=True)


def worker_settings(host_threads: Mapping[str, int] | None = None) -> RunSettings:
    """``settings_for`` this Dask worker: its host's cores (its CPU affinity) and the threads of all
    the workers on its host (``host_threads``: host -> worker threads, from the scheduler when the
    sweep started; a host it does not name counts this worker's threads)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    busy = 1
    try:
        from distributed import get_worker
        from distributed.comm import get_address_host

        w = get_worker()
        busy = (host_threads or {}).get(get_address_host(w.address)) or w.state.nthreads
    except (ImportError, ValueError, AttributeError):
        pass
    return settings_for(cores, busy)


def host_threads_of(client) -> dict[str, int]:
    """host -> the threads of all the scheduler's workers on that host."""
    from distributed.comm import get_address_host

    out: dict[str, int] = {}
    for addr, w in client.scheduler_info().get("workers", {}).items():
        host = get_address_host(addr)
        out[host] = out.get(host, 0) + int(w.get("nthreads") or 1)
    return out


def run_task(run: Run, root: str, assignments: Sequence[str], config_path: str | None, align: str,
             input_noise_dn: int, sequence: str, settings: RunSettings | None = None,
             host_threads: Mapping[str, int] | None = None) -> dict[str, Any]:
    """One run: configuration, seeded input noise, VO, evaluation. Never raises: a failure is a row
    with its error. ``settings`` (``RunSettings``): None on a Dask worker, ``worker_settings``."""
    import dataclasses

    row: dict[str, Any] = {"run_id": run.run_id, "scene": run.scene, "seed": run.seed, "mode": run.mode,
                           "repeat": run.repeat, "vo_seed": run.repeat, "input_noise_dn": input_noise_dn,
                           "noise_seed": run.repeat}
    for k, v in run.params:
        row[k] = v
        row[f"{k}.requested"] = v
    t0 = time.perf_counter()
    try:
        settings = settings or worker_settings(host_threads)
        if settings.cv_threads is not None:
            import cv2

            cv2.setNumThreads(int(settings.cv_threads))
        from vo.config import load_config
        from vo.faults import Faults
        from vo.validate import run_and_evaluate

        config = load_config(config_path, list(assignments))
        faults = dataclasses.replace(Faults(), input_noise_dn=input_noise_dn, noise_seed=run.repeat)
        m = run_and_evaluate(root, sequence, run.mode, config, faults=faults, align=align,
                             frame_cache=process_frame_cache() if settings.frame_cache else None,
                             prefetch=settings.prefetch)
        for k, _ in run.params:
            row[k] = effective_value(m.stats, k)
        row.update(ate_rmse_m=m.ate_m, drift_pct=m.drift_pct, scale_err_pct=m.scale_err_pct,
                   lost_frames=m.lost, frames=m.frames, inlier_pct=m.inlier_pct, runtime_s=m.runtime_s,
                   error=None)
    except Exception as e:  # noqa: BLE001 - recorded in the row; the sweep goes on
        log.warning("%s failed: %s: %s", run.run_id, type(e).__name__, e)
        row.update({c: None for c in METRIC_COLUMNS})
        row["error"] = f"{type(e).__name__}: {e}"
        row["runtime_s"] = time.perf_counter() - t0
    return row


# --------------------------------------------------------------------------------------------------
# Journal and outputs


def read_journal(path: Path) -> dict[str, dict[str, Any]]:
    """run_id -> its latest row. A last line cut short (a crash while writing it) is ignored."""
    rows: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return rows
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                log.warning("%s:%d: incomplete record ignored", path, lineno)
                continue
            if isinstance(row, dict) and "run_id" in row:
                rows[row["run_id"]] = row
    return rows


class Journal:
    """Append-only record of finished runs (``runs.jsonl``), each line flushed to the OS."""

    def __init__(self, path: Path):
        self.path = path
        if path.is_file():  # drop a last line cut short by a crash, so the next record starts clean
            data = path.read_bytes()
            if data and not data.endswith(b"\n"):
                with open(path, "r+b") as f:
                    f.truncate(data.rfind(b"\n") + 1)
        self.f = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()

    def append(self, row: Mapping[str, Any]) -> None:
        self.f.write(json.dumps(row, sort_keys=False, default=str) + "\n")
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def csv_columns(sweep: Sweep) -> list[str]:
    cols = ["run_id", "scene", "seed", "mode", "repeat", "vo_seed", "input_noise_dn", "noise_seed"]
    for k in sweep.grid_keys:
        cols += [k, f"{k}.requested"]
    return cols + list(METRIC_COLUMNS)


def ordered_rows(sweep: Sweep, rows: Mapping[str, Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows of this sweep's runs, in the plan's order."""
    return [rows[r.run_id] for r in sweep.runs if r.run_id in rows]


def format_csv(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=csv_columns(sweep), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buf.getvalue()


def _mean_std(x: Sequence[float]) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation (ddof 1); the deviation of a single value is None (not
    defined: one run says nothing about the spread), shown as "-"."""
    import numpy as np

    if not x:
        return None, None
    a = np.asarray(x, dtype=float)
    return float(a.mean()), (float(a.std(ddof=1)) if a.size > 1 else None)


def _method_of(sweep: Sweep, row: Mapping[str, Any]) -> str:
    """The parameter set of a row, named by its effective values."""
    return " ".join([row["mode"], *(f"{k.rsplit('.', 1)[-1]}={_text(row.get(k))}" for k in sweep.grid_keys)])


def summary_tables(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> dict[str, list[tuple]]:
    """scene -> [(method, runs, failed, ate mean, ate std, runtime mean, runtime std)] in plan order."""
    out: dict[str, list[tuple]] = {}
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["scene"], _method_of(sweep, row)), []).append(row)
    for (scene, method), g in groups.items():
        ok = [r for r in g if not r.get("error")]
        am, asd = _mean_std([r["ate_rmse_m"] for r in ok])
        rm, rsd = _mean_std([r["runtime_s"] for r in ok])
        out.setdefault(scene, []).append((method, len(g), len(g) - len(ok), am, asd, rm, rsd))
    return out


def format_summary(sweep: Sweep, rows: Sequence[Mapping[str, Any]], *, total: int) -> str:
    from vo.validate import markdown_table

    def f(x):
        return "-" if x is None else f"{x:.4f}"

    seeds = ", ".join(f"{k}: {list(v)}" for k, v in sweep.seeds.items())
    lines = [
        f"# Ablation {sweep.name}",
        "",
        f"{len(rows)} of {total} runs recorded; scene seeds {seeds}; {sweep.repeats} repeats per "
        f"parameter set and seed (VO seed = repeat; input noise +-{sweep.input_noise_dn} gray levels, "
        f"seeded by the repeat); alignment {sweep.align}. Mean and sample standard deviation over "
        "seeds and repeats (- for a single run); failed runs are counted, not averaged. Parameters are "
        "the values that ran.",
        "",
    ]
    for scene, table in summary_tables(sweep, rows).items():
        lines += [f"## {scene}", ""]
        body = [(m, str(n), str(nf), f(am), f(asd), f(rm), f(rsd)) for m, n, nf, am, asd, rm, rsd in table]
        lines += [markdown_table(("Method", "Runs", "Failed", "RMS ATE (m)", "RMS ATE stddev", "Runtime (s)",
                                  "Runtime stddev"), body), ""]
    failed = [r for r in rows if r.get("error")]
    if failed:
        lines += ["## Failed runs", ""] + [f"- `{r['run_id']}`: {r['error']}" for r in failed] + [""]
    return "\n".join(lines)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _distinct(values) -> list[Any]:
    """The distinct values, sorted (numerically when all are numbers, else by their text)."""
    out = [json.loads(x) for x in {json.dumps(v) for v in values}]
    return sorted(out) if _numeric(out) else sorted(out, key=_text)


def _savefig_atomic(fig, path: Path) -> None:
    from vo.eval.io import write_bytes_atomic

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes_atomic(path, buf.getvalue())


def _finish_figure(fig, path: Path, plt) -> Path:
    """Lay out, write atomically and close ``fig``; its path."""
    fig.tight_layout()
    _savefig_atomic(fig, path)
    plt.close(fig)
    return path


def _write_box_plots(sweep: Sweep, ok: Sequence[Mapping[str, Any]], out_dir: Path, plt) -> list[Path]:
    """Per scene, the RMS ATE and the runtime of every run as one box per method (parameter set), the
    way repeated runs are shown in the literature (rpg_trajectory_evaluation): ``box_SCENE.png``."""
    written: list[Path] = []
    for scene in sorted({r["scene"] for r in ok}):
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for r in ok:
            if r["scene"] == scene:
                groups.setdefault(_method_of(sweep, r), []).append(r)
        names = list(groups)
        fig, axes = plt.subplots(1, 2, figsize=(max(6.4, 1.2 * len(names) + 3), 4.0))
        for ax, key, label in ((axes[0], "ate_rmse_m", "RMS ATE (m)"), (axes[1], "runtime_s", "runtime (s)")):
            data = [[float(r[key]) for r in groups[n] if r.get(key) is not None] for n in names]
            ax.boxplot(data, showmeans=True)
            ax.set_xticks(range(1, len(names) + 1), names, rotation=20 if len(names) > 3 else 0,
                          ha="right" if len(names) > 3 else "center", fontsize=8)
            ax.set_ylabel(label)
            ax.grid(True, axis="y", alpha=0.3)
        n_runs = sum(len(g) for g in groups.values())
        fig.suptitle(f"{sweep.name}: {scene}, {n_runs} runs (boxes: quartiles, triangles: means)")
        written.append(_finish_figure(fig, out_dir / f"box_{scene}.png", plt))
    return written


def write_plots(sweep: Sweep, rows: Sequence[Mapping[str, Any]], out_dir: Path) -> list[Path]:
    """ATE against each swept parameter (one line per scene and mode, mean +/- std over the runs,
    the other parameters pooled), and a heat map of the mean ATE per scene and mode for a
    two-parameter grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ok = [r for r in rows if not r.get("error") and r.get("ate_rmse_m") is not None]
    written: list[Path] = []
    if not ok:
        return written
    out_dir.mkdir(parents=True, exist_ok=True)
    written += _write_box_plots(sweep, ok, out_dir, plt)
    lines = sorted({(r["scene"], r["mode"]) for r in ok})
    for key in sweep.grid_keys:
        values = _distinct(r.get(key) for r in ok)
        numeric = _numeric(values)
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        for scene, mode in lines:
            xs, means, stds = [], [], []
            for i, v in enumerate(values):
                a = [r["ate_rmse_m"] for r in ok
                     if (r["scene"], r["mode"]) == (scene, mode) and r.get(key) == v]
                if a:
                    m, s = _mean_std(a)
                    xs.append(v if numeric else i)
                    means.append(m)
                    stds.append(0.0 if s is None else s)  # one run: a point without a bar
            ax.errorbar(xs, means, yerr=stds, marker="o", capsize=4, label=f"{scene} {mode}")
        if not numeric:
            ax.set_xticks(range(len(values)), [_text(v) for v in values])
        ax.set_xlabel(f"{key} (value that ran)")
        ax.set_ylabel("RMS ATE (m), mean +/- std")
        ax.set_title(f"{sweep.name}: ATE vs {key}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        written.append(_finish_figure(fig, out_dir / f"ate_vs_{key.replace('.', '_')}.png", plt))
    if len(sweep.grid) == 2:
        k1, k2 = sweep.grid_keys
        for scene, mode in lines:
            sel = [r for r in ok if (r["scene"], r["mode"]) == (scene, mode)]
            v1 = _distinct(r.get(k1) for r in sel)
            v2 = _distinct(r.get(k2) for r in sel)
            grid = np.full((len(v2), len(v1)), np.nan)
            for i, b in enumerate(v2):
                for j, a in enumerate(v1):
                    x = [r["ate_rmse_m"] for r in sel if r.get(k1) == a and r.get(k2) == b]
                    if x:
                        grid[i, j] = float(np.mean(x))
            fig, ax = plt.subplots(figsize=(6.4, 4.8))
            im = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
            ax.set_xticks(range(len(v1)), [_text(v) for v in v1])
            ax.set_yticks(range(len(v2)), [_text(v) for v in v2])
            for i in range(len(v2)):
                for j in range(len(v1)):
                    if math.isfinite(grid[i, j]):
                        ax.text(j, i, f"{grid[i, j]:.3f}", ha="center", va="center", color="w", fontsize=8)
            ax.set_xlabel(k1)
            ax.set_ylabel(k2)
            ax.set_title(f"{scene} {mode}: mean RMS ATE (m)")
            fig.colorbar(im, ax=ax)
            written.append(_finish_figure(fig, out_dir / f"heatmap_{scene}_{mode}.png", plt))
    return written


class _CsvRewriter:
    """runs.csv during a sweep: rewritten (atomically, in full) after a run when the last rewrite is
    at least ``CSV_REWRITE_S`` old, so a long sweep does not spend O(runs^2) rewriting it; the
    journal holds every run the moment it ends and ``write_outputs`` writes the final table."""

    def __init__(self, sweep: Sweep, path: Path):
        self.sweep, self.path, self.last = sweep, path, -math.inf

    def update(self, rows_by_id: Mapping[str, Mapping[str, Any]]) -> None:
        from vo.eval.io import write_text_atomic

        if time.monotonic() - self.last >= CSV_REWRITE_S:
            write_text_atomic(self.path, format_csv(self.sweep, ordered_rows(self.sweep, rows_by_id)))
            self.last = time.monotonic()


CSV_REWRITE_S = 2.0
"""Seconds between two rewrites of runs.csv during a sweep (it is written in full at the end)."""


def write_outputs(sweep: Sweep, out_dir: Path, rows_by_id: Mapping[str, Mapping[str, Any]]) -> None:
    """runs.csv, summary.md and the plots from the recorded rows (each file atomically)."""
    from vo.eval.io import write_text_atomic

    rows = ordered_rows(sweep, rows_by_id)
    write_text_atomic(out_dir / "runs.csv", format_csv(sweep, rows))
    write_text_atomic(out_dir / "summary.md", format_summary(sweep, rows, total=len(sweep.runs)))
    write_plots(sweep, rows, out_dir / "plots")


# --------------------------------------------------------------------------------------------------
# The sweep


def prepare_out_dir(sweep: Sweep, out_dir: str | os.PathLike, *, force: bool = False) -> Path:
    """Create DIR and its spec.json; refuse a DIR holding another spec's results (unless ``force``,
    which starts it afresh)."""
    from vo.eval.io import write_text_atomic

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: not a folder")
    fp = json.dumps(sweep.fingerprint(), sort_keys=True, indent=1, default=str) + "\n"
    spec_file = out / "spec.json"
    if spec_file.is_file() and spec_file.read_text() != fp:
        if not force:
            raise InputError(
                f"--out {out}: holds the results of another spec (spec.json differs); use another --out "
                "or --force to start afresh"
            )
        for name in ("runs.jsonl", "runs.csv", "summary.md"):
            (out / name).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(spec_file, fp)
    except OSError as e:
        raise InputError(f"--out {out}: cannot write: {e.strerror}") from None
    return out


@dataclass
class SweepResult:
    out_dir: Path
    total: int
    skipped: int
    ran: int
    failed: int
    dashboard: str | None


MONITOR_INTERVALS = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""The local cluster's monitoring periods (Dask's defaults: 20 ms, 500 ms, 100 ms). With the defaults
an idle 2-worker cluster takes 0.08 CPU s per second (the client and scheduler process half of it),
0.015 with these: on 2 cores that is CPU the runs do not get, for as long as the sweep lasts. What
they cost: the event loop's "blocked for" warnings and the dashboard's system graphs are coarser, and
a worker notices its memory limit within 1 s instead of 0.1 s (a run allocates far less meanwhile)."""


def _client(scheduler: str | None, workers: int | None):
    """A Dask client: to the scheduler at ``scheduler``, or to a new local cluster of ``workers``
    single-threaded worker processes (default: the CPU count). Returns (client, cluster or None)."""
    from distributed import Client, LocalCluster

    if log.getEffectiveLevel() > logging.DEBUG:  # Dask's INFO lines (workers starting, ...) unless --verbose
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as e:  # ValueError: not an address (no port)
            raise InputError(f"--scheduler {scheduler}: cannot connect: {e}") from None
    n = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
    import dask

    # The workers' statistical profiler walks every thread's stack every 10 ms holding the GIL: a
    # cost on each VO run that the dashboard's profile page does not justify here. And the nanny
    # starts each worker with MALLOC_TRIM_THRESHOLD_=65536: glibc then hands freed memory back to
    # the system at once (and stops raising its mmap threshold), so every image-sized array of the
    # next frame is a fresh mapping, page-faulted in again: 56000 page faults and 0.07 s of system
    # time per 40-frame half-KITTI run instead of 1300 and 0.004 s (more on a machine short of
    # memory). None unsets it (the system's default; a value in the environment is kept).
    dask.config.set({"distributed.worker.profile.enabled": False,
                     "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None})
    dask.config.set(MONITOR_INTERVALS)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_sweep(
    sweep: Sweep,
    out_dir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    cache_dir: str | os.PathLike | None = None,
    force: bool = False,
    quiet: bool = True,
    on_dashboard=None,
) -> SweepResult:
    """Run every run of ``sweep`` not yet recorded in ``out_dir`` on Dask and write the outputs.

    Renders go to ``cache_dir`` (default ``DIR/renders``), which must be visible to every worker.
    ``on_dashboard(link)`` is called with the dashboard address when there is one.
    """
    from distributed import as_completed

    from vo.cliutil import progress
    from vo.validate import cached_root

    # A --scheduler is connected to before anything is written: a bad address leaves --out as it was.
    remote = _client(scheduler, workers) if scheduler else None
    try:
        out = prepare_out_dir(sweep, out_dir, force=force)
    except BaseException:
        if remote is not None:
            _close(*remote)
        raise
    cache = str(Path(cache_dir).resolve() if cache_dir is not None else (out / "renders").resolve())
    journal_path = out / "runs.jsonl"
    rows = read_journal(journal_path)
    done = {r.run_id for r in sweep.runs if r.run_id in rows and not rows[r.run_id].get("error")}
    pending = [r for r in sweep.runs if r.run_id not in done]
    result = SweepResult(out, len(sweep.runs), len(done), 0, 0, None)
    if done:
        log.info("%d of %d runs already recorded in %s; running the other %d", len(done), len(sweep.runs),
                 journal_path, len(pending))
    if not pending:
        if remote is not None:
            _close(*remote)
        write_outputs(sweep, out, rows)
        return result
    client, cluster = remote if remote is not None else _client(None, workers)
    journal = Journal(journal_path)
    try:
        result.dashboard = getattr(client, "dashboard_link", None)
        if on_dashboard is not None and result.dashboard:
            on_dashboard(result.dashboard)
        token = hashlib.sha256(f"{out.resolve()}{time.time_ns()}".encode()).hexdigest()[:8]
        renders = {(d.label, None): str(Path(d.path).resolve()) for d in sweep.datasets}
        for run in pending:
            k = (run.scene, run.seed)
            if k not in renders:
                scene = sweep.scene_objects[k]
                root = cached_root(cache, scene, sweep._overrides(run.scene))
                # Rendered already: the runs get its folder (no task that imports the renderer on a worker).
                renders[k] = str(root) if (root / "manifest.json").is_file() else client.submit(
                    render_task, scene, sweep._overrides(run.scene), cache, sweep.sequence,
                    key=f"render-{run.scene}-{run.seed}-{token}", pure=False,
                )
        host_threads = host_threads_of(client)
        futures = {}
        for i, run in enumerate(pending):
            fut = client.submit(
                run_task, run, renders[(run.scene, run.seed)], sweep.run_assignments(run), sweep.config_path,
                sweep.align, sweep.input_noise_dn, sweep.sequence, None, host_threads, key=f"run-{i}-{token}",
                pure=False,
            )
            futures[fut.key] = (fut, run)
        csv_writer = _CsvRewriter(sweep, out / "runs.csv")
        bar = progress(None, total=len(pending), desc=f"ablate {sweep.name}", quiet=quiet)
        try:
            for fut in as_completed([f for f, _ in futures.values()]):
                run = futures[fut.key][1]
                if fut.status == "finished":
                    row = fut.result()
                else:  # the render it depends on failed (or the task was lost for good)
                    exc = fut.exception()
                    row = {"run_id": run.run_id, "scene": run.scene, "seed": run.seed, "mode": run.mode,
                           "repeat": run.repeat, **{c: None for c in METRIC_COLUMNS},
                           "error": f"{type(exc).__name__}: {exc}"}
                if row["run_id"] in rows and not rows[row["run_id"]].get("error") and row["run_id"] in done:
                    continue  # recorded already (never expected: each run is submitted once)
                rows[row["run_id"]] = row
                journal.append(row)
                result.ran += 1
                result.failed += bool(row.get("error"))
                csv_writer.update(rows)
                bar.update(1)
        finally:
            bar.close()
    finally:
        journal.close()
        # The cluster closes (mostly waiting for its processes to end) while the summary and the
        # plots are written: 0.5-1 s of the sweep's time on 2 cores.
        closer = threading.Thread(target=_close, args=(client, cluster), name="vo-ablate-close")
        closer.start()
        try:
            write_outputs(sweep, out, rows)
        finally:
            closer.join()
    return result


def _close(client, cluster) -> None:
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception as e:  # noqa: BLE001 - every result is recorded by now; say what went wrong
        log.warning("closing the Dask cluster: %s: %s", type(e).__name__, e)


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] != ["render"] or len(sys.argv) != 6:
        sys.exit("usage: python -m vo.ablate render SCENE.yaml CACHE OVERRIDES_JSON SEQUENCE")
    from vo.cliutil import run_main

    sys.exit(run_main("vo ablate render", lambda: _render_main(sys.argv[2:])))
