"""Scene description: the typed, validated form of a ``scenes/*.yaml`` file.

The dataclasses below are the interface between the scene loader (this module), the world and
trajectory builders (``synth.world``, ``synth.trajectory``) and the sensor side (``synth.rig``,
``synth.render``, ``synth.lidar``, ``synth.effects``, ``synth.writer``).

Frames: world z up; body (vehicle or hand-held device) x forward, y left, z up; camera OpenCV
(x right, y down, z forward); LIDAR KITTI Velodyne (x forward, y left, z up). ``T_body_cam0`` and
``T_body_lidar`` are the sensor mounts (``p_body = T_body_cam0 @ p_cam0``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CameraRig:
    """A rectified stereo pair: camera 1 sits ``baseline_m`` along camera 0's +x axis."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    T_body_cam0: np.ndarray
    znear_m: float = 0.1
    zfar_m: float = 250.0

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def T_cam0_cam1(self) -> np.ndarray:
        T = np.eye(4)
        T[0, 3] = self.baseline_m
        return T


@dataclass(frozen=True)
class LidarSpec:
    """A spinning multi-beam LIDAR (KITTI HDL-64E-like by default).

    Beams are spread evenly in elevation from ``elevation_max_deg`` down to ``elevation_min_deg``;
    each revolution samples ``azimuth_steps`` azimuths. Ranges outside [min_range_m, max_range_m] give
    no point. ``range_noise_std_m`` is seeded Gaussian noise along the ray. Reflectance comes from the
    world's per-face reflectance.
    """

    T_body_lidar: np.ndarray
    n_beams: int = 64
    elevation_max_deg: float = 2.0
    elevation_min_deg: float = -24.8
    azimuth_steps: int = 2000
    min_range_m: float = 0.9
    max_range_m: float = 120.0
    range_noise_std_m: float = 0.0


@dataclass(frozen=True)
class EffectsSpec:
    """Image effects, each off by default (zero) and seeded from the scene seed."""

    noise_std_dn: float = 0.0
    """Gaussian sensor noise, standard deviation in gray levels (0..255)."""
    exposure_change_start_s: float = 0.0
    exposure_change_duration_s: float = 0.0
    exposure_change_gain: float = 1.0
    """Brightness gain reached after the change (1 = no change); ramps linearly over the duration."""
    motion_blur_exposure_s: float = 0.0
    """Shutter time; > 0 renders ``motion_blur_subframes`` sub-frame poses over it and averages them."""
    motion_blur_subframes: int = 8
    vignetting_strength: float = 0.0
    """Relative darkening at the image corners (cos^4-like falloff scaled to this value)."""


@dataclass(frozen=True)
class Scene:
    """A fully resolved scene. ``resolved`` is the complete YAML document (defaults filled in,
    overrides applied), written to ``scene.yaml`` next to the rendered sequence."""

    source: str
    name: str
    seed: int
    frames: int
    rate_hz: float
    rig: CameraRig
    lidar: LidarSpec | None
    effects: EffectsSpec
    world: dict[str, Any] = field(default_factory=dict)
    trajectory: dict[str, Any] = field(default_factory=dict)
    resolved: dict[str, Any] = field(default_factory=dict)

    def frame_times_s(self, frames: int | None = None) -> np.ndarray:
        n = self.frames if frames is None else frames
        return np.arange(n, dtype=float) / float(self.rate_hz)
