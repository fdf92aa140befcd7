"""Off-screen stereo rendering with pyrender on OSMesa: 8-bit gray images and planar z-depth.

One :class:`Renderer` per process: the OpenGL context, the scene and its nodes are created once; per
frame only the camera pose changes. Rendering is FLAT (unlit): a surface's gray level is its texture
value whatever the view, so brightness constancy holds exactly between frames and cameras (up to
texture filtering). Depth is pyrender's linearised depth buffer, i.e. planar z in the camera frame,
0 where no surface (or beyond ``zfar_m``).
"""

from __future__ import annotations

import logging
import os

import numpy as np

from synth.rig import T_world_camgl_from_camcv, pyrender_intrinsics
from synth.scene import CameraRig

log = logging.getLogger(__name__)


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


def pyrender_mesh(mesh):
    """One pyrender mesh (one draw call) for a trimesh mesh, unlit-ready.

    The material's base colour factor is 1 (trimesh's default material would scale textures by 0.4)
    and faces are double-sided, so the rendered gray level is exactly the texture value.
    """
    pyrender = import_pyrender()
    texture = _texture_of(mesh, pyrender)
    if texture is not None:
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], baseColorTexture=texture, doubleSided=True,
            metallicFactor=0.0, roughnessFactor=1.0,
        )
        uv = np.asarray(mesh.visual.uv, dtype=np.float32)
        primitive = pyrender.Primitive(
            positions=np.asarray(mesh.vertices, dtype=np.float32),
            indices=np.asarray(mesh.faces, dtype=np.uint32),
            texcoord_0=uv,
            material=material,
        )
    else:
        g = _face_gray(mesh)
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[g, g, g, 1.0], doubleSided=True, metallicFactor=0.0, roughnessFactor=1.0
        )
        primitive = pyrender.Primitive(
            positions=np.asarray(mesh.vertices, dtype=np.float32),
            indices=np.asarray(mesh.faces, dtype=np.uint32),
            material=material,
        )
    return pyrender.Mesh([primitive])


class Renderer:
    """A persistent off-screen renderer of ``meshes`` (trimesh, world frame) seen through ``rig``.

    ``render(T_world_cam)`` takes an OpenCV-axes camera pose and returns ``(gray, depth_m)``:
    (H, W) uint8 and (H, W) float32 planar depth in metres (0 = no surface).
    """

    def __init__(self, meshes, rig: CameraRig):
        pyrender = import_pyrender()
        self._pyrender = pyrender
        self.rig = rig
        self.width_px = int(rig.width_px)
        self.height_px = int(rig.height_px)
        self.scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[0.0, 0.0, 0.0])
        for mesh in meshes:
            self.scene.add(pyrender_mesh(mesh))
        fx, fy, cx, cy = pyrender_intrinsics(rig)
        camera = pyrender.IntrinsicsCamera(fx, fy, cx, cy, znear=float(rig.znear_m), zfar=float(rig.zfar_m))
        self.camera_node = self.scene.add(camera, pose=np.eye(4))
        self._flags = pyrender.RenderFlags.FLAT
        self._renderer = pyrender.OffscreenRenderer(self.width_px, self.height_px)
        log.debug("renderer: %d meshes, %dx%d", len(meshes), self.width_px, self.height_px)

    def render(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gray image (H, W) uint8 and planar depth (H, W) float32 metres of a camera at ``T_world_cam``
        (OpenCV axes)."""
        self.scene.set_pose(self.camera_node, T_world_camgl_from_camcv(T_world_cam))
        color, depth = self._renderer.render(self.scene, flags=self._flags)
        return rgb_to_gray(color), depth

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def rgb_to_gray(color: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W) uint8 (BT.601 weights; exact for gray input where R = G = B)."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2GRAY)
