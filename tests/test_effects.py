"""Image effects: off by default, seeded per frame, motion blur = the mean of sub-frame renders."""

from __future__ import annotations

import numpy as np

from synth.effects import (
    STREAM_NOISE_LEFT,
    STREAM_NOISE_RIGHT,
    any_image_effect,
    exposure_gain,
    finish_image,
    frame_rng,
    subframe_times_s,
    vignetting_map,
)
from synth.scene import EffectsSpec
from synth.testing import AcceleratingTrajectory, box_world, tiny_scene
from synth.writer import FrameRenderer


def test_all_effects_off_by_default_and_image_untouched():
    fx = EffectsSpec()
    assert not any_image_effect(fx)
    img = np.arange(64, dtype=np.uint8).reshape(8, 8)
    assert finish_image([img], fx, 1.0, None, None) is img
    np.testing.assert_array_equal(subframe_times_s(fx, 0.3), [0.3])


def test_frame_rng_is_per_frame_and_per_stream():
    a = frame_rng(7, 12, STREAM_NOISE_LEFT).standard_normal(5)
    np.testing.assert_array_equal(a, frame_rng(7, 12, STREAM_NOISE_LEFT).standard_normal(5))
    assert not np.allclose(a, frame_rng(7, 13, STREAM_NOISE_LEFT).standard_normal(5))
    assert not np.allclose(a, frame_rng(7, 12, STREAM_NOISE_RIGHT).standard_normal(5))
    assert not np.allclose(a, frame_rng(8, 12, STREAM_NOISE_LEFT).standard_normal(5))


def test_exposure_ramp_and_subframe_times():
    fx = EffectsSpec(exposure_change_start_s=1.0, exposure_change_duration_s=2.0, exposure_change_gain=0.5)
    assert exposure_gain(fx, 0.99) == 1.0
    assert abs(exposure_gain(fx, 2.0) - 0.75) < 1e-12
    assert exposure_gain(fx, 3.5) == 0.5
    step = EffectsSpec(exposure_change_start_s=1.0, exposure_change_gain=2.0)
    assert exposure_gain(step, 0.9) == 1.0 and exposure_gain(step, 1.0) == 2.0
    blur = EffectsSpec(motion_blur_exposure_s=0.02, motion_blur_subframes=4)
    t = subframe_times_s(blur, 1.0)
    np.testing.assert_allclose(t, [0.9925, 0.9975, 1.0025, 1.0075])
    assert abs(t.mean() - 1.0) < 1e-12  # the frame time is mid-exposure


def test_vignetting_map():
    scene = tiny_scene(width_px=64, height_px=48)
    v = vignetting_map(EffectsSpec(vignetting_strength=0.3), scene.rig)
    assert v.shape == (48, 64) and v.dtype == np.float32
    assert abs(v.min() - 0.7) < 1e-6 and v.max() <= 1.0 and v.max() > 0.999
    # darker away from the principal point, symmetric about it
    cy, cx = int(round(scene.rig.cy_px)), int(round(scene.rig.cx_px))
    assert v[cy, cx] > v[cy, 2] and v[cy, cx] > v[2, cx]
    assert vignetting_map(EffectsSpec(), scene.rig) is None


def test_sensor_noise_statistics_and_gain():
    fx = EffectsSpec(noise_std_dn=3.0, exposure_change_gain=0.5)
    img = np.full((200, 200), 120, np.uint8)
    out = finish_image([img], fx, 5.0, frame_rng(1, 0, STREAM_NOISE_LEFT), None)
    assert abs(out.astype(float).mean() - 60.0) < 0.2
    assert abs(out.astype(float).std() - 3.0) < 0.15
    again = finish_image([img], fx, 5.0, frame_rng(1, 0, STREAM_NOISE_LEFT), None)
    np.testing.assert_array_equal(out, again)


def test_motion_blur_is_the_mean_of_subframe_renders():
    """Blurred frame == average of renders at the sub-frame poses (rendered independently here), and
    it differs from the sharp frame: blur comes from motion, not a global smear."""
    world, traj = box_world(1), AcceleratingTrajectory(v0_mps=8.0)
    fx = EffectsSpec(motion_blur_exposure_s=0.03, motion_blur_subframes=4)
    scene = tiny_scene(width_px=160, height_px=64, lidar=False, effects=fx)
    sharp_scene = tiny_scene(width_px=160, height_px=64, lidar=False)
    fr = FrameRenderer(scene, world, traj)
    sharp = FrameRenderer(sharp_scene, world, traj)
    try:
        frame = fr.render_frame(3)
        t = subframe_times_s(fx, 0.3)
        subs = []
        for T_world_body in traj.poses_at(t):
            subs.append(sharp.renderer.render(T_world_body @ scene.rig.T_body_cam0)[0].astype(np.float32))
        expected = np.clip(np.rint(np.mean(subs, axis=0)), 0, 255).astype(np.uint8)
        assert np.abs(frame.left.astype(int) - expected.astype(int)).max() <= 1
        sharp_frame = sharp.render_frame(3)
        assert np.abs(frame.left.astype(int) - sharp_frame.left.astype(int)).mean() > 1.0
        # depth (and pose) at the frame time, mid-exposure: identical to the sharp frame's depth
        np.testing.assert_array_equal(frame.depth_m, sharp_frame.depth_m)
    finally:
        fr.close()
        sharp.close()


def test_supersampled_frame_is_the_box_mean_of_a_render_at_n_times_the_size():
    """``effects.supersample`` 3: the frame's image is the rounded mean of each 3 x 3 block of a render
    at 3x the resolution (focal length and principal point scaled about the pixel corners), computed
    here independently; the depth is the one-sample render's at the pixels' centres (to a few steps
    of the depth buffer: tests/test_render.py holds both to the exact depth); edges are antialiased,
    so the images differ where the scene has edges."""
    from synth.scene import CameraRig

    world, traj = box_world(2), AcceleratingTrajectory(v0_mps=8.0)
    scene = tiny_scene(width_px=160, height_px=64, lidar=False, effects=EffectsSpec(supersample=3))
    sharp_scene = tiny_scene(width_px=160, height_px=64, lidar=False)
    assert any_image_effect(scene.effects) and not any_image_effect(sharp_scene.effects)
    r = sharp_scene.rig
    big_rig = CameraRig(width_px=3 * r.width_px, height_px=3 * r.height_px, fx_px=3 * r.fx_px,
                        fy_px=3 * r.fy_px, cx_px=3 * r.cx_px + 1.0, cy_px=3 * r.cy_px + 1.0,
                        baseline_m=r.baseline_m, T_body_cam0=r.T_body_cam0, znear_m=r.znear_m,
                        zfar_m=r.zfar_m)
    fr, sharp = FrameRenderer(scene, world, traj), FrameRenderer(sharp_scene, world, traj)
    from synth.render import Renderer

    big = Renderer(world.render_meshes, big_rig, cull_back_faces=True)
    try:
        frame, sharp_frame = fr.render_frame(4), sharp.render_frame(4)
        T_world_cam0 = traj.pose_at(0.4) @ r.T_body_cam0
        hi, _ = big.render(T_world_cam0)
        expected = np.rint(hi.reshape(64, 3, 160, 3).astype(np.float32).mean(axis=(1, 3)))
        assert frame.left.dtype == np.uint8
        assert np.abs(frame.left.astype(int) - expected.astype(int)).max() <= 1
        assert (frame.left != sharp_frame.left).mean() > 0.01
        both = (frame.depth_m > 0) & (sharp_frame.depth_m > 0)
        assert both.mean() > 0.5 and ((frame.depth_m > 0) == (sharp_frame.depth_m > 0)).all()
        z = sharp_frame.depth_m[both]
        step = z * z / (r.znear_m * 2.0**24)  # the 24-bit depth buffer's step at z
        # the same point, rasterised on another grid: its depth rounds differently by a few steps
        assert (np.abs(frame.depth_m[both] - z) <= 4 * step + 1e-6).all()
    finally:
        fr.close()
        sharp.close()
        big.close()
