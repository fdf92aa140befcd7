"""Scene description: the typed, validated form of a ``scenes/*.yaml`` file.

The dataclasses below are the interface between the scene loader (this module), the world and
trajectory builders (``synth.world``, ``synth.trajectory``) and the sensor side (``synth.rig``,
``synth.render``, ``synth.lidar``, ``synth.effects``, ``synth.writer``).

Frames: world z up; body (vehicle or hand-held device) x forward, y left, z up; camera OpenCV
(x right, y down, z forward); LIDAR KITTI Velodyne (x forward, y left, z up); IMU as mounted
(the body's axes at zero angles). ``T_body_cam0``, ``T_body_lidar`` and ``T_body_imu`` are the
sensor mounts (``p_body = T_body_cam0 @ p_cam0``).

``load_scene`` reads a YAML file, merges it onto the defaults below (``base: other.yaml`` first
merges the file onto another scene), applies ``--set`` overrides, validates every key and returns
a frozen ``Scene``. Every problem is an ``InputError`` "FILE: key.path: what is wrong". The format
is documented key by key in ``scenes/README.md``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vo.errors import InputError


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
    supersample: int = 1
    """Samples per pixel along each axis (odd): each pixel is the mean of ``supersample``^2 samples
    spread evenly over its area, as a camera's pixel integrates the light on it (edges antialiased);
    1: one sample at the pixel's centre. Depth stays the centre sample's."""


@dataclass(frozen=True)
class ImuSpec:
    """The inertial sensor: its mount in the body frame, its rate, and its noise in Kalibr's units
    (every noise term off by default). ``synth.imu`` turns the trajectory into its readings."""

    T_body_imu: np.ndarray = field(default_factory=lambda: np.eye(4))
    rate_hz: float = 200.0
    gravity_mps2: float = 9.81
    """Magnitude of gravity; the world is z up, gravity points along world -z."""
    gyroscope_noise_density: float = 0.0
    """White noise of the gyroscope, rad/s/sqrt(Hz) (continuous time, as Kalibr's imu.yaml)."""
    gyroscope_random_walk: float = 0.0
    """Gyroscope bias random walk, rad/s^2/sqrt(Hz)."""
    accelerometer_noise_density: float = 0.0
    """White noise of the accelerometer, m/s^2/sqrt(Hz)."""
    accelerometer_random_walk: float = 0.0
    """Accelerometer bias random walk, m/s^3/sqrt(Hz)."""
    gyroscope_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Gyroscope bias at the first sample (the random walk starts from it)."""
    accelerometer_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Accelerometer bias at the first sample."""

    @property
    def noisy(self) -> bool:
        return any(
            v != 0.0
            for v in (self.gyroscope_noise_density, self.gyroscope_random_walk,
                      self.accelerometer_noise_density, self.accelerometer_random_walk,
                      *self.gyroscope_bias_rad_s, *self.accelerometer_bias_mps2)
        )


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
    imu: ImuSpec = field(default_factory=ImuSpec)

    def frame_times_s(self, frames: int | None = None) -> np.ndarray:
        n = self.frames if frames is None else frames
        return np.arange(n, dtype=float) / float(self.rate_hz)


# --------------------------------------------------------------------------------------------------
# Defaults. Every key a scene may hold appears here (the trajectory and world sections depend on
# their ``type``); a key that is not here is an error.

_MOUNT = {"xyz_m": [0.0, 0.0, 0.0], "rpy_deg": [0.0, 0.0, 0.0]}

DEFAULTS: dict[str, Any] = {
    "name": "scene",
    "seed": 0,
    "frames": "auto",
    "rate_hz": 10.0,
    "rig": {
        "resolution_px": [1241, 376],
        "fx_px": 718.856,
        "fy_px": 718.856,
        "cx_px": 607.19,
        "cy_px": 185.22,
        "baseline_m": 0.54,
        "cam0_mount": {"xyz_m": [0.27, 0.0, 1.65], "rpy_deg": [0.0, 0.0, 0.0]},
        "znear_m": 0.1,
        "zfar_m": 250.0,
    },
    "lidar": {
        "enabled": True,
        "mount": {"xyz_m": [0.0, 0.0, 1.73], "rpy_deg": [0.0, 0.0, 0.0]},
        "n_beams": 64,
        "elevation_max_deg": 2.0,
        "elevation_min_deg": -24.8,
        "azimuth_steps": 2000,
        "min_range_m": 0.9,
        "max_range_m": 120.0,
        "range_noise_std_m": 0.0,
    },
    "imu": {
        "rate_hz": 200.0,
        "mount": {"xyz_m": [0.0, 0.0, 0.0], "rpy_deg": [0.0, 0.0, 0.0]},
        "gravity_mps2": 9.81,
        "gyroscope_noise_density": 0.0,
        "gyroscope_random_walk": 0.0,
        "accelerometer_noise_density": 0.0,
        "accelerometer_random_walk": 0.0,
        "gyroscope_bias_rad_s": [0.0, 0.0, 0.0],
        "accelerometer_bias_mps2": [0.0, 0.0, 0.0],
    },
    "effects": {
        "noise_std_dn": 0.0,
        "exposure_change_start_s": 0.0,
        "exposure_change_duration_s": 0.0,
        "exposure_change_gain": 1.0,
        "motion_blur_exposure_s": 0.0,
        "motion_blur_subframes": 8,
        "vignetting_strength": 0.0,
        "supersample": 1,
    },
    # What `vo validate` runs on this scene and the thresholds it must pass (null: no threshold).
    # Not used by the renderer; `per_mode` maps a mode to thresholds replacing these for that mode.
    "validate": {
        "modes": ["stereo"],
        "align": "se3",
        "max_ate_m": None,
        "max_drift_pct": None,
        "max_scale_err_pct": None,
        "max_lost": None,
        "min_inlier_pct": None,
        "per_mode": {},
    },
}

VALIDATE_MODES = ("stereo", "descriptor", "mono_lidar")
"""The modes `vo run` knows (``vo.pipeline.MODES``; tests/test_validate.py checks that they agree)."""
VALIDATE_ALIGN = ("se3", "sim3", "none")
VALIDATE_THRESHOLDS = ("max_ate_m", "max_drift_pct", "max_scale_err_pct", "max_lost", "min_inlier_pct")

REFLECTANCE: dict[str, float] = {
    "road": 0.15,
    "sidewalk": 0.35,
    "ground": 0.25,
    "facade_brick": 0.45,
    "facade_panel": 0.55,
    "facade_stucco": 0.5,
    "cars": 0.7,
    "props": 0.6,
    "walls": 0.6,
    "floor": 0.35,
    "ceiling": 0.7,
    "furniture": 0.45,
    "boxes": 0.5,
}
"""Default LIDAR reflectance of each material (``world.reflectance`` overrides them)."""

_URBAN_MATERIALS = (
    "road",
    "sidewalk",
    "ground",
    "facade_brick",
    "facade_panel",
    "facade_stucco",
    "cars",
    "props",
)
_INDOOR_MATERIALS = ("walls", "floor", "ceiling", "furniture", "boxes")

WORLD_DEFAULTS: dict[str, dict[str, Any]] = {
    "urban": {
        "type": "urban",
        "road_width_m": 10.0,
        "sidewalk_width_m": 3.0,
        "curb_height_m": 0.12,
        "building_setback_m": [0.5, 3.0],
        "building_width_m": [8.0, 28.0],
        "building_depth_m": [8.0, 16.0],
        "building_height_m": [7.0, 24.0],
        "building_gap_m": [0.0, 8.0],
        "car_probability": 0.6,
        "car_gap_m": [1.5, 12.0],
        "pole_spacing_m": 30.0,
        "tree_spacing_m": 20.0,
        "ground_margin_m": 80.0,
        "facade_styles": ["brick", "panel", "stucco"],
        "texture_contrast": 1.0,
        "texture_files": {},
        "reflectance": {m: REFLECTANCE[m] for m in _URBAN_MATERIALS},
    },
    "indoor": {
        "type": "indoor",
        "room_size_m": [9.0, 7.0, 3.0],
        "n_tables": 2,
        "n_shelves": 3,
        "n_boxes": 10,
        "n_posters": 12,
        "furniture_clearance_m": 0.6,
        "texture_contrast": 1.0,
        "texture_files": {},
        "reflectance": {m: REFLECTANCE[m] for m in _INDOOR_MATERIALS},
    },
}

TRAJECTORY_DEFAULTS: dict[str, dict[str, Any]] = {
    "vehicle": {
        "type": "vehicle",
        "waypoints_m": [[0.0, 0.0], [100.0, 0.0]],
        "corner_radius_m": 15.0,
        "speed_profile": [{"from_m": 0.0, "speed_mps": 8.0}],
        "stops": [],
        "accel_mps2": 1.5,
        "pitch_per_accel_deg": 0.0,
        "start_standing_s": 0.0,
    },
    "handheld": {
        "type": "handheld",
        "duration_s": 30.0,
        "center_m": [0.0, 0.0, 1.5],
        "position_amplitude_m": [1.0, 1.0, 0.25],
        "position_period_s": [14.0, 10.0, 7.0],
        "rotation_amplitude_deg": [6.0, 10.0, 45.0],
        "rotation_period_s": [7.0, 9.0, 16.0],
        "yaw_offset_deg": 0.0,
        "pitch_offset_deg": 0.0,
        "harmonics": 3,
    },
}

SPEED_ITEM_DEFAULTS = {"from_m": 0.0, "speed_mps": 8.0}
STOP_ITEM_DEFAULTS = {"at_m": 0.0, "duration_s": 2.0}


# --------------------------------------------------------------------------------------------------
# Reading and merging


def _strict_loader():
    """A YAML SafeLoader that rejects a key given twice in one mapping (PyYAML keeps the last)."""
    import yaml

    class StrictLoader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            seen: set = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r}", key_node.start_mark
                    )
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return StrictLoader


def _read_yaml(path: Path, key: str, source: str) -> dict[str, Any]:
    import yaml

    if not path.is_file():
        where = f"{source}: {key}: " if key else ""
        what = "a folder, not a scene file" if path.is_dir() else "file not found"
        raise InputError(f"{where}{what}: {path}")
    try:
        doc = yaml.load(path.read_text(), Loader=_strict_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (a scene is UTF-8 YAML)") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror or e}") from None
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a mapping of keys at the top level, got {type(doc).__name__}")
    return doc


def _load_with_bases(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The document of ``path`` merged onto its ``base:`` scene (recursively), without ``base``."""
    resolved_path = path.resolve()
    if resolved_path in chain:
        raise InputError(f"{path}: base: circular reference")
    doc = _read_yaml(path, "", str(path))
    files = doc.get("world", {}).get("texture_files") if isinstance(doc.get("world"), dict) else None
    if isinstance(files, dict):  # image paths are relative to the scene file that names them
        for name, value in files.items():
            if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
                files[name] = str(path.parent / value)
    base = doc.pop("base", None)
    if base is None:
        return doc
    if not isinstance(base, str) or not base:
        raise InputError(f"{path}: base: expected a file name, got {base!r}")
    base_path = (path.parent / base) if not Path(base).is_absolute() else Path(base)
    if not base_path.is_file():
        raise InputError(f"{path}: base: file not found: {base_path}")
    return _merge_docs(_load_with_bases(base_path, (*chain, resolved_path)), doc)


def _merge_docs(base: dict[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive merge of two user documents (mappings merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge_docs(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _fill(defaults: Mapping[str, Any], doc: Any, source: str, path: str) -> dict[str, Any]:
    """``defaults`` with the values of ``doc``; a key of ``doc`` that ``defaults`` lacks is an error.

    List-valued keys whose items are mappings (speed_profile, stops) get per-item defaults.
    """
    if doc is None and path:  # "rig: null" would silently mean the defaults, dropping a base's section
        raise InputError(f"{source}: {path}: expected a mapping, got null (leave the key out for its "
                         "defaults)")
    if doc is None:
        doc = {}
    if not isinstance(doc, Mapping):
        raise InputError(f"{source}: {path}: expected a mapping, got {type(doc).__name__}")
    out = copy.deepcopy(dict(defaults))
    for key, value in doc.items():
        here = f"{path}.{key}" if path else str(key)
        if key not in defaults:
            known = ", ".join(sorted(str(k) for k in defaults))
            raise InputError(f"{source}: {here}: unknown key (known here: {known})")
        default = defaults[key]
        if isinstance(default, dict) and default:
            out[key] = _fill(default, value, source, here)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _fill_items(items: Any, item_defaults: Mapping[str, Any], source: str, path: str) -> list[dict[str, Any]]:
    if not isinstance(items, list):
        raise InputError(f"{source}: {path}: expected a list, got {type(items).__name__}")
    return [_fill(item_defaults, item, source, f"{path}[{i}]") for i, item in enumerate(items)]


def _section_type(
    doc: Mapping[str, Any], section: str, choices: Mapping[str, Any], default: str, source: str
) -> str:
    sec = doc.get(section)
    if sec is None:
        return default
    if not isinstance(sec, Mapping):
        raise InputError(f"{source}: {section}: expected a mapping, got {type(sec).__name__}")
    kind = sec.get("type", default)
    if kind not in choices:
        raise InputError(f"{source}: {section}.type: {kind!r} is not one of {', '.join(sorted(choices))}")
    return kind


def _complete(doc: Mapping[str, Any], source: str, world_type: str, traj_type: str) -> dict[str, Any]:
    defaults = copy.deepcopy(DEFAULTS)
    defaults["world"] = copy.deepcopy(WORLD_DEFAULTS[world_type])
    defaults["trajectory"] = copy.deepcopy(TRAJECTORY_DEFAULTS[traj_type])
    full = _fill(defaults, doc, source, "")
    if traj_type == "vehicle":
        traj = full["trajectory"]
        traj["speed_profile"] = _fill_items(
            traj["speed_profile"], SPEED_ITEM_DEFAULTS, source, "trajectory.speed_profile"
        )
        traj["stops"] = _fill_items(traj["stops"], STOP_ITEM_DEFAULTS, source, "trajectory.stops")
    return full


# --------------------------------------------------------------------------------------------------
# Typed checks. Each returns the value converted to a plain Python type (so ``resolved`` is clean YAML).


class _Checker:
    def __init__(self, source: str, doc: Mapping[str, Any]):
        self.source = source
        self.doc = doc

    def fail(self, key: str, what: str) -> InputError:
        return InputError(f"{self.source}: {key}: {what}")

    def get(self, key: str) -> Any:
        node: Any = self.doc
        for part in key.replace("]", "").replace("[", ".").split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
        return node

    def num(
        self,
        key: str,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        value: Any = None,
        integer: bool = False,
    ) -> float | int:
        v = self.get(key) if value is None else value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"expected a number, got {v!r}")
        if integer:
            if isinstance(v, float) and not v.is_integer():
                raise self.fail(key, f"expected an integer, got {v!r}")
            v = int(v)
        else:
            v = float(v)
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {v!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise self.fail(key, f"must be <= {hi:g}, got {v:g}")
        return v

    def integer(self, key: str, **kw: Any) -> int:
        return int(self.num(key, integer=True, **kw))

    def boolean(self, key: str) -> bool:
        v = self.get(key)
        if not isinstance(v, bool):
            raise self.fail(key, f"expected true or false, got {v!r}")
        return v

    def string(self, key: str) -> str:
        v = self.get(key)
        if not isinstance(v, str) or not v:
            raise self.fail(key, f"expected a non-empty string, got {v!r}")
        return v

    def vec(self, key: str, n: int, *, value: Any = None, **kw: Any) -> list[float]:
        v = self.get(key) if value is None else value
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.fail(key, f"expected a list of {n} numbers, got {v!r}")
        return [float(self.num(f"{key}[{i}]", value=x, **kw)) for i, x in enumerate(v)]

    def range_pair(self, key: str, *, lo: float = 0.0, lo_open: bool = False) -> list[float]:
        a, b = self.vec(key, 2, lo=lo, lo_open=lo_open)
        if b < a:
            raise self.fail(key, f"expected [min, max] with min <= max, got {[a, b]}")
        return [a, b]


def mount_transform(xyz_m: Sequence[float], rpy_deg: Sequence[float]) -> np.ndarray:
    """4x4 pose of a sensor in the body frame from a position and roll/pitch/yaw in degrees.

    The rotation is ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` about the body axes (x forward, y left, z up),
    so a positive pitch tips the sensor's forward axis down and a positive yaw turns it left.
    """
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [rpy_deg[2], rpy_deg[1], rpy_deg[0]], degrees=True).as_matrix()
    T[:3, 3] = np.asarray(xyz_m, dtype=float)
    return T


R_BODY_CAMFWD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation of a forward-looking OpenCV camera in the body frame: camera z = body x (forward),
camera x = body -y (right), camera y = body -z (down)."""


def camera_mount_transform(xyz_m: Sequence[float], rpy_deg: Sequence[float]) -> np.ndarray:
    """``T_body_cam`` of an OpenCV camera that looks along body +x when ``rpy_deg`` is zero; the
    roll/pitch/yaw (as in ``mount_transform``) turn it away from that forward view."""
    T = mount_transform(xyz_m, rpy_deg)
    T[:3, :3] = T[:3, :3] @ R_BODY_CAMFWD
    return T


def _check_mount(c: _Checker, key: str) -> dict[str, list[float]]:
    return {"xyz_m": c.vec(f"{key}.xyz_m", 3), "rpy_deg": c.vec(f"{key}.rpy_deg", 3, lo=-360.0, hi=360.0)}


def _check_rig(c: _Checker) -> dict[str, Any]:
    res = c.get("rig.resolution_px")
    if not isinstance(res, (list, tuple)) or len(res) != 2:
        raise c.fail("rig.resolution_px", f"expected [width, height], got {res!r}")
    w = c.integer("rig.resolution_px[0]", lo=16, hi=8192)
    h = c.integer("rig.resolution_px[1]", lo=16, hi=8192)
    out = {
        "resolution_px": [w, h],
        "fx_px": c.num("rig.fx_px", lo=0.0, lo_open=True),
        "fy_px": c.num("rig.fy_px", lo=0.0, lo_open=True),
        "cx_px": c.num("rig.cx_px", lo=0.0, hi=float(w)),
        "cy_px": c.num("rig.cy_px", lo=0.0, hi=float(h)),
        "baseline_m": c.num("rig.baseline_m", lo=0.0, lo_open=True, hi=10.0),
        "cam0_mount": _check_mount(c, "rig.cam0_mount"),
        "znear_m": c.num("rig.znear_m", lo=0.0, lo_open=True),
        "zfar_m": c.num("rig.zfar_m", lo=0.0, lo_open=True),
    }
    if out["zfar_m"] <= out["znear_m"]:
        raise c.fail(
            "rig.zfar_m", f"must be greater than rig.znear_m ({out['znear_m']:g}), got {out['zfar_m']:g}"
        )
    return out


def _check_lidar(c: _Checker) -> dict[str, Any]:
    out = {
        "enabled": c.boolean("lidar.enabled"),
        "mount": _check_mount(c, "lidar.mount"),
        "n_beams": c.integer("lidar.n_beams", lo=1, hi=512),
        "elevation_max_deg": c.num("lidar.elevation_max_deg", lo=-90.0, hi=90.0),
        "elevation_min_deg": c.num("lidar.elevation_min_deg", lo=-90.0, hi=90.0),
        "azimuth_steps": c.integer("lidar.azimuth_steps", lo=1, hi=100000),
        "min_range_m": c.num("lidar.min_range_m", lo=0.0),
        "max_range_m": c.num("lidar.max_range_m", lo=0.0, lo_open=True),
        "range_noise_std_m": c.num("lidar.range_noise_std_m", lo=0.0, hi=10.0),
    }
    if out["elevation_min_deg"] > out["elevation_max_deg"]:
        raise c.fail("lidar.elevation_min_deg", "must be <= lidar.elevation_max_deg")
    if out["max_range_m"] <= out["min_range_m"]:
        raise c.fail("lidar.max_range_m", "must be greater than lidar.min_range_m")
    return out


def _check_effects(c: _Checker, rig: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "noise_std_dn": c.num("effects.noise_std_dn", lo=0.0, hi=128.0),
        "exposure_change_start_s": c.num("effects.exposure_change_start_s", lo=0.0),
        "exposure_change_duration_s": c.num("effects.exposure_change_duration_s", lo=0.0),
        "exposure_change_gain": c.num("effects.exposure_change_gain", lo=0.0, lo_open=True, hi=100.0),
        "motion_blur_exposure_s": c.num("effects.motion_blur_exposure_s", lo=0.0, hi=1.0),
        "motion_blur_subframes": c.integer("effects.motion_blur_subframes", lo=1, hi=256),
        "vignetting_strength": c.num("effects.vignetting_strength", lo=0.0, hi=1.0),
        "supersample": _check_supersample(c, rig),
    }


MAX_RENDER_PX = 16384
"""The largest side (px) of the image OpenGL renders: ``rig.resolution_px`` times ``effects.supersample``
(llvmpipe's viewport limit)."""


def _check_supersample(c: _Checker, rig: Mapping[str, Any]) -> int:
    """``effects.supersample``: odd (a sample at every pixel's centre, where the depth is read), and
    the image it renders no larger than ``MAX_RENDER_PX``."""
    n = c.integer("effects.supersample", lo=1, hi=7)
    if n % 2 == 0:
        raise c.fail("effects.supersample",
                     f"must be odd (1, 3, 5 or 7: a sample at each pixel's centre), got {n}")
    side = n * max(rig["resolution_px"])
    if side > MAX_RENDER_PX:
        raise c.fail("effects.supersample", f"{n} x rig.resolution_px {rig['resolution_px']} renders "
                     f"{side} px, above the {MAX_RENDER_PX} px OpenGL renders here")
    return n


def _check_thresholds(c: _Checker, key: str, node: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in VALIDATE_THRESHOLDS:
        v = node.get(name)
        out[name] = None if v is None else c.num(
            f"{key}.{name}", value=v, lo=0.0, hi=100.0 if name == "min_inlier_pct" else None,
            integer=name == "max_lost",
        )
    return out


def _check_validate(c: _Checker) -> dict[str, Any]:
    """The `validate:` section: modes, alignment and thresholds of `vo validate` (see scenes/README.md)."""
    modes = c.get("validate.modes")
    if not isinstance(modes, list) or not modes or any(m not in VALIDATE_MODES for m in modes):
        known = ", ".join(VALIDATE_MODES)
        raise c.fail("validate.modes", f"expected a non-empty list of {known}, got {modes!r}")
    align = c.get("validate.align")
    if align not in VALIDATE_ALIGN:
        raise c.fail("validate.align", f"expected one of {', '.join(VALIDATE_ALIGN)}, got {align!r}")
    per_mode = c.get("validate.per_mode")
    if not isinstance(per_mode, Mapping):
        raise c.fail("validate.per_mode", f"expected a mapping of mode -> thresholds, got {per_mode!r}")
    out: dict[str, Any] = {"modes": list(dict.fromkeys(modes)), "align": align}
    out.update(_check_thresholds(c, "validate", c.get("validate")))
    out["per_mode"] = {}
    for mode, node in per_mode.items():
        if mode not in VALIDATE_MODES:
            known = ", ".join(VALIDATE_MODES)
            raise c.fail(f"validate.per_mode.{mode}", f"unknown mode (expected one of {known})")
        filled = _fill(dict.fromkeys(VALIDATE_THRESHOLDS), node, c.source, f"validate.per_mode.{mode}")
        out["per_mode"][mode] = _check_thresholds(c, f"validate.per_mode.{mode}", filled)
    return out


def _check_imu(c: _Checker) -> dict[str, Any]:
    out: dict[str, Any] = {
        "rate_hz": c.num("imu.rate_hz", lo=0.0, lo_open=True, hi=100000.0),
        "mount": _check_mount(c, "imu.mount"),
        "gravity_mps2": c.num("imu.gravity_mps2", lo=0.0, hi=100.0),
    }
    for key in ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                "accelerometer_random_walk"):
        out[key] = c.num(f"imu.{key}", lo=0.0, hi=100.0)
    out["gyroscope_bias_rad_s"] = c.vec("imu.gyroscope_bias_rad_s", 3, lo=-100.0, hi=100.0)
    out["accelerometer_bias_mps2"] = c.vec("imu.accelerometer_bias_mps2", 3, lo=-1000.0, hi=1000.0)
    return out


def _check_world(c: _Checker) -> dict[str, Any]:
    kind = c.get("world.type")
    if kind == "urban":
        out: dict[str, Any] = {"type": "urban"}
        for key in ("road_width_m", "sidewalk_width_m"):
            out[key] = c.num(f"world.{key}", lo=0.5, hi=100.0)
        out["curb_height_m"] = c.num("world.curb_height_m", lo=0.0, hi=1.0)
        out["building_setback_m"] = c.range_pair("world.building_setback_m")
        for key in ("building_width_m", "building_depth_m", "building_height_m"):
            out[key] = c.range_pair(f"world.{key}", lo=0.5)
        out["building_gap_m"] = c.range_pair("world.building_gap_m")
        out["car_probability"] = c.num("world.car_probability", lo=0.0, hi=1.0)
        out["car_gap_m"] = c.range_pair("world.car_gap_m")
        out["pole_spacing_m"] = c.num("world.pole_spacing_m", lo=1.0)
        out["tree_spacing_m"] = c.num("world.tree_spacing_m", lo=0.0)
        if 0.0 < out["tree_spacing_m"] < 1.0:
            raise c.fail(
                "world.tree_spacing_m", f"must be 0 (no trees) or >= 1, got {out['tree_spacing_m']:g}"
            )
        out["ground_margin_m"] = c.num("world.ground_margin_m", lo=0.0)
        styles = c.get("world.facade_styles")
        if (
            not isinstance(styles, list)
            or not styles
            or len(set(map(str, styles))) != len(styles)
            or not set(map(str, styles)) <= set(FACADE_STYLES)
        ):
            raise c.fail(
                "world.facade_styles",
                f"expected a non-empty list of distinct styles from {FACADE_STYLES}, got {styles!r}",
            )
        out["facade_styles"] = [str(x) for x in styles]
    else:
        out = {"type": "indoor", "room_size_m": c.vec("world.room_size_m", 3, lo=1.0, hi=200.0)}
        for key in ("n_tables", "n_shelves", "n_boxes", "n_posters"):
            out[key] = c.integer(f"world.{key}", lo=0, hi=200)
        out["furniture_clearance_m"] = c.num("world.furniture_clearance_m", lo=0.0)
    out["texture_contrast"] = c.num("world.texture_contrast", lo=0.0, lo_open=True, hi=2.0)
    out["texture_files"] = _check_texture_files(c, kind, out)
    out["reflectance"] = {
        name: c.num(f"world.reflectance.{name}", lo=0.0, hi=1.0) for name in c.get("world.reflectance")
    }
    return out


FACADE_STYLES = ("brick", "panel", "stucco")


def world_materials(world: Mapping[str, Any]) -> tuple[str, ...]:
    """Names of the materials (one render mesh each) of a validated ``world`` section."""
    if world["type"] == "urban":
        facades = tuple(f"facade_{s}" for s in world["facade_styles"])
        return ("road", "sidewalk", "ground", *facades, "cars", "props")
    return ("walls", "floor", "ceiling", "furniture", "boxes")


def _check_texture_files(c: _Checker, kind: str, world: Mapping[str, Any]) -> dict[str, str]:
    """``world.texture_files``: material name -> gray image file replacing the procedural texture."""
    files = c.get("world.texture_files")
    if not isinstance(files, Mapping):
        raise c.fail("world.texture_files", f"expected a mapping of material: image file, got {files!r}")
    known = world_materials(world)
    out: dict[str, str] = {}
    for name, value in files.items():
        key = f"world.texture_files.{name}"
        if name not in known:
            raise c.fail(key, f"unknown material (known: {', '.join(known)})")
        if not isinstance(value, str) or not value:
            raise c.fail(key, f"expected an image file name, got {value!r}")
        path = Path(value).expanduser().resolve()
        if not path.is_file():
            raise c.fail(key, f"file not found: {path}")
        import cv2

        if cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) is None:
            raise c.fail(key, f"not a readable image: {path}")
        out[str(name)] = str(path)
    return out


def _check_trajectory(c: _Checker) -> dict[str, Any]:
    kind = c.get("trajectory.type")
    if kind == "handheld":
        return {
            "type": "handheld",
            "duration_s": c.num("trajectory.duration_s", lo=0.0, lo_open=True),
            "center_m": c.vec("trajectory.center_m", 3),
            "position_amplitude_m": c.vec("trajectory.position_amplitude_m", 3, lo=0.0),
            "position_period_s": c.vec("trajectory.position_period_s", 3, lo=0.1),
            "rotation_amplitude_deg": c.vec("trajectory.rotation_amplitude_deg", 3, lo=0.0, hi=180.0),
            "rotation_period_s": c.vec("trajectory.rotation_period_s", 3, lo=0.1),
            "yaw_offset_deg": c.num("trajectory.yaw_offset_deg", lo=-360.0, hi=360.0),
            "pitch_offset_deg": c.num("trajectory.pitch_offset_deg", lo=-90.0, hi=90.0),
            "harmonics": c.integer("trajectory.harmonics", lo=1, hi=8),
        }
    wps = c.get("trajectory.waypoints_m")
    if not isinstance(wps, list) or len(wps) < 2:
        raise c.fail("trajectory.waypoints_m", f"expected a list of at least 2 [x, y] points, got {wps!r}")
    waypoints = [c.vec(f"trajectory.waypoints_m[{i}]", 2, value=p) for i, p in enumerate(wps)]
    for i in range(1, len(waypoints)):
        if math.dist(waypoints[i], waypoints[i - 1]) < 1.0:
            raise c.fail(f"trajectory.waypoints_m[{i}]", "closer than 1 m to the previous waypoint")
    profile = c.get("trajectory.speed_profile")
    if not profile:
        raise c.fail("trajectory.speed_profile", "expected at least one {from_m, speed_mps} entry")
    speeds = []
    for i in range(len(profile)):
        key = f"trajectory.speed_profile[{i}]"
        item = {
            "from_m": c.num(f"{key}.from_m", lo=0.0),
            "speed_mps": c.num(f"{key}.speed_mps", lo=0.0, lo_open=True, hi=60.0),
        }
        if i == 0 and item["from_m"] != 0.0:
            raise c.fail(f"{key}.from_m", "the first speed must start at 0 m")
        if i > 0 and item["from_m"] <= speeds[-1]["from_m"]:
            raise c.fail(f"{key}.from_m", "must be greater than the previous entry's from_m")
        speeds.append(item)
    stops = []
    for i in range(len(c.get("trajectory.stops"))):
        key = f"trajectory.stops[{i}]"
        item = {
            "at_m": c.num(f"{key}.at_m", lo=0.0, lo_open=True),
            "duration_s": c.num(f"{key}.duration_s", lo=0.0, lo_open=True),
        }
        if stops and item["at_m"] <= stops[-1]["at_m"]:
            raise c.fail(f"{key}.at_m", "must be greater than the previous stop's at_m")
        stops.append(item)
    return {
        "type": "vehicle",
        "waypoints_m": waypoints,
        "corner_radius_m": c.num("trajectory.corner_radius_m", lo=0.0),
        "speed_profile": speeds,
        "stops": stops,
        "accel_mps2": c.num("trajectory.accel_mps2", lo=0.05, hi=20.0),
        "pitch_per_accel_deg": c.num("trajectory.pitch_per_accel_deg", lo=-5.0, hi=5.0),
        "start_standing_s": c.num("trajectory.start_standing_s", lo=0.0),
    }


def _validate(doc: Mapping[str, Any], source: str) -> dict[str, Any]:
    c = _Checker(source, doc)
    out: dict[str, Any] = {
        "name": c.string("name"),
        "seed": c.integer("seed", lo=0, hi=2**32 - 1),
        "frames": doc["frames"],
        "rate_hz": c.num("rate_hz", lo=0.0, lo_open=True, hi=10000.0),
    }
    if out["frames"] != "auto":
        out["frames"] = c.integer("frames", lo=1, hi=10**7)
    out["rig"] = _check_rig(c)
    out["lidar"] = _check_lidar(c)
    out["imu"] = _check_imu(c)
    out["effects"] = _check_effects(c, out["rig"])
    out["world"] = _check_world(c)
    out["trajectory"] = _check_trajectory(c)
    out["validate"] = _check_validate(c)
    return out


# --------------------------------------------------------------------------------------------------


def resolve_document(
    doc: Mapping[str, Any],
    source: str,
    overrides: Sequence[str] = (),
    *,
    frames: int | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """Defaults filled in, ``overrides`` applied and every key checked: the resolved document
    (``frames`` still possibly ``"auto"``)."""
    from vo.overrides import apply_overrides

    doc = dict(doc)
    if "base" in doc:
        raise InputError(f"{source}: base: only allowed in a scene file")
    world_type = _section_type(doc, "world", WORLD_DEFAULTS, "urban", source)
    traj_type = _section_type(doc, "trajectory", TRAJECTORY_DEFAULTS, "vehicle", source)
    full = _complete(doc, source, world_type, traj_type)
    if overrides:
        full = apply_overrides(full, overrides, source=source)
        # A --set may change a section's type, which changes the keys that section may hold.
        w2 = _section_type(full, "world", WORLD_DEFAULTS, world_type, source)
        t2 = _section_type(full, "trajectory", TRAJECTORY_DEFAULTS, traj_type, source)
        if (w2, t2) != (world_type, traj_type):
            full = apply_overrides(_complete(doc, source, w2, t2), overrides, source=source)
        full = _complete(full, source, w2, t2)  # re-checks the shape of list items changed by --set
    if frames is not None:
        full["frames"] = frames
    if seed is not None:
        full["seed"] = seed
    return _validate(full, source)


def scene_from_resolved(resolved: dict[str, Any], source: str) -> Scene:
    """Build the typed ``Scene`` from a resolved document (``frames`` already an integer)."""
    rig_d = resolved["rig"]
    mount = rig_d["cam0_mount"]
    rig = CameraRig(
        width_px=rig_d["resolution_px"][0],
        height_px=rig_d["resolution_px"][1],
        fx_px=rig_d["fx_px"],
        fy_px=rig_d["fy_px"],
        cx_px=rig_d["cx_px"],
        cy_px=rig_d["cy_px"],
        baseline_m=rig_d["baseline_m"],
        T_body_cam0=camera_mount_transform(mount["xyz_m"], mount["rpy_deg"]),
        znear_m=rig_d["znear_m"],
        zfar_m=rig_d["zfar_m"],
    )
    lid = resolved["lidar"]
    lidar = None
    if lid["enabled"]:
        lidar = LidarSpec(
            T_body_lidar=mount_transform(lid["mount"]["xyz_m"], lid["mount"]["rpy_deg"]),
            **{k: v for k, v in lid.items() if k not in ("enabled", "mount")},
        )
    return Scene(
        source=source,
        name=resolved["name"],
        seed=resolved["seed"],
        frames=resolved["frames"],
        rate_hz=resolved["rate_hz"],
        rig=rig,
        lidar=lidar,
        effects=EffectsSpec(**resolved["effects"]),
        imu=imu_spec_from_resolved(resolved["imu"]),
        world=copy.deepcopy(resolved["world"]),
        trajectory=copy.deepcopy(resolved["trajectory"]),
        resolved=resolved,
    )


def imu_spec_from_resolved(imu: Mapping[str, Any]) -> ImuSpec:
    """The typed ``ImuSpec`` of a validated ``imu`` section."""
    rest = {k: v for k, v in imu.items() if k != "mount"}
    for key in ("gyroscope_bias_rad_s", "accelerometer_bias_mps2"):
        rest[key] = tuple(float(x) for x in rest[key])
    return ImuSpec(T_body_imu=mount_transform(imu["mount"]["xyz_m"], imu["mount"]["rpy_deg"]), **rest)


def load_scene(
    path: str | Path, overrides: Sequence[str] = (), *, frames: int | None = None, seed: int | None = None
) -> Scene:
    """Read, complete, override and validate a scene file; return the frozen ``Scene``.

    ``frames: auto`` (the default) becomes the number of frames the trajectory lasts. ``frames`` and
    ``seed`` (the command line's ``--frames``/``--seed``) replace the file's values when given.
    Raises ``InputError`` "FILE: key: what is wrong" on any problem.
    """
    source = str(path)
    doc = _load_with_bases(Path(path))
    resolved = resolve_document(doc, source, overrides, frames=frames, seed=seed)
    return finish_resolution(resolved, source)


def finish_resolution(resolved: dict[str, Any], source: str) -> Scene:
    """Turn ``frames: auto`` into a count, check the frames fit the trajectory, build the Scene."""
    from synth.trajectory import build_trajectory_from_spec

    traj = build_trajectory_from_spec(resolved["trajectory"], resolved["seed"], source)
    rate = resolved["rate_hz"]
    n_fit = int(math.floor(traj.duration_s * rate + 1e-9)) + 1
    if resolved["frames"] == "auto":
        resolved["frames"] = n_fit
    elif resolved["frames"] > n_fit:
        raise InputError(
            f"{source}: frames: {resolved['frames']} frames at {rate:g} Hz last "
            f"{(resolved['frames'] - 1) / rate:.1f} s, longer than the trajectory ({traj.duration_s:.1f} s, "
            f"{n_fit} frames)"
        )
    return scene_from_resolved(resolved, source)


def dump_resolved(scene: Scene) -> str:
    """The YAML text of ``scene.resolved`` (what ``scene.yaml`` holds); ``load_scene`` of it gives
    the same scene."""
    import yaml

    return yaml.safe_dump(scene.resolved, sort_keys=False, default_flow_style=None, width=100)
