"""Image effects: motion blur from sub-frame poses, exposure change, vignetting, sensor noise.

Each is off by default (see :class:`synth.scene.EffectsSpec`). Randomness is drawn per frame from
``np.random.default_rng([seed, frame_index, stream])`` so that any frame can be rendered alone (by a
worker process, or when resuming) and still gives the same bytes.

Timing: frame i is exposed over ``[t_i - e/2, t_i + e/2]`` (e = ``motion_blur_exposure_s``), so the
frame time t_i = i / rate_hz is mid-exposure; depth, LIDAR and ground-truth poses are at t_i.

Order (a physical camera's): scene radiance averaged over each pixel's area (``supersample``, done
by ``synth.render.Renderer``) and over the shutter (blur) -> exposure gain -> vignetting (lens
falloff) -> sensor noise -> 8-bit quantisation.
"""

from __future__ import annotations

import numpy as np

from synth.scene import CameraRig, EffectsSpec

STREAM_NOISE_LEFT = 1
STREAM_NOISE_RIGHT = 2
STREAM_LIDAR = 3


def frame_rng(seed: int, frame_index: int, stream: int) -> np.random.Generator:
    """The random generator of one frame and one purpose (independent of every other frame)."""
    return np.random.default_rng([int(seed), int(frame_index), int(stream)])


def any_image_effect(effects: EffectsSpec) -> bool:
    return bool(
        effects.noise_std_dn > 0
        or effects.exposure_change_gain != 1.0
        or effects.motion_blur_exposure_s > 0
        or effects.vignetting_strength > 0
        or effects.supersample > 1
    )


def subframe_times_s(effects: EffectsSpec, t_s: float) -> np.ndarray:
    """Times of the sub-frames averaged into the frame at ``t_s`` (just ``[t_s]`` without blur)."""
    e = float(effects.motion_blur_exposure_s)
    n = int(effects.motion_blur_subframes)
    if e <= 0 or n <= 1:
        return np.array([float(t_s)])
    return float(t_s) + e * ((np.arange(n) + 0.5) / n - 0.5)


def exposure_gain(effects: EffectsSpec, t_s: float) -> float:
    """Brightness gain at ``t_s``: 1 before the change, ``exposure_change_gain`` after it, linear ramp
    over ``exposure_change_duration_s`` (a step when the duration is 0)."""
    g = float(effects.exposure_change_gain)
    if g == 1.0:
        return 1.0
    t0 = float(effects.exposure_change_start_s)
    d = float(effects.exposure_change_duration_s)
    if t_s < t0:
        return 1.0
    if d <= 0 or t_s >= t0 + d:
        return g
    return 1.0 + (g - 1.0) * (t_s - t0) / d


def vignetting_map(effects: EffectsSpec, rig: CameraRig) -> np.ndarray | None:
    """(H, W) float32 gain, 1 at the principal point, ``1 - strength`` at the farthest image corner:
    natural cos^4 falloff of the off-axis angle, rescaled to the requested corner strength."""
    s = float(effects.vignetting_strength)
    if s <= 0:
        return None
    v, u = np.mgrid[0 : rig.height_px, 0 : rig.width_px].astype(np.float64)
    x = (u - rig.cx_px) / rig.fx_px
    y = (v - rig.cy_px) / rig.fy_px
    cos4 = 1.0 / (1.0 + x * x + y * y) ** 2
    corner = cos4.min()
    falloff = (1.0 - cos4) / (1.0 - corner) if corner < 1 else np.zeros_like(cos4)
    return (1.0 - s * falloff).astype(np.float32)


def finish_image(
    subframes: list[np.ndarray],
    effects: EffectsSpec,
    t_s: float,
    rng: np.random.Generator | None,
    vignette: np.ndarray | None,
) -> np.ndarray:
    """Combine rendered sub-frames ((H, W): uint8, or float32 gray levels from a supersampled render)
    into the final 8-bit image with the effects on.

    Without any effect a single uint8 sub-frame is returned unchanged (no float round trip).
    """
    gain = exposure_gain(effects, t_s)
    noise = float(effects.noise_std_dn)
    untouched = gain == 1.0 and vignette is None and noise <= 0
    if len(subframes) == 1 and untouched and subframes[0].dtype == np.uint8:
        return subframes[0]
    acc = subframes[0].astype(np.float32)
    for img in subframes[1:]:
        acc += img
    if len(subframes) > 1:
        acc *= np.float32(1.0 / len(subframes))
    if gain != 1.0:
        acc *= np.float32(gain)
    if vignette is not None:
        acc *= vignette
    if noise > 0:
        if rng is None:
            raise ValueError("sensor noise needs a random generator")
        acc += rng.standard_normal(acc.shape, dtype=np.float32) * np.float32(noise)
    return np.clip(np.rint(acc), 0, 255).astype(np.uint8)
