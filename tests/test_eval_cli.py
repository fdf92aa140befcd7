"""``vo eval`` end to end on small files in tmp_path: JSON keys, exit codes, errors, plot, --runs."""

from __future__ import annotations

import json
import logging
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
    assert run_eval("--gt", gt, "--est", est, "--plot", tmp_path / "p.pdf", "--quiet") == 0
    assert (tmp_path / "p.pdf").read_bytes()[:5] == b"%PDF-"  # the suffix names the format


@pytest.mark.parametrize("plot, json_name, message", [
    ("p.xyz", "m.json", "--plot {d}/p.xyz: expected a file name ending in one of"),
    ("p", "m.json", "--plot {d}/p: expected a file name ending in one of"),
    ("adir", "m.json", "--plot {d}/adir: is a folder"),
    ("p.png", "adir", "--json {d}/adir: is a folder, expected a file path"),
])
def test_bad_plot_or_json_path_exits_2_before_any_work(kitti_pair, tmp_path, capsys, plot, json_name,
                                                       message):
    """Refused before the evaluation, in one line: nothing is written (no JSON beside a plot that
    could not be made, no plot named otherwise than asked)."""
    gt, est = kitti_pair
    d = tmp_path / "o"
    (d / "adir").mkdir(parents=True)
    assert run_eval("--gt", gt, "--est", est, "--plot", d / plot, "--json", d / json_name, "--quiet") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message.format(d=d) in err[0], err
    assert sorted(p.name for p in d.iterdir()) == ["adir"] and not any((d / "adir").iterdir())


def test_duplicate_stamps_are_kept_as_evo_does_unless_refused(tmp_path, capsys, caplog):
    """evo keeps equal consecutive stamps (its own fr2_desk test data has one): so does vo eval, with
    a warning naming the line; --refuse-duplicate-stamps makes it an error that names the line."""
    gt = make_gt()
    stamps = np.arange(len(gt)) * 0.1
    stamps[7] = stamps[6]
    (tmp_path / "gt.txt").write_text(format_tum_poses(stamps, gt))
    (tmp_path / "est.txt").write_text(format_tum_poses(np.arange(len(gt)) * 0.1, gt))
    args = ["--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--quiet"]
    with caplog.at_level("WARNING", logger="vo.eval.io"):
        assert run_eval(*args) == 0
    msgs = [r.getMessage() for r in caplog.records if "duplicate" in r.getMessage()]
    assert len(msgs) == 1 and "gt.txt:8: 1 duplicate timestamp (" in msgs[0], msgs
    assert msgs[0].endswith("kept, as evo does"), msgs
    assert run_eval(*args, "--keep-duplicate-stamps") == 0
    capsys.readouterr()
    assert run_eval(*args, "--refuse-duplicate-stamps") == 2
    err = capsys.readouterr().err
    assert "gt.txt:8: duplicate timestamp" in err and len(err.strip().splitlines()) == 1, err
    assert run_eval(*args, "--refuse-duplicate-stamps", "--keep-duplicate-stamps") == 2


def test_stamps_that_never_meet_and_a_format_that_cannot_be_guessed_say_why(tmp_path, capsys):
    """The error line says what is likely wrong: one file's stamps in nanoseconds, two clocks that do
    not overlap, an EuRoC CSV under another suffix (no format is guessed from it)."""
    gt = make_gt()
    t = np.arange(len(gt)) * 0.1 + 100.0
    (tmp_path / "gt.txt").write_text(format_tum_poses(t, gt))
    (tmp_path / "ns.txt").write_text(format_tum_poses(t * 1e9, gt))
    (tmp_path / "late.txt").write_text(format_tum_poses(t + 1000.0, gt))
    (tmp_path / "euroc.txt").write_text("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n0,0,0,0,1,0,0,0\n")
    cases = [("ns.txt", "the estimate's stamps are about 1e+09 times the other's: in nanoseconds?"),
             ("late.txt", "the ground truth spans 100.000..111.900 s, the estimate 1100.000..1111.900 s: "
                          "another clock (--t-offset)?")]
    for est, message in cases:
        assert run_eval("--gt", tmp_path / "gt.txt", "--est", tmp_path / est, "--quiet") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no matching timestamps" in err[0] and message in err[0], err
    assert run_eval("--gt", tmp_path / "euroc.txt", "--est", tmp_path / "gt.txt", "--quiet") == 2
    err = capsys.readouterr().err
    assert "1 value on the first pose line: neither KITTI poses (12) nor a TUM trajectory (8); commas: an " \
           "EuRoC CSV?: give --format" in err, err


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
    caption, *table = capsys.readouterr().out.splitlines()
    assert "after SE(3) alignment (evo_ape -a)" in caption  # the table names its alignment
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


def test_a_nearly_straight_path_warns_that_ate_rot_shows_the_alignment(tmp_path, caplog):
    """On a straight drive the SE3 fit's rotation about the path comes from the sideways noise: a
    constant orientation error of the whole estimate after alignment, which the warning explains."""
    n = 60
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 2, 3] = np.linspace(0.0, 60.0, n)  # 60 m straight ahead
    gt[:, 0, 3] = 0.02 * np.sin(np.linspace(0, 3, n))  # a 2 cm weave
    write_kitti_poses(tmp_path / "gt.txt", gt)
    write_kitti_poses(tmp_path / "est.txt", noisy(gt, np.random.default_rng(1), sigma_m=0.01))
    turning = make_gt()  # a loop: well posed
    write_kitti_poses(tmp_path / "gt2.txt", turning)
    write_kitti_poses(tmp_path / "est2.txt", noisy(turning, np.random.default_rng(2)))

    def warnings(*args) -> list[str]:
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="vo.eval"):
            assert run_eval(*args, "--quiet") == 0
        return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]

    said = warnings("--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt")
    assert len(said) == 1 and "nearly on a line" in said[0] and "--align-origin" in said[0]
    assert warnings("--gt", tmp_path / "gt.txt", "--est", tmp_path / "est.txt", "--align-origin") == []
    assert warnings("--gt", tmp_path / "gt2.txt", "--est", tmp_path / "est2.txt") == []


def test_lateral_spread_of_lines_planes_and_clouds():
    from vo.eval.align import lateral_spread

    t = np.linspace(0, 1, 50)
    assert lateral_spread(np.column_stack([t, 2 * t, -t])) < 1e-7
    assert lateral_spread(np.column_stack([t, 0.1 * t**2, 0 * t])) < 0.05
    assert lateral_spread(np.random.default_rng(0).normal(size=(2000, 3))) > 0.9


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
    assert "gt.txt:1: 11 values on the first pose line: neither KITTI poses (12) nor a TUM trajectory (8)" \
        in proc.stderr and "Traceback" not in proc.stderr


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


def make_runs(tmp_path, sigmas=(("good", 0.01), ("bad", 0.2)), n_runs=3, tum_offset_s=None):
    """Method folders of ``vo run`` outputs (00.txt, 00_tum.txt) around ``make_gt()``; returns the GT
    path (KITTI, or TUM when ``tum_offset_s`` is given: the runs' stamps are that much ahead)."""
    gt = make_gt()
    stamps = 10.0 + 0.1 * np.arange(gt.shape[0])
    write_kitti_poses(tmp_path / "gt.txt", gt)
    write_tum_poses(tmp_path / "gt_tum.txt", stamps, gt)
    rng = np.random.default_rng(2)
    for method, sigma in sigmas:
        for k in range(n_runs):
            run = tmp_path / method / f"run{k}"
            run.mkdir(parents=True)
            est = noisy(gt, rng, sigma)
            write_kitti_poses(run / "00.txt", est)
            write_tum_poses(run / "00_tum.txt", stamps + (tum_offset_s or 0.0), est)
    return tmp_path / ("gt.txt" if tum_offset_s is None else "gt_tum.txt")


def test_runs_threshold_is_checked_per_run_and_names_the_runs(tmp_path, capsys):
    gt = make_runs(tmp_path)
    runs = ["--runs", tmp_path / "good", tmp_path / "bad"]
    assert run_eval("--gt", gt, *runs, "--max-ate-rmse-m", "0.1", "--quiet") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "3 of 6 runs past the thresholds" in err[0]
    assert all(f"bad/run{k}: ATE RMSE" in err[0] for k in range(3)) and "good/" not in err[0]
    assert run_eval("--gt", gt, *runs, "--max-ate-rmse-m", "1.0", "--quiet") == 0
    assert run_eval("--gt", gt, *runs, "--max-t-err-pct", "1e-6", "--quiet") == 1  # rel mean t_err
    assert "6 of 6 runs" in capsys.readouterr().err


def test_runs_plot_is_a_box_plot_of_each_method(tmp_path, capsys):
    from vo.eval.plots import runs_figure
    from vo.eval.runs import summarise_runs

    gt = make_runs(tmp_path)
    png = tmp_path / "runs.png"
    assert run_eval("--gt", gt, "--runs", tmp_path / "good", tmp_path / "bad", "--plot", png, "--quiet") == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = summarise_runs([tmp_path / "good", tmp_path / "bad"], gt)
    fig = runs_figure(rows)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["good\n(3 runs)", "bad\n(3 runs)"]
    points = [ln for ln in ax.lines if ln.get_gid() == "runs"]
    assert [sorted(ln.get_ydata()) for ln in points] == [sorted(r.ate_rmse_m) for r in rows]
    medians = [ln for ln in ax.lines if ln.get_linestyle() != "None" and len(ln.get_xdata()) == 2]
    assert any(np.allclose(ln.get_ydata(), np.median(rows[1].ate_rmse_m)) for ln in medians)  # a box


def test_runs_alignment_and_association_options_are_honoured(tmp_path, capsys):
    from vo.eval.evaluate import evaluate, load_pair

    gt = make_runs(tmp_path, sigmas=(("m", 0.05),), n_runs=2, tum_offset_s=50.0)
    out = tmp_path / "runs.json"
    args = ["--gt", gt, "--runs", tmp_path / "m", "--json", out, "--quiet"]
    assert run_eval(*args) == 2  # TUM ground truth: the runs' 00_tum.txt, 50 s ahead
    assert "no matching timestamps" in capsys.readouterr().err
    assert run_eval(*args, "--t-offset", "-50", "--align", "sim3", "--align-frames", "40") == 0
    d = json.loads(out.read_text())
    assert d["align"] == {"type": "sim3", "frames": 40} and d["format"] == "tum"
    pair = load_pair(gt, tmp_path / "m/run1/00_tum.txt", "tum", t_offset_s=-50.0)
    expected = evaluate(pair.T_ref, pair.T_est, "sim3", align_frames=40).ate.rmse
    assert d["runs"][0]["ate_rmse_m"][1] == pytest.approx(expected, rel=1e-12)
    assert expected != pytest.approx(evaluate(pair.T_ref, pair.T_est, "se3").ate.rmse, rel=1e-6)


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--rpe-delta", "2"], "--rpe-delta with --runs"),
        (["--rpe-unit", "m"], "--rpe-unit with --runs"),
        (["--t-offset", "1"], "--t-offset: KITTI pose files have no stamps"),
    ],
)
def test_options_that_do_not_apply_are_refused(tmp_path, capsys, extra, needle):
    gt = make_runs(tmp_path, n_runs=1)
    assert run_eval("--gt", gt, "--runs", tmp_path / "good", *extra, "--quiet") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_single_estimate_refuses_stamp_and_runs_options(kitti_pair, capsys):
    gt, est = kitti_pair
    assert run_eval("--gt", gt, "--est", est, "--t-max-diff", "0.5") == 2
    assert "--t-max-diff: KITTI pose files have no stamps" in capsys.readouterr().err
    assert run_eval("--gt", gt, "--est", est, "--sequence", "01") == 2
    assert "--sequence: only with --runs" in capsys.readouterr().err


def _significant_digits(number: str) -> int:
    digits = number.replace(".", "").lstrip("0").rstrip("0")
    return len(digits)


def test_plot_segments_top_view_and_round_legends():
    import re

    from vo.eval.evaluate import evaluate
    from vo.eval.plots import evaluation_figure

    # 101 m straight ahead (z) over a 2 m hill (y), x constant: a KITTI 100 m length has one segment;
    # the world frame is turned and moved, as TUM ground truth is, so camera 0 is not the identity.
    n = 102
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 2, 3] = np.linspace(0.0, 101.0, n)
    T[:, 1, 3] = -2.0 * np.sin(np.linspace(0.0, np.pi, n))
    T_w_c0 = np.eye(4)
    T_w_c0[:3, :3] = Rotation.from_rotvec([0.3, -1.0, 0.2]).as_matrix()
    T_w_c0[:3, 3] = (4.0, -7.0, 2.0)
    gt = T_w_c0 @ T
    est = noisy(gt, np.random.default_rng(5), 0.03)
    est[:, :3, 3] += np.linspace(0.0, 1.0, n)[:, None] * [0.0, 0.0, 1.0]  # some drift
    result = evaluate(gt, est, "se3")
    assert result.kitti["t_err_pct"] is not None
    fig = evaluation_figure(result)
    try:
        top, _, drift = fig.axes
        x, z = top.lines[0].get_data()  # the ground truth, in the ground plane of camera 0
        np.testing.assert_allclose(x, T[:, 0, 3], atol=1e-9)
        np.testing.assert_allclose(z, T[:, 2, 3], atol=1e-9)
        assert top.get_xlabel().startswith("x of camera 0") and top.get_ylabel().startswith("z of camera 0")
        one = [ln for ln in drift.lines if len(ln.get_xdata()) == 1]
        assert one and all(ln.get_marker() == "o" for ln in one)  # a single segment is a visible point
        assert drift.get_xlim()[0] <= 0.0 and drift.get_xlim()[1] >= 100.0  # the whole path
        legends = [t.get_text() for ax in fig.axes for t in ax.get_legend().get_texts()]
        numbers = [m for text in legends for m in re.findall(r"\d+(?:\.\d+)?", text) if m != "0"]
        assert numbers and all(_significant_digits(m) <= 2 for m in numbers), legends
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_plot_euroc_top_view_is_the_plane_of_largest_extent():
    from vo.eval.evaluate import evaluate
    from vo.eval.plots import evaluation_figure

    gt = make_gt()  # a loop in x-z with a small y wobble; the body frame is not a camera
    fig = evaluation_figure(evaluate(gt, gt, "none"), top_view="extent")
    x, z = fig.axes[0].lines[0].get_data()
    np.testing.assert_allclose(x, gt[:, 0, 3])
    np.testing.assert_allclose(z, gt[:, 2, 3])
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_every_metric_key_is_documented_in_formats_md_and_help_points_there(kitti_pair, tmp_path, capsys):
    from test_run_cli import documented_names, json_keys

    gt, est = kitti_pair
    out = tmp_path / "m.json"
    assert run_eval("--gt", gt, "--est", est, "--json", out, "--quiet") == 0
    keys = json_keys(json.loads(out.read_text()))
    (tmp_path / "r").mkdir()
    gt_runs = make_runs(tmp_path / "r", n_runs=1)
    assert run_eval("--gt", gt_runs, "--runs", tmp_path / "r/good", "--json", out, "--quiet") == 0
    keys |= json_keys(json.loads(out.read_text()))
    missing = keys - documented_names()
    assert not missing, f"vo eval --json keys not in docs/formats.md: {sorted(missing)}"
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    help_text = capsys.readouterr().out
    assert "docs/formats.md" in help_text and "CONTRACT.md" not in help_text
