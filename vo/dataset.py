"""A reader for one sequence in the KITTI odometry layout (CONTRACT.md), real KITTI included.

Opening a sequence checks what is cheap to check (calibration, timestamps, that every image file
exists, that left and right images of the first pair have the same size, that the pair is rectified);
images are read lazily, one pair at a time, and a right image is decoded only when it is first used
(``StereoFrame``). A frame whose image turns out to be unreadable during the run raises
``InputError`` from ``load`` (or, for a right image that fails to decode, from ``StereoFrame.right``)
so that the caller can flag that frame lost and go on.
The estimator never reads ground truth; this reader does not even look at ``poses/``.

``frame_cache=FrameCache(...)`` makes a reader take decoded images (and LIDAR scans) from a cache
shared by the readers of one process: ``vo ablate``'s workers run the same (scene, seed) many times.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vo.errors import InputError
from vo.kitti_format import (
    CAMERA_FOLDERS,
    Calib,
    camera_pair,
    camera_translation,
    cameras_there,
    check_png_chunks,
    check_sequence_name,
    decode_gray,
    frame_name,
    png_gray8_size,
    read_calib,
    read_gray,
    read_times,
    referenced_to_camera_0,
    sequence_dir,
    sequences_there,
)

log = logging.getLogger(__name__)

RECTIFIED_TOL = 1e-6
"""Relative tolerance for "P1 has P0's intrinsics but for P1[0, 2]" (calib.txt prints 12-13 digits)."""


class _LazyRight:
    """``StereoFrame.right``: the stored image, or the one ``decode_right`` gives on first access."""

    def __get__(self, obj, owner=None):
        if obj is None:
            return None  # the field's default
        img = obj.__dict__.get("_right")
        if img is None:
            img = obj.decode_right()
            obj.__dict__["_right"] = img
        return img

    def __set__(self, obj, value):  # by __init__ only (the dataclass is frozen)
        obj.__dict__["_right"] = value


@dataclass(frozen=True, eq=False, repr=False)
class StereoFrame:
    """One rectified stereo pair: 8-bit gray images of the same size, its index and timestamp.

    ``right`` is the right image, or, when it is None, ``decode_right()`` decodes it when it is first
    read: the flow front end needs it only at keyframes, and decoding a PNG is the larger part of
    reading it. A right image that fails to decode then raises ``InputError`` naming its file from
    the attribute (the estimator flags that frame lost, as an unreadable pair). ``right_decoded``:
    whether it has been. ``dataclasses.replace`` works and decodes it (it reads every field);
    ``replace`` keeps it undecoded."""

    index: int
    t_s: float
    left: np.ndarray
    right: np.ndarray | None = _LazyRight()
    decode_right: Callable[[], np.ndarray] | None = None

    def __post_init__(self):
        if self.__dict__.get("_right") is None and self.decode_right is None:
            raise TypeError("StereoFrame needs right or decode_right")

    @property
    def right_decoded(self) -> bool:
        return self.__dict__.get("_right") is not None

    def replace(self, **changes) -> StereoFrame:
        """A copy with the fields ``changes`` names replaced; the right image stays undecoded unless
        it is replaced (``right``, or ``decode_right`` alone) or was decoded."""
        fields = {"index": self.index, "t_s": self.t_s, "left": self.left,
                  "right": self.__dict__.get("_right"), "decode_right": self.decode_right}
        unknown = set(changes) - set(fields)
        if unknown:
            raise TypeError(f"StereoFrame has no field {sorted(unknown)[0]!r}")
        if "decode_right" in changes and "right" not in changes:
            fields["right"] = None
        fields.update(changes)
        return StereoFrame(**fields)

    def __repr__(self) -> str:
        return f"StereoFrame(index={self.index}, t_s={self.t_s}, right_decoded={self.right_decoded})"


def replace_frame(frame, **changes):
    """``dataclasses.replace`` for the frames readers give, a ``StereoFrame``'s right image left
    undecoded (``StereoFrame.replace``)."""
    if isinstance(frame, StereoFrame):
        return frame.replace(**changes)
    return dataclasses.replace(frame, **changes)


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG from its header, without decoding it; other formats are decoded.
    A 16-bit PNG is refused here, at open (the layout's images are 8-bit gray), rather than every
    frame of the run lost to it."""
    with open(path, "rb") as fh:
        head = fh.read(26)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        if len(head) == 26 and head[24] == 16:
            raise InputError(f"{path}: a 16-bit PNG; the images must be 8-bit (gray, or colour converted to "
                             "gray): convert them, e.g. to value / 256 for 16-bit data")
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    img = read_gray(path)
    return img.shape[1], img.shape[0]


def check_principal_point(calib_path: Path, P0: np.ndarray, size: tuple[int, int], image: Path) -> None:
    """``InputError`` unless P0's principal point lies inside the ``size`` (width, height) image
    ``image``: a calibration of another image size (the images downscaled or cropped, calib.txt
    left as it was) would run to a wrong trajectory without a word."""
    w, h = size
    cx, cy = float(P0[0, 2]), float(P0[1, 2])
    where = f"principal point ({cx:.6g}, {cy:.6g}) {{}} the {w}x{h} image {image.name}"
    if not (0.0 <= cx <= w - 1 and 0.0 <= cy <= h - 1):
        raise InputError(f"{calib_path}: key P0: {where.format('outside')}: a calibration of another "
                         "image size?")
    fx, fy = cx / max(w - 1, 1), cy / max(h - 1, 1)
    if not (0.1 <= fx <= 0.9 and 0.1 <= fy <= 0.9):  # a real rig's sits near the middle
        log.warning("%s: key P0: %s (at %.0f %% of its width, %.0f %% of its height): a calibration of "
                    "another image size?", calib_path, where.format("far from the centre of"),
                    100 * fx, 100 * fy)


class FrameCache:
    """A bounded, thread-safe cache of decoded files (images, LIDAR scans) for the readers of one process.

    ``get(path, read)`` returns ``read(path)``, decoded once per file: the key is the path with the
    file's size and modification time, so a file rewritten in place is read again. Cached arrays are
    read-only (a reader that wrote into a shared frame would change the next run's input; it raises
    instead). At most ``max_bytes`` are held. When full, entries of other sequence folders go first,
    least recently used first; once only the current folder's remain, new files are not admitted, so
    a sequence larger than the budget is cached in part instead of evicting itself frame by frame.
    A file that ``read`` fails on is not cached (the error is raised on every read).
    """

    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict[tuple, tuple[np.ndarray, int, str]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    @staticmethod
    def _key(path: Path) -> tuple | None:
        """The entry's key: the path with the file's size and modification time (None: no file)."""
        try:
            st = os.stat(path)
        except OSError:
            return None
        return str(path), st.st_size, st.st_mtime_ns

    def _hit(self, key: tuple) -> np.ndarray | None:
        with self._lock:
            hit = self._entries.get(key)
            if hit is None:
                return None
            self._entries.move_to_end(key)
            self.hits += 1
            return hit[0]

    def peek(self, path: Path) -> np.ndarray | None:
        """The cached decoding of ``path`` (a hit), or None (not counted as a miss: ``get`` counts
        the read that follows)."""
        key = self._key(path)
        return None if key is None else self._hit(key)

    def get(self, path: Path, read: Callable[[Path], np.ndarray]) -> np.ndarray:
        key = self._key(path)
        if key is None:
            return read(path)  # its own error for a missing file
        hit = self._hit(key)
        if hit is not None:
            return hit
        value = read(path)
        value.flags.writeable = False
        base = value.base if isinstance(value.base, np.ndarray) else value  # a view holds its base
        size = int(base.nbytes)
        group = str(Path(path).parent.parent)  # the sequence folder
        with self._lock:
            self.misses += 1
            if key in self._entries:  # read meanwhile by another thread
                return self._entries[key][0]
            for k in [k for k, (_, _, g) in self._entries.items() if g != group]:
                if self.nbytes + size <= self.max_bytes:
                    break
                self.nbytes -= self._entries.pop(k)[1]
            if self.nbytes + size <= self.max_bytes:
                self._entries[key] = (value, size, group)
                self.nbytes += size
        return value

    def __reduce__(self):  # a reader sent to another process takes an empty cache of the same size
        return FrameCache, (self.max_bytes,)


def _read(cache: FrameCache | None, path: Path, decode: Callable[[Path], np.ndarray]) -> np.ndarray:
    """``decode(path)``, through ``cache`` when there is one."""
    return cache.get(path, decode) if cache is not None else decode(path)


RIG_OFFAXIS_TOL = 0.01
"""How far off the x axis camera 1's centre may sit from camera 0's, as a fraction of the baseline,
when the projection matrices carry translations (``check_rectified``): KITTI's colour pair, P2 and
P3 of its calib.txt, is 3.2-3.3 mm off over 0.53-0.54 m (0.6 %; sequences 00-02 and 04-12)."""


def check_camera_matrix(P0: np.ndarray, path: Path) -> None:
    """``InputError`` unless P0 is a camera ``K [I | t]`` with fx, fy > 0 and third row (0, 0, 1, *)."""
    if not (P0[0, 0] > 0 and P0[1, 1] > 0 and P0[2, 2] == 1.0 and not P0[2, :2].any()):
        raise InputError(f"{path}: key P0: expected fx > 0, fy > 0 and third row (0, 0, 1, *)")


def check_rectified(calib: Calib, path: Path) -> None:
    """P1 must be there, with P0's intrinsics but for P1[0, 2] (the right principal point, which a
    pair rectified without zero disparity at infinity shifts along u:
    ``StereoCamera.right_cx_shift_px``), camera 1's centre along +x of camera 0's (a positive
    baseline). Both may carry a translation from the calibration's reference frame (KITTI's colour
    pair P2 / P3, written as P0 / P1): the baseline is their difference, which must lie along x
    within ``RIG_OFFAXIS_TOL`` of its length."""
    P0, P1 = calib.P0, calib.P1
    if P1 is None:
        raise InputError(f"{path}: missing key P1 (camera 1), needed by --mode stereo and --mode descriptor")
    check_camera_matrix(P0, path)
    mask = np.ones((3, 3), dtype=bool)
    mask[0, 2] = False
    scale = max(1.0, float(np.abs(P0).max()))
    diff = np.abs(P0[:, :3] - P1[:, :3])[mask].max()
    if diff > RECTIFIED_TOL * scale:
        raise InputError(
            f"{path}: P1 is not the rectified partner of P0 (their intrinsics differ by {diff:.3g} outside "
            "P1[0,2]); VO needs a rectified stereo pair"
        )
    d = camera_translation(P0) - camera_translation(P1)  # camera 1's centre in camera 0's frame
    if not d[0] > 0:
        raise InputError(f"{path}: key P1: baseline {d[0] + 0.0:.6g} m must be > 0 (P1[0,3] = -fx*b; "
                         "a positive P1[0,3]: are camera 0 and camera 1 swapped?)")
    if np.abs(d[1:]).max() > RIG_OFFAXIS_TOL * d[0] + RECTIFIED_TOL * scale:
        raise InputError(
            f"{path}: P1 is not the rectified partner of P0 (camera 1's centre is at ({d[0]:.4g}, "
            f"{d[1]:.3g}, {d[2]:.3g}) m from camera 0's, off the x axis); VO needs a rectified stereo pair"
        )


def _open_dir(root: str | os.PathLike, sequence: str) -> Path:
    """The folder of sequence ``sequence`` under ``root``; it must exist."""
    check_sequence_name(sequence)
    seq_dir = sequence_dir(root, sequence)
    if not seq_dir.is_dir():
        raise InputError(f"{seq_dir}: sequence folder not found{sequences_there(root)}")
    return seq_dir


def _chosen_calib(path: Path, cameras: tuple[int, ...]):
    """The calibration of ``path`` for the cameras ``cameras`` (``camera_pair``; as read for 0, 1)."""
    calib = read_calib(path)
    return calib if cameras in ((0, 1), (0,)) else camera_pair(calib, cameras, path)


def trajectory_in_camera_0(dataset, T_cl0_cli: np.ndarray) -> np.ndarray:
    """A run's trajectory (n, 4, 4) on ``dataset`` (``StereoSequence`` or ``MonoLidarSequence``) as
    camera 0's, the contract's: the same when its left camera is camera 0, else moved from the chosen
    left camera (``vo run --cameras``) by its calibration (``poses_in_reference_camera``)."""
    if dataset.cameras[0] == 0:
        return T_cl0_cli
    from vo.kitti_format import poses_in_reference_camera

    return poses_in_reference_camera(T_cl0_cli, dataset.left_P)


def _frame_times(seq_dir: Path) -> np.ndarray:
    """The timestamps of ``seq_dir/times.txt`` (at least one)."""
    times_s = read_times(seq_dir / "times.txt")
    if len(times_s) == 0:
        raise InputError(f"{seq_dir / 'times.txt'}: no timestamps")
    return times_s


def _other_cameras_hint(seq_dir: Path) -> str:
    """Where the images of other KITTI cameras are, when the chosen camera's folder is not there."""
    there, pairs = cameras_there(seq_dir)
    if not there:
        return ""
    folders = " and ".join(f"{CAMERA_FOLDERS[c]}/" for c in there)
    run = f": --cameras {pairs[0][0]},{pairs[0][1]} runs on them" if pairs else f": --cameras {there[0]}"
    return f"; {folders} {'is' if len(there) == 1 else 'are'} there{run}"


def _image_paths(seq_dir: Path, folder: str, n: int) -> list[Path]:
    """The ``n`` image paths of ``seq_dir/folder``; every one must exist, and no frame beyond them
    (a times.txt shorter than the images would otherwise cut the run short without a word)."""
    paths = [seq_dir / folder / f"{frame_name(i)}.png" for i in range(n)]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        other = sorted({p.suffix for p in missing[0].parent.glob(f"{missing[0].stem}.*")} - {".png"})
        hint = f"; {missing[0].stem}{other[0]} is there: the layout's images are PNG" if other else ""
        if not (seq_dir / folder).is_dir():
            hint += _other_cameras_hint(seq_dir)
        raise InputError(f"{missing[0]}: image missing ({len(missing)} of {n} frames listed in "
                         f"times.txt{hint})")
    extra = sorted(int(p.stem) for p in paths[0].parent.iterdir()
                   if p.suffix == ".png" and len(p.stem) == 6 and p.stem.isdigit() and int(p.stem) >= n)
    if extra:
        k = len(extra)
        raise InputError(f"{paths[0].parent / frame_name(extra[0])}.png: {k} image{'s' * (k > 1)} beyond the "
                         f"{n} frames of {seq_dir / 'times.txt'} (one timestamp per frame)")
    return paths


class StereoSequence:
    """One sequence ``ROOT/sequences/SS`` of the KITTI layout, images loaded lazily (through
    ``frame_cache`` when given)."""

    def __init__(self, root: str | os.PathLike, sequence: str = "00", frame_cache: FrameCache | None = None,
                 cameras: tuple[int, int] = (0, 1)):
        self.root = Path(root)
        self.sequence = sequence
        self.frame_cache = frame_cache
        self.cameras = tuple(int(c) for c in cameras)
        self.dir = _open_dir(root, sequence)
        self.calib = _chosen_calib(self.dir / "calib.txt", self.cameras)
        self.left_P = self.calib.P0  # as calib.txt has it (``vo run --cameras`` moves the poses to camera 0)
        check_rectified(self.calib, self.dir / "calib.txt")
        self.times_s = _frame_times(self.dir)
        n = len(self.times_s)
        self.left_paths = _image_paths(self.dir, CAMERA_FOLDERS[self.cameras[0]], n)
        self.right_paths = _image_paths(self.dir, CAMERA_FOLDERS[self.cameras[1]], n)
        self.image_size = _image_size(self.left_paths[0])
        check_principal_point(self.dir / "calib.txt", self.calib.P0, self.image_size, self.left_paths[0])
        right_size = _image_size(self.right_paths[0])
        if right_size != self.image_size:
            raise InputError(
                f"{self.right_paths[0]}: size {right_size[0]}x{right_size[1]} differs from the left image"
                f" {self.image_size[0]}x{self.image_size[1]}"
            )

    def __len__(self) -> int:
        return len(self.times_s)

    @property
    def K(self) -> np.ndarray:
        return self.calib.K

    @property
    def camera(self):
        """The rectified stereo camera (``vo.backend.ba.StereoCamera``)."""
        from vo.backend.camera import rig_camera

        return rig_camera(self.calib)

    def load(self, index: int) -> StereoFrame:
        """Read stereo pair ``index``; ``InputError`` naming the file when it is corrupt or mis-sized.

        The left image is decoded here. An 8-bit gray PNG on the right (KITTI's and ``synth``'s) is
        read and checked here (its size from the header, every chunk whole with a right CRC-32:
        ``check_png_chunks``) and decoded when the frame's ``right`` is first used; any other right
        image is decoded here."""
        left = _read(self.frame_cache, self.left_paths[index], read_gray)
        self._check_size(self.left_paths[index], left.shape[1], left.shape[0])
        path = self.right_paths[index]
        t_s = float(self.times_s[index])
        cached = self.frame_cache.peek(path) if self.frame_cache is not None else None
        data = None
        if cached is None:
            try:
                data = path.read_bytes()
            except OSError as e:
                raise InputError(f"{path}: cannot read image ({e.strerror})") from None
        cache = self.frame_cache

        def decode_right() -> np.ndarray:
            img = cached if cached is not None else _read(cache, path, lambda p: decode_gray(data, p))
            self._check_size(path, img.shape[1], img.shape[0])
            return img

        size = png_gray8_size(data) if data is not None else None
        if size is None:  # cached, or not an 8-bit gray PNG: decoded here
            return StereoFrame(index, t_s, left, decode_right())
        self._check_size(path, *size)
        check_png_chunks(data, path)
        return StereoFrame(index, t_s, left, None, decode_right)

    def _check_size(self, path: Path, width: int, height: int) -> None:
        w, h = self.image_size
        if (width, height) != (w, h):
            raise InputError(f"{path}: size {width}x{height} differs from the sequence's {w}x{h}")


def open_sequence(root: str | os.PathLike, sequence: str = "00", frame_cache: FrameCache | None = None,
                  cameras: tuple[int, int] = (0, 1)) -> StereoSequence:
    """Open ``ROOT/sequences/SS`` for VO on the pair ``cameras`` (left, right: KITTI's 0, 1 gray or
    2, 3 colour); ``InputError`` (exit 2) on a bad layout or calibration."""
    return StereoSequence(root, sequence, frame_cache, cameras)


# ------------------------------------------------------------------------------------------------
# One camera + LIDAR (``--mode mono_lidar``): image_0, velodyne/ and calib.txt (P0, Tr) only.
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MonoLidarFrame:
    """One left image and its LIDAR scan.

    image : (h, w) uint8. scan_xyz : (m, 3) float32 points in the LIDAR frame, or None when the scan
    could not be read (``scan_error`` says why); the frame is then estimated without LIDAR.
    """

    index: int
    t_s: float
    image: np.ndarray
    scan_xyz: np.ndarray | None
    scan_error: str | None = None


def _finite_points(path: Path) -> np.ndarray:
    """The (m, 3) points of a scan whose coordinates are all finite; ``InputError`` when there are none."""
    from vo.kitti_format import read_velodyne

    xyz = read_velodyne(path)[:, :3]
    # A row with a NaN or an infinity has a non-finite sum; three column adds cost 0.3 ms
    # where isfinite(xyz).all(axis=1) and the copy cost 4 ms on 124k points.
    finite = np.isfinite(xyz[:, 0] + xyz[:, 1] + xyz[:, 2])
    scan = xyz if finite.all() else xyz[finite]
    if len(scan) == 0:
        raise InputError(f"{path}: LIDAR scan holds no finite point")
    return scan


class MonoLidarSequence:
    """One sequence ``ROOT/sequences/SS`` read for mono + LIDAR VO, images and scans loaded lazily.

    Opening checks what the mode needs: calib.txt with P0 and Tr (LIDAR -> camera 0), times.txt,
    image_0/ with one image per timestamp, velodyne/ with one scan per image. image_1/, depth_0/ and
    poses/ are never opened (ground truth stays out of reach of the estimator). ``frame_cache``:
    images and the finite points of scans are taken from it (``FrameCache``).
    """

    def __init__(self, root: str | os.PathLike, sequence: str = "00", frame_cache: FrameCache | None = None,
                 camera: int = 0):
        self.root = Path(root)
        self.sequence = sequence
        self.frame_cache = frame_cache
        self.cameras = (int(camera),)
        self.dir = _open_dir(root, sequence)
        calib_path = self.dir / "calib.txt"
        calib = _chosen_calib(calib_path, self.cameras)
        self.left_P = calib.P0  # as calib.txt has it, before referenced_to_camera_0
        if calib.T_c0_lidar is None:
            raise InputError(
                f"{calib_path}: missing key Tr (LIDAR -> camera 0), needed by --mode mono_lidar"
            )
        check_camera_matrix(calib.P0, calib_path)
        self.calib = referenced_to_camera_0(calib)  # P0 = K [I | 0]: the scans in the image camera's frame
        self.times_s = _frame_times(self.dir)
        n = len(self.times_s)
        self.image_paths = _image_paths(self.dir, CAMERA_FOLDERS[self.cameras[0]], n)
        velo = self.dir / "velodyne"
        if not velo.is_dir():
            raise InputError(f"{velo}: LIDAR folder not found; --mode mono_lidar needs one scan per image")
        n_scans = sum(1 for p in velo.iterdir() if p.suffix == ".bin")
        self.scan_paths = [velo / f"{frame_name(i)}.bin" for i in range(n)]
        absent = [p for p in self.scan_paths if not p.is_file()]
        if absent or n_scans != n:
            first = f"; first missing {absent[0]}" if absent else ""
            raise InputError(f"{velo}: {n_scans} scans for {n} images{first}")
        self.image_size = _image_size(self.image_paths[0])
        check_principal_point(calib_path, self.calib.P0, self.image_size, self.image_paths[0])
        self._check_first_scan(calib_path)

    def _check_first_scan(self, calib_path: Path) -> None:
        """``InputError`` when the first scan is not in KITTI's layout (``velodyne_layout_problem``)
        or none of its points projects into image 0 through Tr and P0 (Tr the wrong way round, or in
        other units): a run on such scans would have no metric depth anywhere. A first scan that
        cannot be read is left to the run (that frame is estimated without LIDAR)."""
        from vo.kitti_format import read_velodyne, velodyne_layout_problem
        from vo.lidar_depth import project_scan

        path = self.scan_paths[0]
        try:
            pts = read_velodyne(path)
        except InputError:
            return
        problem = velodyne_layout_problem(pts)
        if problem is not None:
            raise InputError(f"{path}: not a KITTI Velodyne scan of little-endian float32 rows (x, y, z, "
                             f"reflectance): {problem}")
        xyz = pts[np.isfinite(pts[:, :3]).all(axis=1), :3]
        if len(xyz) and len(project_scan(xyz, self.T_c0_lidar, self.P0, *self.image_size)) == 0:
            raise InputError(f"{calib_path}: key Tr: none of the {len(xyz)} points of {path.name} projects "
                             f"into image 0 (Tr maps LIDAR -> camera 0, KITTI's Tr_velo_to_cam)")

    def __len__(self) -> int:
        return len(self.times_s)

    @property
    def K(self) -> np.ndarray:
        return self.calib.K

    @property
    def P0(self) -> np.ndarray:
        return self.calib.P0

    @property
    def T_c0_lidar(self) -> np.ndarray:
        return self.calib.T_c0_lidar

    def load(self, index: int) -> MonoLidarFrame:
        """Read image and scan ``index``. A corrupt image raises ``InputError`` (the frame is lost);
        a truncated or unreadable scan gives ``scan_xyz=None`` and ``scan_error`` (no LIDAR there)."""
        image = _read(self.frame_cache, self.image_paths[index], read_gray)
        w, h = self.image_size
        if image.shape != (h, w):
            raise InputError(
                f"{self.image_paths[index]}: size {image.shape[1]}x{image.shape[0]} differs from the"
                f" sequence's {w}x{h}"
            )
        scan, err = None, None
        try:
            scan = _read(self.frame_cache, self.scan_paths[index], _finite_points)
        except InputError as e:
            err = str(e)
        return MonoLidarFrame(index, float(self.times_s[index]), image, scan, err)


def open_mono_lidar(root: str | os.PathLike, sequence: str = "00", frame_cache: FrameCache | None = None,
                    camera: int = 0) -> MonoLidarSequence:
    """Open ``ROOT/sequences/SS`` for ``--mode mono_lidar`` on camera ``camera`` (KITTI's 0..3);
    ``InputError`` (exit 2) names what is missing."""
    return MonoLidarSequence(root, sequence, frame_cache, camera)
