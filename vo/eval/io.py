"""Pose files: KITTI poses, TUM trajectories and EuRoC ground-truth CSV, read and written here only.

Formats (the same as evo's ``tools/file_interface.py`` reads them):

- KITTI: one pose a line, 12 numbers, the first three rows of ``T_c0_ci`` row-major. No stamps.
- TUM: ``t_s tx ty tz qx qy qz qw`` separated by spaces (quaternion x, y, z, w: TUM order).
- EuRoC ASL ground truth: ``t_ns, px, py, pz, qw, qx, qy, qz, ...`` (comma separated, w first,
  nanosecond stamps; further columns such as velocities and biases are ignored).

``#`` starts a comment and blank lines are skipped. Readers raise ``InputError`` with
``FILE:LINE: what`` on a malformed line, a non-finite number, a rotation that is not orthonormal
within ``ROTATION_TOL`` (KITTI) or a quaternion whose norm is off by more than ``QUAT_NORM_TOL``
(TUM, EuRoC), and on unsorted or duplicate stamps. Rotations are kept as read (not
re-orthonormalised) and quaternions are normalised, as evo does, so that metrics agree with evo.

Writers print every number with Python's shortest round-trip ``repr``, so reading a written file
gives back exactly the same floats, and write atomically (a temporary file, then ``os.replace``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from vo.errors import InputError

log = logging.getLogger(__name__)

ROTATION_TOL = 1e-4
"""Largest ``|R R^T - I|`` entry and ``|det R - 1|`` accepted in a KITTI pose file (files written with
7 significant digits, such as KITTI's ground truth, are off by about 1e-7)."""

QUAT_NORM_TOL = 1e-3
"""Largest ``| |q| - 1 |`` accepted in a TUM or EuRoC file (the quaternion is then normalised)."""


# --------------------------------------------------------------------------------------------- parsing


class _LineNumbers:
    """1-based line numbers of the data rows of a file, found only when an error message needs one."""

    def __init__(self, path: Path, lines: np.ndarray | None = None):
        self._path = path
        self._lines = lines

    def __getitem__(self, k: int) -> int:
        if self._lines is None:
            text = self._path.read_text(encoding="utf-8-sig")
            self._lines = np.array(
                [i for i, line in enumerate(text.splitlines(), start=1) if line.split("#", 1)[0].strip()]
            )
        return int(self._lines[k])


def _read_rows(path: Path, delim: str | None, min_cols: int, max_cols: int | None, what: str):
    """Numbers of every data line of ``path``: (matrix (n, cols) float, line numbers of the rows).

    ``#`` starts a comment; blank lines are skipped. numpy's C parser reads well-formed files; any
    problem sends the file through the line-by-line parser, which names the offending line.
    """
    import warnings

    mat = None
    try:
        usecols = None if max_cols is not None else range(min_cols)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": reported below
            mat = np.loadtxt(
                path,
                dtype=float,
                comments="#",
                delimiter=delim,
                ndmin=2,
                encoding="utf-8-sig",
                usecols=usecols,
            )
    except (ValueError, OSError):
        mat = None
    if mat is None or mat.shape[0] == 0 or (max_cols is not None and mat.shape[1] != max_cols):
        mat, lines = _read_rows_by_line(path, delim, min_cols, max_cols, what)
    else:
        lines = _LineNumbers(path)
    bad = ~np.isfinite(mat).all(axis=1)
    if bad.any():
        raise InputError(f"{path}:{lines[int(np.argmax(bad))]}: non-finite value (NaN or inf)")
    return mat, lines


def _read_rows_by_line(path: Path, delim: str | None, min_cols: int, max_cols: int | None, what: str):
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a file of {what}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (expected {what})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror}") from None
    rows: list[list[str]] = []
    line_nos: list[int] = []
    for i, line in enumerate(text.splitlines(), start=1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        fields = [f.strip() for f in s.split(delim)] if delim else s.split()
        n = len(fields)
        if n < min_cols or (max_cols is not None and n > max_cols):
            want = f"{min_cols}" if max_cols == min_cols else f"at least {min_cols}"
            raise InputError(f"{path}:{i}: expected {want} numbers for {what}, got {n}")
        rows.append(fields[:min_cols])
        line_nos.append(i)
    if not rows:
        raise InputError(f"{path}: no poses (an empty file; expected {what})")
    try:
        mat = np.array(rows, dtype=float)
    except ValueError:
        for fields, i in zip(rows, line_nos, strict=True):
            for f in fields:
                try:
                    float(f)
                except ValueError:
                    raise InputError(f"{path}:{i}: not a number: {f!r}") from None
        raise  # pragma: no cover - np.array failed although every field parses
    return mat, _LineNumbers(path, np.asarray(line_nos))


def _check_stamps(path: Path, stamps_s: np.ndarray, lines: _LineNumbers, keep_duplicates: bool) -> None:
    if stamps_s.size < 2:
        return
    d = np.diff(stamps_s)
    bad = d < 0 if keep_duplicates else d <= 0
    if keep_duplicates and not bad.any() and (d == 0).any():
        k = int(np.argmax(d == 0)) + 1
        n = int((d == 0).sum())
        log.warning("%s:%d: %d duplicate timestamp%s (the first %r) kept, as evo does", path, lines[k],
                    n, "s" if n > 1 else "", float(stamps_s[k]))
    if bad.any():
        k = int(np.argmax(bad)) + 1
        what = "duplicate" if d[k - 1] == 0 else "unsorted"
        raise InputError(
            f"{path}:{lines[k]}: {what} timestamp {float(stamps_s[k])!r} (line {lines[k - 1]}: "
            f"{float(stamps_s[k - 1])!r}), stamps must increase"
        )


def _T_from_position_quat_wxyz(path: Path, xyz: np.ndarray, quat_wxyz: np.ndarray, lines: _LineNumbers):
    norms = np.linalg.norm(quat_wxyz, axis=1)
    bad = np.abs(norms - 1.0) > QUAT_NORM_TOL
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(
            f"{path}:{lines[k]}: quaternion norm {norms[k]:.6g} is not 1 (tolerance {QUAT_NORM_TOL:g})"
        )
    q = quat_wxyz / norms[:, None]
    w, x, y, z = q.T
    n = q.shape[0]
    T = np.zeros((n, 4, 4))
    T[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    T[:, 0, 1] = 2.0 * (x * y - z * w)
    T[:, 0, 2] = 2.0 * (x * z + y * w)
    T[:, 1, 0] = 2.0 * (x * y + z * w)
    T[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    T[:, 1, 2] = 2.0 * (y * z - x * w)
    T[:, 2, 0] = 2.0 * (x * z - y * w)
    T[:, 2, 1] = 2.0 * (y * z + x * w)
    T[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    T[:, :3, 3] = xyz
    T[:, 3, 3] = 1.0
    return T


def rotation_errors(R: np.ndarray) -> np.ndarray:
    """Per-rotation distance from SO(3): max of ``|R R^T - I|`` entries and ``|det R - 1|``, shape (n,)."""
    R = np.asarray(R, dtype=float)
    orth = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(-1, -2))
    return np.maximum(orth, np.abs(np.linalg.det(R) - 1.0))


# --------------------------------------------------------------------------------------------- readers


def read_kitti_poses(path: str | os.PathLike) -> np.ndarray:
    """Poses ``T_c0_ci`` of a KITTI pose file, shape (n, 4, 4)."""
    path = Path(path)
    mat, lines = _read_rows(path, None, 12, 12, "KITTI poses (12 numbers a line)")
    T = np.zeros((mat.shape[0], 4, 4))
    T[:, :3, :] = mat.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    err = rotation_errors(T[:, :3, :3])
    bad = err > ROTATION_TOL
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(
            f"{path}:{lines[k]}: rotation is not orthonormal (error {err[k]:.3g} > {ROTATION_TOL:g})"
        )
    return T


def read_tum(path: str | os.PathLike, *, keep_duplicates: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (n,) in seconds and poses (n, 4, 4) of a TUM trajectory ``t tx ty tz qx qy qz qw``.

    Stamps must increase; equal consecutive stamps are an error unless ``keep_duplicates`` (evo keeps
    them, and some of its test files have them).
    """
    path = Path(path)
    mat, lines = _read_rows(path, None, 8, 8, "a TUM trajectory (t tx ty tz qx qy qz qw)")
    stamps_s = mat[:, 0].copy()
    _check_stamps(path, stamps_s, lines, keep_duplicates)
    quat_wxyz = np.roll(mat[:, 4:8], 1, axis=1)
    return stamps_s, _T_from_position_quat_wxyz(path, mat[:, 1:4], quat_wxyz, lines)


def read_euroc_csv(
    path: str | os.PathLike, *, keep_duplicates: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (n,) in seconds and poses (n, 4, 4) of an EuRoC ASL ground-truth CSV.

    Columns ``t_ns, px, py, pz, qw, qx, qy, qz[, ...]``; the stamps are divided by 1e9 as evo does.
    """
    path = Path(path)
    mat, lines = _read_rows(path, ",", 8, None, "an EuRoC ground-truth CSV (t_ns,px,py,pz,qw,qx,qy,qz)")
    stamps_s = mat[:, 0] / 1e9
    _check_stamps(path, stamps_s, lines, keep_duplicates)
    return stamps_s, _T_from_position_quat_wxyz(path, mat[:, 1:4], mat[:, 4:8], lines)


def read_sensor_T_BS(path: str | os.PathLike) -> np.ndarray:
    """``T_BS`` (4, 4) of an EuRoC ``sensor.yaml``: the sensor's pose in the body frame
    (``p_B = T_BS p_S``), written as ``T_BS: {cols: 4, rows: 4, data: [16 numbers, row by row]}``.
    An OpenCV-style first line (``%YAML:1.0``) is skipped. The rotation must be orthonormal to
    ``ROTATION_TOL``, as a KITTI pose file's (EuRoC prints 12 digits), and is then made exactly so;
    the last row must be 0 0 0 1."""
    import yaml

    from vo.geometry import nearest_rigid

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such sensor file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read the sensor file ({e})") from None
    if text.startswith("%YAML:"):  # OpenCV's FileStorage header, which is not YAML
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not YAML ({' '.join(str(e).split())})") from None
    block = doc.get("T_BS") if isinstance(doc, dict) else None
    if block is None:
        raise InputError(f"{path}: no T_BS (an EuRoC sensor.yaml has T_BS: "
                         "{cols: 4, rows: 4, data: [...]})")
    data = block.get("data") if isinstance(block, dict) else block
    try:
        T = np.asarray(data, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: T_BS: data must be 16 numbers") from None
    shape = (block.get("rows", 4), block.get("cols", 4)) if isinstance(block, dict) else (4, 4)
    if shape != (4, 4):
        raise InputError(f"{path}: T_BS: expected rows: 4 and cols: 4, "
                         f"got rows: {shape[0]}, cols: {shape[1]}")
    if T.size != 16:
        raise InputError(f"{path}: T_BS: expected 16 numbers (4 x 4, row by row), got {T.size}")
    T = T.reshape(4, 4)
    if not np.all(np.isfinite(T)):
        raise InputError(f"{path}: T_BS: not finite")
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=1e-12):
        got = " ".join(f"{v:g}" for v in T[3])
        raise InputError(f"{path}: T_BS: the last row must be 0 0 0 1, got {got}")
    err = float(rotation_errors(T[:3, :3]))
    if err > ROTATION_TOL:
        raise InputError(f"{path}: T_BS: rotation is not orthonormal (error {err:.3g} > {ROTATION_TOL:g})")
    return nearest_rigid(T)


# --------------------------------------------------------------------------------------------- writers


def _check_T(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (n, 4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError("poses contain non-finite values")
    return T


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def format_kitti_poses(T: np.ndarray) -> str:
    """KITTI pose file text of poses (n, 4, 4): 12 numbers a line, exact round trip."""
    T = _check_T(T)
    return "".join(_fmt(row) + "\n" for row in T[:, :3, :].reshape(-1, 12).tolist())


def format_tum_poses(stamps_s: np.ndarray, T: np.ndarray) -> str:
    """TUM trajectory text ``t tx ty tz qx qy qz qw`` of stamps (n,) and poses (n, 4, 4)."""
    from vo.geometry import quat_xyzw_from_R

    T = _check_T(T)
    stamps_s = np.asarray(stamps_s, dtype=float).reshape(-1)
    if stamps_s.shape[0] != T.shape[0]:
        raise ValueError(f"{stamps_s.shape[0]} stamps for {T.shape[0]} poses")
    out = []
    for t_s, T_i in zip(stamps_s.tolist(), T, strict=True):
        q = quat_xyzw_from_R(T_i[:3, :3])
        out.append(_fmt([t_s, *T_i[:3, 3], *q]) + "\n")
    return "".join(out)


def _create_temporary(path: Path) -> tuple[int, str]:
    """Create ``.NAME.XXXXXXXX.tmp`` next to ``path`` (exclusively) with mode 0666 less the umask,
    i.e. the mode a plain ``open(path, "w")`` gives (``tempfile.mkstemp`` would give 0600)."""
    for _ in range(100):
        tmp = str(path.parent / f".{path.name}.{os.urandom(6).hex()}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666), tmp
        except FileExistsError:  # pragma: no cover - 48 random bits
            continue
    raise FileExistsError(f"{path}: no free temporary name")  # pragma: no cover


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary ``.NAME.*.tmp`` file in the same folder and
    ``os.replace``: readers never see a partial file, and a failed write leaves none behind. The file
    ends with the permissions a plain write under the process's umask gives (0644 under umask 022);
    an existing file is replaced by a new one, so its own mode is not kept."""
    path = Path(path)
    fd, tmp = _create_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically (``write_bytes_atomic``)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_kitti_poses(path: str | os.PathLike, T_c0_ci: np.ndarray) -> None:
    """Write poses (n, 4, 4) as a KITTI pose file (atomically)."""
    write_text_atomic(path, format_kitti_poses(T_c0_ci))


def write_tum_poses(path: str | os.PathLike, stamps_s: np.ndarray, T: np.ndarray) -> None:
    """Write stamps (n,) and poses (n, 4, 4) as a TUM trajectory file (atomically)."""
    write_text_atomic(path, format_tum_poses(stamps_s, T))
