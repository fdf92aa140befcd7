"""Export a sequence of the KITTI layout to the EuRoC (ASL) and TUM RGB-D layouts (docs/export.md).

The KITTI layout stays the primary output: an export is a pure function of ``ROOT/sequences/SS``
(images, depth, calib.txt, times.txt), ``poses/SS.txt`` and, for the IMU and the gravity-aligned
ground truth, ``scene.yaml``, from which the trajectory (and its analytic derivatives) is rebuilt.
The rebuilt trajectory must reproduce ``poses/SS.txt`` (to 1e-6), or the export is refused.

One clock: frame i of a rendered sequence is at ``t = i / rate_hz`` seconds, IMU sample k at
``k / imu.rate_hz``, both from the first frame (t = 0); EuRoC stamps are ``round(t * 1e9)`` integer
nanoseconds, TUM stamps the same seconds printed with 6 decimals.

A ROOT without ``scene.yaml`` (real KITTI) has no trajectory derivatives: the EuRoC export refuses
(exit 2) unless ``imu=False`` (``--no-imu``), which writes the cameras and, from ``poses/SS.txt``, the
ground truth of camera 0 (body = camera 0, world = camera 0 at frame 0, not gravity-aligned).

Everything is written into a temporary folder beside ``out`` and renamed into place at the end, so
a failed export leaves nothing half-written; an existing ``out`` is replaced only with ``force``.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vo import __version__
from vo.errors import InputError
from vo.geometry import inv_T

log = logging.getLogger(__name__)

FORMATS = ("euroc", "tum_rgbd")

TUM_DEPTH_FACTOR = 5000.0
"""TUM RGB-D depth PNGs store uint16 ``round(metres * 5000)``; 0 = no data (so at most 13.107 m)."""

POSES_TOL = 1e-6
"""Largest difference (metres, rotation entries) accepted between ``poses/SS.txt`` and the poses of
the trajectory rebuilt from ``scene.yaml``."""

EUROC_IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
EUROC_GT_COLUMNS = ("#timestamp", "p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]", "q_RS_w []", "q_RS_x []",
                    "q_RS_y []", "q_RS_z []", "v_RS_R_x [m s^-1]", "v_RS_R_y [m s^-1]", "v_RS_R_z [m s^-1]",
                    "b_w_RS_S_x [rad s^-1]", "b_w_RS_S_y [rad s^-1]", "b_w_RS_S_z [rad s^-1]",
                    "b_a_RS_S_x [m s^-2]", "b_a_RS_S_y [m s^-2]", "b_a_RS_S_z [m s^-2]")
EUROC_CAM_HEADER = "#timestamp [ns],filename"


def stamps_ns(times_s: np.ndarray) -> np.ndarray:
    """Integer nanoseconds (int64) of times in seconds, rounded to nearest."""
    return np.rint(np.asarray(times_s, dtype=float) * 1e9).astype(np.int64)


def quats_wxyz(R: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z), w >= 0, of rotations (n, 3, 3) (EuRoC's order; the same
    quaternions as ``vo.geometry.quat_xyzw_from_R``, in one call)."""
    from scipy.spatial.transform import Rotation

    q_xyzw = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    q_xyzw[q_xyzw[:, 3] < 0] *= -1.0
    return np.column_stack([q_xyzw[:, 3], q_xyzw[:, :3]])


def _num(x: float) -> str:
    return repr(float(x) + 0.0)  # no "-0.0"


# --------------------------------------------------------------------------------------------------
# The source sequence


@dataclass
class Source:
    """What an export reads: the KITTI sequence and, when rendered by synth, its scene."""

    seq: object  # vo.dataset.StereoSequence
    frame_times_s: np.ndarray
    """Exact frame times: ``i / rate_hz`` with a scene, times.txt otherwise."""
    rate_hz: float
    T_c0_ci: np.ndarray | None
    """Ground truth of camera 0 (poses/SS.txt, or from the scene when that file is absent)."""
    scene: object | None = None
    trajectory: object | None = None

    @property
    def root(self) -> Path:
        return self.seq.root

    @property
    def seq_dir(self) -> Path:
        return self.seq.dir

    @property
    def T_c0_c1(self) -> np.ndarray:
        T = np.eye(4)
        T[0, 3] = self.seq.calib.baseline_m
        return T

    @property
    def T_body_cam0(self) -> np.ndarray:
        """Camera 0 in the EuRoC body frame B: the IMU frame with a scene, camera 0 itself without."""
        if self.scene is None:
            return np.eye(4)
        return inv_T(self.scene.imu.T_body_imu) @ self.scene.rig.T_body_cam0

    def T_world_cam0(self) -> np.ndarray | None:
        """(n, 4, 4) camera 0 at the frames in the export's world (gravity-aligned with a scene,
        camera 0 at frame 0 without)."""
        if self.trajectory is not None:
            return self.trajectory.poses_at(self.frame_times_s) @ self.scene.rig.T_body_cam0
        return self.T_c0_ci


def open_source(root: str | os.PathLike, sequence: str = "00") -> Source:
    """Open ``ROOT/sequences/SS`` for export; ``InputError`` naming the file on any inconsistency."""
    from vo.dataset import StereoSequence
    from vo.eval.io import read_kitti_poses

    seq = StereoSequence(root, sequence)
    n = len(seq)
    poses_path = Path(root) / "poses" / f"{sequence}.txt"
    T_c0_ci = None
    if poses_path.is_file():
        T_c0_ci = read_kitti_poses(poses_path)
        if len(T_c0_ci) != n:
            raise InputError(f"{poses_path}: {len(T_c0_ci)} poses for {n} frames in times.txt")
    scene_path = seq.dir / "scene.yaml"
    if not scene_path.is_file():
        dt = np.diff(seq.times_s)
        rate = float(1.0 / np.median(dt)) if len(dt) else 10.0
        return Source(seq, seq.times_s.copy(), rate, T_c0_ci)

    from synth.scene import load_scene
    from synth.trajectory import build_trajectory

    scene = load_scene(scene_path)
    if scene.frames != n:
        raise InputError(f"{scene_path}: frames: {scene.frames}, but times.txt lists {n} frames")
    times = scene.frame_times_s()
    off = np.abs(times - seq.times_s)
    tol = 1e-6 * np.abs(times) + 1e-9
    if np.any(off > tol):
        i = int(np.argmax(off - tol))
        raise InputError(f"{seq.dir / 'times.txt'}:{i + 1}: {seq.times_s[i]!r} s is not frame {i} at "
                         f"rate_hz {scene.rate_hz:g} of {scene_path}")
    trajectory = build_trajectory(scene)
    source = Source(seq, times, float(scene.rate_hz), T_c0_ci, scene, trajectory)
    T_w_c0 = source.T_world_cam0()
    rebuilt = inv_T(T_w_c0[0]) @ T_w_c0
    rebuilt[0] = np.eye(4)
    if T_c0_ci is not None:
        err = np.abs(rebuilt - T_c0_ci).max(axis=(1, 2))
        if err.max() > POSES_TOL:
            i = int(np.argmax(err > POSES_TOL))  # the first pose off, where the two part
            worst = f"m or a rotation entry, at most {err.max():.3g} at line {int(np.argmax(err)) + 1}"
            raise InputError(f"{poses_path}:{i + 1}: differs by {err[i]:.3g} ({worst}) from the trajectory "
                             f"rebuilt from {scene_path} (a scene.yaml of another render, or another synth "
                             "version)")
    source.T_c0_ci = rebuilt if T_c0_ci is None else T_c0_ci
    return source


# --------------------------------------------------------------------------------------------------
# EuRoC (ASL)


def _yaml_matrix_block(name: str, T: np.ndarray) -> str:
    rows = [", ".join(_num(v) for v in row) for row in np.asarray(T, dtype=float)]
    body = (",\n" + " " * 9).join(rows)
    return f"{name}:\n  cols: 4\n  rows: 4\n  data: [{body}]\n"


def euroc_camera_yaml(index: int, T_B_C: np.ndarray, rate_hz: float, width: int, height: int,
                      K: np.ndarray) -> str:
    """``mav0/camN/sensor.yaml`` in EuRoC's layout (pinhole, radial-tangential with zero coefficients:
    the images are rectified and undistorted)."""
    side = "left" if index == 0 else "right"
    return (
        "# General sensor definitions.\n"
        "sensor_type: camera\n"
        f"comment: synthvo cam{index} ({side} camera of the rectified stereo pair, 8-bit gray)\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        + _yaml_matrix_block("T_BS", T_B_C)
        + "\n# Camera specific definitions.\n"
        f"rate_hz: {_num(rate_hz)}\n"
        f"resolution: [{width}, {height}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: [{_num(K[0, 0])}, {_num(K[1, 1])}, {_num(K[0, 2])}, {_num(K[1, 2])}] #fu, fv, cu, cv\n"
        "distortion_model: radial-tangential\n"
        "distortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n"
    )


def euroc_imu_yaml(spec) -> str:
    """``mav0/imu0/sensor.yaml``: the IMU is the body frame (T_BS = identity), noise in Kalibr units."""
    return (
        "#Default imu sensor yaml file\n"
        "sensor_type: imu\n"
        "comment: synthvo IMU (exact readings from the trajectory's analytic derivatives)\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        + _yaml_matrix_block("T_BS", np.eye(4))
        + f"rate_hz: {_num(spec.rate_hz)}\n\n"
        "# inertial sensor noise model parameters (static)\n"
        f"gyroscope_noise_density: {_num(spec.gyroscope_noise_density)}     # [ rad / s / sqrt(Hz) ]   "
        "( gyro \"white noise\" )\n"
        f"gyroscope_random_walk: {_num(spec.gyroscope_random_walk)}       # [ rad / s^2 / sqrt(Hz) ] "
        "( gyro bias diffusion )\n"
        f"accelerometer_noise_density: {_num(spec.accelerometer_noise_density)}  # [ m / s^2 / sqrt(Hz) ]   "
        "( accel \"white noise\" )\n"
        f"accelerometer_random_walk: {_num(spec.accelerometer_random_walk)}    # [ m / s^3 / sqrt(Hz) ].  "
        "( accel bias diffusion )\n"
    )


def kalibr_imu_yaml(spec) -> str:
    """Kalibr's ``imu.yaml`` (the noise model the readings were drawn with)."""
    return (
        "#Accelerometers\n"
        f"accelerometer_noise_density: {_num(spec.accelerometer_noise_density)}"
        "   #Noise density (continuous-time)\n"
        f"accelerometer_random_walk: {_num(spec.accelerometer_random_walk)}   #Bias random walk\n\n"
        "#Gyroscopes\n"
        f"gyroscope_noise_density: {_num(spec.gyroscope_noise_density)}   #Noise density (continuous-time)\n"
        f"gyroscope_random_walk: {_num(spec.gyroscope_random_walk)}   #Bias random walk\n\n"
        "rostopic: /imu0   #the IMU ROS topic\n"
        f"update_rate: {_num(spec.rate_hz)}   #Hz (for discretization of the values above)\n"
    )


def kalibr_camchain_yaml(T_B_C0: np.ndarray, T_c0_c1: np.ndarray, width: int, height: int, K: np.ndarray,
                         with_imu: bool) -> str:
    """Kalibr camchain (``camchain-imucam.yaml`` with ``T_cam_imu``, ``camchain.yaml`` without)."""
    import yaml

    def mat(T):
        return [[float(v) + 0.0 for v in row] for row in np.asarray(T, dtype=float)]

    doc = {}
    T_cam_imu = [inv_T(T_B_C0), inv_T(T_B_C0 @ T_c0_c1)]
    for i in range(2):
        cam: dict = {}
        if with_imu:
            cam["T_cam_imu"] = mat(T_cam_imu[i])
        if i == 1:
            cam["T_cn_cnm1"] = mat(inv_T(T_c0_c1))
        cam.update({
            "cam_overlaps": [1 - i],
            "camera_model": "pinhole",
            "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
            "distortion_model": "radtan",
            "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
            "resolution": [int(width), int(height)],
            "rostopic": f"/cam{i}/image_raw",
        })
        if with_imu:
            cam["timeshift_cam_imu"] = 0.0
        doc[f"cam{i}"] = cam
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)


def _csv_rows(stamps: np.ndarray, values: np.ndarray) -> str:
    return "".join(f"{int(s)}," + ",".join(map(repr, row)) + "\n"
                   for s, row in zip(stamps.tolist(), np.asarray(values, dtype=float).tolist(), strict=True))


@dataclass(frozen=True)
class EurocStreams:
    """The EuRoC export's stamps and values: frames, IMU samples, ground-truth rows."""

    frame_ns: np.ndarray
    imu_ns: np.ndarray | None
    imu_values: np.ndarray | None
    """(m, 6) gyroscope (rad/s) and accelerometer (m/s^2) readings."""
    gt_ns: np.ndarray | None
    gt_values: np.ndarray | None
    """(k, 16) position, quaternion w x y z, velocity, gyroscope bias, accelerometer bias (or (k, 7))."""


def euroc_streams(source: Source, imu: bool = True) -> EurocStreams:
    """Stamps and rows of the EuRoC export of ``source`` (see docs/export.md)."""
    frame_ns = stamps_ns(source.frame_times_s)
    if source.scene is None:
        if imu:
            raise InputError(
                f"{source.seq_dir / 'scene.yaml'}: not found: the IMU needs the trajectory's derivatives "
                "(a sequence rendered by synth); use --no-imu to export the cameras and ground truth only"
            )
        if source.T_c0_ci is None:
            log.warning("%s: no poses: the export has no ground truth", source.root / "poses")
            return EurocStreams(frame_ns, None, None, None, None)
        T = source.T_c0_ci
        gt = np.column_stack([T[:, :3, 3], quats_wxyz(T[:, :3, :3])])
        return EurocStreams(frame_ns, None, None, frame_ns, gt)

    from synth.imu import sample_times_s, simulate_imu

    scene, spec = source.scene, source.scene.imu
    t_first, t_last = float(source.frame_times_s[0]), float(source.frame_times_s[-1])
    _, imu_t = sample_times_s(t_first, t_last, spec.rate_hz)
    readings = simulate_imu(source.trajectory, spec, imu_t, scene.seed)
    imu_ns = stamps_ns(imu_t)
    # ground truth at every IMU sample and every frame (a frame's exact time wins a shared stamp)
    by_ns = dict(zip(imu_ns.tolist(), imu_t.tolist(), strict=True))
    by_ns.update(zip(frame_ns.tolist(), source.frame_times_s.tolist(), strict=True))
    gt_ns = np.array(sorted(by_ns), dtype=np.int64)
    gt_t = np.array([by_ns[s] for s in gt_ns.tolist()])
    kin = source.trajectory.kinematics_at(gt_t).at_mount(spec.T_body_imu)
    T = kin.T_world_frame
    b_g = np.column_stack([np.interp(gt_t, imu_t, readings.gyro_bias_rad_s[:, j]) for j in range(3)])
    b_a = np.column_stack([np.interp(gt_t, imu_t, readings.accel_bias_mps2[:, j]) for j in range(3)])
    gt = np.column_stack([T[:, :3, 3], quats_wxyz(T[:, :3, :3]), kin.velocity_world_mps, b_g, b_a])
    imu_values = np.column_stack([readings.gyro_rad_s, readings.accel_mps2]) if imu else None
    return EurocStreams(frame_ns, imu_ns if imu else None, imu_values, gt_ns, gt)


def _png_is_gray8(path: Path) -> bool:
    with open(path, "rb") as fh:
        head = fh.read(26)
    return head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and head[24] == 8 and head[25] == 0


def _gray_png_bytes(path: Path) -> bytes:
    """The bytes of an 8-bit gray PNG: the file itself when it is one, else decoded and re-encoded."""
    if _png_is_gray8(path):
        return path.read_bytes()
    from synth.writer import encode_png
    from vo.kitti_format import read_gray

    return encode_png(read_gray(path))


def write_euroc(source: Source, tmp: Path, *, imu: bool = True, quiet: bool = False) -> None:
    """Write the EuRoC (ASL) layout of ``source`` into the folder ``tmp``."""
    from vo.cliutil import progress

    streams = euroc_streams(source, imu)
    seq = source.seq
    w, h = seq.image_size
    K = seq.calib.K
    mav0 = tmp / "mav0"
    T_B_C = [source.T_body_cam0, source.T_body_cam0 @ source.T_c0_c1]
    names = [f"{int(s)}.png" for s in streams.frame_ns.tolist()]
    for cam in range(2):
        d = mav0 / f"cam{cam}"
        (d / "data").mkdir(parents=True)
        (d / "sensor.yaml").write_text(euroc_camera_yaml(cam, T_B_C[cam], source.rate_hz, w, h, K))
        (d / "data.csv").write_text(EUROC_CAM_HEADER + "\n" + "".join(
            f"{int(s)},{name}\n" for s, name in zip(streams.frame_ns.tolist(), names, strict=True)))
    paths = list(zip(seq.left_paths, seq.right_paths, names, strict=True))
    for left, right, name in progress(paths, total=len(paths), desc="export euroc", quiet=quiet):
        (mav0 / "cam0" / "data" / name).write_bytes(_gray_png_bytes(left))
        (mav0 / "cam1" / "data" / name).write_bytes(_gray_png_bytes(right))
    with_imu = streams.imu_ns is not None
    kalibr = tmp / "kalibr"
    kalibr.mkdir()
    camchain = "camchain-imucam.yaml" if with_imu else "camchain.yaml"
    (kalibr / camchain).write_text(kalibr_camchain_yaml(T_B_C[0], source.T_c0_c1, w, h, K, with_imu))
    if with_imu:
        spec = source.scene.imu
        (mav0 / "imu0").mkdir()
        (mav0 / "imu0" / "sensor.yaml").write_text(euroc_imu_yaml(spec))
        (mav0 / "imu0" / "data.csv").write_text(EUROC_IMU_HEADER + "\n"
                                                + _csv_rows(streams.imu_ns, streams.imu_values))
        (kalibr / "imu.yaml").write_text(kalibr_imu_yaml(spec))
    if streams.gt_ns is not None:
        d = mav0 / "state_groundtruth_estimate0"
        d.mkdir()
        columns = EUROC_GT_COLUMNS[: 1 + streams.gt_values.shape[1]]
        (d / "data.csv").write_text(", ".join(columns) + "\n" + _csv_rows(streams.gt_ns, streams.gt_values))
        body = "the IMU frame (imu0)" if source.scene is not None else "camera 0 (cam0)"
        world = ("world z up, gravity along -z" if source.scene is not None
                 else "camera 0 at the first frame, not gravity-aligned")
        (d / "sensor.yaml").write_text(
            "# Sensor extrinsics wrt. the body-frame. This is the transformation of the\n"
            "# tracking prima to the body frame.\n"
            "sensor_type: visual-inertial\n"
            f"comment: synthvo exact ground truth T_W_B; body B = {body}; {world}.\n"
            + _yaml_matrix_block("T_BS", np.eye(4))
        )


# --------------------------------------------------------------------------------------------------
# TUM RGB-D


def tum_depth_from_kitti(depth_u16: np.ndarray) -> np.ndarray:
    """KITTI depth_0 values (uint16, metres * 256) -> TUM depth (uint16, metres * 5000); depth beyond
    65535 / 5000 = 13.107 m becomes 0 (no data), as for the Kinect beyond its range."""
    from vo.kitti_format import DEPTH_SCALE

    scaled = np.rint(np.asarray(depth_u16, dtype=np.float64) * (TUM_DEPTH_FACTOR / DEPTH_SCALE))
    return np.where(scaled <= 65535.0, scaled, 0.0).astype(np.uint16)


def write_tum_rgbd(source: Source, tmp: Path, *, quiet: bool = False) -> None:
    """Write the TUM RGB-D layout of ``source`` (left camera and its depth) into the folder ``tmp``."""
    import cv2

    from synth.writer import encode_png
    from vo.cliutil import progress
    from vo.eval.io import format_tum_poses
    from vo.kitti_format import frame_name, read_gray

    seq = source.seq
    depth_dir = seq.dir / "depth_0"
    depth_paths = [depth_dir / f"{frame_name(i)}.png" for i in range(len(seq))]
    missing = [p for p in depth_paths if not p.is_file()]
    if missing:
        raise InputError(f"{missing[0]}: depth missing ({len(missing)} of {len(seq)} frames): the TUM RGB-D "
                         "export needs depth_0/")
    (tmp / "rgb").mkdir(parents=True)
    (tmp / "depth").mkdir()
    stamps = [f"{t:.6f}" for t in source.frame_times_s.tolist()]
    if len(set(stamps)) != len(stamps):
        raise InputError(f"{seq.dir / 'times.txt'}: frames closer than 1 microsecond cannot be named in TUM")
    far = 0
    items = list(zip(seq.left_paths, depth_paths, stamps, strict=True))
    for left, depth_path, stamp in progress(items, total=len(items), desc="export tum_rgbd", quiet=quiet):
        gray = read_gray(left)
        (tmp / "rgb" / f"{stamp}.png").write_bytes(encode_png(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)))
        raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise InputError(f"{depth_path}: cannot read depth image (missing, corrupt or not uint16)")
        tum = tum_depth_from_kitti(raw)
        far += int(np.count_nonzero((raw > 0) & (tum == 0)))
        (tmp / "depth" / f"{stamp}.png").write_bytes(encode_png(tum))
    if far:
        log.info("tum_rgbd: %d depth pixels beyond %.3f m written as 0 (no data)", far,
                 65535 / TUM_DEPTH_FACTOR)
    source_name = f"synthvo {source.root} sequence {source.seq.sequence}"
    for name, what, sub in (("rgb.txt", "color images", "rgb"), ("depth.txt", "depth maps", "depth")):
        (tmp / name).write_text(f"# {what}\n# file: '{source_name}'\n# timestamp filename\n"
                                + "".join(f"{s} {sub}/{s}.png\n" for s in stamps))
    (tmp / "associations.txt").write_text("".join(f"{s} rgb/{s}.png {s} depth/{s}.png\n" for s in stamps))
    K = seq.calib.K
    w, h = seq.image_size
    (tmp / "intrinsics.txt").write_text(
        "# fx fy cx cy width height depth_factor (pinhole, no distortion; depth = value / depth_factor m)\n"
        f"{_num(K[0, 0])} {_num(K[1, 1])} {_num(K[0, 2])} {_num(K[1, 2])} {w} {h} {_num(TUM_DEPTH_FACTOR)}\n")
    T_w_c = source.T_world_cam0()
    if T_w_c is None:
        log.warning("%s: no poses: the export has no groundtruth.txt", source.root / "poses")
        return
    (tmp / "groundtruth.txt").write_text(
        f"# ground truth trajectory\n# file: '{source_name}'\n# timestamp tx ty tz qx qy qz qw\n"
        + format_tum_poses(source.frame_times_s, T_w_c))


# --------------------------------------------------------------------------------------------------


def export_sequence(root: str | os.PathLike, fmt: str, out: str | os.PathLike, sequence: str = "00", *,
                    imu: bool = True, force: bool = False, quiet: bool = False) -> Path:
    """Export ``ROOT/sequences/SEQUENCE`` as ``fmt`` (``euroc`` or ``tum_rgbd``) into the folder
    ``out`` (created; replaced only with ``force``). Returns ``out``."""
    from vo.kitti_format import check_sequence_name

    check_sequence_name(sequence)
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    out = Path(out)
    if out.exists() and not force:
        raise InputError(f"--out {out}: exists; use --force to replace it")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: not a directory")
    source = open_source(root, sequence)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    except OSError as e:
        raise InputError(f"--out {out}: cannot write: {e.strerror or e}") from None
    try:
        if fmt == "euroc":
            write_euroc(source, tmp, imu=imu, quiet=quiet)
        else:
            write_tum_rgbd(source, tmp, quiet=quiet)
        (tmp / "export.json").write_text(json.dumps(_provenance(source, fmt, imu), indent=1) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("exported %s sequence %s as %s to %s", source.root, sequence, fmt, out)
    return out


def _provenance(source: Source, fmt: str, imu: bool) -> dict:
    scene = source.scene
    entry = {
        "generator": "synthvo",
        "version": __version__,
        "format": fmt,
        "source": str(Path(source.root).resolve()),
        "sequence": source.seq.sequence,
        "frames": len(source.seq),
        "rate_hz": source.rate_hz,
        "world": "gravity-aligned: z up, gravity along -z" if scene is not None else "camera 0 at frame 0",
    }
    if scene is not None:
        entry["seed"] = int(scene.seed)
        entry["gravity_mps2"] = float(scene.imu.gravity_mps2)
        if fmt == "euroc" and imu:
            entry["imu"] = dict(scene.resolved["imu"])
    return entry
