"""vo.eval agrees with evo 1.38.1 to 1e-6 relative on evo's own real test trajectories.

Every file pair of $SYNTHVO_REFDATA/trajectories: ATE (none, se3, sim3, origin, se3 on the first 100
poses), rotation ATE, RPE with delta 1 frame and 100 m (1 m on the small TUM/EuRoC scenes, where
evo finds no 100 m pair and neither may we), RPE after Sim(3), and the number of associated poses.
evo runs once per pair (module-scoped fixture); our side goes through the same path as ``vo eval``.
"""

from __future__ import annotations

import copy
import json
import logging

import numpy as np
import pytest

from vo.errors import InputError
from vo.eval.evaluate import evaluate, load_pair
from vo.eval.metrics import Stats, rpe_errors

evo = pytest.importorskip("evo", reason="evo (the reference implementation) is not installed")

PAIRS = {
    "kitti00_orb": ("KITTI_00_gt.txt", "KITTI_00_ORB.txt", "kitti"),
    "kitti00_sptam": ("KITTI_00_gt.txt", "KITTI_00_SPTAM.txt", "kitti"),
    "fr2_desk_orb": ("fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", "tum"),
    "fr1_xyz_rgbdslam": ("freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", "tum"),
    "euroc_v102": ("V102_groundtruth.csv", "V102.txt", "euroc"),
}
STATS = ("rmse", "mean", "median", "std", "min", "max")
RTOL = 1e-6
ATOL = 1e-12  # only for values that are rounding noise around 0 (the origin pose after --align-origin)
N_ALIGN = 100


def _evo_results(gt_path, est_path, fmt) -> dict:
    from evo import main_ape, main_rpe
    from evo.core import metrics, sync
    from evo.tools import file_interface as fi

    logging.getLogger("evo").setLevel(logging.ERROR)
    if fmt == "kitti":
        ref, est = fi.read_kitti_poses_file(gt_path), fi.read_kitti_poses_file(est_path)
    else:
        ref = (
            fi.read_euroc_csv_trajectory(gt_path) if fmt == "euroc" else fi.read_tum_trajectory_file(gt_path)
        )
        est = fi.read_tum_trajectory_file(est_path)
        ref, est = sync.associate_trajectories(ref, est)  # evo's defaults: max diff 0.01 s, offset 0
    PR = metrics.PoseRelation
    out = {"n": ref.num_poses}

    def ape(rel, **kw):
        return main_ape.ape(copy.deepcopy(ref), copy.deepcopy(est), rel, **kw).stats

    for name, kw in {
        "none": {},
        "se3": {"align": True},
        "sim3": {"align": True, "correct_scale": True},
        "origin": {"align_origin": True},
        "se3_first": {"align": True, "n_to_align": N_ALIGN},
    }.items():
        out[f"ate_{name}"] = ape(PR.translation_part, **kw)
        out[f"rot_{name}"] = ape(PR.rotation_angle_deg, **kw)
    delta_m = 100.0 if fmt == "kitti" else 1.0
    for key, delta, unit, kw in (
        ("1f", 1, metrics.Unit.frames, {}),
        ("m", delta_m, metrics.Unit.meters, {}),
        ("1f_sim3", 1, metrics.Unit.frames, {"align": True, "correct_scale": True}),
    ):
        for rel_name, rel in (("trans", PR.translation_part), ("rot", PR.rotation_angle_deg)):
            r = main_rpe.rpe(
                copy.deepcopy(ref),
                copy.deepcopy(est),
                rel,
                delta=delta,
                delta_unit=unit,
                all_pairs=False,
                **kw,
            )
            out[f"rpe_{key}_{rel_name}"] = r.stats
            out[f"rpe_{key}_{rel_name}_n"] = r.np_arrays["error_array"].size
    out["delta_m"] = delta_m
    return out


@pytest.fixture(scope="module", params=sorted(PAIRS))
def case(request, trajectories):
    gt_name, est_name, fmt = PAIRS[request.param]
    gt_path, est_path = trajectories / gt_name, trajectories / est_name
    pair = load_pair(gt_path, est_path, fmt, keep_duplicate_stamps=True)
    return request.param, pair, _evo_results(gt_path, est_path, fmt)


def assert_stats_equal(ours: Stats | dict, theirs: dict, what: str) -> None:
    ours = ours if isinstance(ours, dict) else ours.as_dict()
    for k in STATS:
        np.testing.assert_allclose(ours[k], theirs[k], rtol=RTOL, atol=ATOL, err_msg=f"{what}.{k}")


def test_associated_pose_count(case):
    name, pair, ref = case
    assert pair.T_ref.shape[0] == pair.T_est.shape[0] == ref["n"], name


@pytest.mark.parametrize("align", ["none", "se3", "sim3", "origin"])
def test_ate_and_rotation_ate(case, align):
    name, pair, ref = case
    d = evaluate(pair.T_ref, pair.T_est, align).as_dict()
    assert d["ate"]["n"] == d["ate_rot_deg"]["n"] == ref["n"]
    assert_stats_equal(d["ate"], ref[f"ate_{align}"], f"{name} ate {align}")
    assert_stats_equal(d["ate_rot_deg"], ref[f"rot_{align}"], f"{name} ate_rot_deg {align}")


def test_ate_aligned_on_first_poses(case):
    name, pair, ref = case
    d = evaluate(pair.T_ref, pair.T_est, "se3", align_frames=N_ALIGN).as_dict()
    assert_stats_equal(d["ate"], ref["ate_se3_first"], f"{name} ate se3 first {N_ALIGN}")
    assert_stats_equal(d["ate_rot_deg"], ref["rot_se3_first"], f"{name} rot se3 first {N_ALIGN}")


def test_rpe_one_frame(case):
    name, pair, ref = case
    d = evaluate(pair.T_ref, pair.T_est, "none").as_dict()
    assert d["rpe"]["delta_frames"] == 1
    assert d["rpe"]["trans"]["n"] == ref["rpe_1f_trans_n"] == ref["n"] - 1
    assert_stats_equal(d["rpe"]["trans"], ref["rpe_1f_trans"], f"{name} rpe trans")
    assert_stats_equal(d["rpe"]["rot_deg"], ref["rpe_1f_rot"], f"{name} rpe rot")
    # A rigid alignment leaves RPE unchanged; Sim(3) rescales it exactly as evo_rpe -as does.
    d_se3 = evaluate(pair.T_ref, pair.T_est, "se3").as_dict()
    assert_stats_equal(d_se3["rpe"]["trans"], ref["rpe_1f_trans"], f"{name} rpe trans se3")
    d_sim3 = evaluate(pair.T_ref, pair.T_est, "sim3").as_dict()
    assert_stats_equal(d_sim3["rpe"]["trans"], ref["rpe_1f_sim3_trans"], f"{name} rpe trans sim3")
    assert_stats_equal(d_sim3["rpe"]["rot_deg"], ref["rpe_1f_sim3_rot"], f"{name} rpe rot sim3")


def test_rpe_in_metres(case):
    name, pair, ref = case
    trans_m, rot_deg, (i, j) = rpe_errors(pair.T_ref, pair.T_est, ref["delta_m"], "m")
    assert_stats_equal(Stats.of(trans_m), ref["rpe_m_trans"], f"{name} rpe {ref['delta_m']} m trans")
    assert_stats_equal(Stats.of(rot_deg), ref["rpe_m_rot"], f"{name} rpe {ref['delta_m']} m rot")
    assert np.all(j > i) and i.size == ref["rpe_m_trans_n"] == ref["rpe_m_rot_n"]


def test_rpe_100m_fails_where_evo_fails(case):
    name, pair, ref = case
    if ref["delta_m"] == 100.0:  # KITTI 00: evo found 100 m pairs, compared in test_rpe_in_metres
        trans_m, _, _ = rpe_errors(pair.T_ref, pair.T_est, 100.0, "m")
        assert trans_m.size == ref["rpe_m_trans_n"] > 30
        return
    # evo raises "delta = 100 (m) produced an empty index list" on the small scenes; so do we, clearly.
    with pytest.raises(InputError, match="no pose pairs"):
        rpe_errors(pair.T_ref, pair.T_est, 100.0, "m")


def test_cli_json_matches_evo(case, tmp_path, trajectories):
    from vo.cli import main

    name, _, ref = case
    gt_name, est_name, fmt = PAIRS[name]
    out = tmp_path / "m.json"
    argv = ["eval", "--gt", str(trajectories / gt_name), "--est", str(trajectories / est_name)]
    argv += ["--format", fmt, "--align", "sim3", "--json", str(out), "--quiet"]  # evo's default association
    assert main(argv) == 0
    d = json.loads(out.read_text())
    assert d["n_poses"] == ref["n"]
    assert_stats_equal(d["ate"], ref["ate_sim3"], f"{name} cli ate sim3")
    assert_stats_equal(d["ate_rot_deg"], ref["rot_sim3"], f"{name} cli rot sim3")


@pytest.mark.parametrize("max_diff_s, offset_s", [(0.02, 0.005), (0.005, -0.003)])
def test_association_options_match_evo(trajectories, max_diff_s, offset_s):
    from evo import main_ape
    from evo.core import metrics, sync
    from evo.tools import file_interface as fi

    gt_path, est_path = trajectories / "fr2_desk_groundtruth.txt", trajectories / "fr2_desk_ORB.txt"
    ref, est = sync.associate_trajectories(
        fi.read_tum_trajectory_file(gt_path),
        fi.read_tum_trajectory_file(est_path),
        max_diff=max_diff_s,
        offset_2=offset_s,
    )
    theirs = main_ape.ape(ref, est, metrics.PoseRelation.translation_part, align=True).stats
    pair = load_pair(
        gt_path, est_path, "tum", t_max_diff_s=max_diff_s, t_offset_s=offset_s, keep_duplicate_stamps=True
    )
    assert pair.T_ref.shape[0] == ref.num_poses
    assert_stats_equal(
        evaluate(pair.T_ref, pair.T_est, "se3").ate, theirs, f"fr2_desk {max_diff_s} {offset_s}"
    )
