"""Off-screen stereo rendering with pyrender on OSMesa: 8-bit gray images and planar z-depth.

One :class:`Renderer` per process: the OpenGL context, the scene and its nodes are created once; per
frame only the camera pose changes. Rendering is FLAT (unlit): a surface's gray level is its texture
value whatever the view, so brightness constancy holds exactly between frames and cameras (up to
texture filtering). Depth is the linearised depth buffer, i.e. planar z in the camera frame, 0
where no surface (or beyond ``zfar_m``). OSMesa's depth buffer has 24 bits, so depth resolves about
``z^2 / (znear_m * 2^24)``: with znear 0.1 m, 0.06 mm at 10 m, 1.5 mm at 50 m, 6 mm at 100 m (the
depth PNG's own step is 3.9 mm); a larger znear_m buys precision far away.
No anti-aliasing: OSMesa renders single-sampled; textures are mip-mapped (trilinear).

Draw order is ours and fixed: the meshes are drawn in the order given (``draw_order``, by default the
list order), not in pyrender's (which sorts by the distance of each node's origin, here all at the
world origin, and so falls back on the order of a set of objects, which changes from process to
process). The world is built so that the image does not depend on that order either: no two meshes
meet where the depth buffer cannot tell them apart (``synth.world``: objects stand ``contact_gap_m``
above what carries them; ``draw_order_differences`` measures it).
"""

from __future__ import annotations

import logging
import os

import numpy as np

from synth.rig import T_world_camgl_from_camcv, pyrender_intrinsics
from synth.scene import CameraRig

log = logging.getLogger(__name__)

DEPTH_BUFFER_BITS = 24
"""OSMesa's depth buffer (``GL_DEPTH_BITS``): window depth steps of 2**-24."""


def depth_step_m(z_m, znear_m: float, zfar_m: float):
    """The depth buffer's resolution at planar depth ``z_m``: the change of z that moves the window
    depth ``d = f (z - n) / (z (f - n))`` by one step of 2**-24, ``z^2 (f - n) / (n f 2^24)``."""
    z = np.asarray(z_m, dtype=float)
    return z * z * (zfar_m - znear_m) / (znear_m * zfar_m * 2.0**DEPTH_BUFFER_BITS)


def import_pyrender():
    """Import pyrender with OSMesa as the default platform (set before OpenGL is first imported)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    import pyrender

    return pyrender


def _texture_of(mesh, pyrender):
    """A pyrender texture (repeat wrap, trilinear mipmaps) from a trimesh TextureVisuals, or None."""
    visual = getattr(mesh, "visual", None)
    if visual is None or getattr(visual, "kind", None) != "texture" or visual.uv is None:
        return None
    material = visual.material
    image = getattr(material, "image", None)
    if image is None:
        image = getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[..., :3]
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    sampler = pyrender.Sampler(
        magFilter=pyrender.constants.GLTF.LINEAR,
        minFilter=pyrender.constants.GLTF.LINEAR_MIPMAP_LINEAR,
        wrapS=pyrender.constants.GLTF.REPEAT,
        wrapT=pyrender.constants.GLTF.REPEAT,
    )
    return pyrender.Texture(source=np.ascontiguousarray(arr, dtype=np.uint8), source_channels="RGB",
                            sampler=sampler)


def _face_gray(mesh) -> float:
    """Uniform gray level in [0, 1] of an untextured mesh (its main face colour, else mid-gray)."""
    visual = getattr(mesh, "visual", None)
    try:
        colors = np.asarray(visual.face_colors, dtype=float)
        if colors.size:
            rgb = colors[:, :3].mean(axis=0) / 255.0
            return float(rgb @ np.array([0.299, 0.587, 0.114]))
    except (AttributeError, ValueError):
        pass
    return 0.5


def pyrender_mesh(mesh, double_sided: bool = True, reverse_faces: bool = False):
    """One pyrender mesh (one draw call) for a trimesh mesh, unlit-ready.

    The material's base colour factor is 1 (trimesh's default material would scale textures by 0.4),
    so the rendered gray level is exactly the texture value. Faces are double-sided unless
    ``double_sided`` is False: then back faces (clockwise as seen) are culled. ``reverse_faces``
    draws the triangles in the opposite order (for ``draw_order_differences``).
    """
    pyrender = import_pyrender()
    texture = _texture_of(mesh, pyrender)
    faces = np.asarray(mesh.faces, dtype=np.uint32)
    if reverse_faces:
        faces = np.ascontiguousarray(faces[::-1])
    if texture is not None:
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], baseColorTexture=texture, doubleSided=double_sided,
            metallicFactor=0.0, roughnessFactor=1.0,
        )
        uv = np.asarray(mesh.visual.uv, dtype=np.float32)
        primitive = pyrender.Primitive(
            positions=np.asarray(mesh.vertices, dtype=np.float32),
            indices=faces,
            texcoord_0=uv,
            material=material,
        )
    else:
        g = _face_gray(mesh)
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[g, g, g, 1.0], doubleSided=double_sided, metallicFactor=0.0, roughnessFactor=1.0
        )
        primitive = pyrender.Primitive(
            positions=np.asarray(mesh.vertices, dtype=np.float32),
            indices=faces,
            material=material,
        )
    return pyrender.Mesh([primitive])


class Renderer:
    """A persistent off-screen renderer of ``meshes`` (trimesh, world frame) seen through ``rig``.

    ``render(T_world_cam)`` takes an OpenCV-axes camera pose and returns ``(gray, depth_m)``:
    (H, W) uint8 (float32 gray levels with ``supersample`` > 1) and (H, W) float32 planar depth in
    metres (0 = no surface). The meshes are drawn in
    the order of ``draw_order`` (indices into ``meshes``; default: their list order), every frame.
    ``reverse_faces``: each mesh's triangles in the opposite order (for the diagnostic below).
    ``cull_back_faces``: draw only the front of each face (counter-clockwise as seen), for meshes
    whose faces all face the free space (``synth.world``): a face seen from behind is then hidden
    behind a front face anyway, and leaving it out keeps it from tying in depth with that face at
    their common edge (a roof seen from below, by the top of its wall).
    """

    def __init__(self, meshes, rig: CameraRig, draw_order=None, *, cull_back_faces: bool = False,
                 reverse_faces: bool = False, supersample: int = 1):
        pyrender = import_pyrender()
        self._pyrender = pyrender
        self.rig = rig
        self.width_px = int(rig.width_px)
        self.height_px = int(rig.height_px)
        self.supersample = int(supersample)
        if self.supersample < 1 or self.supersample % 2 == 0:
            raise ValueError(f"supersample must be odd and >= 1, got {supersample}")
        self.scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[0.0, 0.0, 0.0])
        nodes = [self.scene.add(pyrender_mesh(m, not cull_back_faces, reverse_faces)) for m in meshes]
        fx, fy, cx, cy = pyrender_intrinsics(rig, self.supersample)
        camera = pyrender.IntrinsicsCamera(fx, fy, cx, cy, znear=float(rig.znear_m), zfar=float(rig.zfar_m))
        self.camera_node = self.scene.add(camera, pose=np.eye(4))
        self._flags = pyrender.RenderFlags.FLAT
        n = self.supersample
        self._renderer = pyrender.OffscreenRenderer(self.width_px * n, self.height_px * n)
        self._gray_textures = all(_is_gray(m) for m in meshes)
        self._platform = self._renderer._platform
        self._inner = self._renderer._renderer
        self.set_draw_order(range(len(nodes)) if draw_order is None else draw_order, nodes)
        # OSMesa renders into its own buffer, which render() reads directly; other platforms (EGL)
        # render into pyrender's framebuffer objects and go through pyrender's own read-back
        self._osmesa = not self._platform.supports_framebuffers()
        if not self._osmesa:  # pragma: no cover - the tests run on OSMesa
            log.warning("pyrender platform %s: using pyrender's read-back (slower; tested on OSMesa only)",
                        type(self._platform).__name__)
        log.debug("renderer: %d meshes, %dx%d", len(meshes), self.width_px, self.height_px)

    def set_draw_order(self, order, nodes=None) -> None:
        """Draw the meshes in ``order`` (a permutation of their indices) from the next frame on.

        Replaces pyrender's ``Renderer._sorted_mesh_nodes`` (distance of each node's origin from the
        camera, ties in the order of a set) on this renderer's instance: every pass (colour, depth)
        draws the same fixed list."""
        if nodes is None:
            nodes = self._nodes
        order = [int(i) for i in order]
        if sorted(order) != list(range(len(nodes))):
            raise ValueError(f"draw order {order} is not a permutation of 0..{len(nodes) - 1}")
        self._nodes = list(nodes)
        drawn = [self._nodes[i] for i in order]
        self._inner._sorted_mesh_nodes = lambda scene: drawn

    def render(self, T_world_cam: np.ndarray, *, depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Gray image (H, W) uint8 and planar depth (H, W) float32 metres (0 = no surface; None when
        ``depth`` is False) of a camera at ``T_world_cam`` (OpenCV axes).

        Does what ``pyrender.OffscreenRenderer.render`` does on OSMesa (draw into the OSMesa buffer,
        read it back) but reads one channel when every texture is gray (R = G = B) and the depth
        buffer only when asked for. tests/test_render.py checks the output against the geometry.

        With ``supersample`` n > 1 the image is rendered n times larger in each axis (``pyrender_intrinsics``)
        and each pixel is the mean of its n x n samples, returned as float32 (the caller quantises
        once, after the other effects); the depth is that of each pixel's centre sample (n is odd),
        the point that a render without supersampling samples.
        """
        self.scene.set_pose(self.camera_node, T_world_camgl_from_camcv(T_world_cam))
        n = self.supersample
        if not self._osmesa:  # pragma: no cover
            color, z = self._renderer.render(self.scene, flags=self._flags)
            gray, z = rgb_to_gray(color), (centre_samples(z, n) if depth else None)
        else:
            gray, z = self._render_osmesa(depth)
        if n == 1:
            return gray, z
        h, w = self.height_px, self.width_px
        return gray.reshape(h, n, w, n).mean(axis=(1, 3), dtype=np.float32), z

    def _render_osmesa(self, depth: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Gray (uint8) of the whole OpenGL image and planar depth at the pixels' centre samples (or
        None), on OSMesa."""
        from OpenGL import GL

        n = self.supersample
        w, h = self.width_px * n, self.height_px * n
        self._platform.make_current()
        try:
            self._inner.viewport_width, self._inner.viewport_height = w, h
            self._inner.render(self.scene, self._flags)
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, 0)
            GL.glReadBuffer(GL.GL_FRONT)
            GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
            if self._gray_textures:
                buf = GL.glReadPixels(0, 0, w, h, GL.GL_RED, GL.GL_UNSIGNED_BYTE)
                gray = np.ascontiguousarray(np.frombuffer(buf, dtype=np.uint8).reshape(h, w)[::-1])
            else:
                buf = GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
                gray = rgb_to_gray(np.frombuffer(buf, dtype=np.uint8).reshape(h, w, 3)[::-1])
            z = None
            if depth:
                buf = GL.glReadPixels(0, 0, w, h, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
                window_z = centre_samples(np.frombuffer(buf, dtype=np.float32).reshape(h, w)[::-1], n)
                z = linear_depth(window_z, self.rig.znear_m, self.rig.zfar_m)
        finally:
            self._platform.make_uncurrent()
        return gray, z

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def centre_samples(image: np.ndarray, n: int) -> np.ndarray:
    """The centre sample of each n x n block of ``image`` (n odd): a supersampled image's values at
    the pixels' centres; ``image`` itself for n = 1."""
    if n == 1:
        return image
    return np.ascontiguousarray(image[n // 2::n, n // 2::n])


def linear_depth(window_z: np.ndarray, znear_m: float, zfar_m: float) -> np.ndarray:
    """OpenGL window depth in [0, 1] of a perspective projection -> planar z in metres (float32);
    1 (the cleared far plane: no surface) -> 0. ``z = n f / (f - d (f - n))``."""
    n, f = np.float32(znear_m), np.float32(zfar_m)
    d = np.asarray(window_z, dtype=np.float32)
    z = np.multiply(d, n - f)  # in place from here on: one temporary instead of four
    z += f
    np.divide(n * f, z, out=z)
    z[d >= np.float32(1.0)] = 0.0
    return z


def _is_gray(mesh) -> bool:
    """True when the mesh renders gray: a texture with R = G = B, or no texture (a gray factor)."""
    visual = getattr(mesh, "visual", None)
    if visual is None or getattr(visual, "kind", None) != "texture":
        return True
    image = getattr(visual.material, "image", None)
    if image is None:
        image = getattr(visual.material, "baseColorTexture", None)
    if image is None:
        return True
    arr = np.asarray(image)
    return arr.ndim == 2 or arr.shape[2] == 1 or bool(
        np.array_equal(arr[..., 0], arr[..., 1]) and np.array_equal(arr[..., 0], arr[..., 2])
    )


def rgb_to_gray(color: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W) uint8 (BT.601 weights; exact for gray input where R = G = B)."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2GRAY)


def draw_order_differences(meshes, rig: CameraRig, T_world_cams, *,
                           cull_back_faces: bool = True) -> np.ndarray:
    """Pixels that change when everything is drawn in the opposite order, per camera pose: (n,) int.

    The second render draws the meshes in reverse order and the triangles of each in reverse order,
    which swaps every pair of triangles, of one mesh or of two: a pixel where any two triangles tie
    in the depth buffer (whichever is drawn first wins it) differs between the two renders; 0
    everywhere means the images do not depend on the draw order."""
    out = []
    backward = list(range(len(meshes)))[::-1]
    with Renderer(meshes, rig, cull_back_faces=cull_back_faces) as r, \
            Renderer(meshes, rig, backward, cull_back_faces=cull_back_faces, reverse_faces=True) as r_back:
        for T in T_world_cams:
            a, _ = r.render(T, depth=False)
            b, _ = r_back.render(T, depth=False)
            out.append(int(np.count_nonzero(a != b)))
    return np.array(out, dtype=int)
