"""Small, fast, fully known inputs for the sensor side's tests: a textured box world, an analytic
trajectory with acceleration and yaw, and a tiny Scene built directly from the dataclasses.

They stand in for ``synth.world.build_world`` / ``synth.trajectory.build_trajectory`` so that the
renderer, LIDAR, writer and checker are tested against ground truth by construction.
"""

from __future__ import annotations

import numpy as np
import trimesh

from synth.scene import CameraRig, EffectsSpec, LidarSpec, Scene
from synth.world import World
from vo.geometry import make_T, so3_exp

# body x forward, y left, z up -> OpenCV camera (x right, y down, z forward)
R_BODY_CAMCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def multiscale_texture(rng: np.random.Generator, size_px: int = 256) -> np.ndarray:
    """(size, size) uint8 gray texture: blocky noise at several scales (corners) plus fine grain."""
    import cv2

    acc = np.zeros((size_px, size_px), np.float32)
    for cells, weight in ((4, 1.0), (8, 0.8), (16, 0.7), (32, 0.5), (64, 0.35)):
        grid = rng.uniform(-1, 1, size=(cells, cells)).astype(np.float32)
        acc += weight * cv2.resize(grid, (size_px, size_px), interpolation=cv2.INTER_NEAREST)
    acc = cv2.GaussianBlur(acc, (0, 0), 0.8)
    acc = (acc - acc.min()) / (acc.max() - acc.min())
    return np.rint(25 + 205 * acc).astype(np.uint8)


def _textured(mesh: trimesh.Trimesh, rng: np.random.Generator, metres_per_repeat: float) -> trimesh.Trimesh:
    """Give ``mesh`` (boxes, quads) a texture by planar projection along each face's dominant axis."""
    from PIL import Image

    mesh = mesh.copy()
    mesh.unmerge_vertices()
    V = mesh.vertices
    n = np.abs(mesh.face_normals)
    axis = np.argmax(n, axis=1)
    uv = np.zeros((len(V), 2))
    for f, a in enumerate(axis):
        others = [k for k in range(3) if k != a]
        idx = mesh.faces[f]
        uv[idx] = V[idx][:, others] / metres_per_repeat
    uv += rng.uniform(0, 1, size=2)
    image = Image.fromarray(multiscale_texture(rng)).convert("RGB")
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return mesh


def box_world(seed: int = 0, *, length_m: float = 60.0) -> World:
    """A street-like corridor along world +x: textured ground, two walls, and boxes (cars, poles)."""
    rng = np.random.default_rng([seed, 7])
    mid = length_m / 2
    L = length_m
    ground = trimesh.creation.box(extents=[L + 40, 16, 0.2], transform=make_T(np.eye(3), [mid, 0, -0.1]))
    walls = [
        trimesh.creation.box(extents=[length_m + 40, 0.5, 8], transform=make_T(np.eye(3), [mid, y, 4]))
        for y in (-6.5, 6.5)
    ]
    boxes = []
    for _ in range(int(length_m / 3)):
        x = rng.uniform(-5, length_m + 10)
        y = rng.choice([-1, 1]) * rng.uniform(2.8, 5.5)
        ext = rng.uniform([0.4, 0.4, 0.8], [4.0, 1.8, 3.0])
        T = make_T(so3_exp([0, 0, rng.uniform(-0.5, 0.5)]), [x, y, ext[2] / 2])
        boxes.append(trimesh.creation.box(extents=ext, transform=T))
    parts = [
        _textured(ground, rng, 6.0),
        _textured(trimesh.util.concatenate(walls), rng, 5.0),
        _textured(trimesh.util.concatenate(boxes), rng, 2.0),
    ]
    collision = trimesh.util.concatenate([trimesh.Trimesh(p.vertices, p.faces, process=False) for p in parts])
    reflectance = np.concatenate(
        [np.full(len(p.faces), r, np.float32) for p, r in zip(parts, (0.2, 0.5, 0.8), strict=True)]
    )
    return World(render_meshes=parts, collision_mesh=collision, face_reflectance=reflectance)


class AcceleratingTrajectory:
    """Body pose: forward along world x with speed ``v0 + a t + wobble sin(w t)``, weaving sideways,
    yawing, pitching. Smooth (analytic), defined for any t (also before 0 and after the end).
    """

    def __init__(self, v0_mps: float = 3.0, accel_mps2: float = 1.5, wobble_mps: float = 0.0,
                 wobble_rad_s: float = 4.0):
        self.v0_mps = v0_mps
        self.accel_mps2 = accel_mps2
        self.wobble_mps = wobble_mps
        self.wobble_rad_s = wobble_rad_s

    def poses_at(self, times_s) -> np.ndarray:
        t = np.asarray(times_s, dtype=float).reshape(-1)
        out = np.zeros((t.size, 4, 4))
        for k, tk in enumerate(t):
            x = self.v0_mps * tk + 0.5 * self.accel_mps2 * tk * tk
            x += self.wobble_mps / self.wobble_rad_s * (1.0 - np.cos(self.wobble_rad_s * tk))
            y = 0.4 * np.sin(0.9 * tk)
            yaw = 0.08 * np.sin(1.3 * tk + 0.3)
            pitch = 0.02 * np.sin(2.1 * tk)
            out[k] = make_T(so3_exp([0, 0, yaw]) @ so3_exp([0, pitch, 0]), [x, y, 0.0])
        return out

    def pose_at(self, t_s: float) -> np.ndarray:
        return self.poses_at([t_s])[0]


def tiny_scene(
    *,
    frames: int = 4,
    width_px: int = 160,
    height_px: int = 64,
    seed: int = 5,
    lidar: bool = True,
    effects: EffectsSpec | None = None,
    azimuth_steps: int = 360,
    n_beams: int = 16,
    range_noise_std_m: float = 0.0,
) -> Scene:
    """A Scene built directly (no YAML) for the box world: KITTI-like rig and LIDAR mounts, small."""
    f = width_px * 0.6
    rig = CameraRig(
        width_px=width_px, height_px=height_px, fx_px=f, fy_px=f, cx_px=width_px / 2 - 0.3,
        cy_px=height_px / 2 + 0.2, baseline_m=0.54, T_body_cam0=make_T(R_BODY_CAMCV, [0.27, 0.0, 1.65]),
        znear_m=0.1, zfar_m=250.0,
    )
    spec = None
    if lidar:
        spec = LidarSpec(T_body_lidar=make_T(np.eye(3), [0.0, 0.0, 1.73]), n_beams=n_beams,
                         azimuth_steps=azimuth_steps, range_noise_std_m=range_noise_std_m)
    effects = effects or EffectsSpec()
    resolved = {
        "name": "tiny", "seed": seed, "frames": frames, "rate_hz": 10.0,
        "rig": {"resolution_px": [width_px, height_px], "fx_px": f},
        "lidar": {"enabled": lidar, "n_beams": n_beams, "azimuth_steps": azimuth_steps,
                  "range_noise_std_m": range_noise_std_m},
        "effects": {k: getattr(effects, k) for k in effects.__dataclass_fields__},
    }
    return Scene(source="<tiny>", name="tiny", seed=seed, frames=frames, rate_hz=10.0, rig=rig, lidar=spec,
                 effects=effects, resolved=resolved)
