"""pyrender through synth.render follows OpenCV's camera convention to a hundredth of a pixel.

Ground truth by construction: markers and planes placed in 3-D, rendered with asymmetric camera
poses (rotated about all three axes, translated), compared with K [R | t] and with Embree ray casts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from synth.render import Renderer
from synth.rig import camera_poses, projection_matrices
from synth.scene import CameraRig
from vo.geometry import inv_T, make_T, so3_exp, transform_points

W_PX, H_PX = 200, 150


def make_rig() -> CameraRig:
    # deliberately non-square pixels and a principal point off the image centre
    T_body_cam0 = make_T(so3_exp([0.1, -0.2, 0.05]) @ np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]]).T,
                         [0.3, -0.1, 1.2])
    return CameraRig(width_px=W_PX, height_px=H_PX, fx_px=120.0, fy_px=131.0, cx_px=97.3, cy_px=71.6,
                     baseline_m=0.4, T_body_cam0=T_body_cam0, znear_m=0.1, zfar_m=200.0)


T_WORLD_BODY = make_T(so3_exp([0.3, -0.25, 0.7]), [2.5, -1.3, 0.4])


def gaussian_texture(n: int = 32) -> Image.Image:
    i = np.arange(n) + 0.5 - n / 2
    g = np.exp(-(i[:, None] ** 2 + i[None, :] ** 2) / (2 * (n / 8) ** 2))
    return Image.fromarray(np.rint(255 * g).astype(np.uint8)).convert("RGB")


def marker(T_world_cam: np.ndarray, center_cam: np.ndarray, half_px: float, fx_px: float) -> trimesh.Trimesh:
    """A square facing the camera (fronto-parallel, so its image is an axis-aligned square) carrying a
    symmetric Gaussian blob whose intensity centroid is the projection of ``center_cam``."""
    half_m = half_px / fx_px * center_cam[2]
    c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * half_m
    V_cam = np.column_stack([center_cam[0] + c[:, 0], center_cam[1] + c[:, 1], np.full(4, center_cam[2])])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    visual = trimesh.visual.TextureVisuals(uv=uv, image=gaussian_texture())
    return trimesh.Trimesh(transform_points(T_world_cam, V_cam), [[0, 1, 2], [0, 2, 3]], visual=visual,
                           process=False)


def centroids(gray: np.ndarray, boxes: list[tuple[int, int, int, int]]) -> np.ndarray:
    out = []
    for u0, u1, v0, v1 in boxes:
        g = gray[v0:v1, u0:u1].astype(float)
        v, u = np.mgrid[v0:v1, u0:u1]
        out.append([(g * u).sum() / g.sum(), (g * v).sum() / g.sum()])
    return np.array(out)


@pytest.mark.parametrize("supersample", [1, 3])
@pytest.mark.parametrize("camera", [0, 1])
def test_marker_lands_where_K_R_t_projects_it(camera, supersample):
    rig = make_rig()
    T_world_cam0, T_world_cam1 = camera_poses(rig, T_WORLD_BODY)
    T_world_cam = T_world_cam1 if camera == 1 else T_world_cam0
    # marker centres given in camera `camera`'s frame, spread over the image, at different depths
    pix = np.array([[41.37, 37.81], [152.62, 40.13], [47.9, 108.55], [158.21, 111.04], [101.5, 74.3]])
    depth_m = np.array([3.0, 4.0, 2.5, 5.5, 7.25])
    centers_cam = depth_m[:, None] * np.column_stack([pix, np.ones(len(pix))]) @ np.linalg.inv(rig.K).T
    half_px = 12.0
    meshes = [marker(T_world_cam, c, half_px, rig.fx_px) for c in centers_cam]
    # expected pixels from the calibration of camera 0: P0 or P1 applied to points in camera 0's frame
    P0, P1 = projection_matrices(rig)
    P = P1 if camera == 1 else P0
    X_cam0 = transform_points(inv_T(T_world_cam0) @ T_world_cam, centers_cam)
    x = np.column_stack([X_cam0, np.ones(len(X_cam0))]) @ P.T
    expected_px = x[:, :2] / x[:, 2:]
    assert np.all((expected_px > half_px + 2) & (expected_px < np.array([W_PX, H_PX]) - half_px - 2))
    with Renderer(meshes, rig, supersample=supersample) as r:
        gray, _ = r.render(T_world_cam)
    assert gray.dtype == (np.uint8 if supersample == 1 else np.float32)
    boxes = [(int(u) - 20, int(u) + 21, int(v) - 20, int(v) + 21) for u, v in expected_px]
    got_px = centroids(gray, boxes)
    err_px = np.abs(got_px - expected_px)
    assert gray.max() > 200, "the markers were not rendered at full brightness (material scaling?)"
    assert err_px.max() < 0.01, f"marker centroids off by {err_px.max():.4f} px:\n{got_px - expected_px}"


@pytest.mark.parametrize("supersample", [1, 3])
def test_half_pixel_slip_would_be_caught(supersample):
    """The same measurement on a renderer that ignores the half-pixel shift sees ~0.5 px: the test
    above is sensitive to exactly the bug it guards against. Supersampled, the slip is a half sample
    not scaled with the image: (n - 1) / (2 n) px, a third of a pixel at n = 3."""
    rig = make_rig()
    T_world_cam0, _ = camera_poses(rig, T_WORLD_BODY)
    center = np.array([0.3, -0.2, 3.0])
    meshes = [marker(T_world_cam0, center, 12.0, rig.fx_px)]
    expected = rig.K @ center
    expected = expected[:2] / expected[2]
    import synth.render as render_mod

    if supersample == 1:
        wrong = lambda r, n: (r.fx_px, r.fy_px, r.cx_px, r.cy_px)  # noqa: E731  (OpenGL's own convention)
    else:
        wrong = lambda r, n: (n * r.fx_px, n * r.fy_px, n * r.cx_px + 0.5, n * r.cy_px + 0.5)  # noqa: E731
    original = render_mod.pyrender_intrinsics
    render_mod.pyrender_intrinsics = wrong
    try:
        with Renderer(meshes, rig, supersample=supersample) as r:
            gray, _ = r.render(T_world_cam0)
    finally:
        render_mod.pyrender_intrinsics = original
    u, v = expected.astype(int)
    got = centroids(gray, [(u - 24, u + 25, v - 24, v + 25)])[0]
    slip = -0.5 if supersample == 1 else -(supersample - 1) / (2 * supersample)
    np.testing.assert_allclose(got - expected, [slip, slip], atol=0.02)


def _plane_scene(T_world_cam, normal_cam, offset_m):
    """A large quad on the plane n . X = d (camera frame), and the exact depth of every pixel centre."""
    n = np.asarray(normal_cam, float)
    n /= np.linalg.norm(n)
    a = np.cross(n, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    p0 = n * offset_m
    corners = np.array([p0 + 30 * (sa * a + sb * b) for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    mesh = trimesh.Trimesh(transform_points(T_world_cam, corners), [[0, 1, 2], [0, 2, 3]], process=False)
    return mesh, n


@pytest.mark.parametrize("supersample", [1, 3])
@pytest.mark.parametrize("normal_cam", [[0.45, 0.0, -1.0], [0.0, -0.5, -1.0], [-0.3, 0.35, -1.0]])
def test_depth_of_tilted_planes_is_exact_at_pixel_centres(normal_cam, supersample):
    """A tilted plane's depth changes ~1 cm per pixel here, so a half-pixel slip shows as ~5 mm (a
    third of a pixel, 3 mm, with the centre sample of a 3 x 3 supersampled render taken off by one)."""
    rig = make_rig()
    T_world_cam0, _ = camera_poses(rig, T_WORLD_BODY)
    offset = -3.0
    mesh, n = _plane_scene(T_world_cam0, normal_cam, offset)
    with Renderer([mesh], rig, supersample=supersample) as r:
        _, depth = r.render(T_world_cam0)
    v, u = np.mgrid[0:H_PX, 0:W_PX]
    rays = np.stack([(u - rig.cx_px) / rig.fx_px, (v - rig.cy_px) / rig.fy_px, np.ones_like(u, float)], -1)
    z_true = offset / (rays @ n)  # n . (z r) = d
    valid = (z_true > 0) & (z_true < 150)
    assert valid.mean() > 0.95 and (depth[valid] > 0).all()
    grad = np.hypot(*np.gradient(z_true))
    assert np.median(grad[valid]) > 0.005, "plane not tilted enough to detect a half-pixel slip"
    err = np.abs(depth - z_true)[valid]
    assert err.max() < 1e-3, f"depth off by up to {err.max() * 1000:.2f} mm"


@pytest.mark.parametrize("supersample", [1, 5])
def test_supersampled_pixel_is_the_covered_fraction_of_its_area(supersample):
    """A white plane whose vertical edge sits at u0 (OpenCV pixels, not on a pixel boundary) on black:
    each pixel of the edge's column is white by the fraction of its area [u - 0.5, u + 0.5) right of
    u0, to within the half sample (0.5 / n) that n samples across a pixel leave; without
    supersampling the pixel is all or nothing (its centre decides)."""
    rig = make_rig()
    T_world_cam0, _ = camera_poses(rig, T_WORLD_BODY)
    z, u0 = 4.0, 91.37
    x0 = (u0 - rig.cx_px) / rig.fx_px * z
    corners = np.array([[x0, -9.0, z], [x0 + 20.0, -9.0, z], [x0 + 20.0, 9.0, z], [x0, 9.0, z]])
    plane = trimesh.Trimesh(transform_points(T_world_cam0, corners), [[0, 1, 2], [0, 2, 3]], process=False)
    plane.visual.face_colors = [255, 255, 255, 255]
    with Renderer([plane], rig, supersample=supersample) as r:
        gray, depth = r.render(T_world_cam0)
    u = np.arange(W_PX)
    frac = np.clip(u + 0.5 - u0, 0.0, 1.0)
    rows = slice(10, H_PX - 10)
    got = np.asarray(gray, float)[rows] / 255.0
    err = np.abs(got - frac[None, :])
    assert err.max() <= 0.5 / supersample + 1e-6, f"coverage off by up to {err.max():.3f}"
    edge = int(np.floor(u0 + 0.5))
    assert 0.0 < frac[edge] < 1.0
    if supersample == 1:
        assert set(np.unique(got[:, edge]).tolist()) <= {0.0, 1.0}
    else:  # pixel 91 is [90.5, 91.5), its samples at 90.6, 90.8, ..., 91.4: one of them right of 91.37
        np.testing.assert_allclose(got[:, edge], 1 / 5, atol=1e-6)
    np.testing.assert_array_equal(depth[rows, edge + 1:] > 0, True)
    np.testing.assert_array_equal(depth[rows, :edge] > 0, False)


@pytest.mark.parametrize("supersample", [1, 3])
def test_depth_agrees_with_embree_ray_cast_on_a_box_world(supersample):
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    rig = make_rig()
    T_world_cam0, _ = camera_poses(rig, T_WORLD_BODY)
    rng = np.random.default_rng(3)
    boxes = []
    for _ in range(12):
        center_cam = np.array([rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(4, 15)])
        T = T_world_cam0 @ make_T(so3_exp(rng.normal(size=3)), center_cam)
        boxes.append(trimesh.creation.box(extents=rng.uniform(0.5, 2.0, size=3), transform=T))
    world = trimesh.util.concatenate(boxes)
    with Renderer([world], rig, supersample=supersample) as r:
        _, depth = r.render(T_world_cam0)
    v, u = np.mgrid[0:H_PX, 0:W_PX]
    rays_cam = np.stack([(u - rig.cx_px) / rig.fx_px, (v - rig.cy_px) / rig.fy_px, np.ones(u.shape)], -1)
    rays_cam = rays_cam.reshape(-1, 3)
    dirs = rays_cam / np.linalg.norm(rays_cam, axis=1, keepdims=True)
    dirs_world = dirs @ T_world_cam0[:3, :3].T
    origins = np.repeat(T_world_cam0[:3, 3][None], len(dirs), axis=0)
    loc, idx_ray, _ = RayMeshIntersector(world).intersects_location(origins, dirs_world, multiple_hits=False)
    z_cast = np.zeros(len(dirs))
    z_cast[idx_ray] = transform_points(inv_T(T_world_cam0), loc)[:, 2]
    z_cast = z_cast.reshape(H_PX, W_PX)
    hit = z_cast > 0
    assert hit.mean() > 0.2
    np.testing.assert_array_equal(depth[~hit], 0.0)  # no surface -> 0
    # away from depth edges (where a pixel centre may fall either side of a silhouette)
    from scipy.ndimage import maximum_filter, minimum_filter

    smooth = hit & (maximum_filter(z_cast, 3) - minimum_filter(z_cast, 3) < 0.2)
    err = np.abs(depth - z_cast)[smooth]
    assert smooth.sum() > 1000
    assert np.percentile(err, 99.9) < 2e-3 and np.median(err) < 3e-4, (
        f"depth vs ray cast: median {np.median(err) * 1e3:.3f} mm, max {err.max() * 1e3:.3f} mm"
    )


def test_flat_rendering_is_view_independent():
    """The gray level of a textured surface does not depend on the viewing direction (no lighting)."""
    rig = make_rig()
    T_world_cam0, _ = camera_poses(rig, T_WORLD_BODY)
    tex = Image.fromarray(np.full((8, 8), 137, np.uint8)).convert("RGB")
    T_world_box = T_world_cam0 @ make_T(so3_exp([0.4, 0.5, 0.1]), [0, 0, 6])
    box = trimesh.creation.box(extents=[2, 2, 2], transform=T_world_box)
    uv = np.random.default_rng(0).uniform(size=(len(box.vertices), 2))
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=tex)
    with Renderer([box], rig) as r:
        gray, depth = r.render(T_world_cam0)
    assert set(np.unique(gray[depth > 0]).tolist()) == {137}


def test_draw_order_is_ours_and_fixed():
    """Two meshes in the same place: the one drawn first wins every tied pixel, in the order we give
    (pyrender's own order falls back on a set, which changes from process to process)."""
    rig = make_rig()
    T_world_cam0, _ = camera_poses(rig, T_WORLD_BODY)

    def square(gray: int) -> trimesh.Trimesh:
        m = trimesh.creation.box(extents=[3, 3, 0.01], transform=T_world_cam0 @ make_T(np.eye(3), [0, 0, 6]))
        m.visual.face_colors = [gray, gray, gray, 255]
        return m

    meshes = [square(60), square(200)]
    with Renderer(meshes, rig) as r:
        first, _ = r.render(T_world_cam0)
        r.set_draw_order([1, 0])
        second, _ = r.render(T_world_cam0)
        with pytest.raises(ValueError, match="permutation"):
            r.set_draw_order([0, 0])
    covered = first > 0
    assert covered.mean() > 0.1
    assert np.all(first[covered] == 60) and np.all(second[covered] == 200)


@pytest.mark.parametrize("name", ["kitti_urban", "indoor_handheld"])
def test_shipped_scenes_do_not_depend_on_the_draw_order(name):
    """Every pair of triangles drawn both ways round (meshes and the triangles in each forward, then
    backward) gives the same images at full resolution over the whole path: no two surfaces tie in
    the depth buffer where they are seen."""
    from synth.render import draw_order_differences
    from synth.scene import load_scene
    from synth.writer import build_world_and_trajectory

    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / f"{name}.yaml")
    world, trajectory = build_world_and_trajectory(scene)
    assert len(world.render_meshes) <= 8
    times_s = scene.frame_times_s()[np.linspace(0, scene.frames - 1, 16).round().astype(int)]
    T0, T1 = camera_poses(scene.rig, trajectory.poses_at(times_s))
    diff = draw_order_differences(world.render_meshes, scene.rig, np.concatenate([T0, T1]))
    assert diff.sum() == 0, f"{diff.sum()} pixels in {np.count_nonzero(diff)} of {diff.size} images differ"
