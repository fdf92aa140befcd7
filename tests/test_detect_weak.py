"""Weak-texture detection (vo.frontend.detect, vo.frontend.descriptor): the image's noise estimate,
the predicted LK standard deviation against LK's measured scatter, and the policy: weak corners
only where an image has too few, only where LK can follow them, none on noise, and nothing changed
on a textured image."""

from __future__ import annotations

import numpy as np
import pytest

from vo.config import FrontendConfig, VOConfig, load_config
from vo.errors import InputError
from vo.frontend.detect import (
    QUANTISATION_NOISE_DN,
    detect_grid,
    grid_geometry,
    noise_sigma_dn,
    track_std_px,
    weak_grid_geometry,
)
from vo.frontend.track import build_pyramid, track_points

H, W = 240, 376  # low_texture's half-resolution image


def smooth_texture(rng: np.random.Generator, blur_px: float = 2.0) -> np.ndarray:
    """Zero-mean, unit-std band-limited texture (float)."""
    import cv2

    t = cv2.GaussianBlur(rng.standard_normal((H, W)), (0, 0), blur_px)
    return t / t.std()


def image(base: np.ndarray, contrast_dn: float, noise_dn: float, rng: np.random.Generator) -> np.ndarray:
    """8-bit image: 128 + contrast * texture + white noise, rounded."""
    img = 128 + contrast_dn * base + noise_dn * rng.standard_normal(base.shape)
    return np.clip(img, 0, 255).round().astype(np.uint8)


@pytest.mark.parametrize("noise_dn", [1.0, 2.0, 4.0])
def test_noise_estimate_recovers_the_added_noise_on_textured_images(noise_dn):
    rng = np.random.default_rng(1)
    img = image(smooth_texture(rng), 40.0, noise_dn, rng)  # texture well above the noise
    # The rounding to 8 bits adds 1/12 gray level^2 of variance.
    assert noise_sigma_dn(img) == pytest.approx(np.hypot(noise_dn, QUANTISATION_NOISE_DN), rel=0.08)


def test_noise_estimate_never_below_rounding_noise():
    yy, xx = np.mgrid[0:H, 0:W]
    ramp = (60 + 0.3 * xx + 0.2 * yy).round().astype(np.uint8)  # noiseless: only 8-bit rounding
    assert noise_sigma_dn(ramp) == pytest.approx(QUANTISATION_NOISE_DN)
    assert noise_sigma_dn(np.full((H, W), 77, np.uint8)) == pytest.approx(QUANTISATION_NOISE_DN)


def test_predicted_track_std_matches_the_scatter_of_lk_on_a_standing_view():
    """Two images of the same view with independent noise: LK's displacement is pure error, and its
    scatter per axis is what sigma_n * sqrt(2 / lambda_min) predicts (within LK's iteration stop and
    the anisotropy: the prediction is for the worst direction, so measured <= predicted * 1.3)."""
    rng = np.random.default_rng(2)
    base = smooth_texture(rng)
    sigma = 1.5
    a = image(base, 8.0, sigma, rng)  # weak texture: 8 gray levels std
    b = image(base, 8.0, sigma, np.random.default_rng(3))
    cfg = FrontendConfig(fb_max_px=10.0)  # keep every track: the scatter is what is measured
    u, v = np.meshgrid(np.arange(20, W - 20, 6), np.arange(20, H - 20, 6))
    uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float32)
    std = track_std_px(a, uv, cfg.lk_window_px)
    out, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
    err = (out - uv)[ok]
    std = std[ok]
    checked = 0
    for lo, hi in ((0.03, 0.06), (0.06, 0.12), (0.12, 0.25)):
        m = (std >= lo) & (std < hi)
        if m.sum() < 50:
            continue
        rms_axis = float(np.sqrt(np.mean(err[m] ** 2)))  # over both axes
        pred = float(np.sqrt(np.mean(std[m] ** 2)))
        assert 0.4 * pred <= rms_axis <= 1.3 * pred, (lo, hi, rms_axis, pred)
        checked += 1
    assert checked >= 2


def cells_of(uv: np.ndarray, cfg: FrontendConfig) -> np.ndarray:
    """Cell of each point in the weak-texture pass's grid (one weak corner per cell)."""
    cell, _ = weak_grid_geometry(W, H, cfg)
    return (uv[:, 1] // cell).astype(int) * 1000 + (uv[:, 0] // cell).astype(int)


def test_weak_image_gets_well_conditioned_corners_up_to_the_shortfall():
    rng = np.random.default_rng(4)
    img = image(smooth_texture(rng), 4.0, 1.0, rng)  # washed out: 4 gray levels of texture, 1 of noise
    off = FrontendConfig(weak_min_corners=0)
    cfg = FrontendConfig()
    strong = detect_grid(img, None, off)
    assert len(strong) < cfg.weak_min_corners // 2
    uv = detect_grid(img, None, cfg)
    assert len(uv) == cfg.weak_min_corners  # filled up to the shortfall, not beyond
    np.testing.assert_array_equal(uv[: len(strong)], strong)  # the strong corners stay, first
    weak = uv[len(strong) :]
    assert np.all(track_std_px(img, weak, cfg.lk_window_px) <= cfg.weak_max_track_std_px + 1e-6)
    weak_cells, strong_cells = cells_of(weak, cfg), cells_of(strong, cfg)
    assert len(np.unique(weak_cells)) == len(weak)  # one per cell of the weak pass's grid
    assert not np.isin(weak_cells, strong_cells).any()  # only in cells without a strong corner
    assert weak_grid_geometry(W, H, cfg)[0] > grid_geometry(W, H, cfg)[0]  # coarser than the strong one
    b = cfg.border_px
    assert np.all((uv >= b) & (uv < np.array([W - b, H - b])))
    # Existing tracks count towards the target and keep their distance.
    existing = weak[:40].astype(float) + 0.5
    more = detect_grid(img, existing, cfg)
    assert len(more) + len(existing) <= cfg.weak_min_corners
    _, dist = grid_geometry(W, H, cfg)
    d = np.linalg.norm(more[:, None, :] - existing[None, :, :], axis=2)
    assert d.min() >= dist


def test_weak_corners_track_better_than_the_fast_floor_lowered_to_3():
    """What the policy buys over lowering fast_min_threshold: the corners it adds on a washed-out
    image move less between two noisy images of the same view than FAST-3's weakest."""
    rng = np.random.default_rng(5)
    base = smooth_texture(rng)
    a, b = image(base, 4.0, 1.0, rng), image(base, 4.0, 1.0, np.random.default_rng(6))
    fb_free = FrontendConfig(fb_max_px=10.0)

    def scatter(uv):
        out, ok = track_points(build_pyramid(a, fb_free), build_pyramid(b, fb_free), uv, fb_free)
        return float(np.median(np.linalg.norm(out - uv, axis=1)[ok]))

    strong = detect_grid(a, None, FrontendConfig(weak_min_corners=0))
    weak = detect_grid(a, None, FrontendConfig())[len(strong) :]
    fast3 = detect_grid(a, None, FrontendConfig(weak_min_corners=0, fast_min_threshold=3))
    added3 = fast3[~np.isin(cells_of(fast3, FrontendConfig()), cells_of(strong, FrontendConfig()))]
    assert len(weak) >= 50 and len(added3) >= 20
    assert scatter(weak) < 0.75 * scatter(added3)


@pytest.mark.parametrize("noise_dn", [1.0, 3.0])
def test_no_weak_corner_on_noise_alone(noise_dn):
    rng = np.random.default_rng(7)
    img = image(np.zeros((H, W)), 0.0, noise_dn, rng)
    # (FAST itself fires on noise of 3 gray levels above fast_min_threshold = 7; the weak pass adds
    # none: a noise peak's predicted LK deviation is 0.21 px or more whatever the noise level.)
    off = detect_grid(img, None, FrontendConfig(weak_min_corners=0))
    assert len(detect_grid(img, None, FrontendConfig())) - len(off) <= 2


def test_textured_image_is_detected_as_without_weak_corners():
    rng = np.random.default_rng(8)
    img = image(smooth_texture(rng, blur_px=1.0), 40.0, 1.0, rng)
    a = detect_grid(img, None, FrontendConfig())
    assert len(a) >= FrontendConfig().weak_min_corners
    np.testing.assert_array_equal(a, detect_grid(img, None, FrontendConfig(weak_min_corners=0)))


def test_descriptor_weak_keypoints_only_where_orb_finds_too_few():
    import cv2

    from vo.frontend.descriptor import orb_features

    cfg = VOConfig()
    d = cfg.descriptor

    def orb(threshold):
        return cv2.ORB_create(nfeatures=d.orb_features, scaleFactor=d.orb_scale_factor, nlevels=d.orb_levels,
                              edgeThreshold=15, fastThreshold=threshold)

    strong, weak = orb(cfg.frontend.fast_threshold), orb(d.weak_fast_threshold)
    rng = np.random.default_rng(9)
    textured = image(smooth_texture(rng, blur_px=1.0), 40.0, 1.0, rng)
    uv0, desc0 = orb_features(textured, strong)
    uv1, desc1 = orb_features(textured, strong, weak, cfg)
    assert len(uv0) >= cfg.frontend.weak_min_corners
    np.testing.assert_array_equal(uv0, uv1)
    np.testing.assert_array_equal(desc0, desc1)
    washed = image(smooth_texture(rng), 4.0, 1.0, rng)
    uv0, _ = orb_features(washed, strong)
    uv1, desc1 = orb_features(washed, strong, weak, cfg)
    assert len(uv0) < cfg.frontend.weak_min_corners and len(uv1) > len(uv0) + 50
    assert desc1.shape == (len(uv1), 32)
    noise = image(np.zeros((H, W)), 0.0, 2.0, rng)
    assert len(orb_features(noise, strong, weak, cfg)[0]) <= len(orb_features(noise, strong)[0]) + 5


def test_weak_corner_keys_are_validated():
    cfg = load_config(None, ["frontend.weak_min_corners=0", "descriptor.weak_fast_threshold=5"])
    assert cfg.frontend.weak_min_corners == 0 and cfg.descriptor.weak_fast_threshold == 5
    for bad in ("frontend.weak_min_corners=-1", "frontend.weak_max_track_std_px=0",
                "descriptor.weak_fast_threshold=0"):
        with pytest.raises(InputError, match=bad.split("=")[0]):
            load_config(None, [bad])
