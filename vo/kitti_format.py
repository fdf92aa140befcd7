"""The KITTI odometry layout (CONTRACT.md), one place per convention.

File names, calib.txt, times.txt, depth PNG encoding, Velodyne .bin scans and gray images are read
and written here and nowhere else. Pose files (KITTI / TUM / EuRoC) live in ``vo.eval.io``.
Every reader raises ``InputError`` naming the file (and the key or line) on bad input.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vo.errors import InputError

DEPTH_SCALE = 256.0
"""depth_0/*.png stores uint16 ``round(metres * 256)``; 0 means no surface."""

DEPTH_MAX_M = 65535 / DEPTH_SCALE
"""Largest depth a uint16 PNG can hold (255.996 m); farther surfaces are written as 0 (no surface)."""

CALIB_KEYS = ("P0", "P1", "P2", "P3", "Tr")


def frame_name(index: int) -> str:
    """Zero-padded six-digit frame name, ``000000`` for the first frame."""
    if index < 0:
        raise ValueError(f"negative frame index {index}")
    return f"{index:06d}"


def sequence_dir(root: str | os.PathLike, sequence: str) -> Path:
    return Path(root) / "sequences" / sequence


def sequences_there(root: str | os.PathLike) -> str:
    """What a root without the asked-for sequence holds, for the error line: the sequences under
    ``ROOT/sequences`` and how to pick one, that its folders are not named as sequences (two
    digits), that ROOT is itself a sequence folder, or that the KITTI layout's folder is missing."""
    root = Path(root)
    if not (root / "sequences").is_dir():
        if (root / "image_0").is_dir() or (root / "calib.txt").is_file():
            return (f" ({root} is a sequence folder itself: ROOT is the dataset root above it, "
                    f"{root.parent.parent} for ROOT/sequences/{root.name}/)")
        return f" (no {root / 'sequences'}: expected the KITTI layout ROOT/sequences/SS/)"
    there = sorted(d.name for d in (root / "sequences").iterdir() if d.is_dir())
    if not there:
        return f" ({root / 'sequences'} is empty)"
    valid = [d for d in there if len(d) == 2 and d.isdigit()]
    if not valid:
        shown = ", ".join(there[:4]) + (f" and {len(there) - 4} more" if len(there) > 4 else "")
        one_digit = there[0].isdigit() and len(there[0]) < 2
        hint = f": rename {there[0]} to {int(there[0]):02d}" if one_digit else ""
        return f" ({root / 'sequences'} holds {shown}; sequence folders are named by two digits, 00-99{hint})"
    shown = ", ".join(valid[:8]) + (f" and {len(valid) - 8} more" if len(valid) > 8 else "")
    return f" ({root / 'sequences'} holds {shown}: pass --sequence {valid[0]})"


def check_sequence_name(sequence: str) -> str:
    if len(sequence) != 2 or not sequence.isdigit():
        raise InputError(f"--sequence {sequence!r}: expected two digits such as 00")
    return sequence


def camera_translation(P: np.ndarray) -> np.ndarray:
    """``t`` (3,) of a camera ``P = K [I | t]`` (3x4): the calibration's reference frame's origin in
    the camera's frame. 0 for KITTI's camera 0, (-b, 0, 0) for its camera 1, about 6 cm along x for
    its colour camera 2."""
    return np.linalg.solve(np.asarray(P, float)[:, :3], np.asarray(P, float)[:, 3])


@dataclass(frozen=True)
class Calib:
    """Projection matrices of a rectified rig (3x4 each) and the LIDAR -> camera 0 transform.

    ``P1[0, 3] = -fx * baseline_m``. ``P2``, ``P3`` and ``Tr`` may be absent in real KITTI input,
    ``P1`` in a single camera's (``--mode mono_lidar`` needs only ``P0`` and ``Tr``; the stereo modes
    refuse it, ``vo.dataset.check_rectified``). ``Tr`` is stored as a 4x4 ``T_c0_lidar``.
    """

    P0: np.ndarray
    P1: np.ndarray | None
    P2: np.ndarray | None = None
    P3: np.ndarray | None = None
    T_c0_lidar: np.ndarray | None = None

    @property
    def K(self) -> np.ndarray:
        return self.P0[:, :3].copy()

    @property
    def baseline_m(self) -> float:
        """Stereo baseline between camera 0 and camera 1 (positive when camera 1 is to the right)."""
        if self.P1 is None:
            raise ValueError("no P1: a single camera has no baseline")
        # P = K [I | t] for each: camera 1's centre sits t0 - t1 from camera 0's (-P1[0,3] / fx
        # when P0 has no translation, KITTI's cameras 0 and 1; P2 / P3 both carry one).
        return float(camera_translation(self.P0)[0] - camera_translation(self.P1)[0])


def referenced_to_camera_0(calib: Calib) -> Calib:
    """``calib`` with camera 0 as its reference frame: P0 = K [I | 0], every other P_i = K_i [I | t_i - t0]
    and Tr moved into camera 0 (``[I | t0] Tr``). The same calibration when P0 has no translation
    (KITTI's camera 0); KITTI's colour camera 2 written as P0 sits 6 cm from the reference camera,
    and a LIDAR point moved by Tr alone would be 6 cm off in the camera's frame."""
    t0 = camera_translation(calib.P0)
    if not t0.any():
        return calib

    def moved(P):
        if P is None:
            return None
        out = np.array(P, float)
        out[:, 3] = out[:, :3] @ (camera_translation(P) - t0)
        return out

    T = None
    if calib.T_c0_lidar is not None:
        T = np.array(calib.T_c0_lidar, float)
        T[:3, 3] += t0
    return Calib(moved(calib.P0), moved(calib.P1), moved(calib.P2), moved(calib.P3), T)


CAMERA_FOLDERS = {0: "image_0", 1: "image_1", 2: "image_2", 3: "image_3"}
"""KITTI's four cameras: 0 / 1 the gray pair, 2 / 3 the colour pair (``vo run --cameras``)."""

CAMERA_PAIRS = ((0, 1), (2, 3))
"""KITTI's two stereo pairs (left, right): the gray one and the colour one."""


def cameras_there(seq_dir: str | os.PathLike) -> tuple[list[int], list[tuple[int, int]]]:
    """The KITTI cameras whose image folders ``seq_dir`` holds, and the stereo pairs among them (for
    the hints of ``synth check`` and ``vo run`` when the folders they read are not there)."""
    there = [c for c, f in CAMERA_FOLDERS.items() if (Path(seq_dir) / f).is_dir()]
    return there, [p for p in CAMERA_PAIRS if set(p) <= set(there)]


def camera_pair(calib: Calib, cameras: tuple[int, ...], path: str | os.PathLike) -> Calib:
    """``calib`` with cameras ``cameras`` (left[, right]: indices of P0..P3) as P0 (and P1), P2 / P3
    dropped, Tr kept (the LIDAR in the calibration's reference frame): what the readers of the
    chosen images use. ``InputError`` naming ``path`` when a chosen camera has no matrix."""
    chosen = []
    for c in cameras:
        P = getattr(calib, f"P{c}")
        if P is None:
            wanted = ",".join(str(k) for k in cameras)
            raise InputError(f"{Path(path)}: missing key P{c} (camera {c}), needed by --cameras {wanted}")
        chosen.append(P)
    return Calib(chosen[0], chosen[1] if len(chosen) > 1 else None, None, None, calib.T_c0_lidar)


def poses_in_reference_camera(T_cl0_cli: np.ndarray, P_left: np.ndarray) -> np.ndarray:
    """A trajectory of camera ``P_left = K [I | t]`` relative to its first pose (n, 4, 4) as the
    trajectory of the calibration's reference camera (KITTI's camera 0, ``P = K [I | 0]``), relative
    to its first pose: ``T_0_l T T_l_0`` with ``T_l_0 = [I | t]``, the two cameras rigidly mounted
    with parallel axes (rectified). The identity when ``t`` is 0."""
    t = camera_translation(P_left)
    if not t.any():
        return np.asarray(T_cl0_cli, float)
    T_l_0 = np.eye(4)
    T_l_0[:3, 3] = t
    T_0_l = np.eye(4)
    T_0_l[:3, 3] = -t
    return T_0_l @ np.asarray(T_cl0_cli, float) @ T_l_0


def _parse_numbers(path: Path, key: str, text: str, count: int) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise InputError(f"{path}: key {key}: not a list of numbers") from None
    if values.size != count:
        raise InputError(f"{path}: key {key}: expected {count} numbers, got {values.size}")
    if not np.all(np.isfinite(values)):
        raise InputError(f"{path}: key {key}: non-finite value")
    return values


def read_calib(path: str | os.PathLike) -> Calib:
    """Read a KITTI odometry calib.txt. P0 is required; P1 (the stereo modes need it), P2, P3 and Tr
    are optional; blank lines and lines starting with ``#`` are skipped."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(f"{path}: cannot read calibration: {e.strerror}") from None
    entries: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):  # blank lines and comments
            continue
        if ":" not in line:
            raise InputError(f"{path}:{lineno}: expected 'KEY: numbers'")
        key, rest = line.split(":", 1)
        key = key.strip()
        if key == "Tr_velo_to_cam":  # older KITTI raw naming
            key = "Tr"
        if key not in CALIB_KEYS:
            expected = ", ".join(CALIB_KEYS)
            raise InputError(f"{path}:{lineno}: unknown key {key!r} (expected one of {expected})")
        if key in entries:
            raise InputError(f"{path}:{lineno}: duplicate key {key}")
        if key == "Tr" and len(rest.split()) == 16:  # written as a 4x4 matrix
            M = _parse_numbers(path, key, rest, 16).reshape(4, 4)
            if not np.array_equal(M[3], [0.0, 0.0, 0.0, 1.0]):
                raise InputError(f"{path}: key Tr: a 4x4 transform's last row must be 0 0 0 1")
            entries[key] = M[:3]
            continue
        entries[key] = _parse_numbers(path, key, rest, 12).reshape(3, 4)
    if "P0" not in entries:
        raise InputError(f"{path}: missing key P0")
    T = None
    if "Tr" in entries:
        T = np.eye(4)
        T[:3, :] = entries["Tr"]
    return Calib(entries["P0"], entries.get("P1"), entries.get("P2"), entries.get("P3"), T)


def format_calib(calib: Calib) -> str:
    lines = []
    for key in CALIB_KEYS:
        if key == "Tr":
            M = None if calib.T_c0_lidar is None else calib.T_c0_lidar[:3, :]
        else:
            M = getattr(calib, key)
        if M is None:
            continue
        # repr() is the shortest text that reads back to the same float: round trips are exact.
        lines.append(f"{key}: " + " ".join(repr(float(v)) for v in np.asarray(M, dtype=float).reshape(-1)))
    return "\n".join(lines) + "\n"


MAX_MEDIAN_FRAME_STEP_S = 1e5
"""A sequence whose frames are more than a day apart (median) has its stamps in other units: at
10 Hz, nanoseconds are 1e8 a frame and microseconds 1e5."""


def read_times(path: str | os.PathLike) -> np.ndarray:
    """One timestamp in seconds per line (blank lines skipped); strictly increasing. Errors name the
    line: a line of two values (an index and a time, two stamps on one line) is refused, not read as
    two frames."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read timestamps: {getattr(e, 'strerror', None) or e}") from None
    values, line_nos = [], []
    for no, line in enumerate(text.splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) > 1:
            raise InputError(f"{path}:{no}: expected one timestamp a line, got {len(fields)} values")
        try:
            values.append(float(fields[0]))
        except ValueError:
            raise InputError(f"{path}:{no}: not a number: {fields[0][:40]!r}") from None
        line_nos.append(no)
    t = np.array(values, dtype=float)
    if not np.all(np.isfinite(t)):
        raise InputError(f"{path}:{line_nos[int(np.argmin(np.isfinite(t)))]}: non-finite timestamp")
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        raise InputError(f"{path}:{line_nos[bad[0] + 1]}: timestamps not strictly increasing")
    if len(t) > 1 and np.median(np.diff(t)) > MAX_MEDIAN_FRAME_STEP_S:
        raise InputError(f"{path}: frames {np.median(np.diff(t)):.3g} s apart (median): timestamps in "
                         "nanoseconds or microseconds? times.txt holds seconds")
    return t


def format_times(times_s: np.ndarray) -> str:
    return "".join(f"{t:.6e}\n" for t in np.asarray(times_s, dtype=float))


def encode_depth(depth_m: np.ndarray) -> np.ndarray:
    """Planar z-depth in metres -> uint16 ``round(m * 256)``; non-finite, <= 0 or too far -> 0.

    float32 input (a renderer's depth buffer) is scaled in float32: multiplying by 256 is exact, so the
    result is the same as in float64, at a third of the cost.
    """
    d = np.asarray(depth_m)
    if d.dtype != np.float32:
        d = d.astype(np.float64)
    scaled = d * d.dtype.type(DEPTH_SCALE)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(scaled) & (scaled > 0) & (scaled <= 65535.0)
    return np.where(valid, np.rint(scaled), 0).astype(np.uint16)


def decode_depth(depth_u16: np.ndarray) -> np.ndarray:
    """uint16 depth image -> float32 metres, 0 where there is no surface."""
    return np.asarray(depth_u16, dtype=np.float32) / np.float32(DEPTH_SCALE)


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Read a depth_0 PNG as float32 metres (0 = no surface)."""
    import cv2

    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot read depth image (missing or corrupt)")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise InputError(f"{path}: depth image must be single-channel uint16, got {img.dtype} {img.shape}")
    return decode_depth(img)


PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
"""The last chunk of every whole PNG (empty, its CRC-32 fixed)."""


def read_gray(path: str | os.PathLike) -> np.ndarray:
    """Read an 8-bit gray image; colour input is converted; corrupt or missing files raise InputError.
    A PNG cut short (no IEND chunk near its end: a copy or a write that stopped) is refused before
    libpng sees it, which would print its own "libpng error" line beside ours."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        raise InputError(f"{Path(path)}: cannot read image (missing or corrupt)") from None
    if data[:8] == PNG_SIGNATURE and PNG_IEND not in data[-4096:]:
        raise InputError(f"{Path(path)}: cannot read image (truncated: {len(data)} bytes, no IEND chunk)")
    return decode_gray(data, path)


def _gray(img: np.ndarray | None, path: str | os.PathLike) -> np.ndarray:
    """OpenCV's decoding ``img`` of ``path`` (None: it failed) as an 8-bit gray image."""
    import cv2

    if img is None:
        raise InputError(f"{Path(path)}: cannot read image (missing or corrupt)")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        raise InputError(f"{Path(path)}: expected an 8-bit image, got {img.dtype}")
    return img


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_gray8_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) when ``data`` starts as an 8-bit gray PNG (IHDR colour type 0, bit depth 8),
    else None."""
    if len(data) < 33 or data[:8] != PNG_SIGNATURE or data[12:16] != b"IHDR":
        return None
    if data[24] != 8 or data[25] != 0:
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def check_png_chunks(data: bytes, path: str | os.PathLike) -> None:
    """``InputError`` naming ``path`` unless every chunk of the PNG ``data`` is whole, its CRC-32
    right, up to an IEND chunk: what a truncated or damaged file fails, checked without inflating
    the image (about a tenth of decoding's cost)."""
    import zlib

    view = memoryview(data)
    pos, n = len(PNG_SIGNATURE), len(data)
    while pos + 12 <= n:
        length = int.from_bytes(data[pos:pos + 4], "big")
        end = pos + 12 + length
        if end > n:
            break
        if zlib.crc32(view[pos + 4:end - 4]) != int.from_bytes(data[end - 4:end], "big"):
            raise InputError(f"{path}: cannot read image (corrupt: CRC error in its "
                             f"{bytes(data[pos + 4:pos + 8]).decode('latin-1')!r} chunk at byte {pos})")
        if data[pos + 4:pos + 8] == b"IEND":
            return
        pos = end
    raise InputError(f"{path}: cannot read image (truncated: {n} bytes, no IEND chunk)")


def decode_gray(data: bytes, path: str | os.PathLike) -> np.ndarray:
    """The 8-bit gray image encoded in ``data`` (the bytes of ``path``), as ``read_gray`` reads it."""
    import cv2

    return _gray(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), path)


def read_velodyne(path: str | os.PathLike) -> np.ndarray:
    """Read a KITTI Velodyne scan: float32 rows (x, y, z, reflectance) in the LIDAR frame."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read LIDAR scan: {e.strerror}") from None
    if len(raw) % 16:
        raise InputError(f"{path}: size {len(raw)} bytes is not a multiple of 16 (4 float32 per point)")
    return np.frombuffer(raw, dtype="<f4").reshape(-1, 4).copy()


VELODYNE_MAX_RANGE_M = 1e4
"""A scan coordinate beyond this many metres is no LIDAR return (``velodyne_layout_problem``)."""


def velodyne_layout_problem(points_xyzr: np.ndarray) -> str | None:
    """Why ``points_xyzr`` (n, 4), read as KITTI's little-endian float32 rows (x, y, z,
    reflectance), does not look like a LIDAR scan, or None when it does.

    The bytes of other layouts read as KITTI's give rows of another kind, which a reader would
    otherwise take for a scan: float64 rows split each value into a tiny and a plausible float32
    (coordinates within 1e-30 of zero that no sensor reports), big-endian floats give huge or
    non-finite values, and (x, y, z) rows without reflectance shift every fourth value into the
    reflectance column, which then holds negative numbers (reflectance and intensity are >= 0)."""
    pts = np.asarray(points_xyzr, dtype=np.float32).reshape(-1, 4)
    if len(pts) == 0:
        return None
    xyz = pts[:, :3]
    finite = np.isfinite(pts).all(axis=1)
    if finite.mean() < 0.5:
        return f"{np.count_nonzero(~finite)} of {len(pts)} rows not finite"
    xyz, refl = xyz[finite], pts[finite, 3]
    far = np.abs(xyz).max(axis=1) > VELODYNE_MAX_RANGE_M
    if far.mean() > 0.01:
        return f"{np.count_nonzero(far)} of {len(xyz)} points beyond {VELODYNE_MAX_RANGE_M:g} m"
    tiny = ((xyz != 0) & (np.abs(xyz) < 1e-30)).any(axis=1)
    if tiny.mean() > 0.01:
        return f"{np.count_nonzero(tiny)} of {len(xyz)} points with a coordinate within 1e-30 m of 0"
    negative = refl < 0
    if negative.mean() > 0.01:
        return f"{np.count_nonzero(negative)} of {len(xyz)} reflectance values negative"
    return None


def velodyne_bytes(points_xyzr: np.ndarray) -> bytes:
    """Serialise (n, 4) points to the KITTI .bin layout (little-endian float32)."""
    pts = np.ascontiguousarray(np.asarray(points_xyzr, dtype="<f4").reshape(-1, 4))
    return pts.tobytes()
