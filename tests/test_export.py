"""``synth export`` and ``synth render --format``: the EuRoC (ASL) and TUM RGB-D layouts of a small
rendered street, read back the way other tools read them (evo, vo eval, TUM's association rules),
against the KITTI layout they come from; the IMU dead-reckoned from the files; error cases."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from synth.cli import main as synth_main
from synth.export import EUROC_GT_COLUMNS, EUROC_IMU_HEADER, TUM_DEPTH_FACTOR
from synth.imu import integrate_imu
from vo.eval.io import read_kitti_poses, write_tum_poses
from vo.geometry import R_from_quat_xyzw, inv_T, rotation_angle, so3_log
from vo.kitti_format import read_times

SCENES = Path(__file__).resolve().parents[1] / "scenes"

# 100 m of street with a corner and a speed change, 2 frames a second (about 14 s, 28 frames) at a
# tiny resolution without LIDAR; the IMU mounted with a lever arm and a rotation about every axis.
STREET = [
    "trajectory.waypoints_m=[[0, 0], [60, 0], [60, 40]]",
    "trajectory.stops=[]",
    "trajectory.speed_profile=[{from_m: 0, speed_mps: 8.0}, {from_m: 30, speed_mps: 6.0}]",
    "rate_hz=2",
    "rig.resolution_px=[160, 48]", "rig.fx_px=92.68", "rig.fy_px=91.77", "rig.cx_px=77.85", "rig.cy_px=23.18",
    "lidar.enabled=false",
    "imu.mount={xyz_m: [0.3, -0.2, 1.1], rpy_deg: [10, -20, 30]}",
]


def run(argv, capsys=None) -> tuple[int, str]:
    try:
        code = synth_main([str(a) for a in argv])
    except SystemExit as e:  # argparse
        code = e.code
    err = capsys.readouterr().err if capsys is not None else ""
    return code, err


@pytest.fixture(scope="module")
def street(tmp_path_factory) -> Path:
    """ROOT of the rendered street, with ROOT/euroc/00 and ROOT/tum_rgbd/00 from render --format."""
    root = tmp_path_factory.mktemp("export") / "data"
    argv = ["render", SCENES / "kitti_urban.yaml", "--out", root, "--seed", "3", "--quiet",
            "--format", "euroc", "--format", "tum_rgbd"]
    for s in STREET:
        argv += ["--set", s]
    code, _ = run(argv)
    assert code == 0
    return root


def _csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(int64 stamps, float values) of an EuRoC CSV (the stamps read as integers, not floats)."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    stamps = np.array([int(ln.split(",", 1)[0]) for ln in lines], dtype=np.int64)
    values = np.array([[float(v) for v in ln.split(",")[1:]] for ln in lines])
    return stamps, values


def _camera_stamps(cam_dir: Path) -> np.ndarray:
    lines = (cam_dir / "data.csv").read_text().splitlines()[1:]
    return np.array([int(ln.split(",")[0]) for ln in lines], dtype=np.int64)


def _T_BS(path: Path) -> np.ndarray:
    return np.array(yaml.safe_load(path.read_text())["T_BS"]["data"], dtype=float).reshape(4, 4)


def _gt_poses(values: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(values), 1, 1))
    T[:, :3, 3] = values[:, :3]
    T[:, :3, :3] = R_from_quat_xyzw(np.column_stack([values[:, 4:7], values[:, 3]]))
    return T


def test_euroc_layout_columns_and_calibration(street):
    mav0 = street / "euroc" / "00" / "mav0"
    n = len(read_times(street / "sequences" / "00" / "times.txt"))
    imu_csv = (mav0 / "imu0" / "data.csv").read_text().splitlines()
    assert imu_csv[0] == EUROC_IMU_HEADER and len(imu_csv[1].split(",")) == 7
    gt_csv = (mav0 / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()
    assert gt_csv[0] == ", ".join(EUROC_GT_COLUMNS) and len(gt_csv[1].split(",")) == 17
    assert gt_csv[0].startswith("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w []")
    assert gt_csv[0].endswith("b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")
    for cam in ("cam0", "cam1"):
        lines = (mav0 / cam / "data.csv").read_text().splitlines()
        assert lines[0] == "#timestamp [ns],filename" and len(lines) == n + 1
        for line in lines[1:]:
            stamp, name = line.split(",")
            assert name == f"{stamp}.png" and (mav0 / cam / "data" / name).is_file()
        sensor = yaml.safe_load((mav0 / cam / "sensor.yaml").read_text())
        assert sensor["sensor_type"] == "camera" and sensor["camera_model"] == "pinhole"
        assert sensor["resolution"] == [160, 48] and sensor["rate_hz"] == 2.0
        assert sensor["intrinsics"] == [92.68, 91.77, 77.85, 23.18]
        assert sensor["distortion_model"] == "radial-tangential"
        assert sensor["distortion_coefficients"] == [0.0] * 4
    # cam1 = cam0 moved by the baseline along cam0's x; T_BS = inv(T_body_imu) T_body_cam0
    T0, T1 = _T_BS(mav0 / "cam0" / "sensor.yaml"), _T_BS(mav0 / "cam1" / "sensor.yaml")
    T_c0_c1 = np.eye(4)
    T_c0_c1[0, 3] = 0.54
    assert np.allclose(inv_T(T0) @ T1, T_c0_c1, atol=1e-12)
    from synth.scene import load_scene

    scene = load_scene(street / "sequences" / "00" / "scene.yaml")
    assert np.allclose(T0, inv_T(scene.imu.T_body_imu) @ scene.rig.T_body_cam0, atol=1e-15)
    imu = yaml.safe_load((mav0 / "imu0" / "sensor.yaml").read_text())
    assert imu["sensor_type"] == "imu" and imu["rate_hz"] == 200.0
    assert np.allclose(_T_BS(mav0 / "imu0" / "sensor.yaml"), np.eye(4))
    assert imu["gyroscope_noise_density"] == 0.0 and imu["accelerometer_random_walk"] == 0.0
    kalibr = street / "euroc" / "00" / "kalibr"
    k_imu = yaml.safe_load((kalibr / "imu.yaml").read_text())
    assert set(k_imu) == {"accelerometer_noise_density", "accelerometer_random_walk",
                          "gyroscope_noise_density", "gyroscope_random_walk", "rostopic", "update_rate"}
    chain = yaml.safe_load((kalibr / "camchain-imucam.yaml").read_text())
    assert np.allclose(chain["cam0"]["T_cam_imu"], inv_T(T0))
    assert np.allclose(chain["cam1"]["T_cam_imu"], inv_T(T1))
    assert np.allclose(chain["cam1"]["T_cn_cnm1"], inv_T(T1) @ T0)
    assert chain["cam0"]["distortion_model"] == "radtan"
    assert chain["cam1"]["intrinsics"] == sensor["intrinsics"]
    info = json.loads((street / "euroc" / "00" / "export.json").read_text())
    assert info["seed"] == 3 and info["imu"]["rate_hz"] == 200.0 and info["format"] == "euroc"


def test_stamps_of_camera_imu_and_ground_truth_share_one_clock(street):
    mav0 = street / "euroc" / "00" / "mav0"
    times = read_times(street / "sequences" / "00" / "times.txt")
    cam_ns, cam1_ns = _camera_stamps(mav0 / "cam0"), _camera_stamps(mav0 / "cam1")
    imu_ns, _ = _csv(mav0 / "imu0" / "data.csv")
    gt_ns, _ = _csv(mav0 / "state_groundtruth_estimate0" / "data.csv")
    assert np.array_equal(cam_ns, cam1_ns)
    assert np.array_equal(cam_ns, np.arange(len(times)) * 500_000_000)  # frame i at i / 2 Hz
    assert np.allclose(cam_ns * 1e-9, times, rtol=1e-6, atol=0)  # times.txt: the same clock
    assert np.array_equal(imu_ns, np.arange(len(imu_ns)) * 5_000_000)  # 200 Hz from the first frame
    assert imu_ns[0] == cam_ns[0] and imu_ns[-1] == cam_ns[-1]
    assert np.all(np.isin(cam_ns, imu_ns)) and np.array_equal(gt_ns, imu_ns)
    tum = street / "tum_rgbd" / "00"
    rgb = [ln.split()[0] for ln in (tum / "rgb.txt").read_text().splitlines() if not ln.startswith("#")]
    assert np.array_equal(np.rint(np.array(rgb, dtype=float) * 1e9).astype(np.int64), cam_ns)


def test_integrating_the_exported_imu_reproduces_the_ground_truth(street):
    """RK4 on the 200 Hz samples read from imu0/data.csv, from the ground truth's first row, for 10 s.
    The residual (measured about 1 mm) is first order in the sample interval: with the lever arm of
    this mount, the specific force jumps where the path's curvature derivative does (tests/test_imu.py)."""
    mav0 = street / "euroc" / "00" / "mav0"
    imu_ns, imu = _csv(mav0 / "imu0" / "data.csv")
    gt_ns, gt = _csv(mav0 / "state_groundtruth_estimate0" / "data.csv")
    keep = imu_ns <= 10_000_000_000
    assert keep.sum() == 2001
    T_gt = _gt_poses(gt)
    g = yaml.safe_load((street / "sequences" / "00" / "scene.yaml").read_text())["imu"]["gravity_mps2"]
    R, p, v = integrate_imu(imu_ns[keep] * 1e-9, imu[keep, :3], imu[keep, 3:], T_gt[0, :3, :3],
                            T_gt[0, :3, 3], gt[0, 7:10], g)
    end = int(np.searchsorted(gt_ns, 10_000_000_000))
    pos_err = np.linalg.norm(p[-1] - T_gt[end, :3, 3])
    rot_err_deg = np.degrees(rotation_angle(R[-1].T @ T_gt[end, :3, :3]))
    travelled = np.linalg.norm(np.diff(T_gt[: end + 1, :3, 3], axis=0), axis=1).sum()
    assert travelled > 60.0  # through the corner and the speed change
    assert pos_err < 0.01 and rot_err_deg < 0.01
    assert np.linalg.norm(v[-1] - gt[end, 7:10]) < 0.002


def test_imu_rates_agree_with_finite_differences_of_the_ground_truth(street):
    mav0 = street / "euroc" / "00" / "mav0"
    imu_ns, imu = _csv(mav0 / "imu0" / "data.csv")
    gt_ns, gt = _csv(mav0 / "state_groundtruth_estimate0" / "data.csv")
    assert np.array_equal(imu_ns, gt_ns)
    T = _gt_poses(gt)
    dt = 0.005
    w_fd = np.array([so3_log(T[k - 1, :3, :3].T @ T[k + 1, :3, :3]) for k in range(1, len(T) - 1)]) / (2 * dt)
    a_fd = (T[2:, :3, 3] - 2 * T[1:-1, :3, 3] + T[:-2, :3, 3]) / dt**2
    f_fd = np.einsum("nji,nj->ni", T[1:-1, :3, :3], a_fd - [0.0, 0.0, -9.81])
    v_fd = (T[2:, :3, 3] - T[:-2, :3, 3]) / (2 * dt)
    # central differences are O(dt^2); where the motion has a kink or jump they are off by more
    w_err = np.linalg.norm(imu[1:-1, :3] - w_fd, axis=1)
    f_err = np.linalg.norm(imu[1:-1, 3:] - f_fd, axis=1)
    assert np.median(w_err) < 1e-5 and np.percentile(w_err, 99) < 1e-3
    assert np.median(f_err) < 1e-3 and np.percentile(f_err, 99) < 0.05
    assert np.abs(gt[1:-1, 7:10] - v_fd).max() < 1e-3
    assert np.abs(imu[:, :3]).max() > 0.1 and np.abs(imu[:, 3:5]).max() > 1.0  # it turns and accelerates


def test_evo_reads_the_ground_truth_as_the_kitti_poses(street):
    from evo.tools import file_interface

    kitti = read_kitti_poses(street / "poses" / "00.txt")
    mav0 = street / "euroc" / "00" / "mav0"
    traj = file_interface.read_euroc_csv_trajectory(str(mav0 / "state_groundtruth_estimate0" / "data.csv"))
    cam_ns = _camera_stamps(mav0 / "cam0")
    at_frames = np.isin(np.rint(traj.timestamps * 1e9).astype(np.int64), cam_ns)
    assert at_frames.sum() == len(kitti)
    T_W_C = np.array(traj.poses_se3)[at_frames] @ _T_BS(mav0 / "cam0" / "sensor.yaml")
    assert np.abs(inv_T(T_W_C[0]) @ T_W_C - kitti).max() < 1e-9
    # the world is z up with the road at z = 0: the IMU rides 1.1 m above it (its mount), the body's
    # small pitch aside
    assert np.allclose(np.array(traj.poses_se3)[:, 2, 3], 1.1, atol=0.02)
    tum = file_interface.read_tum_trajectory_file(str(street / "tum_rgbd" / "00" / "groundtruth.txt"))
    T_W_C = np.array(tum.poses_se3)
    assert len(T_W_C) == len(kitti) and np.abs(inv_T(T_W_C[0]) @ T_W_C - kitti).max() < 1e-9
    assert np.allclose(tum.timestamps, cam_ns * 1e-9, atol=1e-12)


def test_vo_eval_round_trips_the_euroc_ground_truth(street, tmp_path, capsys):
    """An estimate in camera 0's frame, moved to the body with the export's own T_BS, evaluated
    against the EuRoC CSV by ``vo eval --format euroc``: zero error after SE(3) alignment."""
    from vo.cli import main as vo_main

    mav0 = street / "euroc" / "00" / "mav0"
    T_B_C = _T_BS(mav0 / "cam0" / "sensor.yaml")
    times = read_times(street / "sequences" / "00" / "times.txt")
    est = read_kitti_poses(street / "poses" / "00.txt") @ inv_T(T_B_C)  # T_c0_b: the body in c0's frame
    write_tum_poses(tmp_path / "est.txt", times, est)
    out = tmp_path / "m.json"
    code = vo_main(["eval", "--gt", str(mav0 / "state_groundtruth_estimate0" / "data.csv"), "--est",
                    str(tmp_path / "est.txt"), "--format", "euroc", "--align", "se3", "--json", str(out)])
    assert code == 0, capsys.readouterr().err
    m = json.loads(out.read_text())
    assert m["ate"]["n"] == len(times) and m["ate"]["rmse"] < 1e-6 and m["ate_rot_deg"]["max"] < 1e-4
    assert m["length_m"] > 60.0


def test_vo_eval_moves_the_body_ground_truth_to_the_camera_with_gt_sensor(street, tmp_path, capsys):
    """A camera-0 estimate (the render's exact poses) against the EuRoC body ground truth: with
    ``--gt-sensor cam0/sensor.yaml`` zero error; without it, the lever arm and the mount's axes."""
    from vo.cli import main as vo_main

    mav0 = street / "euroc" / "00" / "mav0"
    times = read_times(street / "sequences" / "00" / "times.txt")
    write_tum_poses(tmp_path / "est.txt", times, read_kitti_poses(street / "poses" / "00.txt"))
    gt = str(mav0 / "state_groundtruth_estimate0" / "data.csv")
    base = ["eval", "--gt", gt, "--est", str(tmp_path / "est.txt"), "--format", "euroc"]
    for extra, ok in (([], False), (["--gt-sensor", str(mav0 / "cam0" / "sensor.yaml")], True)):
        out = tmp_path / "m.json"
        assert vo_main([*base, *extra, "--json", str(out), "--quiet"]) == 0, capsys.readouterr().err
        m = json.loads(out.read_text())
        if ok:
            assert m["ate"]["rmse"] < 1e-6 and m["ate_rot_deg"]["max"] < 1e-4
        else:
            assert m["ate"]["rmse"] > 0.05 and m["ate_rot_deg"]["max"] > 10.0
    # the same through an OpenCV-style header and a rotation printed to 6 digits
    T = _T_BS(mav0 / "cam0" / "sensor.yaml")
    rows = ", ".join(f"{v:.6f}" for v in T.ravel())
    (tmp_path / "six.yaml").write_text(f"%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [{rows}]\n")
    out = tmp_path / "m6.json"
    assert vo_main([*base, "--gt-sensor", str(tmp_path / "six.yaml"), "--json", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["ate"]["rmse"] < 1e-5


def test_vo_eval_runs_take_gt_sensor_too(street, tmp_path, capsys):
    """``vo eval --runs`` with ``--gt-sensor``: the camera-0 estimates of a run folder (SS_tum.txt,
    here the render's exact poses) against the body ground truth score as the camera's."""
    from vo.cli import main as vo_main

    mav0 = street / "euroc" / "00" / "mav0"
    times = read_times(street / "sequences" / "00" / "times.txt")
    run = tmp_path / "exact" / "run0"
    run.mkdir(parents=True)
    write_tum_poses(run / "00_tum.txt", times, read_kitti_poses(street / "poses" / "00.txt"))
    gt = str(mav0 / "state_groundtruth_estimate0" / "data.csv")
    ates = []
    for extra in ([], ["--gt-sensor", str(mav0 / "cam0" / "sensor.yaml")]):
        out = tmp_path / "m.json"
        assert vo_main(["eval", "--runs", str(tmp_path / "exact"), "--gt", gt, "--format", "euroc", *extra,
                        "--json", str(out), "--quiet"]) == 0, capsys.readouterr().err
        ates.append(json.loads(out.read_text())["runs"][0]["ate_rmse_m"][0])
    assert ates[0] > 0.05 and ates[1] < 1e-6, ates


@pytest.mark.parametrize("text,needle", [
    ("sensor_type: camera\n", "no T_BS"),
    ("T_BS: {cols: 4, rows: 3, data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0]}\n", "rows: 3"),
    ("T_BS: {cols: 4, rows: 4, data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0]}\n", "expected 16 numbers"),
    ("T_BS: {cols: 4, rows: 4, data: [1, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}\n", "not orthonormal"),
    ("T_BS: {cols: 4, rows: 4, data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1]}\n", "last row"),
    ("T_BS: [1, 2\n", "not YAML"),
    (None, "no such sensor file"),
])
def test_a_bad_gt_sensor_file_exits_2_naming_it(street, tmp_path, capsys, text, needle):
    from vo.cli import main as vo_main

    mav0 = street / "euroc" / "00" / "mav0"
    sensor = tmp_path / "sensor.yaml"
    if text is not None:
        sensor.write_text(text)
    times = read_times(street / "sequences" / "00" / "times.txt")
    write_tum_poses(tmp_path / "est.txt", times, read_kitti_poses(street / "poses" / "00.txt"))
    gt = str(mav0 / "state_groundtruth_estimate0" / "data.csv")
    code = vo_main(["eval", "--gt", gt, "--est", str(tmp_path / "est.txt"), "--gt-sensor", str(sensor),
                    "--json", str(tmp_path / "m.json")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and str(sensor) in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.json").exists()


def _tum_file_list(path: Path) -> dict[float, list[str]]:
    """TUM's associate.py ``read_file_list``: '#' lines skipped, fields split on spaces/commas/tabs."""
    text = path.read_text().replace(",", " ").replace("\t", " ")
    rows = [[v for v in line.split(" ") if v.strip()] for line in text.split("\n") if line and line[0] != "#"]
    return {float(r[0]): r[1:] for r in rows if len(r) > 1}


def test_tum_rgbd_depth_decodes_to_the_kitti_depth_and_associates(street):
    tum = street / "tum_rgbd" / "00"
    seq = street / "sequences" / "00"
    rgb, depth = _tum_file_list(tum / "rgb.txt"), _tum_file_list(tum / "depth.txt")
    # associate.py: greedy nearest pairs within 0.02 s; here every pair has a difference of 0
    assert sorted(rgb) == sorted(depth) and len(rgb) == len(read_times(seq / "times.txt"))
    pairs = [ln.split() for ln in (tum / "associations.txt").read_text().splitlines()]
    assert [(float(a), b, float(c), d) for a, b, c, d in pairs] == [
        (t, rgb[t][0], t, depth[t][0]) for t in sorted(rgb)]
    checked = 0
    for i, t in enumerate(sorted(rgb)):
        d_tum = cv2.imread(str(tum / depth[t][0]), cv2.IMREAD_UNCHANGED)
        d_kitti = cv2.imread(str(seq / "depth_0" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert d_tum.dtype == np.uint16 and d_tum.shape == d_kitti.shape
        m_tum, m_kitti = d_tum / TUM_DEPTH_FACTOR, d_kitti / 256.0
        in_range = m_kitti <= 65535 / TUM_DEPTH_FACTOR
        assert np.array_equal(d_tum[~in_range], np.zeros((~in_range).sum(), np.uint16))
        assert np.array_equal(d_tum[in_range] == 0, d_kitti[in_range] == 0)
        assert np.abs(m_tum - m_kitti)[in_range].max() <= 0.5 / TUM_DEPTH_FACTOR + 1e-12
        checked += int(np.count_nonzero(d_tum))
        color = cv2.imread(str(tum / rgb[t][0]), cv2.IMREAD_UNCHANGED)
        gray = cv2.imread(str(seq / "image_0" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert color.shape == (*gray.shape, 3) and all(np.array_equal(color[..., c], gray) for c in range(3))
    assert checked > 1000
    gt = _tum_file_list(tum / "groundtruth.txt")
    assert sorted(gt) == sorted(rgb)


def test_export_command_gives_the_same_files_as_render_format(street, tmp_path, capsys):
    out = tmp_path / "euroc"
    code, err = run(["export", street, "--format", "euroc", "--out", out, "--quiet"], capsys)
    assert code == 0, err
    ref = street / "euroc" / "00"
    files = sorted(p.relative_to(ref) for p in ref.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    for rel in files:
        if rel.name != "export.json":  # names the source path
            assert (ref / rel).read_bytes() == (out / rel).read_bytes(), rel
    # EuRoC images are the rendered PNGs themselves
    first = sorted((ref / "mav0" / "cam1" / "data").iterdir(), key=lambda p: int(p.stem))[0]
    assert first.read_bytes() == (street / "sequences" / "00" / "image_1" / "000000.png").read_bytes()
    # an existing DIR is refused without --force (before any work), replaced with it
    code, err = run(["export", street, "--format", "euroc", "--out", out], capsys)
    assert code == 2 and str(out) in err and "--force" in err
    code, err = run(["export", street, "--format", "tum_rgbd", "--out", out, "--force", "--quiet"], capsys)
    assert code == 0 and (out / "rgb.txt").is_file() and not (out / "mav0").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


@pytest.fixture
def copy(street, tmp_path) -> Path:
    root = tmp_path / "copy"
    shutil.copytree(street / "sequences", root / "sequences")
    shutil.copytree(street / "poses", root / "poses")
    return root


def test_noise_is_seeded_and_its_biases_are_in_the_ground_truth(copy, street, tmp_path, capsys):
    """The IMU section of scene.yaml drives the export: noise and biases (Kalibr units) appear in the
    readings, in the ground truth's bias columns and in imu.yaml; the cameras are untouched."""
    scene_path = copy / "sequences" / "00" / "scene.yaml"
    doc = yaml.safe_load(scene_path.read_text())
    doc["imu"].update(gyroscope_noise_density=0.001, gyroscope_random_walk=0.0002,
                      accelerometer_noise_density=0.01, accelerometer_random_walk=0.002,
                      accelerometer_bias_mps2=[0.1, 0.0, -0.05])
    scene_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    outs = []
    for k in range(2):
        out = tmp_path / f"noisy{k}"
        code, err = run(["export", copy, "--format", "euroc", "--out", out, "--quiet"], capsys)
        assert code == 0, err
        outs.append(out)
    a, b = (o / "mav0" / "imu0" / "data.csv" for o in outs)
    assert a.read_bytes() == b.read_bytes()  # seeded
    _, noisy = _csv(a)
    _, clean = _csv(street / "euroc" / "00" / "mav0" / "imu0" / "data.csv")
    _, gt = _csv(outs[0] / "mav0" / "state_groundtruth_estimate0" / "data.csv")
    white = noisy - clean - gt[:, 10:16]
    assert white[:, :3].std() == pytest.approx(0.001 * np.sqrt(200.0), rel=0.1)
    assert white[:, 3:].std() == pytest.approx(0.01 * np.sqrt(200.0), rel=0.1)
    assert np.allclose(gt[0, 13:16], [0.1, 0.0, -0.05]) and np.abs(np.diff(gt[:, 10:13], axis=0)).max() > 0
    k_imu = yaml.safe_load((outs[0] / "kalibr" / "imu.yaml").read_text())
    assert k_imu["gyroscope_random_walk"] == 0.0002 and k_imu["accelerometer_noise_density"] == 0.01
    ref = street / "euroc" / "00" / "mav0" / "cam0" / "data.csv"
    assert (outs[0] / "mav0" / "cam0" / "data.csv").read_bytes() == ref.read_bytes()


def test_root_without_scene_refuses_the_imu_or_exports_cameras_only(copy, tmp_path, capsys):
    (copy / "sequences" / "00" / "scene.yaml").unlink()
    out = tmp_path / "e"
    code, err = run(["export", copy, "--format", "euroc", "--out", out], capsys)
    assert code == 2 and "scene.yaml" in err and "--no-imu" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    code, err = run(["export", copy, "--format", "euroc", "--out", out, "--no-imu", "--quiet"], capsys)
    assert code == 0, err
    assert not (out / "mav0" / "imu0").exists() and (out / "kalibr" / "camchain.yaml").is_file()
    assert np.allclose(_T_BS(out / "mav0" / "cam0" / "sensor.yaml"), np.eye(4))
    gt_ns, gt = _csv(out / "mav0" / "state_groundtruth_estimate0" / "data.csv")
    assert gt.shape[1] == 7  # position and quaternion: no derivatives without the trajectory
    kitti = read_kitti_poses(copy / "poses" / "00.txt")
    assert np.abs(_gt_poses(gt) - kitti).max() < 1e-12  # body = camera 0, world = camera 0 at frame 0


@pytest.mark.parametrize("damage, needle", [
    ("poses", "poses/00.txt:"),
    ("depth", "depth_0"),
    ("imu_key", "imu.rate_hz"),
    ("frames", "frames"),
])
def test_bad_sources_exit_2_naming_the_file_or_key(copy, tmp_path, capsys, damage, needle):
    seq = copy / "sequences" / "00"
    fmt = "euroc"
    if damage == "poses":  # a pose that the trajectory rebuilt from scene.yaml does not give
        lines = (copy / "poses" / "00.txt").read_text().splitlines()
        row = lines[5].split()
        row[3] = repr(float(row[3]) + 0.01)
        lines[5] = " ".join(row)
        (copy / "poses" / "00.txt").write_text("\n".join(lines) + "\n")
        needle = f"{copy / 'poses' / '00.txt'}:6"
    elif damage == "depth":
        shutil.rmtree(seq / "depth_0")
        fmt = "tum_rgbd"
    else:
        doc = yaml.safe_load((seq / "scene.yaml").read_text())
        if damage == "imu_key":
            doc["imu"]["rate_hz"] = -5
        else:
            doc["frames"] = 3
        (seq / "scene.yaml").write_text(yaml.safe_dump(doc))
    out = tmp_path / "bad"
    code, err = run(["export", copy, "--format", fmt, "--out", out], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".bad")]


def test_usage_errors_exit_2(street, tmp_path, capsys):
    from synth.cli import EXPORT_FORMATS
    from synth.export import FORMATS

    assert EXPORT_FORMATS == FORMATS
    for argv in (["export", street, "--format", "kitti", "--out", tmp_path / "x"],
                 ["export", street, "--out", tmp_path / "x"],
                 ["export", street, "--format", "euroc", "--out", tmp_path / "x", "--sequence", "7"]):
        code, err = run(argv, capsys)
        assert code == 2 and err.strip(), argv


def test_real_kitti_exports_cameras_and_ground_truth(kitti_snippet, tmp_path, capsys):
    out = tmp_path / "kitti_euroc"
    code, err = run(["export", kitti_snippet, "--format", "euroc", "--out", out, "--no-imu", "--quiet"],
                    capsys)
    assert code == 0, err
    times = read_times(kitti_snippet / "sequences" / "00" / "times.txt")
    lines = (out / "mav0" / "cam0" / "data.csv").read_text().splitlines()[1:]
    assert len(lines) == len(times)
    sensor = yaml.safe_load((out / "mav0" / "cam0" / "sensor.yaml").read_text())
    from vo.kitti_format import read_calib

    P0 = read_calib(kitti_snippet / "sequences" / "00" / "calib.txt").P0
    assert sensor["intrinsics"] == [P0[0, 0], P0[1, 1], P0[0, 2], P0[1, 2]]
    assert sensor["rate_hz"] == pytest.approx(1.0 / np.median(np.diff(times)))
    if (kitti_snippet / "poses" / "00.txt").is_file():
        _, gt = _csv(out / "mav0" / "state_groundtruth_estimate0" / "data.csv")
        kitti = read_kitti_poses(kitti_snippet / "poses" / "00.txt")
        assert np.abs(_gt_poses(gt)[:, :3, 3] - kitti[:, :3, 3]).max() < 1e-12


def test_render_refuses_an_existing_export_before_rendering(tmp_path, capsys):
    root = tmp_path / "data"
    (root / "euroc" / "00").mkdir(parents=True)
    argv = ["render", SCENES / "kitti_urban.yaml", "--out", root, "--format", "euroc", "--quiet"]
    for s in STREET:
        argv += ["--set", s]
    code, err = run(argv, capsys)
    assert code == 2 and str(root / "euroc" / "00") in err and "--force" in err
    assert not (root / "sequences").exists()
