"""vo validate: thresholds, the render cache, the injected faults, assert_vo and the pytest fixture.

Thresholds of the fault tests, from benchmarks/validate_margins.py on the short street at half KITTI
resolution (the ``short_street_half`` fixture): the good build over the clean input and three seeds
of +-1 gray level of input noise, and each fault. Measured first on the main of 15:30 and again after
the stereo, synth and RAFset work landed (16:59, figures below); the thresholds held both times.

- max_scale_err_pct 3.0: good |scale error| at most 0.53 % (2.14 % under one noise seed before the
  stereo seed fix), margin 0.86 over that worst case; a 5 % baseline error gives +4.56..+4.98 %.
- max_ate_m 0.5: good 0.025..0.070 m (0.237 m worst before), margin 2x; the right image one frame
  late gives 3.98..5.07 m.
- max_lost 0: no good run loses a frame; the right image one frame late loses 0..8 of 48.
- min_inlier_pct 93.5: good 96.57..96.69 % (95.97 % worst before), margin 2.5 points; without the
  forward-backward check 91.18..91.58 %. The ATE does not see that fault on rendered data
  (0.044..0.193 m, like the good build: PnP RANSAC and the Huber BA reject the extra bad tracks),
  the inlier share does.

On the real KITTI snippet the same faults give: scale +5.05 % (baseline), ATE 0.49 m (right image
late, 0.027 m good), inliers 80.0 % (no forward-backward check, 95.3 % good).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import HALF_KITTI, SCENES, SHORT_STREET
from vo.cli import main as vo_main
from vo.errors import InputError
from vo.faults import FAULTS, PerturbedSequence, faulty_calib
from vo.validate import Thresholds, split_assignments, validate_dataset

pytest_plugins = ["pytester"]

GOOD = {"max_scale_err_pct": 3.0, "max_ate_m": 0.5, "max_lost": 0, "min_inlier_pct": 93.5}
GOOD_ARGS = ["--max-scale-err-pct", "3.0", "--max-ate-m", "0.5", "--max-lost", "0",
             "--min-inlier-pct", "93.5"]


def test_modes_agree_with_the_pipeline():
    from synth.scene import VALIDATE_MODES
    from vo.pipeline import MODES

    assert set(VALIDATE_MODES) == set(MODES)


def test_scene_validate_section_is_strict(tmp_path):
    from synth.scene import load_scene

    s = load_scene(SCENES / "kitti_urban.yaml",
                   ["validate.max_ate_m=0.1", "validate.per_mode={descriptor: {max_lost: 2}}"])
    v = s.resolved["validate"]
    assert v["max_ate_m"] == 0.1 and v["per_mode"]["descriptor"]["max_lost"] == 2 and v["modes"] == ["stereo"]
    for bad, key in [
        ("validate.max_ate_m=-1", "validate.max_ate_m"),
        ("validate.modes=[foo]", "validate.modes"),
        ("validate.per_mode={descriptor: {max_lst: 2}}", "validate.per_mode.descriptor.max_lst"),
        ("validate.per_mode={sonar: {max_lost: 2}}", "validate.per_mode.sonar"),
        ("validate.max_lost=1.5", "validate.max_lost"),
        ("validate.min_inlier_pct=101", "validate.min_inlier_pct"),
        ("validate.align=sim2", "validate.align"),
    ]:
        with pytest.raises(InputError, match=key.replace(".", r"\.")):
            load_scene(SCENES / "kitti_urban.yaml", [bad])


def test_thresholds_name_what_failed():
    from vo.validate import RunMetrics

    m = RunMetrics(ate_m=0.2, drift_pct=3.0, scale_err_pct=-4.0, lost=2, frames=10, inlier_pct=90.0, fps=10.0,
                   runtime_s=1.0, stats={})
    t = Thresholds(max_ate_m=0.1, max_drift_pct=5.0, max_scale_err_pct=3.0, max_lost=1, min_inlier_pct=95.0)
    f = t.failures(m)
    assert f == ["ATE 0.2000 m > 0.1 m", "scale error -4.00 % beyond +/-3 %", "lost 2 > 1",
                 "inliers 90.0 % < 95 %"]
    both = Thresholds(max_ate_m=0.5, max_lost=0)
    assert Thresholds(max_ate_m=0.5).replaced_by(Thresholds(max_lost=0)) == both
    assert Thresholds(max_ate_m=0.5).replaced_by(Thresholds(max_ate_m=0.1)).max_ate_m == 0.1
    with pytest.raises(InputError, match="max-ate-m"):
        Thresholds(max_ate_m=-1.0)


def test_set_goes_to_the_scene_or_the_vo():
    scene, vo = split_assignments(
        ["rig.baseline_m=0.3", "frontend.fb_max_px=0.5", "scene.seed=3", "vo.seed=2"])
    assert scene == ["rig.baseline_m=0.3", "seed=3"] and vo == ["frontend.fb_max_px=0.5", "seed=2"]
    with pytest.raises(InputError, match="both a scene and a VO key"):
        split_assignments(["seed=1"])
    with pytest.raises(InputError, match="unknown key 'rgi'"):
        split_assignments(["rgi.baseline_m=1"])
    with pytest.raises(InputError, match="--dataset renders nothing"):
        split_assignments(["rig.baseline_m=0.3"], scenes=False)


def test_faults_change_only_what_they_name(short_street_half):
    from vo.dataset import open_sequence

    base = open_sequence(short_street_half)
    good = base.load(5)
    wrapped = PerturbedSequence(base, FAULTS["baseline_5pct"])
    assert wrapped.camera.baseline_m == pytest.approx(1.05 * base.camera.baseline_m, rel=1e-12)
    assert wrapped.camera.fx == base.camera.fx and len(wrapped) == len(base)
    late = PerturbedSequence(base, FAULTS["right_late_1_frame"]).load(5)
    assert (late.left == good.left).all() and (late.right == base.load(4).right).all()
    assert (PerturbedSequence(base, FAULTS["right_late_1_frame"]).load(0).right == base.load(0).right).all()
    # Tr rotated by exactly 1 degree, translation kept
    import numpy as np

    T = base.calib.T_c0_lidar
    T2 = faulty_calib(base.calib, FAULTS["tr_rotated_1deg"]).T_c0_lidar
    dR = T2[:3, :3] @ T[:3, :3].T
    assert np.degrees(np.arccos((np.trace(dR) - 1) / 2)) == pytest.approx(1.0, abs=1e-9)
    # seeded input noise: the same seed gives the same image, another seed another one
    from vo.faults import Faults

    a = PerturbedSequence(base, Faults(input_noise_dn=1, noise_seed=1)).load(3)
    b = PerturbedSequence(base, Faults(input_noise_dn=1, noise_seed=1)).load(3)
    c = PerturbedSequence(base, Faults(input_noise_dn=1, noise_seed=2)).load(3)
    assert (a.left == b.left).all() and (a.left != c.left).any()
    assert np.abs(a.left.astype(int) - base.load(3).left).max() == 1


@pytest.fixture(scope="module")
def good_report(short_street_half):
    return validate_dataset(short_street_half, modes=("stereo",), thresholds=Thresholds(**GOOD))


def test_good_build_passes(good_report):
    assert good_report.passed, good_report.table()


@pytest.mark.parametrize(
    "name, expect",
    [("baseline_5pct", "scale error"), ("right_late_1_frame", "ATE"), ("no_fb_check", "inliers")],
)
def test_each_stereo_fault_fails_validation(short_street_half, capsys, name, expect):
    rc = vo_main(["validate", "--dataset", str(short_street_half), "--quiet", "--inject", name, *GOOD_ARGS])
    out = capsys.readouterr().out
    assert rc == 1, out
    row = [line for line in out.splitlines() if "| stereo" in line][0]
    assert "FAIL" in row and expect in row, out
    assert f"fault injected: {name}" in out


def test_real_kitti_catches_the_stereo_faults(kitti_snippet, capsys):
    # The good build on real KITTI (ATE 0.027 m, scale +0.07 %, 95.3 % inliers) passes these; each
    # fault fails them (measured: scale +5.05 %, ATE 0.49 m, inliers 80.0 %).
    args = ["validate", "--dataset", str(kitti_snippet), "--quiet", "--max-ate-m", "0.1",
            "--max-scale-err-pct", "2.0", "--min-inlier-pct", "90"]
    assert vo_main(args) == 0, capsys.readouterr().out
    for name in ("baseline_5pct", "right_late_1_frame", "no_fb_check"):
        assert vo_main([*args, "--inject", name]) == 1, name
    capsys.readouterr()


def _scene_file(tmp_path: Path, validate: str = "") -> Path:
    sets = [*SHORT_STREET, *HALF_KITTI]
    import yaml

    doc = {"base": str(SCENES / "kitti_urban.yaml"), "frames": 20, "seed": 7, "lidar": {"enabled": False}}
    for s in sets:
        k, v = s.split("=", 1)
        node = doc
        parts = k.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(v)
    doc["lidar"].pop("azimuth_steps", None)
    path = tmp_path / "street.yaml"
    path.write_text(yaml.safe_dump(doc) + textwrap.dedent(validate))
    return path


def test_validate_renders_once_and_judges_by_the_scene_file(tmp_path, capsys, monkeypatch):
    scene = _scene_file(tmp_path, """
        validate:
          modes: [stereo]
          max_ate_m: 0.5
          max_lost: 0
          per_mode: {stereo: {max_scale_err_pct: 3.0}}
        """)
    cache = tmp_path / "cache"
    assert vo_main(["validate", str(scene), "--cache", str(cache), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| kitti_urban" in out and "pass" in out and "all 1 passed" in out
    [root] = [p for p in cache.iterdir() if not p.name.startswith(".")]
    assert (root / "manifest.json").is_file()

    import synth.writer

    def no_render(*a, **kw):
        raise AssertionError("rendered again")

    monkeypatch.setattr(synth.writer, "render_sequence", no_render)
    # the second call renders nothing; the CLI threshold replaces the file's
    assert vo_main(["validate", str(scene), "--cache", str(cache), "--quiet", "--max-ate-m", "0.0001"]) == 1
    out = capsys.readouterr().out
    assert "FAIL: ATE" in out and "> 0.0001 m" in out
    # a changed threshold in the file does not change the cache key either
    scene.write_text(scene.read_text().replace("max_ate_m: 0.5", "max_ate_m: 0.6"))
    assert vo_main(["validate", str(scene), "--cache", str(cache), "--quiet"]) == 0
    capsys.readouterr()
    # a --set of a scene key does
    with pytest.raises(AssertionError, match="rendered again"):
        vo_main(["validate", str(scene), "--cache", str(cache), "--quiet", "--set", "rig.baseline_m=0.5"])


def test_bad_input_exits_2(tmp_path, capsys, short_street_half):
    assert vo_main(["validate"]) == 2
    assert vo_main(["validate", str(tmp_path / "missing.yaml")]) == 2
    assert vo_main(["validate", "--dataset", str(tmp_path)]) == 2
    assert vo_main(["validate", "--dataset", str(short_street_half), "--inject", "gremlins"]) == 2
    assert vo_main(["validate", "--dataset", str(short_street_half), "--set", "frontend.nope=1"]) == 2
    assert vo_main(["validate", "--dataset", str(short_street_half), "--max-ate-m", "-1"]) == 2
    err = capsys.readouterr().err
    assert "missing.yaml" in err and "gremlins" in err and "frontend.nope" in err


def test_a_camera_that_does_not_move_is_validated_and_its_scale_unknown(tmp_path, capsys):
    """A still camera (no path, no scale to compare) with ``--align none`` (the alignments need a
    path that turns): ATE and lost frames are judged as anywhere; a scale threshold fails by name
    instead of the whole run being refused."""
    from tests.test_dataset_vo import make_sequence
    from vo.eval.io import write_kitti_poses

    root = make_sequence(tmp_path / "data", n=6, size=(320, 240), disparity_px=25)
    (root / "poses").mkdir()
    write_kitti_poses(root / "poses" / "00.txt", np.repeat(np.eye(4)[None], 6, axis=0))
    assert vo_main(["validate", "--dataset", str(root), "--quiet"]) == 2  # --align se3 by default
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "alignment impossible" in err[0] and "vo validate --align none" in err[0], err
    assert "--align-origin" not in err[0]  # vo eval's option, which vo validate does not have
    args = ["validate", "--dataset", str(root), "--quiet", "--align", "none"]
    assert vo_main([*args, "--max-ate-m", "0.01", "--max-lost", "0"]) == 0
    capsys.readouterr()
    assert vo_main([*args, "--max-scale-err-pct", "1"]) == 1
    out = capsys.readouterr().out
    assert "scale error unknown (the estimate does not move) with max 1 %" in out, out


def test_assert_vo_fails_with_the_table(short_street_half):
    from vo.faults import FAULTS
    from vo.testing import assert_vo

    report = assert_vo(short_street_half, "stereo", **GOOD)
    assert report.passed
    with pytest.raises(AssertionError) as e:
        assert_vo(short_street_half, "stereo", faults=FAULTS["baseline_5pct"], **GOOD)
    msg = str(e.value)
    assert "| scene" in msg and "FAIL: " in msg and "scale error +" in msg and "1 of 1 failed" in msg


def test_pytest_fixture_reports_the_table(pytester, short_street_half):
    pytester.makeconftest('pytest_plugins = ["vo.testing"]\n')
    pytester.makepyfile(f"""
        def test_good(vo_validate):
            vo_validate({str(short_street_half)!r}, "stereo", max_ate_m=0.5)

        def test_too_strict(vo_validate):
            vo_validate({str(short_street_half)!r}, "stereo", max_ate_m=0.0001)
        """)
    result = pytester.runpytest_inprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*FAIL: ATE * m > 0.0001 m*"])


# mono_lidar on the same street (benchmarks/validate_margins.py ROOT --mode mono_lidar, 16:59 main):
# good scale error +0.08..+0.18 %, ATE 0.031..0.047 m over the clean input and two noise seeds
# (+0.37 %, 0.045 m worst on the RAFset branch before it landed). Tr pitched by 1 degree: scale
# -2.49..-3.06 %, ATE 0.26..0.32 m; LIDAR ranges 2 % long: scale +2.01..+2.24 %, ATE 0.21..0.23 m.
# Thresholds: scale error 1.2 % (the worst good value, 0.37 %, plus 0.83), ATE 0.15 m (3x).
# (A 1-degree yaw of Tr, tr_yawed_1deg, moves the drift from 0.53..0.67 % to 0.83..0.93 % and the ATE
# to 0.048..0.056 m only: not tested, too close to the good build's spread on this short street.)
MONO_GOOD = {"max_scale_err_pct": 1.2, "max_ate_m": 0.15, "max_lost": 0}


def test_mono_lidar_good_build_passes(short_street_half):
    report = validate_dataset(short_street_half, modes=("mono_lidar",), thresholds=Thresholds(**MONO_GOOD))
    assert report.passed, report.table()


@pytest.mark.parametrize("name", ["tr_rotated_1deg", "lidar_ranges_2pct"])
def test_each_mono_lidar_fault_fails_validation(short_street_half, name):
    from vo.testing import assert_vo

    with pytest.raises(AssertionError, match="FAIL: .*scale error"):  # (the ATE may fail too)
        assert_vo(short_street_half, "mono_lidar", faults=FAULTS[name], **MONO_GOOD)


def test_dataset_on_the_colour_pair_with_cameras(short_street_half, tmp_path, capsys):
    """``vo validate --dataset ROOT --cameras 2,3`` on a colour-layout root judges the estimate that
    ``vo run --cameras 2,3`` writes (camera 0's): the same ATE as ``vo eval`` of that file; without
    --dataset, --cameras is refused."""
    import json
    import shutil

    from tests.test_dataset_vo import _colour_layout

    root, _ = _colour_layout(short_street_half, tmp_path / "colour")
    (root / "poses").mkdir()
    shutil.copy(short_street_half / "poses" / "00.txt", root / "poses" / "00.txt")
    assert vo_main(["run", str(root), "--mode", "stereo", "--cameras", "2,3", "--out", str(tmp_path / "o"),
                    "--quiet"]) == 0
    assert vo_main(["eval", "--gt", str(root / "poses" / "00.txt"), "--est", str(tmp_path / "o" / "00.txt"),
                    "--json", str(tmp_path / "m.json"), "--quiet"]) == 0
    ate = json.loads((tmp_path / "m.json").read_text())["ate"]["rmse"]
    report = validate_dataset(root, cameras=(2, 3))
    assert report.passed and report.results[0].metrics.ate_m == pytest.approx(ate, abs=1e-6)
    capsys.readouterr()
    assert vo_main(["validate", str(SCENES / "kitti_urban.yaml"), "--cameras", "2,3", "--quiet"]) == 2
    assert "--cameras goes with --dataset" in capsys.readouterr().err
