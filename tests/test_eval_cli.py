"""``vo eval`` end to end on small files in tmp_path: JSON keys, exit codes, errors, plot, --runs."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vo.cli import main
from vo.eval.io import format_tum_poses, write_kitti_poses, write_tum_poses

STAT_KEYS = {"rmse", "mean", "median", "std", "min", "max", "n"}


def make_gt(n: int = 120) -> np.ndarray:
    s = np.linspace(0, 2 * np.pi, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.column_stack([0.05 * np.sin(s), s, 0 * s])).as_matrix()
    T[:, :3, 3] = np.column_stack([5 * np.sin(s), 0.3 * np.cos(3 * s), 5 * (1 - np.cos(s))])
    return T


def noisy(T: np.ndarray, rng: np.random.Generator, sigma_m: float = 0.05) -> np.ndarray:
    E = T.copy()
    E[:, :3, 3] += rng.normal(scale=sigma_m, size=(T.shape[0], 3))
    return E


@pytest.fixture
def kitti_pair(tmp_path):
    gt = make_gt()
    est = noisy(gt, np.random.default_rng(0))
    write_kitti_poses(tmp_path / "gt.txt", gt)
    write_kitti_poses(tmp_path / "est.txt", est)
    return tmp_path / "gt.txt", tmp_path / "est.txt"


def run_eval(*args) -> int:
    return main(["eval", *map(str, args)])


def test_json_has_the_contract_keys(kitti_pair, tmp_path, capsys):
    gt, est = kitti_pair
    out = tmp_path / "m.json"
    assert run_eval("--gt", gt, "--est", est, "--json", out) == 0
    table = capsys.readouterr().out
    assert "ATE (m)" in table and "KITTI" in table
    d = json.loads(out.read_text())
    assert {"ate", "ate_rot_deg", "rpe", "kitti", "rel", "align", "length_m", "n_poses"} <= set(d)
    assert set(d["ate"]) == STAT_KEYS and set(d["ate_rot_deg"]) == STAT_KEYS
    assert d["rpe"]["delta_frames"] == 1 and set(d["rpe"]["trans"]) == set(d["rpe"]["rot_deg"]) == STAT_KEYS
    assert {"t_err_pct", "r_err_deg_per_100m", "segments"} <= set(d["kitti"])
    assert d["kitti"]["t_err_pct"] is None  # a 30 m path: no 100 m segment
    assert {"lengths_m", "t_err_pct", "r_err_deg_per_m"} <= set(d["rel"]) and len(d["rel"]["lengths_m"]) == 5
    assert {"type", "scale", "R", "t"} == set(d["align"]) and d["align"]["type"] == "se3"
    assert d["n_poses"] == d["ate"]["n"] == 120
    assert 0.05 < d["ate"]["rmse"] < 0.12  # sigma 0.05 per axis -> about 0.087 m


def test_sim3_and_origin_alignment_types(kitti_pair, tmp_path):
    gt, est = kitti_pair
    out = tmp_path / "m.json"
    assert run_eval("--gt", gt, "--est", est, "--align", "sim3", "--json", out, "--quiet") == 0
    assert json.loads(out.read_text())["align"]["type"] == "sim3"
    assert (
        run_eval("--gt", gt, "--est", est, "--align", "none", "--align-origin", "--json", out, "--quiet") == 0
    )
    assert json.loads(out.read_text())["align"]["type"] == "origin"


def test_malformed_line_is_exit_2_naming_file_and_line(kitti_pair, capsys):
    gt, est = kitti_pair
    lines = est.read_text().splitlines()
    lines[2] = lines[2].replace(" ", " nan ", 1).rsplit(" ", 1)[0]
    est.write_text("\n".join(lines) + "\n")
    assert run_eval("--gt", gt, "--est", est) == 2
    err = capsys.readouterr().err.strip()
    assert f"{est}:3:" in err and len(err.splitlines()) == 1


def test_kitti_pose_counts_must_match(kitti_pair, capsys):
    gt, est = kitti_pair
    est.write_text("".join(est.read_text().splitlines(keepends=True)[:-5]))
    assert run_eval("--gt", gt, "--est", est) == 2
    err = capsys.readouterr().err
    assert "115 poses" in err and "120" in err


def test_threshold_failure_is_exit_1(kitti_pair, capsys):
    gt, est = kitti_pair
    assert run_eval("--gt", gt, "--est", est, "--max-ate-rmse-m", "0.001", "--quiet") == 1
    assert "ATE RMSE" in capsys.readouterr().err
    assert (
        run_eval("--gt", gt, "--est", est, "--max-ate-rmse-m", "1.0", "--max-t-err-pct", "100", "--quiet")
        == 0
    )


def test_bad_option_combinations_are_exit_2(kitti_pair, tmp_path, capsys):
    gt, est = kitti_pair
    assert run_eval("--gt", gt, "--est", est, "--align", "sim3", "--align-origin") == 2
    assert "--align-origin" in capsys.readouterr().err
    assert run_eval("--gt", gt, "--est", est, "--json", tmp_path / "nope" / "m.json") == 2
    assert "does not exist" in capsys.readouterr().err
    assert run_eval("--gt", gt) == 2
    assert run_eval("--gt", gt, "--est", tmp_path / "missing.txt") == 2
    assert "missing.txt: no such file" in capsys.readouterr().err


def test_tum_association_with_offset(tmp_path, capsys):
    gt = make_gt(200)
    stamps = 100.0 + 0.05 * np.arange(200)
    write_tum_poses(tmp_path / "gt.txt", stamps, gt)
    est = noisy(gt[::2], np.random.default_rng(1))
    write_tum_poses(tmp_path / "est.txt", stamps[::2] + 50.0, est)  # the estimate clock is 50 s ahead
    args = ["--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--format", "tum"]
    assert run_eval(*args) == 2
    assert "no matching timestamps" in capsys.readouterr().err
    out = tmp_path / "m.json"
    assert run_eval(*args, "--t-offset", "-50", "--json", out, "--quiet") == 0
    d = json.loads(out.read_text())
    assert d["n_poses"] == 100 and d["format"] == "tum"
    assert d["ate"]["rmse"] < 0.12  # the right poses were paired (noise 0.05 m per axis)


def test_euroc_ground_truth_with_tum_estimate(tmp_path):
    gt = make_gt(150)
    stamps_ns = 1_403_715_524_000_000_000 + 5_000_000 * np.arange(150, dtype=np.int64)
    quat_wxyz = np.roll(Rotation.from_matrix(gt[:, :3, :3]).as_quat(), 1, axis=1)
    rows = [
        f"{t},{p[0]!r},{p[1]!r},{p[2]!r},{q[0]!r},{q[1]!r},{q[2]!r},{q[3]!r},0,0,0"
        for t, p, q in zip(stamps_ns.tolist(), gt[:, :3, 3].tolist(), quat_wxyz.tolist(), strict=True)
    ]
    (tmp_path / "gt.csv").write_text("#timestamp,px,py,pz,qw,qx,qy,qz,vx,vy,vz\n" + "\n".join(rows) + "\n")
    (tmp_path / "est.txt").write_text(format_tum_poses(stamps_ns[::3] / 1e9, gt[::3]))
    out = tmp_path / "m.json"
    assert run_eval("--gt", tmp_path / "gt.csv", "--est", tmp_path / "est.txt", "--json", out, "--quiet") == 0
    d = json.loads(out.read_text())
    assert d["format"] == "euroc" and d["n_poses"] == 50 and d["ate"]["rmse"] < 1e-9


def test_plot_writes_a_png(kitti_pair, tmp_path):
    gt, est = kitti_pair
    png = tmp_path / "p.png"
    assert run_eval("--gt", gt, "--est", est, "--plot", png, "--quiet") == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_runs_table_mean_and_stddev(tmp_path, capsys):
    gt = make_gt()
    write_kitti_poses(tmp_path / "gt.txt", gt)
    rng = np.random.default_rng(2)
    expected = {}
    for method, sigma in (("good", 0.01), ("bad", 0.2)):
        rmses, times = [], []
        for k in range(3):
            run = tmp_path / method / f"run{k}"
            run.mkdir(parents=True)
            est = noisy(gt, rng, sigma)
            write_kitti_poses(run / "00.txt", est)
            (run / "00_stats.json").write_text(
                json.dumps({"mode": "stereo", "totals": {"frames": 120, "seconds": 1.5 + k}})
            )
            from vo.eval.metrics import ate

            rmses.append(ate(gt, est, "se3").rmse)
            times.append(1.5 + k)
        expected[method] = (np.mean(rmses), np.std(rmses, ddof=1), np.mean(times), np.std(times, ddof=1))
    out = tmp_path / "runs.json"
    code = run_eval("--gt", tmp_path / "gt.txt", "--runs", tmp_path / "good", tmp_path / "bad", "--json", out)
    assert code == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split("|")[1:7] == [
        " Method ",
        " Runs ",
        " RMS ATE (m) ",
        " RMS ATE stddev ",
        " Runtime (s) ",
        " Runtime stddev ",
    ]
    assert table[2].split("|")[1].strip() == "good" and table[3].split("|")[1].strip() == "bad"
    rows = {r["method"]: r for r in json.loads(out.read_text())["runs"]}
    for method, (am, asd, rm, rsd) in expected.items():
        r = rows[method]
        assert r["ate_rmse_mean_m"] == pytest.approx(am, rel=1e-12)
        assert r["ate_rmse_std_m"] == pytest.approx(asd, rel=1e-12)
        assert r["runtime_mean_s"] == pytest.approx(rm) and r["runtime_std_s"] == pytest.approx(rsd)
        assert r["runs"] == ["run0", "run1", "run2"]
    assert run_eval("--gt", tmp_path / "gt.txt", "--runs", tmp_path / "empty_missing") == 2


def test_console_entry_point_exit_code(tmp_path):
    (tmp_path / "gt.txt").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "vo.cli",
            "eval",
            "--gt",
            str(tmp_path / "gt.txt"),
            "--est",
            str(tmp_path / "gt.txt"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "gt.txt:1: expected 12 numbers" in proc.stderr and "Traceback" not in proc.stderr


def test_runtime_from_stats_variants():
    from vo.eval.runs import runtime_s_from_stats

    assert runtime_s_from_stats({"totals": {"seconds": 2.5, "ms_total": {"total": 9999.0}}}) == 2.5
    assert runtime_s_from_stats({"totals": {"ms_total": {"detect": 100.0, "total": 1500.0}}}) == 1.5
    assert runtime_s_from_stats({"wall_ms": 250}) == 0.25
    assert runtime_s_from_stats({"totals": {"frames": 3}}) is None


def straight(n: int = 12) -> np.ndarray:
    """A short straight drive along the camera's z axis (positions on one line)."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 2, 3] = np.linspace(0.0, 5.0, n)
    return T


@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_degenerate_alignment_says_what_to_do(tmp_path, capsys, align):
    gt = straight()
    est = noisy(gt, np.random.default_rng(3), 0.01)
    write_kitti_poses(tmp_path / "gt.txt", gt)
    write_kitti_poses(tmp_path / "est.txt", est)
    args = ["--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--quiet"]
    assert run_eval(*args, *(["--align", align] if align != "se3" else [])) == 2  # se3 is the default
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "alignment impossible" in err[0] and "degenerate" in err[0]
    assert "--align none" in err[0] and "--align-origin" in err[0]
    out = tmp_path / "m.json"
    for fix in (["--align", "none"], ["--align-origin"]):  # what the line proposes works
        assert run_eval(*args, *fix, "--json", out) == 0
        d = json.loads(out.read_text())
        assert d["align"]["type"] == ("none" if fix[0] == "--align" else "origin")
        assert d["ate"]["rmse"] < 0.05  # noise 0.01 m per axis (and, with origin, on the first pose)
