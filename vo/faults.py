"""Known faults and seeded input perturbations, injected into what the estimator sees.

``PerturbedSequence(dataset, faults)`` wraps a sequence (``vo.dataset.StereoSequence`` or anything
with the same interface) and changes only what the estimator reads from it: the calibration, the
images, the LIDAR scans. The estimator's code is never touched, so a validation that passes on the
good build and fails on each of these shows that the validation can see that kind of breakage.
Faults that live in the configuration (the forward-backward check switched off) are ``--set``
assignments carried by the same ``Faults`` value (``config_assignments``).

``FAULTS`` names the faults of issue 9; ``vo validate --inject NAME`` applies one of them:

- ``baseline_5pct``: the stereo baseline in the calibration the VO reads is 5 % too long
  (P1[0, 3] scaled by 1.05), so every stereo depth is 5 % too large;
- ``right_late_1_frame``: the right image of frame i is that of frame i - 1 (frame 0 keeps its own),
  a stereo pair out of sync by one frame;
- ``no_fb_check``: the forward-backward check of the LK tracker switched off
  (``frontend.fb_max_px`` beyond any image);
- ``tr_rotated_1deg``: ``Tr`` (LIDAR -> camera 0) rotated by 1 degree about camera 0's x axis (a
  pitch error of the LIDAR mount): every LIDAR point lands about 1 degree off vertically, where the
  depth of a street scene changes fastest (the road);
- ``tr_yawed_1deg``: the same about camera 0's y axis (yaw): the points land 1 degree off
  horizontally, along facades whose depth changes slowly, so the error it causes is small;
- ``lidar_ranges_2pct``: every LIDAR range 2 % too long (points scaled about the LIDAR origin).

``Faults.right_gain`` and ``Faults.right_row_shift_px`` are not faults either but imperfections of
real rigs that the stereo VO measures and corrects (``vo.frontend.flow.FlowFrontend.stereo``), for
``benchmarks/bench_rig_faults.py``: the right image times a gain (a camera with another gain or
exposure), the right image moved down by whole rows (a pair rectified that far off; the rows
that come in repeat the edge row), and ``Faults.right_col_shift_px``: the right image moved left by
a number of pixels, whole or not (a Fourier shift, ``shift_cols``), so that every disparity is that much
larger than the calibration says: a disparity offset such as KITTI's +0.2 px, which the window BA
estimates (``stereo.estimate_disparity_offset``).

``Faults.input_noise_dn`` (with ``noise_seed``) is not a fault but the seeded perturbation that
makes the repeats of ``vo ablate`` differ, the one of the stability benchmark (issue 7): integer
noise uniform on -a..a gray levels added to every pixel of every image the estimator reads, drawn
from ``default_rng([noise_seed, frame, camera])`` so that a frame's noise does not depend on the
order frames are read in.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from vo.dataset import replace_frame
from vo.errors import InputError

FB_CHECK_OFF_PX = 1.0e6
"""``frontend.fb_max_px`` that lets every forward-backward residual through (larger than any image)."""


@dataclass(frozen=True)
class Faults:
    """What to change in the estimator's view of a sequence. The defaults change nothing."""

    baseline_scale: float = 1.0
    right_delay_frames: int = 0
    right_gain: float = 1.0
    right_row_shift_px: int = 0
    right_col_shift_px: float = 0.0
    tr_rotation_deg: float = 0.0
    tr_rotation_axis_c0: tuple[float, float, float] = (1.0, 0.0, 0.0)
    lidar_range_scale: float = 1.0
    input_noise_dn: int = 0
    noise_seed: int = 0
    config_assignments: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (self.baseline_scale > 0 and self.lidar_range_scale > 0):
            raise InputError("faults: baseline_scale and lidar_range_scale must be > 0")
        if self.right_delay_frames < 0:
            raise InputError("faults: right_delay_frames must be >= 0")
        if not (np.isfinite(self.right_gain) and 0.1 <= self.right_gain <= 10.0):
            raise InputError(f"faults: right_gain: expected a number in 0.1..10, got {self.right_gain!r}")
        if not (isinstance(self.right_row_shift_px, int) and abs(self.right_row_shift_px) <= 64):
            got = self.right_row_shift_px
            raise InputError(f"faults: right_row_shift_px: expected an integer in -64..64, got {got!r}")
        if not (np.isfinite(self.right_col_shift_px) and abs(self.right_col_shift_px) <= 8.0):
            got = self.right_col_shift_px
            raise InputError(f"faults: right_col_shift_px: expected a number in -8..8, got {got!r}")
        if not (isinstance(self.input_noise_dn, int) and 0 <= self.input_noise_dn <= 64):
            got = self.input_noise_dn
            raise InputError(f"faults: input_noise_dn: expected an integer in 0..64, got {got!r}")
        if self.noise_seed < 0:
            raise InputError("faults: noise_seed must be >= 0")
        if not np.linalg.norm(self.tr_rotation_axis_c0) > 0:
            raise InputError("faults: tr_rotation_axis_c0 must not be zero")

    @property
    def touches_data(self) -> bool:
        """True when the dataset has to be wrapped (anything beyond configuration assignments)."""
        return any(
            getattr(self, f.name) != f.default
            for f in dataclasses.fields(self)
            if f.name not in ("config_assignments", "noise_seed", "tr_rotation_axis_c0")
        )

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["tr_rotation_axis_c0"] = list(self.tr_rotation_axis_c0)
        d["config_assignments"] = list(self.config_assignments)
        return d


FAULTS: dict[str, Faults] = {
    "baseline_5pct": Faults(baseline_scale=1.05),
    "right_late_1_frame": Faults(right_delay_frames=1),
    "no_fb_check": Faults(config_assignments=(f"frontend.fb_max_px={FB_CHECK_OFF_PX!r}",)),
    "tr_rotated_1deg": Faults(tr_rotation_deg=1.0),
    "tr_yawed_1deg": Faults(tr_rotation_deg=1.0, tr_rotation_axis_c0=(0.0, 1.0, 0.0)),
    "lidar_ranges_2pct": Faults(lidar_range_scale=1.02),
}


def fault(name: str) -> Faults:
    """The named fault of ``FAULTS``; ``InputError`` naming the known ones otherwise."""
    try:
        return FAULTS[name]
    except KeyError:
        raise InputError(f"--inject {name!r}: unknown fault (known: {', '.join(FAULTS)})") from None


def rotation_about(axis: tuple[float, float, float], angle_rad: float) -> np.ndarray:
    """3x3 rotation by ``angle_rad`` about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def faulty_calib(calib, faults: Faults):
    """``calib`` (``vo.kitti_format.Calib``) as the faults present it: baseline scaled, Tr rotated."""
    P1 = None
    if calib.P1 is not None:  # a single camera (mono_lidar) has no baseline to scale
        P1 = np.array(calib.P1, dtype=float, copy=True)
        P1[0, 3] = calib.P0[0, 3] + (calib.P1[0, 3] - calib.P0[0, 3]) * faults.baseline_scale
    T = calib.T_c0_lidar
    if T is not None and faults.tr_rotation_deg != 0.0:
        R = np.eye(4)
        R[:3, :3] = rotation_about(faults.tr_rotation_axis_c0, np.deg2rad(faults.tr_rotation_deg))
        T = R @ T
    return dataclasses.replace(calib, P1=P1, T_c0_lidar=T)


def scale_ranges(points: np.ndarray, scale: float) -> np.ndarray:
    """A scan (n, 3) or (n, 4) (x, y, z[, reflectance]) with every range scaled about the LIDAR origin."""
    out = np.array(points, copy=True)
    out[:, :3] *= out.dtype.type(scale)
    return out


def scale_gray(image: np.ndarray, gain: float) -> np.ndarray:
    """``image`` (8-bit) times ``gain``, rounded to the nearest gray level and clipped to 0..255."""
    return np.clip(np.rint(image.astype(np.float64) * gain), 0, 255).astype(np.uint8)


def shift_rows(image: np.ndarray, rows: int) -> np.ndarray:
    """``image`` moved down by ``rows`` (up when negative); the rows that come in repeat the edge row."""
    if rows == 0:
        return image
    h = image.shape[0]
    src = np.clip(np.arange(h) - rows, 0, h - 1)
    return image[src]


def shift_cols(image: np.ndarray, px: float) -> np.ndarray:
    """``image`` moved left by ``px`` pixels (right when negative), whole or not: each row is
    resampled at ``u + px`` by a Fourier shift of its mirror extension (exact for band-limited
    content: 0.003 gray levels rms on a sum of sinusoids, where OpenCV's bicubic is off by 1.3),
    rounded to 8 bits; the columns that come in are the mirror image of the edge. As the right image
    of a rig: every disparity ``px`` larger."""
    if px == 0.0:
        return image
    a = np.asarray(image, np.float64)
    w = a.shape[1]
    even = np.concatenate([a, a[:, ::-1]], axis=1)  # no jump at either end: no ringing
    phase = np.exp(2j * np.pi * np.fft.rfftfreq(2 * w) * float(px))
    out = np.fft.irfft(np.fft.rfft(even, axis=1) * phase, n=2 * w, axis=1)[:, :w]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def add_noise(image: np.ndarray, amplitude_dn: int, rng: np.random.Generator) -> np.ndarray:
    """``image`` (8-bit) plus integer noise uniform on -amplitude_dn..amplitude_dn, clipped to 0..255."""
    noise = rng.integers(-amplitude_dn, amplitude_dn + 1, size=image.shape, dtype=np.int16)
    return np.clip(image.astype(np.int16) + noise, 0, 255).astype(np.uint8)


class PerturbedSequence:
    """A sequence as the faults present it to the estimator; everything else is the wrapped one's.

    Works for the stereo reader (frames with ``left``/``right``) and the mono + LIDAR reader (frames
    with ``image`` and ``scan_xyz``; ``P0`` and ``T_c0_lidar`` read from the calibration). Overrides
    ``calib``, ``camera``, ``P0``, ``T_c0_lidar`` and ``load``; every other attribute is read through.
    """

    IMAGE_FIELDS = {"left": 0, "right": 1, "image": 0}  # frame field -> camera index (noise stream)

    def __init__(self, base, faults: Faults):
        self.base = base
        self.faults = faults
        self.calib = faulty_calib(base.calib, faults)

    def __getattr__(self, name: str):
        if name == "base":  # not set yet (unpickling): never recurse
            raise AttributeError(name)
        return getattr(self.base, name)

    def __len__(self) -> int:
        return len(self.base)

    @property
    def camera(self):
        """The rectified stereo camera of the (faulty) calibration."""
        from vo.backend.camera import rig_camera

        return rig_camera(self.calib)

    @property
    def P0(self) -> np.ndarray:
        return self.calib.P0

    @property
    def T_c0_lidar(self) -> np.ndarray | None:
        return self.calib.T_c0_lidar

    def load(self, index: int):
        f = self.faults
        frame = self.base.load(index)
        changes: dict[str, Any] = {}
        if f.right_delay_frames and hasattr(frame, "right"):
            late = max(0, index - f.right_delay_frames)
            if late != index:
                changes["right"] = self.base.load(late).right
        if (f.right_gain != 1.0 or f.right_row_shift_px or f.right_col_shift_px) and hasattr(frame, "right"):
            right = changes.get("right", frame.right)
            if f.right_gain != 1.0:
                right = scale_gray(right, f.right_gain)
            changes["right"] = shift_cols(shift_rows(right, f.right_row_shift_px), f.right_col_shift_px)
        if f.input_noise_dn > 0:
            for name, cam in self.IMAGE_FIELDS.items():
                def noisy(img, cam=cam):
                    return add_noise(img, f.input_noise_dn, np.random.default_rng([f.noise_seed, index, cam]))

                if name == "right" and name not in changes and not getattr(frame, "right_decoded", True):
                    changes["decode_right"] = lambda noisy=noisy: noisy(frame.right)  # left undecoded
                elif getattr(frame, name, None) is not None:
                    changes[name] = noisy(changes.get(name, getattr(frame, name)))
        if f.lidar_range_scale != 1.0 and getattr(frame, "scan_xyz", None) is not None:
            changes["scan_xyz"] = scale_ranges(frame.scan_xyz, f.lidar_range_scale)
        return replace_frame(frame, **changes) if changes else frame


def apply_faults(dataset, faults: Faults | None):
    """``dataset`` wrapped by ``PerturbedSequence`` when ``faults`` change the data, else itself."""
    if faults is None or not faults.touches_data:
        return dataset
    return PerturbedSequence(dataset, faults)
