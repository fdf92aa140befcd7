"""``vo run --mode mono_lidar`` on rendered data: LIDAR depth of features against the rendered depth_0,
stop detection on a rendered stop, metric scale, a truncated scan, ground truth out of reach, and
exit 2 on each bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vo.cli import main as vo_main
from vo.config import load_config
from vo.dataset import open_mono_lidar
from vo.eval.io import read_kitti_poses
from vo.kitti_format import read_depth

REPO = Path(__file__).resolve().parents[1]

# Half KITTI resolution, 1000 LIDAR azimuths, 4 m/s with a 1 s stop at 8 m: 60 frames, 9.4 m.
STOP_STREET = [
    "rig.resolution_px=[620, 188]",
    "rig.fx_px=359.428",
    "rig.fy_px=359.428",
    f"rig.cx_px={(607.19 + 0.5) / 2 - 0.5}",
    f"rig.cy_px={(185.22 + 0.5) / 2 - 0.5}",
    "lidar.azimuth_steps=1000",
    "trajectory.waypoints_m=[[0, 0], [40, 0]]",
    "trajectory.stops=[{at_m: 8, duration_s: 1.0}]",
    "trajectory.speed_profile=[{from_m: 0, speed_mps: 4.0}]",
]


@pytest.fixture(scope="session")
def stop_street(tmp_path_factory) -> Path:
    from synth.cli import main as synth_main

    root = tmp_path_factory.mktemp("stop_street") / "data"
    argv = ["render", str(REPO / "scenes" / "kitti_urban.yaml"), "--out", str(root), "--seed", "7",
            "--frames", "60", "--quiet"]
    for s in STOP_STREET:
        argv += ["--set", s]
    assert synth_main(argv) == 0
    return root


def run_vo(root: Path, out: Path, *extra: str) -> tuple[np.ndarray, dict]:
    assert vo_main(["run", str(root), "--mode", "mono_lidar", "--out", str(out), "--quiet", *extra]) == 0
    return read_kitti_poses(out / "00.txt"), json.loads((out / "00_stats.json").read_text())


@pytest.fixture(scope="session")
def stop_out(stop_street, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stop_run")
    run_vo(stop_street, out)
    return out


@pytest.fixture(scope="session")
def stop_run(stop_out):
    return read_kitti_poses(stop_out / "00.txt"), json.loads((stop_out / "00_stats.json").read_text())


def sim3_scale(gt: np.ndarray, est: np.ndarray) -> float:
    from vo.eval.align import umeyama

    return float(umeyama(est[:, :3, 3], gt[:, :3, 3], with_scale=True)[2])


# -- LIDAR depth of features -----------------------------------------------------------------------


def _depth_case(root: Path, index: int):
    from vo.frontend.detect import detect_grid
    from vo.lidar_depth import project_scan

    ds = open_mono_lidar(root)
    frame = ds.load(index)
    scan = project_scan(frame.scan_xyz, ds.T_c0_lidar, ds.P0, *ds.image_size)
    gt = read_depth(ds.dir / "depth_0" / f"{index:06d}.png")
    return ds, frame, scan, gt, detect_grid


def _params(ds):
    from vo.estimators.mono_lidar import depth_params

    return depth_params(load_config(), ds.K[0, 0])


def test_lidar_depth_on_smooth_surfaces_within_1cm(stop_street):
    from vo.lidar_depth import feature_depth

    errors = []
    for index in (0, 20, 50):
        ds, frame, scan, gt, _ = _depth_case(stop_street, index)
        h, w = gt.shape
        # Every 4th pixel where the rendered depth is smooth: a 9x9 window spanning < 1 % of depth.
        v, u = np.mgrid[8 : h - 8 : 4, 8 : w - 8 : 4]
        u, v = u.ravel(), v.ravel()
        win = np.stack([gt[v + dv, u + du] for dv in range(-4, 5) for du in range(-4, 5)])
        z_gt = gt[v, u]
        smooth = (win.min(axis=0) > 0) & (win.max(axis=0) - win.min(axis=0) < 0.01 * z_gt)
        z = feature_depth(scan, np.column_stack([u, v])[smooth].astype(float), ds.K, _params(ds))
        ok = np.isfinite(z)
        assert ok.sum() > 200, f"frame {index}: only {ok.sum()} smooth pixels got depth"
        errors.append(np.abs(z[ok] - z_gt[smooth][ok]))
    e = np.concatenate(errors)
    assert np.median(e) < 0.01, f"median {np.median(e):.4f} m"
    assert np.percentile(e, 95) < 0.05


def _depth_edges(gt: np.ndarray, step_px: int = 3):
    """Pixels on a depth discontinuity of the rendered depth: along a row or a column, the pixels
    ``step_px`` before and after differ by more than 30 % in depth, and the inverse depth (linear
    along any line on a plane) bends by more than 30 % of its value, so that a slanted plane (the
    road far ahead) is not taken for an edge. Returns (u, v, near, far)."""
    h, w = gt.shape
    v, u = np.mgrid[8 : h - 8, 8 : w - 8]
    u, v = u.ravel(), v.ravel()
    z0 = gt[v, u]
    edge = np.zeros(len(u), bool)
    near, far = np.full(len(u), np.inf), np.zeros(len(u))
    for du, dv in ((step_px, 0), (0, step_px)):
        a, b = gt[v - dv, u - du], gt[v + dv, u + du]
        ok = (a > 0) & (b > 0) & (z0 > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            bend = np.abs(1 / a + 1 / b - 2 / z0) * z0
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        e = ok & (bend > 0.3) & (hi > 1.3 * lo)
        edge |= e
        near = np.where(e, np.minimum(near, lo), near)
        far = np.where(e, np.maximum(far, hi), far)
    return u[edge], v[edge], near[edge], far[edge]


def test_lidar_depth_is_never_assigned_across_a_discontinuity(stop_street):
    from vo.lidar_depth import DepthParams, feature_depth

    n_edges = n_nearest_wrong = 0
    for index in (0, 20, 50):
        ds, frame, scan, gt, _ = _depth_case(stop_street, index)
        u, v, near, far = _depth_edges(gt)
        n_edges += len(u)
        uv = np.column_stack([u, v]).astype(float)
        params = _params(ds)
        z = feature_depth(scan, uv, ds.K, params)
        got = np.isfinite(z)
        # Whatever gets a depth has the depth of one side of the edge, never one across it.
        one_side = (np.abs(z - near) < 0.05 * near) | (np.abs(z - far) < 0.05 * far)
        assert one_side[got].all(), f"frame {index}: {(~one_side[got]).sum()} edge pixels got a depth across"
        assert got.mean() < 0.2
        # The nearest-point baseline does assign depths across the edge: the check can fail.
        nearest = DepthParams(method="nearest", max_neighbour_px=params.max_neighbour_px)
        z_nn = feature_depth(scan, uv, ds.K, nearest)
        with np.errstate(invalid="ignore"):
            n_nearest_wrong += int((np.isfinite(z_nn) & ~((np.abs(z_nn - near) < 0.05 * near)
                                                           | (np.abs(z_nn - far) < 0.05 * far))).sum())
    assert n_edges > 3000 and n_nearest_wrong > 300


# -- the estimator ---------------------------------------------------------------------------------


def test_stop_is_detected_and_held(stop_street, stop_run):
    T, stats = stop_run
    gt = read_kitti_poses(stop_street / "poses" / "00.txt")
    step = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    still = np.flatnonzero(step < 1e-6) + 1  # frames that have not moved since the previous one
    assert still.size >= 8
    stopped = {f["index"] for f in stats["frames"] if f["stopped"]}
    assert set(still.tolist()) <= stopped | {int(still[0])}, "a standing frame was not detected stopped"
    # Frames flagged stopped while moving moved less than 1 cm.
    moving = [i for i in stopped if i not in set(still.tolist())]
    assert all(step[i - 1] < 0.01 for i in moving)
    p = T[still, :3, 3]
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.02
    assert stats["totals"]["stopped_frames"] == len(stopped)
    assert stats["totals"]["lost_frames"] == 0


def test_stop_detection_off_is_honoured(stop_street, tmp_path):
    _, stats = run_vo(stop_street, tmp_path, "--set", "mono_lidar.stop_detection_enabled=false")
    assert stats["totals"]["stopped_frames"] == 0
    assert stats["config"]["mono_lidar"]["stop_detection_enabled"] is False


def test_metric_scale_on_a_short_street(short_street, tmp_path):
    T, stats = run_vo(short_street, tmp_path)
    gt = read_kitti_poses(short_street / "poses" / "00.txt")
    assert len(T) == len(gt) and stats["totals"]["lost_frames"] == 0
    s = sim3_scale(gt, T)
    assert abs(s - 1.0) < 0.005, f"Sim3 scale {s:.5f}"
    assert stats["mode"] == "mono_lidar"
    assert {"load", "track", "lidar", "pnp", "ba", "total"} <= set(stats["totals"]["ms_median"])


def test_truncated_scan_is_estimated_without_lidar_and_flagged(stop_street, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(stop_street, root, ignore=shutil.ignore_patterns("depth_0", "image_1"))
    scan = root / "sequences" / "00" / "velodyne" / "000012.bin"
    scan.write_bytes(scan.read_bytes()[:1001])  # not a multiple of 16 bytes
    T, stats = run_vo(root, tmp_path / "out")
    f = stats["frames"][12]
    assert f["lidar"] is False and "000012.bin" in f["reason"] and not f["lost"]
    assert stats["totals"]["no_lidar_indices"] == [12]
    assert len(T) == 60
    gt = read_kitti_poses(root / "poses" / "00.txt")
    assert np.linalg.norm(T[12, :3, 3] - gt[12, :3, 3]) < 0.05  # scale carried over by the map


def test_estimator_never_reads_ground_truth(stop_street, stop_out, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(stop_street, root, ignore=shutil.ignore_patterns("depth_0", "image_1", "poses"))
    assert not (root / "poses").exists() and not (root / "sequences" / "00" / "depth_0").exists()
    run_vo(root, tmp_path / "out")
    for name in ("00.txt", "00_tum.txt"):
        assert (tmp_path / "out" / name).read_bytes() == (stop_out / name).read_bytes()


def test_a_single_camera_with_lidar_needs_only_p0_and_tr(stop_street, stop_out, tmp_path, capsys):
    """A mono camera + LIDAR dataset has no camera 1: calib.txt with P0 and Tr alone (no image_1)
    gives the same poses, byte for byte; the stereo modes say what they miss."""
    root = tmp_path / "data"
    shutil.copytree(stop_street, root, ignore=shutil.ignore_patterns("depth_0", "image_1", "poses"))
    calib = root / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines(True)
    calib.write_text("".join(ln for ln in lines if ln.startswith(("P0:", "Tr:"))))
    run_vo(root, tmp_path / "out")
    for name in ("00.txt", "00_tum.txt"):
        assert (tmp_path / "out" / name).read_bytes() == (stop_out / name).read_bytes()
    capsys.readouterr()
    assert vo_main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "s"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing key P1" in err[0] and "--mode stereo" in err[0], err


def test_essential_matrix_and_triangulation_recover_a_known_motion():
    from vo.estimators.mono_lidar import essential_motion, triangulate_two_view
    from vo.geometry import inv_T, make_T, so3_exp, transform_points

    rng = np.random.default_rng(3)
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    p_w = rng.uniform([-15, -3, 6], [15, 3, 50], (300, 3))
    T_w_a = np.eye(4)
    T_w_b = make_T(so3_exp([0.01, -0.05, 0.004]), [0.3, -0.05, 1.5])

    def pix(T_w_c):
        p = transform_points(inv_T(T_w_c), p_w)
        return (p[:, :2] / p[:, 2:]) * [700, 700] + [600, 180]

    uv_a, uv_b = pix(T_w_a), pix(T_w_b)
    uv_b[:30] += rng.uniform(-40, 40, (30, 2))  # 10 % gross outliers
    T_b_a, inl = essential_motion(K, uv_a, uv_b, 1.0, 0.999)
    T_b_a_true = inv_T(T_w_b)
    assert np.abs(T_b_a[:3, :3] - T_b_a_true[:3, :3]).max() < 1e-4
    t_true = T_b_a_true[:3, 3] / np.linalg.norm(T_b_a_true[:3, 3])
    assert np.linalg.norm(T_b_a[:3, 3] - t_true) < 1e-4 and abs(np.linalg.norm(T_b_a[:3, 3]) - 1) < 1e-9
    # An outlier displaced along its epipolar line cannot be seen by an essential matrix: a few stay.
    assert inl[:30].sum() <= 3 and inl[30:].mean() > 0.95
    p_tri, parallax = triangulate_two_view(K, T_w_a, T_w_b, uv_a[30:], uv_b[30:])
    assert np.abs(p_tri - p_w[30:]).max() < 1e-6 and (parallax > 0).all()
    assert essential_motion(K, uv_a[:5], uv_b[:5], 1.0, 0.999) is None


# -- bad input -------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def tiny(stop_street, tmp_path_factory) -> Path:
    """The first 3 frames of the stop street: image_0, velodyne, calib, times."""
    root = tmp_path_factory.mktemp("tiny") / "data"
    src, dst = stop_street / "sequences" / "00", root / "sequences" / "00"
    for sub in ("image_0", "velodyne"):
        (dst / sub).mkdir(parents=True)
        for p in sorted((src / sub).iterdir())[:3]:
            shutil.copy(p, dst / sub / p.name)
    shutil.copy(src / "calib.txt", dst / "calib.txt")
    (dst / "times.txt").write_text("".join(src.joinpath("times.txt").read_text().splitlines(True)[:3]))
    return root


@pytest.mark.parametrize(
    "case, needle",
    [
        ("no_velodyne", "velodyne: LIDAR folder not found"),
        ("no_tr", "missing key Tr"),
        ("fewer_scans", "2 scans for 3 images; first missing"),
        ("more_scans", "4 scans for 3 images"),
        ("scan_float64", "not a KITTI Velodyne scan of little-endian float32 rows"),
        ("scan_big_endian", "not a KITTI Velodyne scan of little-endian float32 rows"),
        ("scan_xyz_only", "reflectance values negative"),
        ("scans_behind", "key Tr: none of the"),
    ],
)
def test_bad_input_exits_2_naming_what_is_missing(tiny, tmp_path, capsys, case, needle):
    root = tmp_path / "data"
    shutil.copytree(tiny, root)
    seq = root / "sequences" / "00"
    if case == "no_velodyne":
        shutil.rmtree(seq / "velodyne")
    elif case == "no_tr":
        lines = (seq / "calib.txt").read_text().splitlines(True)
        (seq / "calib.txt").write_text("".join(ln for ln in lines if not ln.startswith("Tr:")))
    elif case == "fewer_scans":
        (seq / "velodyne" / "000001.bin").unlink()
    elif case == "more_scans":
        shutil.copy(seq / "velodyne" / "000002.bin", seq / "velodyne" / "000003.bin")
    elif case.startswith("scan_"):  # the scans written in the layouts other tools use
        from vo.kitti_format import read_velodyne

        for p in (seq / "velodyne").iterdir():
            pts = read_velodyne(p)
            if case == "scan_float64":
                p.write_bytes(pts.astype("<f8").tobytes())
            elif case == "scan_big_endian":
                p.write_bytes(pts.astype(">f4").tobytes())
            else:  # x, y, z rows only
                p.write_bytes(pts[: len(pts) // 4 * 4, :3].tobytes())
    elif case == "scans_behind":  # no point where Tr and P0 say the camera looks
        from vo.kitti_format import read_velodyne, velodyne_bytes

        for p in (seq / "velodyne").iterdir():
            pts = read_velodyne(p)
            pts[:, 0] = -np.abs(pts[:, 0]) - 1.0  # LIDAR x is the camera's forward
            p.write_bytes(velodyne_bytes(pts))
    out = tmp_path / "out"
    assert vo_main(["run", str(root), "--mode", "mono_lidar", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()  # nothing half-written


def test_a_scan_with_no_point_in_the_image_is_no_lidar(tiny, tmp_path):
    """A scan whose points all lie behind the camera gives no depth: the frame is estimated without
    LIDAR and flagged, as with a scan that cannot be read, instead of a LIDAR frame without depth."""
    from vo.kitti_format import read_velodyne, velodyne_bytes

    root = tmp_path / "data"
    shutil.copytree(tiny, root)
    scan = root / "sequences" / "00" / "velodyne" / "000001.bin"
    pts = read_velodyne(scan)
    pts[:, 0] = -np.abs(pts[:, 0]) - 1.0  # every point behind the camera (LIDAR x is forward)
    scan.write_bytes(velodyne_bytes(pts))
    _, stats = run_vo(root, tmp_path / "out")
    f = stats["frames"][1]
    assert f["lidar"] is False and "projects into the image" in f["reason"], f
    assert stats["totals"]["no_lidar_indices"] == [1]
    assert [g["lidar"] for g in stats["frames"]] == [True, False, True]


def test_tiny_sequence_runs(tiny, tmp_path):
    T, stats = run_vo(tiny, tmp_path / "out")
    assert len(T) == 3 and stats["totals"]["frames"] == 3


def test_non_finite_scan_rows_are_dropped_and_an_empty_scan_is_no_lidar(tiny, tmp_path):
    from vo.kitti_format import read_velodyne, velodyne_bytes

    root = tmp_path / "data"
    shutil.copytree(tiny, root)
    velo = root / "sequences" / "00" / "velodyne"
    pts = read_velodyne(velo / "000001.bin")
    pts[[3, 10], 0] = np.nan
    pts[20, 2] = np.inf
    (velo / "000001.bin").write_bytes(velodyne_bytes(pts))
    (velo / "000002.bin").write_bytes(b"")
    ds = open_mono_lidar(root)
    f1, f2 = ds.load(1), ds.load(2)
    assert len(f1.scan_xyz) == len(pts) - 3 and np.isfinite(f1.scan_xyz).all()
    assert f2.scan_xyz is None and "000002.bin" in f2.scan_error


def test_a_camera_with_its_own_translation_gets_the_scans_in_its_frame(tiny, tmp_path):
    """P0 = K [I | t0] (KITTI's colour camera 2 as P0, with Tr to the reference camera 0): the
    calibration is moved to the image camera, P0 = K [I | 0] and Tr shifted by t0, so that every
    LIDAR point lands at the same pixel and at its depth in that camera's frame."""
    from vo.kitti_format import Calib, format_calib, read_calib, read_velodyne
    from vo.lidar_depth import project_scan

    root = tmp_path / "data"
    shutil.copytree(tiny, root)
    calib_path = root / "sequences" / "00" / "calib.txt"
    c = read_calib(calib_path)
    t0 = np.array([0.06, -0.0014, 0.0062])  # about KITTI's camera 2 from camera 0
    P0 = c.P0.copy()
    P0[:, 3] = P0[:, :3] @ t0
    T_ref_lidar = c.T_c0_lidar.copy()
    T_ref_lidar[:3, 3] -= t0  # the same rig: the image camera where it was, the reference 6 cm away
    calib_path.write_text(format_calib(Calib(P0, None, None, None, T_ref_lidar)))
    ds = open_mono_lidar(root)
    assert not ds.P0[:, 3].any()
    np.testing.assert_allclose(ds.T_c0_lidar, c.T_c0_lidar, rtol=0, atol=1e-12)
    pts = read_velodyne(root / "sequences" / "00" / "velodyne" / "000000.bin")
    a = project_scan(pts, c.T_c0_lidar, c.P0, *ds.image_size)
    b = project_scan(pts, ds.T_c0_lidar, ds.P0, *ds.image_size)
    np.testing.assert_allclose(b.uv, a.uv, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.z_m, a.z_m, rtol=0, atol=1e-6)


def test_without_any_lidar_depth_the_essential_frames_are_lost_not_poses(tiny, tmp_path, capsys):
    """Scans that never give a feature depth (here five points at one spot 20 m ahead) leave the
    essential matrix a direction without a length: those frames are flagged lost with the reason,
    instead of a trajectory that stands still under frames that say nothing went wrong."""
    from vo.kitti_format import velodyne_bytes

    root = tmp_path / "data"
    shutil.copytree(tiny, root)
    for p in (root / "sequences" / "00" / "velodyne").iterdir():
        p.write_bytes(velodyne_bytes(np.tile([[20.0, 0.0, 0.0, 0.5]], (5, 1))))
    out = tmp_path / "out"
    assert vo_main(["run", str(root), "--mode", "mono_lidar", "--out", str(out), "--quiet"]) == 1
    assert "frames lost" in capsys.readouterr().err
    frames = json.loads((out / "00_stats.json").read_text())["frames"]
    assert [f["lost"] for f in frames] == [False, True, True]
    assert all("no metric scale yet" in f["reason"] for f in frames[1:]), [f["reason"] for f in frames]


def test_cameras_2_runs_mono_lidar_on_image_2_with_p2(stop_street, stop_out, tmp_path, capsys):
    """``--cameras 2`` reads image_2/ and P2 (here the stop street's camera 0 images and matrix, so
    the poses are the default run's bit for bit); without image_0/ the default run says where the
    images are."""
    from conftest import copy_layout

    from vo.kitti_format import Calib, format_calib, read_calib

    root = tmp_path / "data"
    src, dst = copy_layout(stop_street, root, {"image_0": "image_2", "velodyne": "velodyne"})
    c = read_calib(src / "calib.txt")
    (dst / "calib.txt").write_text(format_calib(Calib(c.P0, c.P1, c.P0, None, c.T_c0_lidar)))
    poses, _ = run_vo(root, tmp_path / "o", "--cameras", "2")
    assert poses.tobytes() == read_kitti_poses(stop_out / "00.txt").tobytes()
    capsys.readouterr()
    code = vo_main(["run", str(root), "--mode", "mono_lidar", "--out", str(tmp_path / "x"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "image_2/ is there: --cameras 2" in err[0], err
