"""The rendered worlds are trackable: FAST corners spread over the image, Lucas-Kanade tracks them
between consecutive frames at the scene's own resolution, and the tracks agree with the motion that
ground-truth depth and poses predict (so the texture detail is real, not aliasing). The low-texture
scene really is poor in corners."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synth.rig import camera_poses
from synth.scene import load_scene
from synth.trajectory import build_trajectory
from synth.world import build_world
from vo.geometry import inv_T

SCENES = Path(__file__).resolve().parents[1] / "scenes"
CELL_PX = 40


def _render_pair(name: str, t_s: float):
    from synth.render import Renderer

    scene = load_scene(SCENES / name)
    world, traj = build_world(scene), build_trajectory(scene)
    T0, _ = camera_poses(scene.rig, traj.pose_at(t_s))
    T1, _ = camera_poses(scene.rig, traj.pose_at(t_s + 1.0 / scene.rate_hz))
    with Renderer(world.render_meshes, scene.rig) as r:
        img0, depth0 = r.render(T0)
        img1, _ = r.render(T1)
    return scene, T0, T1, img0, depth0, img1


def _fast(img: np.ndarray) -> np.ndarray:
    import cv2

    kps = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True).detect(img)
    return np.array([k.pt for k in kps], np.float32).reshape(-1, 2)


@pytest.mark.parametrize(
    "name, t_s, min_good",
    [("kitti_urban.yaml", 3.0, 800), ("kitti_urban.yaml", 20.0, 800), ("indoor_handheld.yaml", 5.0, 400)],
)
def test_fast_corners_track_with_lucas_kanade(name: str, t_s: float, min_good: int):
    import cv2

    scene, T0, T1, img0, depth0, img1 = _render_pair(name, t_s)
    pts0 = _fast(img0)
    z = depth0[np.round(pts0[:, 1]).astype(int), np.round(pts0[:, 0]).astype(int)]
    pts0, z = pts0[z > 0], z[z > 0]  # corners on surfaces (the sky has none)
    cells = np.unique((pts0[:, 0] // CELL_PX).astype(int) * 1000 + (pts0[:, 1] // CELL_PX).astype(int))
    n_cells = -(-scene.rig.width_px // CELL_PX) * -(-scene.rig.height_px // CELL_PX)
    assert len(cells) > 0.5 * n_cells, f"corners in only {len(cells)} of {n_cells} grid cells"
    pts1, status, _ = cv2.calcOpticalFlowPyrLK(
        img0, img1, pts0.reshape(-1, 1, 2), None, winSize=(21, 21), maxLevel=3
    )
    ok = status.ravel() == 1
    # ground-truth motion of each corner from its depth and the two poses
    K = scene.rig.K
    p_c0 = (np.column_stack([pts0, np.ones(len(pts0))]) @ np.linalg.inv(K).T) * z[:, None]
    T_c1_c0 = inv_T(T1) @ T0
    proj = (p_c0 @ T_c1_c0[:3, :3].T + T_c1_c0[:3, 3]) @ K.T
    err = np.linalg.norm(pts1.reshape(-1, 2) - proj[:, :2] / proj[:, 2:3], axis=1)
    good = ok & (err < 1.0)
    assert good.sum() >= min_good, f"{good.sum()} good tracks of {len(pts0)}"
    assert good.sum() >= 0.7 * len(pts0)
    assert np.median(err[ok]) < 0.3


def test_low_texture_scene_has_few_corners():
    _, _, _, rich, _, _ = _render_pair("indoor_handheld.yaml", 5.0)
    _, _, _, poor, _, _ = _render_pair("low_texture.yaml", 5.0)
    assert len(_fast(poor)) < 0.1 * len(_fast(rich))
    grad = lambda img: np.abs(np.diff(img.astype(float), axis=1)).mean()  # noqa: E731 - local detail
    assert grad(poor) < 0.3 * grad(rich)
