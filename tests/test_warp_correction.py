"""The front end's correction of translation-only LK for a predicted patch warp
(``frontend.lk_warp_correction``, ``vo.frontend.kernels.warp_bias``, ``vo.frontend.flow.predicted_warps``).

The images are an analytic texture (Gaussian blobs of 1.5-5 px, evaluated at any point), so that the
second image is the first one under an exact affine map and every point's true match is known.
"""

from __future__ import annotations

import numpy as np
import pytest

from vo.backend.camera import stereo_camera
from vo.config import FrontendConfig
from vo.frontend import Tracks
from vo.frontend.flow import FlowFrontend, FlowView, predicted_warps
from vo.frontend.kernels import warp_bias
from vo.frontend.track import build_pyramid, track_points
from vo.geometry import so3_exp

H, W = 240, 320
C = np.array([W / 2.0, H / 2.0])


def blobs(rng: np.random.Generator, n: int = 900):
    centres = rng.uniform([-20, -20], [W + 20, H + 20], size=(n, 2))
    sigma = rng.uniform(1.5, 5.0, n)
    amp = rng.uniform(-1.0, 1.0, n)

    def image(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros_like(x)
        for (cx, cy), s, a in zip(centres, sigma, amp, strict=True):
            out += a * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
        return out

    return image


def warped_pair(A: np.ndarray, t: np.ndarray, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Image 0 and image 1 = image 0 under ``q = C + A (p - C) + t`` (8-bit)."""
    f = blobs(np.random.default_rng(seed))
    y, x = np.mgrid[0:H, 0:W].astype(float)
    i0 = f(x, y)
    Ai = np.linalg.inv(A)
    d = np.stack([x - C[0] - t[0], y - C[1] - t[1]])
    src = np.einsum("ij,jhw->ihw", Ai, d)
    i1 = f(src[0] + C[0], src[1] + C[1])
    lo, hi = min(i0.min(), i1.min()), max(i0.max(), i1.max())
    return tuple(np.clip((i - lo) / (hi - lo) * 235 + 10, 0, 255).round().astype(np.uint8) for i in (i0, i1))


def similarity(scale: float, angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    return scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


@pytest.mark.parametrize("A", [similarity(1.06, 0.0), similarity(0.94, 0.0), similarity(1.04, 4.0),
                               np.array([[1.0, 0.0], [0.1, 1.0]])],
                         ids=["grow-6%", "shrink-6%", "grow-4%-turn-4deg", "shear"])
def test_the_correction_removes_most_of_lk_error_under_a_known_warp(A):
    """LK alone ends up a tenth of a pixel or more from the true match of a growing, turning or
    sheared patch; corrected by ``warp_bias`` for the true map it is within a few hundredths."""
    t = np.array([2.3, -1.7])
    i0, i1 = warped_pair(A, t)
    cfg = FrontendConfig()
    u, v = np.meshgrid(np.arange(40.0, W - 40, 9.0), np.arange(40.0, H - 40, 9.0))
    uv0 = np.stack([u.ravel(), v.ravel()], axis=1) + 0.37
    truth = C + (uv0 - C) @ A.T + t
    p0, p1 = build_pyramid(i0, cfg), build_pyramid(i1, cfg)
    uv1, ok = track_points(p0, p1, uv0, cfg, truth + 0.4)
    assert ok.mean() > 0.8
    err = np.linalg.norm(uv1[ok] - truth[ok], axis=1)
    bias = warp_bias(i0, uv0[ok], np.broadcast_to(A, (int(ok.sum()), 2, 2)).copy(), cfg.lk_window_px // 2)
    err_c = np.linalg.norm(uv1[ok] - bias - truth[ok], axis=1)
    assert np.median(err) > 0.06
    assert np.median(err_c) < 0.35 * np.median(err)
    assert np.median(err_c) < 0.03
    # the identity map predicts no shift
    assert np.abs(warp_bias(i0, uv0, np.broadcast_to(np.eye(2), (len(uv0), 2, 2)).copy(), 5)).max() < 1e-12


def test_warp_bias_gives_zero_where_it_cannot_tell():
    i0, _ = warped_pair(np.eye(2), np.zeros(2))
    A = np.broadcast_to(similarity(1.1, 0.0), (4, 2, 2)).copy()
    uv = np.array([[2.0, 50.0], [W - 3.0, 50.0], [100.0, 1.0], [100.0, H - 2.0]])  # windows leave the image
    assert not warp_bias(i0, uv, A, 5).any()
    flat = np.full((H, W), 100, np.uint8)  # no gradient: H is singular
    assert not warp_bias(flat, np.array([[100.0, 100.0]]), A[:1], 5).any()


def _project(K, T, X):
    Y = X @ T[:3, :3].T + T[:3, 3]
    p = Y @ K.T
    return p[:, :2] / p[:, 2:3]


def test_predicted_warps_are_the_jacobian_of_a_fronto_parallel_plane():
    """Against central differences of the exact map: back-project the neighbours of each pixel onto the
    plane z = z0 of the previous camera, move, project."""
    cam = stereo_camera(718.856, 718.856, 607.19, 185.22, 0.54)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
    rng = np.random.default_rng(5)
    T = np.eye(4)
    T[:3, :3] = so3_exp(np.array([0.01, -0.03, 0.02]))
    T[:3, 3] = [0.1, -0.05, -0.9]  # forward motion: the scene comes closer
    uv = rng.uniform([50, 30], [1190, 350], size=(40, 2))
    z = rng.uniform(3.0, 60.0, 40)
    z[:3] = [np.inf, np.nan, -1.0]  # at infinity: the rotation's homography alone
    A = predicted_warps(cam, uv, z, T)
    zz = np.where(np.isfinite(z) & (z > 0), z, 1e12)
    h = 1e-3
    for i in range(len(uv)):
        cols = []
        for e in (np.array([h, 0.0]), np.array([0.0, h])):
            q = np.stack([uv[i] + e, uv[i] - e])
            X = np.column_stack([(q[:, 0] - cam.cx) / cam.fx, (q[:, 1] - cam.cy) / cam.fy, np.ones(2)])
            X = X * zz[i]
            if not np.isfinite(z[i]) or z[i] <= 0:
                X = X / zz[i] * 1e6  # far away; the translation does not matter
                Tr = T.copy()
                Tr[:3, 3] = 0
                p = _project(K, Tr, X)
            else:
                p = _project(K, T, X)
            cols.append((p[0] - p[1]) / (2 * h))
        np.testing.assert_allclose(A[i], np.column_stack(cols), atol=1e-6)
    # a patch that would grow more than 2x (4x its area) in one frame: no warp predicted
    near = predicted_warps(cam, np.array([[cam.cx, cam.cy]]), np.array([1.5]), np.block(
        [[np.eye(3), np.array([[0.0], [0.0], [-0.9]])], [np.zeros((1, 3)), np.ones((1, 1))]]))
    np.testing.assert_array_equal(near[0], np.eye(2))
    # the depth ratio is the growth of a patch straight ahead: z / (z - 0.9)
    forward = np.eye(4)
    forward[2, 3] = -0.9
    ahead = predicted_warps(cam, np.array([[cam.cx, cam.cy]]), np.array([9.0]), forward)
    np.testing.assert_allclose(ahead[0], np.eye(2) * 9.0 / 8.1, atol=1e-12)


@pytest.mark.parametrize("on", [True, False])
def test_flow_frontend_applies_the_correction_after_the_forward_backward_check(on):
    A = similarity(1.06, 0.0)
    t = np.array([1.1, 0.6])
    i0, i1 = warped_pair(A, t, seed=8)
    from dataclasses import replace

    from vo.config import VOConfig

    cfg = VOConfig()
    cfg = replace(cfg, frontend=replace(cfg.frontend, lk_warp_correction=on))
    cam = stereo_camera(300.0, 300.0, W / 2, H / 2, 0.5)
    fe = FlowFrontend(cfg, cam)
    u, v = np.meshgrid(np.arange(40.0, W - 40, 11.0), np.arange(40.0, H - 40, 11.0))
    uv0 = (np.stack([u.ravel(), v.ravel()], axis=1) + 0.21).astype(np.float32)
    truth = C + (uv0 - C) @ A.T + t
    tracks = Tracks(np.arange(len(uv0)), uv0, np.full(len(uv0), np.nan))
    prev = FlowView(None, build_pyramid(i0, cfg.frontend))
    cur = FlowView(None, build_pyramid(i1, cfg.frontend))
    warps = np.broadcast_to(A, (len(uv0), 2, 2)).copy()
    out = fe.track(prev, cur, tracks, truth, warps)
    plain_uv, plain_ok = track_points(prev.left, cur.left, uv0, cfg.frontend, truth)
    np.testing.assert_array_equal(out.ids, np.flatnonzero(plain_ok))  # the same tracks kept
    err = np.median(np.linalg.norm(out.uv - truth[out.ids], axis=1))
    if on:
        assert err < 0.35 * np.median(np.linalg.norm(plain_uv[plain_ok] - truth[plain_ok], axis=1))
    else:
        np.testing.assert_array_equal(out.uv, plain_uv[plain_ok])


def test_on_a_shipped_scene_render_the_correction_removes_most_of_the_looming_error(short_street):
    """On kitti_urban as rendered (exact depth and poses): FAST corners of every 6th frame tracked by
    the front end's LK into the next frame, against their true matches. Where the depth changes by
    3 % or more per frame, the correction with the predicted warp (exact depth and motion here) cuts
    the median error by more than half (measured: 0.12-0.34 -> 0.05-0.11 px, docs/vo_config.md
    "Patch warp"); where it hardly changes it does no harm."""
    import cv2

    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.kitti_format import read_depth

    ds = open_sequence(short_street, "00")
    cam = ds.camera
    gt = read_kitti_poses(short_street / "poses" / "00.txt")
    cfg = FrontendConfig()
    errs, corr, growth = [], [], []
    for k in range(0, len(gt) - 1, 6):
        a, b = ds.load(k), ds.load(k + 1)
        depth = read_depth(short_street / "sequences" / "00" / "depth_0" / f"{k:06d}.png")
        uv = np.array([p.pt for p in cv2.FastFeatureDetector_create(20).detect(a.left)])
        h, w = a.left.shape
        uv = uv[(uv[:, 0] > 16) & (uv[:, 0] < w - 17) & (uv[:, 1] > 16) & (uv[:, 1] < h - 17)]
        iu, iv = uv[:, 0].astype(int), uv[:, 1].astype(int)
        patch = np.stack([depth[iv + dy, iu + dx] for dy in (-5, 0, 5) for dx in (-5, 0, 5)])
        z = depth[iv, iu]
        smooth = (patch.min(0) > 0) & (patch.max(0) - patch.min(0) < 0.02 * z) & (z < 60)
        uv, z = uv[smooth], z[smooth]
        T = np.linalg.inv(gt[k + 1]) @ gt[k]
        X = np.column_stack([(uv[:, 0] - cam.cx) / cam.fx * z, (uv[:, 1] - cam.cy) / cam.fy * z, z])
        Y = X @ T[:3, :3].T + T[:3, 3]
        truth = np.column_stack([cam.fx * Y[:, 0] / Y[:, 2] + cam.cx, cam.fy * Y[:, 1] / Y[:, 2] + cam.cy])
        p0, p1 = build_pyramid(a.left, cfg), build_pyramid(b.left, cfg)
        uv1, ok = track_points(p0, p1, uv, cfg, truth + 0.4)
        fixed = uv1 - warp_bias(a.left, uv, predicted_warps(cam, uv, z, T), 5)
        errs.append(np.linalg.norm(uv1 - truth, axis=1)[ok])
        corr.append(np.linalg.norm(fixed - truth, axis=1)[ok])
        growth.append((z / Y[:, 2] - 1.0)[ok])
    e, c, g = np.concatenate(errs), np.concatenate(corr), np.concatenate(growth)
    looming = np.abs(g) >= 0.03
    steady = np.abs(g) < 0.01
    assert looming.sum() > 100 and steady.sum() > 100
    assert np.median(e[looming]) > 0.08
    assert np.median(c[looming]) < 0.5 * np.median(e[looming])
    assert np.median(c[steady]) < np.median(e[steady]) + 0.005
