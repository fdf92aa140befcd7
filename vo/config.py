"""The VO configuration: one typed, frozen, validated value per component.

Built from the defaults, then an optional YAML file (``--config FILE``), then ``--set`` dotted keys
(``--set frontend.grid_cell_px=40``). Unknown keys and ill-typed values are ``InputError`` (exit 2).
Every parameter and the reason for its default is documented in docs/vo_config.md.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vo.errors import InputError
from vo.overrides import apply_overrides

PNP_METHODS = ("p3p", "ap3p", "sqpnp", "epnp")
LOST_POSE_POLICIES = ("constant_velocity", "last")
LK_PHOTOMETRIC = ("none", "global", "gain", "affine")
LK_PHOTOMETRIC_STEREO = (*LK_PHOTOMETRIC, "rig")
DISPARITY_OFFSET_FUSION = ("average", "window")


@dataclass(frozen=True)
class FrontendConfig:
    """Corner selection and Lucas-Kanade tracking (``--mode stereo``)."""

    grid_cell_px: int | None = None  # None: auto (``vo.frontend.detect.grid_geometry``)
    grid_min_cells: int | None = None  # only with an auto grid_cell_px; None: 800
    corners_per_cell: int = 3
    fast_threshold: int = 20
    fast_min_threshold: int = 7
    weak_min_corners: int = 160
    weak_max_track_std_px: float = 0.2
    min_track_distance_px: float = 10.0
    border_px: int = 10
    pyramid_levels: int = 4
    stereo_guess_pyramid_levels: int = 2
    stereo_new_lk_max_iters: int = 10
    stereo_coarse_guess: bool = False
    lk_window_px: int = 11
    lk_coarse_window_px: int = 9
    lk_max_iters: int = 10
    lk_eps_px: float = 0.01
    fb_max_px: float = 0.2
    fb_weight_px: float = 0.035
    lk_warp_correction: bool = True
    lk_photometric: str = "global"
    lk_photometric_stereo: str = "rig"
    lk_min_eig_per_px: float = 1e-4
    lk_gain_deadband: float = 0.02
    lk_rig_gain_deadband: float = 0.01


@dataclass(frozen=True)
class StereoConfig:
    """Left -> right matching of a rectified pair and triangulation."""

    epipolar_max_dy_px: float = 1.0
    min_disparity_px: float = 1.0
    # None: auto, from the rig (vo.frontend.stereo: min_depth_for, max_depth_for, max_stereo_depth_for)
    min_depth_m: float | None = None  # auto: the baseline
    max_depth_m: float | None = 60.0  # auto: the depth at min_disparity_px
    max_stereo_depth_m: float | None = 60.0  # auto: as far as max_depth_m
    estimate_disparity_offset: bool = True
    disparity_offset_px: float = 0.0
    disparity_offset_sigma_px: float = 0.5
    disparity_offset_min_sigma_px: float = 0.02
    disparity_offset_min_depth_m: float = 0.0
    disparity_offset_min_keyframes: int = 2
    disparity_offset_gauge_keyframes: int = 1
    disparity_offset_fusion: str = "average"


@dataclass(frozen=True)
class DescriptorConfig:
    """ORB features matched by descriptor (``--mode descriptor``)."""

    orb_features: int = 1500
    orb_levels: int = 4
    orb_scale_factor: float = 1.2
    ratio: float = 0.8
    max_hamming: int = 64
    search_radius_px: float = 40.0
    stereo_sad_half_px: int = 5
    max_stereo_depth_m: float = 10.0
    weak_fast_threshold: int = 3


@dataclass(frozen=True)
class BackendConfig:
    """PnP, keyframes, sliding-window bundle adjustment and landmark culling."""

    pnp_method: str = "ap3p"
    pnp_ransac_reproj_px: float = 2.0
    pnp_ransac_iters: int = 100
    pnp_confidence: float = 0.999
    min_inliers: int = 12
    pnp_prior_group_fraction: float = 0.1
    track_retry_fraction: float = 0.35
    refine_huber_px: float = 1.0
    refine_max_iters: int = 10
    stereo_every_frame: bool | None = None  # None: auto (``stereo_every_frame_for``)
    keyframe_min_tracked_fraction: float = 0.5
    keyframe_min_tracks: int = 80
    keyframe_max_interval_frames: int = 5
    window_keyframes: int = 7
    window_fixed_keyframes: int = 2
    ba_enabled: bool = True
    ba_huber_px: float = 1.0
    ba_max_iters: int = 10
    cull_min_observations: int = 2
    lost_pose: str = "constant_velocity"


@dataclass(frozen=True)
class MonoLidarConfig:
    """One camera + LIDAR (``--mode mono_lidar``): the aged feature set, LIDAR depth, motion.

    Corner detection and LK use the ``frontend`` section; PnP, keyframe window and BA the ``backend``
    section (``min_inliers``, ``pnp_*``, ``refine_*``, ``window_*``, ``ba_*``, ``lost_pose``).
    Every mechanism has an ``*_enabled`` switch for ablation. docs/vo_config.md has the measurements.
    """

    aging_enabled: bool = True
    overlap_check_enabled: bool = True
    overlap_radius_px: float = 3.0
    overlap_age_bonus: float = 1.0
    reappearance_enabled: bool = True
    reappear_radius_px: float = 3.0
    reappear_max_frames: int = 5
    max_features: int = 2000
    aged_sample_fraction: float = 0.5
    flow_filter_enabled: bool = True
    flow_filter_k_std: float = 1.0
    stop_detection_enabled: bool = True
    stop_max_mean_flow_mrad: float = 0.25
    keyframe_min_flow_mrad: float = 40.0
    keyframe_max_interval_frames: int = 10
    keyframe_min_tracked_fraction: float = 0.6
    essential_ransac_px: float = 1.0
    essential_confidence: float = 0.999
    triangulate_enabled: bool = True
    triangulate_min_parallax_deg: float = 1.0
    lidar_depth_method: str = "plane"
    lidar_neighbours: int = 10
    lidar_min_neighbours: int = 5
    lidar_max_neighbour_mrad: float = 30.0
    lidar_plane_max_rms_m: float = 0.05
    lidar_plane_max_rms_rel: float = 0.005
    lidar_min_depth_m: float = 0.5
    lidar_max_depth_m: float = 80.0
    lidar_every_frame: bool = True
    lidar_virtual_baseline_m: float = 0.5


@dataclass(frozen=True)
class VOConfig:
    """The whole estimator's configuration."""

    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    descriptor: DescriptorConfig = field(default_factory=DescriptorConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    mono_lidar: MonoLidarConfig = field(default_factory=MonoLidarConfig)
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (YAML/JSON serialisable) of every resolved value."""
        return dataclasses.asdict(self)

    def __post_init__(self) -> None:
        _validate(self)


SECTIONS = {
    "frontend": FrontendConfig,
    "stereo": StereoConfig,
    "descriptor": DescriptorConfig,
    "backend": BackendConfig,
    "mono_lidar": MonoLidarConfig,
}


OPTIONAL_KEYS: dict[str, Any] = {
    "frontend.grid_cell_px": 0,
    "frontend.grid_min_cells": 0,
    "backend.stereo_every_frame": False,
    "stereo.min_depth_m": 0.0,
    "stereo.max_depth_m": 0.0,
    "stereo.max_stereo_depth_m": 0.0,
}
"""Keys that may be None ("auto"), with a value of their type: they accept what that type accepts,
null or the word auto."""


def stereo_every_frame_for(mode: str, cfg: BackendConfig) -> bool:
    """Whether the tracked points are matched in the right image at every frame in ``mode``:
    ``backend.stereo_every_frame`` when set, else (auto) on for ``descriptor``, off for ``stereo``
    (docs/vo_config.md, the key's row: what each mode gains and costs)."""
    if cfg.stereo_every_frame is not None:
        return bool(cfg.stereo_every_frame)
    return mode == "descriptor"


def _coerce(source: str, key: str, value: Any, default: Any) -> Any:
    """Check ``value`` against the type of the default (of ``OPTIONAL_KEYS``' value for keys that may
    be auto); ints are accepted for floats."""
    optional = key in OPTIONAL_KEYS
    if optional:
        if value is None or value == "auto":
            return None
        default = OPTIONAL_KEYS[key]
    auto = " or auto" if optional else ""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            words = "true, false or auto" if optional else "true or false"
            raise InputError(f"{source}: key {key}: expected {words}, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{source}: key {key}: expected an integer{auto}, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{source}: key {key}: expected a number{auto}, got {value!r}")
        if not math.isfinite(value):  # YAML's .nan / .inf: no key of the configuration means them
            raise InputError(f"{source}: key {key}: expected a finite number{auto}, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{source}: key {key}: expected a string, got {value!r}")
        return value
    raise AssertionError(f"unsupported config type for {key}")  # pragma: no cover


def _merge(source: str, base: dict[str, Any], update: Mapping[str, Any], prefix: str = "") -> None:
    for key, value in update.items():
        dotted = f"{prefix}{key}"
        if key not in base:
            raise InputError(f"{source}: unknown key {dotted!r}")
        if isinstance(base[key], dict):
            if not isinstance(value, Mapping):
                raise InputError(f"{source}: key {dotted}: expected a mapping")
            _merge(source, base[key], value, prefix=f"{dotted}.")
        else:
            base[key] = value


def config_from_dict(data: Mapping[str, Any], *, source: str = "config") -> VOConfig:
    """Build and validate a ``VOConfig`` from a (partial) nested dict; unknown keys are errors."""
    defaults = VOConfig().to_dict()
    merged = VOConfig().to_dict()
    _merge(source, merged, data)
    kwargs: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        section = {
            k: _coerce(source, f"{name}.{k}", v, defaults[name][k]) for k, v in merged[name].items()
        }
        kwargs[name] = cls(**section)
    kwargs["seed"] = _coerce(source, "seed", merged["seed"], defaults["seed"])
    try:
        return VOConfig(**kwargs)
    except InputError as e:
        raise InputError(f"{source}: {e}") from None


def load_config(path: str | os.PathLike | None = None, assignments: Sequence[str] = ()) -> VOConfig:
    """Defaults, then the YAML file at ``path`` (if any), then ``--set`` assignments."""
    import yaml

    data: dict[str, Any] = {}
    source = "VO configuration"
    if path is not None:
        p = Path(path)
        source = str(p)
        try:
            loaded = yaml.safe_load(p.read_text())
        except OSError as e:
            raise InputError(f"{p}: cannot read configuration: {e.strerror}") from None
        except UnicodeDecodeError:
            raise InputError(f"{p}: not a text file (a configuration is UTF-8 YAML)") from None
        except yaml.YAMLError as e:
            raise InputError(f"{p}: not valid YAML: {str(e).splitlines()[0]}") from None
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, Mapping):
            raise InputError(f"{p}: expected a mapping at the top level")
        data = dict(loaded)
    base = VOConfig().to_dict()
    _merge(source, base, data)
    resolved = apply_overrides(base, list(assignments), source="VO configuration")
    return config_from_dict(resolved, source=source if not assignments else "VO configuration")


def _validate(cfg: VOConfig) -> None:
    f, s, d, b = cfg.frontend, cfg.stereo, cfg.descriptor, cfg.backend

    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise InputError(f"key {key}: {what}")

    need(f.grid_cell_px is None or f.grid_cell_px >= 4, "frontend.grid_cell_px", "must be >= 4 or auto")
    need(f.grid_min_cells is None or f.grid_min_cells >= 1, "frontend.grid_min_cells", "must be >= 1 or auto")
    need(f.grid_cell_px is None or f.grid_min_cells is None, "frontend.grid_min_cells",
         "applies only to an automatic frontend.grid_cell_px; set one of the two, not both")
    need(f.corners_per_cell >= 1, "frontend.corners_per_cell", "must be >= 1")
    need(1 <= f.fast_min_threshold <= f.fast_threshold <= 255, "frontend.fast_min_threshold",
         "need 1 <= fast_min_threshold <= fast_threshold <= 255")
    need(f.weak_min_corners >= 0, "frontend.weak_min_corners", "must be >= 0 (0: no weak corners)")
    need(f.weak_max_track_std_px > 0, "frontend.weak_max_track_std_px", "must be > 0")
    need(f.min_track_distance_px >= 0, "frontend.min_track_distance_px", "must be >= 0")
    need(f.border_px >= 0, "frontend.border_px", "must be >= 0")
    need(1 <= f.pyramid_levels <= 8, "frontend.pyramid_levels", "must be in 1..8")
    need(1 <= f.stereo_guess_pyramid_levels <= 8, "frontend.stereo_guess_pyramid_levels", "must be in 1..8")
    need(f.stereo_new_lk_max_iters >= 1, "frontend.stereo_new_lk_max_iters", "must be >= 1")
    need(f.lk_window_px >= 5 and f.lk_window_px % 2 == 1, "frontend.lk_window_px", "must be odd and >= 5")
    need(f.lk_coarse_window_px >= 5 and f.lk_coarse_window_px % 2 == 1, "frontend.lk_coarse_window_px",
         "must be odd and >= 5")
    need(f.lk_max_iters >= 1, "frontend.lk_max_iters", "must be >= 1")
    need(f.lk_eps_px > 0, "frontend.lk_eps_px", "must be > 0")
    need(f.fb_max_px > 0, "frontend.fb_max_px", "must be > 0")
    need(f.fb_weight_px >= 0, "frontend.fb_weight_px", "must be >= 0 (0: every track weighs 1)")
    for key, models in (("lk_photometric", LK_PHOTOMETRIC), ("lk_photometric_stereo", LK_PHOTOMETRIC_STEREO)):
        need(getattr(f, key) in models, f"frontend.{key}", f"must be one of {', '.join(models)}")
    need(f.lk_min_eig_per_px >= 0, "frontend.lk_min_eig_per_px", "must be >= 0")
    need(0 <= f.lk_gain_deadband < 1, "frontend.lk_gain_deadband", "must be in [0, 1)")
    need(0 <= f.lk_rig_gain_deadband < 1, "frontend.lk_rig_gain_deadband", "must be in [0, 1)")
    need(s.epipolar_max_dy_px > 0, "stereo.epipolar_max_dy_px", "must be > 0")
    need(s.min_disparity_px > 0, "stereo.min_disparity_px", "must be > 0")
    for key in ("min_depth_m", "max_depth_m", "max_stereo_depth_m"):
        v = getattr(s, key)
        need(v is None or (math.isfinite(v) and v > 0), f"stereo.{key}", "must be > 0 or auto")
    need(s.min_depth_m is None or s.max_depth_m is None or s.min_depth_m < s.max_depth_m,
         "stereo.max_depth_m", "need min_depth_m < max_depth_m")
    need(s.min_depth_m is None or s.max_stereo_depth_m is None or s.min_depth_m < s.max_stereo_depth_m,
         "stereo.max_stereo_depth_m", "must be > min_depth_m")
    need(math.isfinite(s.disparity_offset_px) and abs(s.disparity_offset_px) < 10.0,
         "stereo.disparity_offset_px", "must be finite, |offset| < 10 px")
    need(s.disparity_offset_sigma_px > 0, "stereo.disparity_offset_sigma_px", "must be > 0")
    need(0 < s.disparity_offset_min_sigma_px <= s.disparity_offset_sigma_px,
         "stereo.disparity_offset_min_sigma_px",
         "need 0 < disparity_offset_min_sigma_px <= disparity_offset_sigma_px")
    need(0 <= s.disparity_offset_min_depth_m and (s.max_depth_m is None or s.disparity_offset_min_depth_m
                                                  < s.max_depth_m), "stereo.disparity_offset_min_depth_m",
         "need 0 <= disparity_offset_min_depth_m < max_depth_m")
    need(s.disparity_offset_min_keyframes >= 2, "stereo.disparity_offset_min_keyframes", "must be >= 2")
    need(s.disparity_offset_gauge_keyframes >= 0, "stereo.disparity_offset_gauge_keyframes",
         "must be >= 0 (0: the window's fixed keyframes, the solution's own estimate)")
    need(s.disparity_offset_fusion in DISPARITY_OFFSET_FUSION, "stereo.disparity_offset_fusion",
         f"must be one of {', '.join(DISPARITY_OFFSET_FUSION)}")
    need(0 <= d.stereo_sad_half_px <= 15, "descriptor.stereo_sad_half_px", "must be in 0..15 (0: off)")
    need(s.min_depth_m is None or d.max_stereo_depth_m > s.min_depth_m, "descriptor.max_stereo_depth_m",
         "must be > stereo.min_depth_m")
    need(1 <= d.weak_fast_threshold <= 255, "descriptor.weak_fast_threshold", "must be in 1..255")
    need(d.orb_features >= 10, "descriptor.orb_features", "must be >= 10")
    need(d.orb_levels >= 1, "descriptor.orb_levels", "must be >= 1")
    need(d.orb_scale_factor > 1.0, "descriptor.orb_scale_factor", "must be > 1")
    need(0 < d.ratio <= 1.0, "descriptor.ratio", "must be in (0, 1]")
    need(0 < d.max_hamming <= 256, "descriptor.max_hamming", "must be in 1..256")
    need(d.search_radius_px > 0, "descriptor.search_radius_px", "must be > 0")
    need(b.pnp_method in PNP_METHODS, "backend.pnp_method", f"must be one of {', '.join(PNP_METHODS)}")
    need(b.pnp_ransac_reproj_px > 0, "backend.pnp_ransac_reproj_px", "must be > 0")
    need(b.pnp_ransac_iters >= 1, "backend.pnp_ransac_iters", "must be >= 1")
    need(0 < b.pnp_confidence < 1, "backend.pnp_confidence", "must be in (0, 1)")
    need(b.min_inliers >= 6, "backend.min_inliers", "must be >= 6")
    need(0 <= b.track_retry_fraction <= 1, "backend.track_retry_fraction", "must be in [0, 1] (0: off)")
    need(b.refine_huber_px > 0, "backend.refine_huber_px", "must be > 0")
    need(b.refine_max_iters >= 0, "backend.refine_max_iters", "must be >= 0")
    need(0 < b.keyframe_min_tracked_fraction <= 1, "backend.keyframe_min_tracked_fraction",
         "must be in (0, 1]")
    need(b.keyframe_min_tracks >= b.min_inliers, "backend.keyframe_min_tracks", "must be >= min_inliers")
    need(b.keyframe_max_interval_frames >= 1, "backend.keyframe_max_interval_frames", "must be >= 1")
    need(b.window_keyframes >= 2, "backend.window_keyframes", "must be >= 2")
    need(1 <= b.window_fixed_keyframes < b.window_keyframes, "backend.window_fixed_keyframes",
         "must be >= 1 and < window_keyframes")
    need(b.ba_huber_px > 0, "backend.ba_huber_px", "must be > 0")
    need(b.ba_max_iters >= 1, "backend.ba_max_iters", "must be >= 1")
    need(b.cull_min_observations >= 1, "backend.cull_min_observations", "must be >= 1")
    need(b.lost_pose in LOST_POSE_POLICIES, "backend.lost_pose",
         f"must be one of {', '.join(LOST_POSE_POLICIES)}")
    need(cfg.seed >= 0, "seed", "must be >= 0")
    _validate_mono_lidar(cfg.mono_lidar)


LIDAR_DEPTH_METHODS = ("plane", "nearest")


def _validate_mono_lidar(m: MonoLidarConfig) -> None:
    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise InputError(f"key mono_lidar.{key}: {what}")

    for key in ("overlap_radius_px", "reappear_radius_px", "stop_max_mean_flow_mrad",
                "keyframe_min_flow_mrad", "essential_ransac_px", "lidar_max_neighbour_mrad",
                "lidar_min_depth_m", "lidar_virtual_baseline_m"):
        need(getattr(m, key) > 0, key, "must be > 0")
    need(m.overlap_age_bonus >= 0, "overlap_age_bonus", "must be >= 0")
    need(m.reappear_max_frames >= 1, "reappear_max_frames", "must be >= 1")
    need(m.max_features >= 10, "max_features", "must be >= 10")
    need(0 < m.aged_sample_fraction <= 1, "aged_sample_fraction", "must be in (0, 1]")
    need(m.flow_filter_k_std > 0, "flow_filter_k_std", "must be > 0")
    need(m.keyframe_max_interval_frames >= 1, "keyframe_max_interval_frames", "must be >= 1")
    need(0 < m.keyframe_min_tracked_fraction <= 1, "keyframe_min_tracked_fraction", "must be in (0, 1]")
    need(0 < m.essential_confidence < 1, "essential_confidence", "must be in (0, 1)")
    need(m.triangulate_min_parallax_deg >= 0, "triangulate_min_parallax_deg", "must be >= 0")
    need(m.lidar_depth_method in LIDAR_DEPTH_METHODS, "lidar_depth_method",
         f"must be one of {', '.join(LIDAR_DEPTH_METHODS)}")
    need(m.lidar_neighbours >= 1, "lidar_neighbours", "must be >= 1")
    need(3 <= m.lidar_min_neighbours <= m.lidar_neighbours, "lidar_min_neighbours",
         "must be >= 3 and <= lidar_neighbours")
    need(m.lidar_plane_max_rms_m >= 0 and m.lidar_plane_max_rms_rel >= 0, "lidar_plane_max_rms_m",
         "tolerances must be >= 0")
    need(m.lidar_max_depth_m > m.lidar_min_depth_m, "lidar_max_depth_m", "must be > lidar_min_depth_m")
