"""vo ablate: the spec is checked before anything runs; a sweep through a real Dask scheduler with
two workers, one killed mid-sweep, records every run exactly once and gives the same table as the
default local cluster; re-runs skip what is recorded; failures are rows, not crashes."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.conftest import HALF_KITTI, REPO, SCENES, SHORT_STREET
from vo.cli import main as vo_main

BIN = Path(sys.executable).parent


def _spec(tmp_path: Path, **extra) -> Path:
    sets = ["frames=20", "lidar.enabled=false", *[s for s in SHORT_STREET if not s.startswith("lidar.")],
            *HALF_KITTI]
    doc = {
        "name": "tiny",
        "scenes": [{"path": str(SCENES / "kitti_urban.yaml"), "name": "street", "set": sets}],
        "seeds": [7],
        "modes": ["stereo"],
        "repeats": 3,
        "grid": {"backend.keyframe_max_interval_frames": [3, 5]},
    }
    doc.update(extra)
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_spec_errors_exit_2_before_anything_runs(tmp_path, capsys):
    spec = _spec(tmp_path, grid={"frontend.no_such_key": [1, 2]})
    assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "frontend.no_such_key" in capsys.readouterr().err
    spec = _spec(tmp_path, repeat=3)
    assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "repeat: unknown key" in capsys.readouterr().err
    spec = _spec(tmp_path, scenes=[{"path": str(SCENES / "kitti_urban.yaml"), "set": ["rig.nope=1"]}])
    assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "rig.nope" in capsys.readouterr().err
    spec = _spec(tmp_path, grid={"backend.min_inliers": [2]})
    assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "backend.min_inliers" in capsys.readouterr().err
    for extra, message in (
        ({"grid": {"frontend.grid_cell_px": [20, 20]}}, "grid.frontend.grid_cell_px: value 20 listed twice"),
        ({"sequence": 5}, 'sequence: expected two digits in quotes such as "00", got 5'),
        ({"set": ["frames=3"]}, "set: 'frames' is a scene key: put it in scenes[i].set"),
        ({"repeats": 10**8}, "the plan has 200000000 runs"),  # refused at once, not planned for minutes
    ):
        spec = _spec(tmp_path, **extra)
        assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    spec = _spec(tmp_path)  # a --scheduler that is no address: refused before anything is written
    assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "notanaddress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scheduler notanaddress: cannot connect" in err[0], err
    assert not (tmp_path / "o").exists()


def test_the_plan_names_every_run_once(tmp_path):
    from vo.ablate import load_spec

    sweep = load_spec(_spec(tmp_path, seeds=[7, 8], modes=["stereo", "descriptor"]))
    assert len(sweep.runs) == 2 * 2 * 2 * 3
    assert len({r.run_id for r in sweep.runs}) == len(sweep.runs)
    r = sweep.runs[0]
    assert sweep.run_assignments(r)[-2:] == ["backend.keyframe_max_interval_frames=3", "seed=0"]


def test_the_summary_shows_no_spread_for_a_single_run(tmp_path):
    # one run per parameter set has no sample standard deviation: "-", not a spread of 0.0000
    from vo.ablate import format_summary, load_spec

    sweep = load_spec(_spec(tmp_path, repeats=1))
    key = "backend.keyframe_max_interval_frames"
    rows = [{"scene": "street", "mode": "stereo", key: 3, "ate_rmse_m": 0.5, "runtime_s": 2.0, "error": ""},
            {"scene": "street", "mode": "stereo", key: 5, "ate_rmse_m": 0.5, "runtime_s": 2.0, "error": ""},
            {"scene": "street", "mode": "stereo", key: 5, "ate_rmse_m": 0.7, "runtime_s": 3.0, "error": ""}]
    table = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
             for line in format_summary(sweep, rows, total=3).splitlines() if "keyframe_max" in line}
    assert table["stereo keyframe_max_interval_frames=3"] == ["1", "0", "0.5000", "-", "2.0000", "-"]
    assert table["stereo keyframe_max_interval_frames=5"] == [
        "2", "0", "0.6000", "0.1414", "2.5000", "0.7071"]


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A real `dask scheduler` and two `dask worker` processes on 127.0.0.1; stopped at the end."""
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    env = _env()
    procs = []

    def start(args):
        p = subprocess.Popen([str(BIN / "dask"), *args], cwd=d, env=env, stdout=subprocess.DEVNULL,
                             stderr=open(d / f"log{len(procs)}.txt", "w"), start_new_session=True)
        procs.append(p)
        return p

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--scheduler-file", str(sched_file)])
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.is_file(), (d / "log0.txt").read_text()
        address = json.loads(sched_file.read_text())["address"]
        workers = [start(["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                          "--name", f"w{i}", "--host", "127.0.0.1"]) for i in range(2)]
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """One render cache for the module: each test's sweep renders the same (scene, seed)."""
    return tmp_path_factory.mktemp("renders")


def _lines(path: Path) -> int:
    return sum(1 for line in path.read_text().splitlines() if line.strip()) if path.is_file() else 0


@pytest.mark.slow
def test_sweep_survives_a_killed_worker_and_matches_the_local_cluster(tmp_path, dask_cluster, cache):
    address, workers = dask_cluster
    spec = _spec(tmp_path)  # both sweeps share the render cache: the same rendered bytes
    out1, out2 = tmp_path / "remote", tmp_path / "local"
    proc = subprocess.Popen(
        [str(BIN / "vo"), "ablate", str(spec), "--out", str(out1), "--scheduler", address,
         "--cache", str(cache), "--quiet"],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    total = 6
    killed_at = None
    deadline = time.monotonic() + 600
    while proc.poll() is None and time.monotonic() < deadline:
        n = _lines(out1 / "runs.jsonl")
        if killed_at is None and n >= 1:
            os.killpg(workers[0].pid, signal.SIGKILL)  # mid-sweep: runs in flight on it are lost
            killed_at = n
        time.sleep(0.1)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, out + err
    assert killed_at is not None and killed_at < total, f"killed after {killed_at} of {total} runs"
    rows = _rows(out1)
    assert len(rows) == total and len({r["run_id"] for r in rows}) == total
    assert _lines(out1 / "runs.jsonl") == total  # each run recorded exactly once
    assert all(not r["error"] for r in rows), rows
    # repeats differ (seeded input noise and VO seed), so the spread is not zero
    for k in ("3", "5"):
        ates = {r["ate_rmse_m"] for r in rows if r["backend.keyframe_max_interval_frames"] == k}
        assert len(ates) == 3, ates

    # The same sweep on the default local cluster: the same table, runtime aside.
    local_args = ["ablate", str(spec), "--out", str(out2), "--cache", str(cache), "--quiet", "--workers", "2"]
    assert vo_main(local_args) == 0
    local = _rows(out2)
    drop = ("runtime_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in local] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows
    ]
    summary = (out1 / "summary.md").read_text()
    assert "| Method" in summary and "RMS ATE stddev" in summary
    assert "stereo keyframe_max_interval_frames=3" in summary
    assert (out1 / "plots" / "ate_vs_backend_keyframe_max_interval_frames.png").stat().st_size > 1000
    assert (out1 / "plots" / "box_street.png").stat().st_size > 1000

    # Re-running skips everything recorded; a lost (cut) journal line is run again.
    journal = (out2 / "runs.jsonl").read_text().splitlines(keepends=True)
    (out2 / "runs.jsonl").write_text("".join(journal[:-1]) + journal[-1][: len(journal[-1]) // 2])
    from vo.ablate import load_spec, run_sweep

    res = run_sweep(load_spec(spec), out2, workers=1, cache_dir=cache)
    assert (res.skipped, res.ran, res.failed) == (total - 1, 1, 0)
    assert _rows(out2) == local or [r["run_id"] for r in _rows(out2)] == [r["run_id"] for r in local]
    res = run_sweep(load_spec(spec), out2, workers=1, cache_dir=cache)
    assert (res.skipped, res.ran) == (total, 0)


def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path, capsys, cache):
    # mono_lidar on a scene rendered without LIDAR fails at run time (bad input for that run);
    # the stereo runs of the same sweep finish.
    spec = _spec(tmp_path, modes=["stereo", "mono_lidar"], repeats=1, grid={})
    out = tmp_path / "o"
    args = ["ablate", str(spec), "--out", str(out), "--quiet", "--workers", "1", "--cache", str(cache)]
    assert vo_main(args) == 1
    rows = _rows(out)
    assert [r["mode"] for r in rows] == ["stereo", "mono_lidar"]
    assert not rows[0]["error"] and float(rows[0]["ate_rmse_m"]) > 0
    assert rows[1]["error"] and not rows[1]["ate_rmse_m"]
    assert "Failed runs" in (out / "summary.md").read_text()
    import pandas  # installed with the test tools (evo needs it): runs.csv is what pandas reads

    df = pandas.read_csv(out / "runs.csv")
    assert list(df["mode"]) == ["stereo", "mono_lidar"] and df["ate_rmse_m"].dtype == float
    assert df["ate_rmse_m"].isna().tolist() == [False, True] and df["error"].isna().tolist() == [True, False]
    assert "1 failed" in capsys.readouterr().out
    # another spec into the same folder is refused
    spec2 = _spec(tmp_path, modes=["stereo"], repeats=2, grid={})
    assert vo_main(["ablate", str(spec2), "--out", str(out), "--quiet", "--cache", str(cache)]) == 2


@pytest.mark.slow
def test_ctrl_c_loses_nothing_finished(tmp_path, cache):
    # 16 runs: Ctrl-C goes out when the first is in runs.jsonl; with 4 the worker had finished them
    # all before the signal arrived once, on a machine at load 9 (exit 0, a race of the test)
    total = 16
    spec = _spec(tmp_path, repeats=total // 2)
    out = tmp_path / "o"
    # Ctrl-C as in a terminal: a shell without job control starts background commands with SIGINT
    # ignored, the child inherits that and Python then installs no KeyboardInterrupt handler (so
    # `bash .ci/run &` ran the sweep to its end and exited 0): the child starts with the default
    proc = subprocess.Popen(
        [str(BIN / "vo"), "ablate", str(spec), "--out", str(out), "--workers", "1", "--cache", str(cache),
         "--quiet"], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 600
    while proc.poll() is None and _lines(out / "runs.jsonl") < 1 and time.monotonic() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    done = _lines(out / "runs.jsonl")
    assert proc.returncode == 130 and "interrupted" in err, err
    assert 1 <= done < total
    assert len(_rows(out)) == done  # runs.csv holds every finished run
    from vo.ablate import load_spec, run_sweep

    res = run_sweep(load_spec(spec), out, workers=1, cache_dir=cache)
    assert (res.skipped, res.ran, res.failed) == (done, total - done, 0)
    assert len(_rows(out)) == total


@pytest.mark.parametrize("spec", sorted((SCENES / "ablations").glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_specs_are_valid(spec):
    from vo.ablate import load_spec

    sweep = load_spec(spec)  # every scene, seed and grid point checked
    assert sweep.runs and len({r.run_id for r in sweep.runs}) == len(sweep.runs)


def test_a_run_on_a_worker_gives_the_row_vo_run_gives(tmp_path, cache):
    # The worker's settings (frame cache, no background loading, one OpenCV thread) against vo run's
    # (every PNG decoded, background loading, OpenCV's threads): the same row, runtime aside, with
    # the cache filling and with every frame from it.
    import cv2

    from vo.ablate import VO_RUN, load_spec, process_frame_cache, render_task, run_task, settings_for

    sweep = load_spec(_spec(tmp_path, repeats=2, grid={}))
    (label, _), scene = next(iter(sweep.scene_objects.items()))
    root = render_task(scene, sweep._overrides(label), str(cache), sweep.sequence)
    saved = cv2.getNumThreads()
    try:
        def row(run, settings):
            r = run_task(run, root, sweep.run_assignments(run), sweep.config_path, sweep.align,
                         sweep.input_noise_dn, sweep.sequence, settings)
            assert not r["error"], r["error"]
            return {k: v for k, v in r.items() if k != "runtime_s"}

        for run in sweep.runs:
            reference = row(run, VO_RUN)
            assert row(run, settings_for(2, 2)) == reference == row(run, settings_for(2, 2))
        assert process_frame_cache().hits > 20 * 3  # each left image of three runs, and keyframes' right
    finally:
        cv2.setNumThreads(saved)


def test_a_sweep_without_a_grid_gets_a_box_plot_per_scene(tmp_path):
    """The literature's comparison (modes only, no grid: flow_vs_descriptor.yaml) has no parameter to
    plot against: it gets the box plots of ATE and runtime per method, and failed runs stay out."""
    from types import SimpleNamespace

    from vo.ablate import write_plots

    sweep = SimpleNamespace(name="fvd", grid={}, grid_keys=[])
    rows = [{"scene": "street", "mode": m, "ate_rmse_m": a, "runtime_s": 1.0 + a, "error": ""}
            for m, a in (("stereo", 0.1), ("stereo", 0.2), ("descriptor", 0.5), ("descriptor", 0.7))]
    rows.append({"scene": "street", "mode": "stereo", "ate_rmse_m": None, "runtime_s": None, "error": "boom"})
    written = write_plots(sweep, rows, tmp_path / "plots")
    assert [p.name for p in written] == ["box_street.png"]
    assert written[0].stat().st_size > 1000
    assert write_plots(sweep, rows[-1:], tmp_path / "none") == []


def test_a_sweep_over_an_existing_dataset_runs_it_as_it_is(tmp_path, short_street_half, capsys):
    """``datasets:`` (an existing root with ground truth, real KITTI or a render): nothing is
    rendered, the runs are named by the dataset, a re-run skips them, a changed ground truth makes
    the folder another spec's; a dataset that does not open fails the spec at once."""
    import shutil

    from vo.ablate import load_spec, run_sweep

    data = tmp_path / "street"
    shutil.copytree(short_street_half, data)
    doc = {"name": "data", "datasets": [{"path": str(data), "name": "street"}],
           "modes": ["stereo"], "repeats": 1, "grid": {"backend.keyframe_max_interval_frames": [3, 5]}}
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(doc))
    sweep = load_spec(spec)
    assert [r.run_id for r in sweep.runs] == ["street/stereo/backend.keyframe_max_interval_frames=3/r0",
                                              "street/stereo/backend.keyframe_max_interval_frames=5/r0"]
    out = tmp_path / "o"
    assert vo_main(["ablate", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    rows = _rows(out)
    assert [r["scene"] for r in rows] == ["street", "street"] and all(not r["error"] for r in rows)
    assert all(0 < float(r["ate_rmse_m"]) < 1.0 and r["seed"] == "" for r in rows)
    assert not (out / "renders").exists() or not any((out / "renders").iterdir())
    assert "## street" in (out / "summary.md").read_text()
    res = run_sweep(load_spec(spec), out, workers=1)
    assert (res.skipped, res.ran) == (2, 0)
    gt = data / "poses" / "00.txt"
    gt.write_text(gt.read_text().replace("1.0", "1.00", 1))  # the same poses, another file
    assert vo_main(["ablate", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    assert "holds the results of another spec" in capsys.readouterr().err
    # bad datasets: refused before anything runs
    for bad, needle in (({"path": str(tmp_path / "nowhere")}, "datasets[0]"),
                        ({"path": str(data), "seeds": 3}, "datasets[0].seeds: unknown key"),
                        ("twice", "two datasets are labelled")):
        items = [doc["datasets"][0], doc["datasets"][0]] if bad == "twice" else [bad]
        spec.write_text(yaml.safe_dump({**doc, "datasets": items}))
        assert vo_main(["ablate", str(spec), "--out", str(tmp_path / "o2")]) == 2
        assert needle in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()
