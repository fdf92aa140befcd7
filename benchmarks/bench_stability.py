"""Stability of the VO: the spread of its error under small perturbations of what it sees (issue 7).

    .venv/bin/python benchmarks/bench_stability.py DATA [DATA ...] [--runs 10] [--kind noise seed]
        [--amplitude 1] [--frames N] [--mode stereo] [--set KEY=VALUE ...] [--json FILE]
        [--kind noise noise-track seed] [--decisions]

For each dataset (a root in the KITTI layout with ground truth) the VO runs ``--runs`` times:
``noise``: seeded integer noise of +-``amplitude`` gray levels (uniform on -a..a) added to every
pixel of both images the estimator reads (``vo.faults.PerturbedSequence``, the dataset wrapper of
``vo ablate``'s repeats: the estimator is not touched), one noise seed per run, the VO's seed fixed;
``noise-track`` (a diagnostic, stereo mode): the same noise, but new corners are detected on the
unperturbed left image (tracking, stereo matching and everything after them see the noisy images):
the share of the spread that comes from which corners the detector picks;
``seed``: the unperturbed images, the VO's
``seed`` (``VOConfig.seed``: RANSAC's samples) set to 1..runs. Reported per kind: mean, std, min,
max and max/min of the ATE (SE3 alignment, as evo_ape -a) and of the drift (translation error over
10..50 % of the path length, the rel protocol of ``vo eval``), and the lost frames. An estimator
whose error depends on a pixel has a fragile decision somewhere; a max/min near 1 says it has none.

``--decisions`` (a diagnostic) compares what each run decided with run 1's: the keyframe indices
(same in how many runs, the first frame where one differs), the lost frames, and the tracks: at
each frame the share of run 1's tracks that the other run also follows (same birth frame, birth
pixel within 0.6 px), and at the keyframes both share the share of run 1's new corners the other
run picked too (docs/vo_config.md, "Stability under noise", has what it showed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vo.dataset import replace_frame  # noqa: E402


class _View:
    """A view of the sequence ``base``: what the subclass does not define is the base's."""

    def __init__(self, base):
        self.base = base

    def __getattr__(self, name: str):
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)


class FirstFrames(_View):
    """The first ``frames`` frames of a sequence (all of them when None); everything else is the
    wrapped sequence's."""

    def __init__(self, base, frames: int | None = None):
        super().__init__(base)
        n = len(base) if frames is None else min(int(frames), len(base))
        self.times_s = np.asarray(base.times_s)[:n]

    def __len__(self) -> int:
        return len(self.times_s)


class Frames(_View):
    """The frames ``indices`` (increasing) of a sequence, each with its own timestamp: a camera that
    delivered only those (dropped frames, a lower rate). ``indices`` are the wrapped sequence's
    frames (for the ground truth: ``gt[indices]``). Everything else is the wrapped sequence's."""

    def __init__(self, base, indices):
        super().__init__(base)
        self.indices = np.asarray(indices, dtype=np.int64)
        self.times_s = np.asarray(base.times_s)[self.indices]

    def __len__(self) -> int:
        return len(self.indices)

    def load(self, index: int):
        return replace_frame(self.base.load(int(self.indices[index])), index=int(index))


class EveryKth(Frames):
    """Every ``k``-th frame of a sequence (frames 0, k, 2k, ...): the same rig at 1/k of its frame
    rate, with its own timestamps."""

    def __init__(self, base, k: int):
        if int(k) < 1:
            raise ValueError(f"every {k}-th frame: k must be at least 1")
        super().__init__(base, np.arange(0, len(base), int(k)))


@dataclass(frozen=True)
class RunScore:
    """One run's figures: ATE (m, SE3), drift (% and deg/100 m over 10..50 % of the path), fps."""

    ate_m: float
    drift_pct: float | None
    rot_drift_deg_per_100m: float | None
    lost: int
    keyframes: int
    frames_per_s: float
    wall_s: float


def score_run(dataset, gt: np.ndarray, config, mode: str = "stereo") -> tuple[RunScore, object]:
    """Run the VO on ``dataset`` and score it against ``gt`` (n, 4, 4) as ``vo eval --align se3`` does."""
    from vo.pipeline import run_sequence

    t0 = time.perf_counter()
    res = run_sequence(dataset, config, mode)
    wall = time.perf_counter() - t0
    tot = res.stats_dict()["totals"]
    score = score_poses(gt, res.T_c0_ci, wall, int(tot["lost_frames"]), int(tot["keyframes"]))
    return score, res


def score_poses(gt: np.ndarray, T_c0_ci: np.ndarray, wall_s: float, lost: int,
                keyframes: int = 0) -> RunScore:
    """Score a trajectory (n, 4, 4) against the first n poses of ``gt`` as ``vo eval --align se3``
    does; ``wall_s`` is the run's wall time (frames per second = n / wall_s)."""
    from vo.eval.evaluate import evaluate

    ev = evaluate(gt[: len(T_c0_ci)], T_c0_ci, "se3")
    mean = ev.rel["mean"]
    rot = mean["r_err_deg_per_m"]
    return RunScore(
        ate_m=float(ev.ate.rmse),
        drift_pct=mean["t_err_pct"],
        rot_drift_deg_per_100m=None if rot is None else 100.0 * rot,
        lost=lost,
        keyframes=keyframes,
        frames_per_s=len(T_c0_ci) / wall_s,
        wall_s=wall_s,
    )


@contextlib.contextmanager
def detect_on(clean) -> Iterator[None]:
    """Within the block, the stereo front end detects new corners on ``clean.load(i).left`` (the
    unperturbed sequence) instead of the image it tracks on: a diagnostic of ``--kind noise-track``."""
    from vo.frontend.flow import FlowFrontend

    original = FlowFrontend.detect

    def detect(self, cur, tracks):
        return original(self, replace(cur, frame=clean.load(cur.frame.index)), tracks)

    FlowFrontend.detect = detect
    try:
        yield
    finally:
        FlowFrontend.detect = original


class DecisionLog:
    """Within the block, every ``Estimator`` records per frame its keyframe flag and its tracks'
    birth keys (birth frame, birth pixel): ``runs`` gets one list of frames per run."""

    def __init__(self):
        self.runs: list[list[tuple[bool, bool, np.ndarray]]] = []

    @contextlib.contextmanager
    def recording(self) -> Iterator[None]:
        from vo.pipeline import Estimator

        original = Estimator.process
        frames: list[tuple[bool, bool, np.ndarray]] = []
        births: dict[int, tuple[float, float, float]] = {}

        def process(est, index, *a, **k):
            st = original(est, index, *a, **k)
            keys = np.empty((0, 3))
            if est.tracks is not None and len(est.tracks):
                for i, uv in zip(est.tracks.ids.tolist(), est.tracks.uv.tolist(), strict=True):
                    births.setdefault(i, (float(index), uv[0], uv[1]))
                keys = np.array([births[i] for i in est.tracks.ids.tolist()])
            frames.append((bool(st.keyframe), bool(st.lost), keys))
            return st

        Estimator.process = process
        try:
            yield
        finally:
            Estimator.process = original
            self.runs.append(frames)

    def summary(self, tol_px: float = 0.6) -> dict:
        """Run 1 against each other run: keyframes, lost frames, shared tracks and new corners."""
        from scipy.spatial import cKDTree

        def shared(a: np.ndarray, b: np.ndarray) -> float:
            if len(a) == 0 or len(b) == 0:
                return float("nan")
            s = np.array([1e4, 1.0, 1.0])  # the birth frame must be equal
            d, _ = cKDTree(b * s).query(a * s, k=1)
            return float((d <= tol_px).mean())

        ref = self.runs[0]
        kf_ref = [i for i, f in enumerate(ref) if f[0]]
        out = {"runs": len(self.runs), "same_keyframes": 1, "first_keyframe_difference": [],
               "lost": [sum(f[1] for f in r) for r in self.runs], "tracks_shared": [], "new_shared": []}
        for run in self.runs[1:]:
            kf = [i for i, f in enumerate(run) if f[0]]
            out["same_keyframes"] += kf == kf_ref
            diff = [a for a, b in zip(kf_ref, kf, strict=False) if a != b]
            out["first_keyframe_difference"].append(diff[0] if diff else None)
            n = min(len(ref), len(run))
            out["tracks_shared"].append(float(np.nanmedian([shared(ref[i][2], run[i][2]) for i in range(n)])))
            new = []
            for i in sorted(set(kf_ref) & set(kf)):
                a, b = ref[i][2], run[i][2]
                new.append(shared(a[a[:, 0] == i], b[b[:, 0] == i]) if len(a) and len(b) else float("nan"))
            out["new_shared"].append(float(np.nanmedian(new)) if new else float("nan"))
        return out


def spread(values) -> dict:
    """mean, std, min, max and max/min of ``values`` (Nones dropped)."""
    v = np.array([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"n": 0}
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
        "min": float(v.min()),
        "max": float(v.max()),
        "max_over_min": float(v.max() / v.min()) if v.min() > 0 else float("inf"),
    }


def config_or_exit(prog: str, assignments):
    """The VO configuration with ``assignments`` (``--set``); a bad one: one line naming it on stderr,
    prefixed ``prog:``, and exit 2."""
    from vo.config import load_config
    from vo.errors import InputError

    try:
        return load_config(None, assignments)
    except InputError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def read_gt(root: Path, sequence: str) -> np.ndarray:
    """The ground truth ``ROOT/poses/SS.txt`` (n, 4, 4); SystemExit naming the file when it is missing."""
    from vo.eval.io import read_kitti_poses

    gt_path = Path(root) / "poses" / f"{sequence}.txt"
    if not gt_path.is_file():
        raise SystemExit(f"{gt_path}: ground truth missing (the benchmark scores against it)")
    return read_kitti_poses(gt_path)


def open_with_gt(root: Path, sequence: str):
    """The stereo sequence ``ROOT/sequences/SS`` and its ground truth (``read_gt``)."""
    from vo.dataset import open_sequence

    ds = open_sequence(root, sequence)
    return ds, read_gt(root, sequence)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", nargs="+", type=Path, help="dataset roots (KITTI layout with poses/)")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--kind", nargs="+", default=["noise", "seed"], choices=["noise", "noise-track", "seed"])
    ap.add_argument("--amplitude", type=int, default=1, help="noise amplitude, gray levels")
    ap.add_argument("--frames", type=int, default=None, help="first N frames only")
    ap.add_argument("--mode", default="stereo", choices=["stereo", "descriptor"])
    ap.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path, help="write every run's figures here")
    ap.add_argument("--verbose", action="store_true", help="one line per run")
    ap.add_argument("--decisions", action="store_true",
                    help="compare each run's keyframes, lost frames and tracks with run 1's")
    args = ap.parse_args()
    if "noise-track" in args.kind and args.mode != "stereo":
        ap.error("--kind noise-track needs --mode stereo (it replaces the flow front end's detector)")

    from vo.config import load_config
    from vo.faults import Faults, apply_faults

    cfg = load_config(None, args.assignments)
    report = {"overrides": args.assignments, "runs": args.runs, "amplitude": args.amplitude, "data": {}}
    print(f"{'data':<22} {'kind':<11} {'ATE mean':>9} {'std':>7} {'min':>7} {'max':>7} {'max/min':>7} "
          f"{'drift% mean':>11} {'max/min':>7} {'lost':>5}")
    for root in args.data:
        ds, gt = open_with_gt(root, args.sequence)
        ds = FirstFrames(ds, args.frames)
        name = root.name
        report["data"][name] = {}
        for kind in args.kind:
            scores = []
            log = DecisionLog()
            for r in range(args.runs):
                guard = contextlib.nullcontext()
                if kind.startswith("noise"):
                    # the seeded noise of vo ablate's repeats (frame i's, camera c's: seed (r + 1, i, c))
                    run_ds = apply_faults(ds, Faults(input_noise_dn=args.amplitude, noise_seed=r + 1))
                    run_cfg = cfg
                    if kind == "noise-track":
                        guard = detect_on(ds)
                else:
                    run_ds = ds
                    run_cfg = replace(cfg, seed=r + 1)
                record = log.recording() if args.decisions else contextlib.nullcontext()
                with guard, record:
                    s, _ = score_run(run_ds, gt, run_cfg, args.mode)
                scores.append(s)
                if args.verbose:
                    print(f"  {name} {kind} run {r + 1}: ATE {s.ate_m:.4f} m, drift {s.drift_pct} %, "
                          f"lost {s.lost}, keyframes {s.keyframes}, {s.frames_per_s:.1f} fps", flush=True)
            a = spread([s.ate_m for s in scores])
            d = spread([s.drift_pct for s in scores])
            report["data"][name][kind] = {
                "ate_m": a, "drift_pct": d,
                "rot_drift_deg_per_100m": spread([s.rot_drift_deg_per_100m for s in scores]),
                "runs": [s.__dict__ for s in scores],
            }
            lost = max(s.lost for s in scores)
            print(f"{name:<22} {kind:<11} {a['mean']:9.4f} {a['std']:7.4f} {a['min']:7.4f} {a['max']:7.4f} "
                  f"{a['max_over_min']:7.2f} {d.get('mean', float('nan')):11.3f} "
                  f"{d.get('max_over_min', float('nan')):7.2f} {lost:5d}", flush=True)
            if args.decisions and args.runs > 1:
                dec = log.summary()
                report["data"][name][kind]["decisions"] = dec
                print(f"  decisions: same keyframes in {dec['same_keyframes']}/{dec['runs']} runs "
                      f"(first difference at frame {dec['first_keyframe_difference']}), lost {dec['lost']}; "
                      f"run 1's tracks shared, median over frames: "
                      f"{' '.join(f'{x:.2f}' for x in dec['tracks_shared'])}; "
                      "its new corners at common keyframes: "
                      f"{' '.join(f'{x:.2f}' for x in dec['new_shared'])}",
                      flush=True)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
