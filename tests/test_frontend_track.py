"""Front end on images with known answers: sub-pixel LK shifts, forward-backward rejection,
grid FAST selection, rectified stereo matching and triangulation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vo.backend.camera import project, stereo_camera, triangulate_rectified
from vo.config import FrontendConfig, StereoConfig
from vo.frontend.detect import detect_grid, grid_geometry, grid_summary
from vo.frontend.stereo import coarse_disparity_guess, match_stereo_lk
from vo.frontend.track import build_pyramid, global_shift, track_points

H, W = 240, 320


def texture(rng: np.random.Generator, h: int = H, w: int = W, blur_px: float = 1.5) -> np.ndarray:
    """A band-limited random texture (float, periodic), so that sub-pixel shifts are exact in Fourier.

    Structure at several scales (blur ``blur_px``, 4x and 12x that), like natural images, so that the
    coarse pyramid levels have something to track.
    """
    ky = np.fft.fftfreq(h)[:, None]
    kx = np.fft.fftfreq(w)[None, :]
    out = np.zeros((h, w))
    for scale, weight in ((1.0, 1.0), (4.0, 3.0), (12.0, 6.0)):
        spectrum = np.fft.fft2(rng.standard_normal((h, w)))
        spectrum *= np.exp(-2 * (np.pi * blur_px * scale) ** 2 * (kx**2 + ky**2))
        part = np.real(np.fft.ifft2(spectrum))
        out += weight * part / part.std()
    return out


def shifted(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """``img`` moved by (+dx, +dy) pixels (content at x appears at x + dx), exactly, periodic."""
    h, w = img.shape
    ky = np.fft.fftfreq(h)[:, None]
    kx = np.fft.fftfreq(w)[None, :]
    return np.real(np.fft.ifft2(np.fft.fft2(img) * np.exp(-2j * np.pi * (kx * dx + ky * dy))))


def to_u8(*imgs: np.ndarray) -> list[np.ndarray]:
    lo = min(float(i.min()) for i in imgs)
    hi = max(float(i.max()) for i in imgs)
    return [np.clip((i - lo) / (hi - lo) * 235 + 10, 0, 255).round().astype(np.uint8) for i in imgs]


def grid_points(step: int = 24, margin: int = 40) -> np.ndarray:
    u, v = np.meshgrid(np.arange(margin, W - margin, step), np.arange(margin, H - margin, step))
    return np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float32)


@pytest.mark.parametrize("dx,dy", [(0.3, -0.2), (2.7, 1.4), (-11.25, 6.5), (23.6, -17.1)])
def test_lk_recovers_known_shift_to_subpixel_accuracy(dx, dy):
    rng = np.random.default_rng(4)
    base = texture(rng)
    a, b = to_u8(base, shifted(base, dx, dy))
    cfg = FrontendConfig()
    uv = grid_points()
    out, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
    assert ok.mean() > 0.95
    err = out[ok] - (uv[ok] + np.array([dx, dy], np.float32))
    assert np.median(np.linalg.norm(err, axis=1)) < 0.03
    assert np.abs(err).max() < 0.15


def test_lk_mean_error_on_exact_shifts_is_below_a_hundredth_of_a_pixel():
    """The claim of docs/vo_config.md, as stated: LK is unbiased to < 0.01 px on exact shifts.

    The mean error per axis of 280 tracks, at every quarter-pixel fraction of the shift in x and y
    (16 shifts) on three textures. Measured: at most 0.0095 px, a slight pull toward whole pixels at
    the quarter fractions (+-0.007 px) and none at whole and half pixels.
    """
    cfg = FrontendConfig()
    uv = grid_points(step=12)
    bias = {}
    for seed in (4, 5, 6):
        base = texture(np.random.default_rng(seed))
        for fx in (0.0, 0.25, 0.5, 0.75):
            for fy in (0.0, 0.25, 0.5, 0.75):
                shift = np.array([3.0 + fx, -2.0 + fy])
                a, b = to_u8(base, shifted(base, *shift))
                out, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
                assert ok.mean() > 0.95
                bias[seed, fx, fy] = np.abs((out[ok] - (uv[ok] + shift)).mean(axis=0)).max()
    worst = max(bias, key=bias.get)
    assert bias[worst] < 0.01, (worst, bias[worst])


def test_lk_initial_guess_reaches_large_motion():
    """A 60 px shift is beyond 4 pyramid levels with an 11 px window; a prediction brings it in."""
    rng = np.random.default_rng(5)
    base = texture(rng)
    a, b = to_u8(base, shifted(base, 60.0, 0.0))
    cfg = FrontendConfig()
    uv = grid_points()
    _, ok_plain = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
    guess = uv + np.array([58.0, 1.0], np.float32)
    out, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg, guess)
    keep = ok & (out[:, 0] < W - 1)
    assert keep.mean() > 0.6
    assert np.median(np.abs(out[keep, 0] - uv[keep, 0] - 60.0)) < 0.05
    assert ok_plain.mean() < keep.mean()


@pytest.mark.parametrize("dx,dy", [(0.0, 0.0), (60.0, 0.0), (-97.3, 21.6), (13.5, -44.0)])
def test_global_shift_finds_the_whole_image_motion(dx, dy):
    """Phase correlation at an eighth of the resolution: within 4 px (half a pixel there) of the true
    shift, up to a sixth of the image; and that guess brings LK to a 100 px motion it does not reach
    alone."""
    rng = np.random.default_rng(11)
    base = texture(rng, 480, 640)
    a, b = to_u8(base, shifted(base, dx, dy))
    got = global_shift(a, b)
    assert got is not None and np.all(np.abs(got - [dx, dy]) < 4.0), got
    if abs(dx) > 90:
        cfg = FrontendConfig()
        uv = grid_points() * 2
        pa, pb = build_pyramid(a, cfg), build_pyramid(b, cfg)
        _, ok_plain = track_points(pa, pb, uv, cfg)
        out, ok = track_points(pa, pb, uv, cfg, uv + got.astype(np.float32))
        keep = ok & (out[:, 0] > 0)
        assert ok_plain.mean() < 0.2 and keep.mean() > 0.6, (ok_plain.mean(), keep.mean())
        assert np.median(np.abs(out[keep] - uv[keep] - [dx, dy])) < 0.05


def test_global_shift_declines_what_it_cannot_compare():
    img = np.zeros((480, 640), np.uint8)
    assert global_shift(img, img[:, :600]) is None
    assert global_shift(img[:100, :100], img[:100, :100]) is None  # 13 px at an eighth
    assert global_shift(np.zeros((2, 480, 640), np.uint8), np.zeros((2, 480, 640), np.uint8)) is None


def test_forward_backward_check_rejects_unrelated_image():
    rng = np.random.default_rng(6)
    a, b = to_u8(texture(rng), texture(rng))
    cfg = FrontendConfig()
    uv = grid_points()
    _, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
    assert ok.mean() < 0.1


def test_track_points_empty_input():
    cfg = FrontendConfig()
    img = np.zeros((H, W), np.uint8)
    out, ok = track_points(build_pyramid(img, cfg), build_pyramid(img, cfg), np.empty((0, 2)), cfg)
    assert out.shape == (0, 2) and ok.shape == (0,)


def fine_texture(rng: np.random.Generator) -> np.ndarray:
    import cv2

    return cv2.GaussianBlur(rng.standard_normal((H, W)), (0, 0), 1.0)


def test_grid_detection_respects_cells_border_and_existing_tracks():
    rng = np.random.default_rng(7)
    (img,) = to_u8(fine_texture(rng))
    cfg = FrontendConfig(
        grid_cell_px=30, corners_per_cell=1, border_px=12, min_track_distance_px=10.0
    )
    existing = np.array([[45.0, 45.0], [200.0, 100.0]])
    uv = detect_grid(img, existing, cfg)
    assert len(uv) > 40
    cells = (uv[:, 1] // 30).astype(int) * 100 + (uv[:, 0] // 30).astype(int)
    assert len(np.unique(cells)) == len(cells)  # at most one corner per cell
    assert cells.tolist().count(1 * 100 + 1) == 0  # the cell of (45, 45) already holds a track
    assert np.all((uv >= 12) & (uv < np.array([W - 12, H - 12])))
    d = np.linalg.norm(uv[:, None, :] - existing[None, :, :], axis=2)
    assert d.min() >= 10.0
    # Two corners per cell when asked.
    uv2 = detect_grid(img, None, FrontendConfig(grid_cell_px=30, corners_per_cell=2))
    cells2 = (uv2[:, 1] // 30).astype(int) * 100 + (uv2[:, 0] // 30).astype(int)
    assert np.bincount(np.unique(cells2, return_inverse=True)[1]).max() == 2
    assert len(uv2) > len(uv)


def test_grid_cells_shrink_on_small_images_only():
    cfg = FrontendConfig()  # auto: 30 px cells, at least 800 of them, 10 px from existing tracks
    assert grid_geometry(1241, 376, cfg) == (24, 8.0)  # KITTI 00-02: 546 cells at 30 px, 832 at 24
    assert grid_geometry(1226, 370, cfg) == (23, pytest.approx(10.0 * 23 / 30))  # KITTI 04-10
    assert grid_geometry(1920, 1080, cfg) == (30, 10.0)  # 2304 cells: the 30 px side stays
    cell, dist = grid_geometry(620, 188, cfg)  # half resolution: 147 cells at 30 px
    assert cell == 12 and -(-620 // cell) * -(-188 // cell) >= 800
    assert dist == pytest.approx(10.0 * 12 / 30)
    assert grid_geometry(620, 188, FrontendConfig(grid_min_cells=100)) == (30, 10.0)
    assert grid_geometry(1241, 376, FrontendConfig(grid_min_cells=400)) == (30, 10.0)
    # An explicit cell side is the side that runs, on any image (issue 9: a sweep measures its values).
    for side in (20, 30, 40, 50, 60):
        assert grid_geometry(1241, 376, FrontendConfig(grid_cell_px=side)) == (side, 10.0)
        assert grid_geometry(620, 188, FrontendConfig(grid_cell_px=side))[0] == side
    summary = grid_summary(1241, 376, FrontendConfig(grid_cell_px=50))
    assert summary["grid_cell_px"] == 50 and summary["grid_cells"] == 25 * 8
    assert not summary["grid_cell_px_auto"] and grid_summary(620, 188, cfg)["grid_cell_px_auto"]
    # The detector follows: on a small textured image it fills the finer grid.
    rng = np.random.default_rng(9)
    (img,) = to_u8(fine_texture(rng))
    fixed = detect_grid(img, None, FrontendConfig(grid_min_cells=1))
    scaled = detect_grid(img, None, cfg)
    cell, _ = grid_geometry(W, H, cfg)
    assert cell < 30 and len(scaled) > 3 * len(fixed)
    cells = (scaled[:, 1] // cell).astype(int) * 1000 + (scaled[:, 0] // cell).astype(int)
    assert np.bincount(np.unique(cells, return_inverse=True)[1]).max() == cfg.corners_per_cell


def test_an_explicit_cell_side_is_never_overridden():
    from vo.config import config_from_dict, load_config
    from vo.errors import InputError

    assert load_config(None, ["frontend.grid_cell_px=40"]).frontend.grid_cell_px == 40
    assert load_config(None, ["frontend.grid_cell_px=auto"]).frontend.grid_cell_px is None
    assert load_config(None, ["frontend.grid_min_cells=600"]).frontend.grid_min_cells == 600
    # A minimum cell count cannot shrink a side the user chose: asking for both is refused.
    with pytest.raises(InputError, match="frontend.grid_min_cells"):
        load_config(None, ["frontend.grid_cell_px=40", "frontend.grid_min_cells=400"])
    with pytest.raises(InputError, match="expected an integer or auto"):
        config_from_dict({"frontend": {"grid_cell_px": "big"}})


def test_threshold_is_lowered_in_empty_cells():
    rng = np.random.default_rng(8)
    (img,) = to_u8(fine_texture(rng))
    img = img.astype(np.float32)
    img[:, W // 2 :] = 128 + (img[:, W // 2 :] - 128) * 0.12  # a low-contrast right half
    img = img.round().astype(np.uint8)
    # The FAST floor alone (weak corners off: they would fill the strict half too).
    strict = FrontendConfig(fast_threshold=25, fast_min_threshold=25, grid_min_cells=1, weak_min_corners=0)
    lowered = FrontendConfig(fast_threshold=25, fast_min_threshold=3, grid_min_cells=1, weak_min_corners=0)
    right_strict = (detect_grid(img, None, strict)[:, 0] >= W // 2 + 5).sum()
    uv = detect_grid(img, None, lowered)
    right_lowered = (uv[:, 0] >= W // 2 + 5).sum()
    assert right_lowered > right_strict + 10
    # The high-contrast half is not affected by the lowered threshold.
    left_strict = (detect_grid(img, None, strict)[:, 0] < W // 2 - 5).sum()
    assert abs((uv[:, 0] < W // 2 - 5).sum() - left_strict) <= 3


CAM = stereo_camera(400.0, 400.0, W / 2, H / 2, 0.5)


def test_stereo_lk_recovers_disparity_and_triangulates():
    rng = np.random.default_rng(9)
    base = texture(rng)
    disparity = 12.35
    left, right = to_u8(base, shifted(base, -disparity, 0.0))
    fcfg, scfg = FrontendConfig(), StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
    uv = grid_points()
    u_right = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), uv, CAM, fcfg, scfg)
    ok = np.isfinite(u_right)
    assert ok.mean() > 0.9
    assert np.median(np.abs(uv[ok, 0] - u_right[ok] - disparity)) < 0.03
    pts = triangulate_rectified(CAM, uv[ok], u_right[ok])
    assert np.allclose(np.median(pts[:, 2]), CAM.fx * CAM.baseline_m / disparity, rtol=2e-3)


def test_stereo_lk_mean_disparity_error_is_below_a_hundredth_of_a_pixel():
    """The same claim for the stereo match (``match_stereo_lk``): the mean disparity error of 280
    matches at every eighth-pixel fraction of the disparity on three textures is < 0.01 px
    (measured: at most 0.0072 px)."""
    fcfg, scfg = FrontendConfig(), StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
    uv = grid_points(step=12)
    bias = {}
    for seed in (4, 9, 12):
        base = texture(np.random.default_rng(seed))
        for disparity in 12.0 + np.arange(8) / 8:
            left, right = to_u8(base, shifted(base, -disparity, 0.0))
            pyr_left, pyr_right = build_pyramid(left, fcfg), build_pyramid(right, fcfg)
            u_right = match_stereo_lk(pyr_left, pyr_right, uv, CAM, fcfg, scfg)
            ok = np.isfinite(u_right)
            assert ok.mean() > 0.9
            bias[seed, disparity] = abs(float(np.mean(uv[ok, 0] - u_right[ok] - disparity)))
    worst = max(bias, key=bias.get)
    assert bias[worst] < 0.01, (worst, bias[worst])


def test_stereo_points_with_a_disparity_guess_are_matched_on_fewer_levels_to_the_same_pixel():
    """``fcfg.stereo_guess_pyramid_levels``: a point with a guessed disparity (a landmark's) is
    matched on 2 pyramid levels, one without (a new corner) on all 4. At a 37.6 px disparity, beyond
    what 2 levels reach from a zero guess, the guessed points (guess 1.5 px off) land where the full
    pyramid puts them (< 0.01 px) and the unguessed ones of the same call are still matched."""
    base = texture(np.random.default_rng(21))
    disparity = 37.6
    left, right = to_u8(base, shifted(base, -disparity, 0.0))
    scfg = StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
    uv = grid_points(step=16, margin=56)
    guess = np.where(np.arange(len(uv)) % 2 == 0, disparity + 1.5, np.nan)
    full = FrontendConfig(stereo_guess_pyramid_levels=4)
    pyr_full = build_pyramid(left, full), build_pyramid(right, full)
    u_full = match_stereo_lk(*pyr_full, uv, CAM, full, scfg, guess)
    fcfg = FrontendConfig()
    assert fcfg.stereo_guess_pyramid_levels == 2 and fcfg.pyramid_levels == 4
    u_two = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), uv, CAM, fcfg, scfg, guess)
    guessed = np.isfinite(guess)
    for sel in (guessed, ~guessed):
        ok = np.isfinite(u_two[sel])
        assert ok.mean() > 0.9
        assert np.median(np.abs(uv[sel][ok, 0] - u_two[sel][ok] - disparity)) < 0.03
    both = guessed & np.isfinite(u_full) & np.isfinite(u_two)
    assert both.sum() > 0.9 * guessed.sum()
    assert np.abs(u_two[both] - u_full[both]).max() < 0.01
    assert np.array_equal(u_two[~guessed], u_full[~guessed], equal_nan=True)
    # the same points from a zero guess on 2 levels: mostly out of reach (so the guess is what works)
    two = FrontendConfig(pyramid_levels=2, stereo_coarse_guess=False)
    u_near = match_stereo_lk(build_pyramid(left, two), build_pyramid(right, two), uv, CAM, two, scfg)
    right_px = np.abs(uv[:, 0] - u_near - disparity) < 0.05
    assert right_px.mean() < 0.3


def test_backward_track_runs_only_on_accepted_forward_tracks(monkeypatch):
    """``track_points(accept=...)``: the backward LK of the forward-backward check runs only on the
    points whose forward track succeeded and passes ``accept`` (the stereo match's epipolar and
    disparity test), and every result is the one of the full call with ``accept`` applied after it:
    LK's points are independent."""
    import vo.frontend.track as track

    base = texture(np.random.default_rng(5))
    left, right = to_u8(base, shifted(base, -9.3, 0.0))
    fcfg = FrontendConfig()
    uv = grid_points(step=10)
    pl, pr = build_pyramid(left, fcfg), build_pyramid(right, fcfg)

    def accept(uv_src, fwd):
        return fwd[:, 0] < 200.0  # an arbitrary test that rejects part of the points

    full = track_points(pl, pr, uv, fcfg, with_fb=True)
    sizes = []
    real_lk = track._lk_split

    def counting_lk(src, src_half, dst, dst_half, pts, guess, cfg, max_level):
        sizes.append(len(pts))
        return real_lk(src, src_half, dst, dst_half, pts, guess, cfg, max_level)

    monkeypatch.setattr(track, "_lk_split", counting_lk)
    part = track_points(pl, pr, uv, fcfg, with_fb=True, accept=accept)
    keep = full[1] & accept(uv, full[0])
    assert 0 < keep.sum() < len(uv)
    assert len(sizes) == 2 and sizes[0] == len(uv)
    assert keep.sum() <= sizes[1] <= accept(uv, full[0]).sum() < len(uv)
    assert np.array_equal(part[0], full[0])
    assert np.array_equal(part[1], keep)
    assert np.array_equal(part[2][keep], full[2][keep]) and np.isinf(part[2][~accept(uv, full[0])]).all()


def test_new_corners_stereo_iterations_are_capped_without_moving_the_matches():
    """``fcfg.stereo_new_lk_max_iters`` (default 10, as every LK call): with 5, the stereo match of new
    corners stops after 5 iterations per level. Where a zero start reaches the disparity (12 and 38
    px) the capped matches are the same points within 0.005 px of 10 iterations (measured at most
    0.0013 px); at 61 px, where the coarsest level has to travel 7.6 px, 10 iterations match more
    points: the price (docs/vo_config.md) of 1.15x the snippet's frames per CPU second."""
    scfg = StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
    uv = grid_points(step=16, margin=100)
    assert FrontendConfig().stereo_new_lk_max_iters == FrontendConfig().lk_max_iters == 10
    for seed in (4, 21):
        base = texture(np.random.default_rng(seed))
        for disparity in (12.4, 37.6, 61.2):
            left, right = to_u8(base, shifted(base, -disparity, 0.0))
            u = {}
            for iters in (5, 10):
                f = FrontendConfig(stereo_new_lk_max_iters=iters)
                u[iters] = match_stereo_lk(build_pyramid(left, f), build_pyramid(right, f), uv, CAM, f, scfg)
            ok5, ok10 = np.isfinite(u[5]), np.isfinite(u[10])
            if disparity < 40:
                assert ok5.all() and ok10.all()
                assert np.abs(u[5] - u[10]).max() < 0.005
            else:
                assert ok5.sum() < ok10.sum()
                both = ok5 & ok10
                assert np.abs(u[5][both] - u[10][both]).max() < 0.005


def test_new_corners_start_from_the_coarse_block_matching_disparity():
    """``fcfg.stereo_coarse_guess``: new corners (no landmark) start their left -> right LK from the
    quarter-resolution block matching's disparity (``coarse_disparity_guess``) instead of zero. At
    61 and 91 px (0.5 and 0.45 of ``CAM``'s 200 px at 1 m), where a zero start leaves LK's coarsest
    level too far to travel, it matches many more points, at the same sub-pixel accuracy; at 12 and
    38 px, which a zero start reaches, the matches are those of the zero start (< 0.001 px)."""
    scfg = StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
    uv = grid_points(step=16, margin=100)
    for seed in (4, 21):
        base = texture(np.random.default_rng(seed))
        for disparity in (12.4, 37.6, 61.2, 90.7):
            left, right = to_u8(base, shifted(base, -disparity, 0.0))
            u = {}
            for guess in (False, True):
                f = FrontendConfig(stereo_coarse_guess=guess)
                u[guess] = match_stereo_lk(build_pyramid(left, f), build_pyramid(right, f), uv, CAM, f, scfg)
            ok0, ok1 = np.isfinite(u[False]), np.isfinite(u[True])
            assert np.median(np.abs(uv[ok1, 0] - u[True][ok1] - disparity)) < 0.02
            if disparity < 40:
                assert ok1.mean() == ok0.mean() == 1.0
                assert np.abs(u[True] - u[False]).max() < 1e-3
            else:
                assert ok1.mean() >= 0.6 and ok1.mean() >= ok0.mean() + 0.15, (seed, disparity)
    # the guess itself: within a few pixels where the blocks match, NaN on a blank pair
    left, right = to_u8(base, shifted(base, -61.2, 0.0))
    f = FrontendConfig()
    g = coarse_disparity_guess(build_pyramid(left, f), build_pyramid(right, f), uv, 200.0)
    assert np.isfinite(g).mean() > 0.5 and np.nanmax(np.abs(g - 61.2)) < 4.0
    blank = np.full_like(left, 128)
    assert np.isnan(coarse_disparity_guess(build_pyramid(blank, FrontendConfig()),
                                           build_pyramid(blank, FrontendConfig()), uv, 200.0)).all()


def test_stereo_rejects_vertical_offset_and_wrong_sign():
    rng = np.random.default_rng(10)
    base = texture(rng)
    fcfg, scfg = FrontendConfig(), StereoConfig(epipolar_max_dy_px=1.0)
    uv = grid_points()
    left, right_dy = to_u8(base, shifted(base, -8.0, 3.0))  # not rectified: 3 px vertical offset
    u = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right_dy, fcfg), uv, CAM, fcfg, scfg)
    assert np.isfinite(u).mean() < 0.05
    left, right_neg = to_u8(base, shifted(base, +8.0, 0.0))  # negative disparity: behind the rig
    u = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right_neg, fcfg), uv, CAM, fcfg, scfg)
    assert np.isfinite(u).mean() < 0.05


def test_triangulation_inverts_projection():
    rng = np.random.default_rng(11)
    pts = np.column_stack([rng.uniform(-5, 5, 50), rng.uniform(-2, 2, 50), rng.uniform(2, 40, 50)])
    uv, u_right = project(CAM, pts)
    assert np.allclose(triangulate_rectified(CAM, uv, u_right), pts, atol=1e-9)
    bad = triangulate_rectified(CAM, uv[:1], uv[:1, 0] + 1.0)  # negative disparity
    assert np.all(np.isnan(bad))


@pytest.mark.parametrize("disparity", [*(12.0 + np.arange(8) / 8), 30.4])
def test_sad_subpixel_disparity_is_unbiased(disparity):
    """The equiangular SAD fit used for descriptor stereo matches: its mean error is < 0.01 px at any
    fraction (vo/frontend/stereo.py), on three textures, for whole and fractional left positions
    (measured: at most 0.0064 px; a parabola fit would be off by up to 0.09 px at quarter pixels)."""
    from vo.frontend.stereo import refine_disparity_sad

    for seed in (4, 9, 12):
        base = texture(np.random.default_rng(seed))
        left, right = to_u8(base, shifted(base, -disparity, 0.0))
        for left_fraction_px in (0.0, 0.3, 0.45):
            rng = np.random.default_rng(12)
            uv = grid_points(step=12) + np.float32(left_fraction_px)  # sub-pixel left positions
            start = uv[:, 0] - np.round(disparity) + rng.integers(-1, 2, len(uv))  # integer-ish match
            u_right = refine_disparity_sad(left, right, uv, start)
            ok = np.isfinite(u_right)
            assert ok.mean() > 0.75  # minima on the +-2 px search border are rejected
            err = (uv[ok, 0] - u_right[ok]) - disparity
            assert abs(err.mean()) < 0.01, (seed, left_fraction_px, err.mean())
            assert np.median(np.abs(err)) < 0.05


def _exposed(base: np.ndarray, shift: tuple[float, float], gain, bias: float = 0.0) -> list[np.ndarray]:
    """The 8-bit pair (base, base shifted) with the second image's brightness ``gain * I + bias``;
    ``gain`` may be an (H, W) map (vignetting)."""
    lo, hi = base.min(), base.max()
    scale = lambda img: (img - lo) / (hi - lo) * 235 + 10  # noqa: E731
    a = np.clip(scale(base), 0, 255).round().astype(np.uint8)
    b = np.clip(gain * scale(shifted(base, *shift)) + bias, 0, 255).round().astype(np.uint8)
    return [a, b]


def _vignette(strength: float) -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W]
    r2 = ((u - W / 2) ** 2 + (v - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
    return 1.0 - strength * r2


@pytest.mark.parametrize(
    "gain,bias",
    [(0.95, 0.0), (0.8, 0.0), (0.6, 0.0), (1.25, -20.0), ("vignette", 0.0)],
)
def test_affine_lk_is_unbiased_under_brightness_changes(gain, bias):
    """``lk_photometric="affine"``: a gain (exposure change), a gain and a bias, or a smooth gain map
    (vignetting, 20 % at the corners) between the images leave the tracks nearly as accurate as
    without (no change: mean error 0.0076 px, rms 0.039 px). Measured on three textures: gains
    0.95-0.6 keep every track, mean error <= 0.009 px, rms <= 0.045 px; 1.25 I - 20 keeps 89-91 %
    (0.4-0.9 % of the pixels saturate), mean <= 0.0102 px, rms <= 0.051 px; the vignette keeps
    94-98 %, mean <= 0.0082 px, rms <= 0.082 px (the gain varies by ~1 % across a window). OpenCV's
    LK alone (``"none"``) keeps 1.4 % of them at 0.8 (54 % at 0.95), biased by 0.14-9 px."""
    uv = grid_points(step=12)
    shift = np.array([3.3, -1.6])
    g = _vignette(0.2) if gain == "vignette" else gain
    for seed in (4, 5, 6):
        a, b = _exposed(texture(np.random.default_rng(seed)), tuple(shift), g, bias)
        cfg = FrontendConfig(lk_photometric="affine")
        if bias == 0:  # the gain model fits these as well
            gcfg = FrontendConfig(lk_photometric="gain")
            out, ok = track_points(build_pyramid(a, gcfg), build_pyramid(b, gcfg), uv, gcfg)
            err = out[ok] - (uv[ok] + shift)
            assert ok.mean() > 0.9 and np.abs(err.mean(axis=0)).max() < 0.01
        out, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
        assert ok.mean() > (0.95 if bias == 0 and gain != "vignette" else 0.85), (seed, ok.mean())
        err = out[ok] - (uv[ok] + shift)
        assert np.abs(err.mean(axis=0)).max() < (0.01 if bias == 0 else 0.012)
        assert np.sqrt((err**2).sum(axis=1).mean()) < (0.06 if gain != "vignette" else 0.1)
        if gain in (0.8, 0.6):
            plain = FrontendConfig(lk_photometric="none")
            _, ok_plain = track_points(build_pyramid(a, plain), build_pyramid(b, plain), uv, plain)
            assert ok_plain.mean() < 0.2  # what the affine model is for


def test_affine_stereo_disparity_is_unbiased_with_a_right_camera_gain():
    """A right camera 12 % darker and 5 DN offset (two sensors, two gains): the disparity of 280
    matches stays within 0.01 px of the truth on average with ``lk_photometric_stereo="affine"``."""
    uv = grid_points(step=12)
    for seed in (4, 9):
        for disparity in (12.0, 12.375):
            left, right = _exposed(texture(np.random.default_rng(seed)), (-disparity, 0.0), 0.88, 5.0)
            fcfg = FrontendConfig(lk_photometric_stereo="affine")
            scfg = StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
            pl, pr = build_pyramid(left, fcfg), build_pyramid(right, fcfg)
            u_right = match_stereo_lk(pl, pr, uv, CAM, fcfg, scfg)
            ok = np.isfinite(u_right)
            assert ok.mean() > 0.9
            assert abs(float(np.mean(uv[ok, 0] - u_right[ok] - disparity))) < 0.01


def test_photometric_gain_and_refinement_limits():
    from vo.frontend.track import photometric_gain, refine_photometric

    base = texture(np.random.default_rng(4))
    a, b = _exposed(base, (3.3, -1.6), 0.7)
    cfg = FrontendConfig(lk_photometric="affine")
    pa, pb = build_pyramid(a, cfg), build_pyramid(b, cfg)
    uv = grid_points(step=12)
    # The brightness ratio at motion predictions 2 px off: within 2 % of the gain.
    assert photometric_gain(pa, pb, uv, uv + np.float32([5.3, 0.4])) == pytest.approx(0.7, rel=0.02)
    # Flat patches, starts outside the image and starts that need more than REFINE_MAX_STEP_PX fail.
    flat = build_pyramid(np.full((H, W), 90, np.uint8), cfg)
    _, ok = refine_photometric(flat, flat, uv, uv, cfg)
    assert not ok.any()
    start = uv + np.float32([3.3, -1.6])
    start[:5] = np.nan
    start[5:10] = [-50.0, 10.0]
    q, ok = refine_photometric(pa, pb, uv, start, cfg)
    assert not ok[:10].any() and ok[10:].mean() > 0.95
    assert np.isnan(q[:5]).all()  # a failed point keeps its start


def _exact_shift_bias(gain: float, cfg: FrontendConfig) -> tuple[float, float]:
    """Worst mean error per axis (px) and smallest share of tracks kept by ``track_points`` over 16
    shifts (every quarter-pixel fraction in x and y, as the exact-shift test above) on three
    textures, the second image's brightness ``gain`` times the first's; inf when almost none kept."""
    uv = grid_points(step=12)
    worst, kept = 0.0, 1.0
    for seed in (4, 5, 6):
        base = texture(np.random.default_rng(seed))
        for fx in (0.0, 0.25, 0.5, 0.75):
            for fy in (0.0, 0.25, 0.5, 0.75):
                shift = np.array([3.0 + fx, -2.0 + fy])
                a, b = _exposed(base, tuple(shift), gain)
                out, ok = track_points(build_pyramid(a, cfg), build_pyramid(b, cfg), uv, cfg)
                kept = min(kept, float(ok.mean()))
                if ok.sum() < 10:
                    return np.inf, kept
                worst = max(worst, float(np.abs((out[ok] - (uv[ok] + shift)).mean(axis=0)).max()))
    return worst, kept


@pytest.mark.parametrize("gain", [0.8, 0.9, 1.15])
def test_global_gain_lk_is_unbiased_under_an_exposure_change(gain):
    """``lk_photometric="global"``: after an exposure change between the images, OpenCV's LK on the
    source scaled by the estimated gain recovers exact sub-pixel shifts as it does without a change
    (mean error < 0.01 px per axis; measured 0.0086-0.0089 px at gains 0.8-1.15, 0.0086 px without
    a change), from starts 3.6 px off; OpenCV's LK alone keeps 5 % of the tracks at 0.9."""
    bias, kept = _exact_shift_bias(gain, FrontendConfig(lk_photometric="global"))
    assert kept > 0.95 and bias < 0.01, (kept, bias)
    bias_none, kept_none = _exact_shift_bias(gain, FrontendConfig(lk_photometric="none"))
    assert kept_none < 0.5 or bias_none > 0.05, (kept_none, bias_none)


def test_global_gain_is_measured_at_the_tracks():
    """The gain at the predicted positions (3.6 px off here) is 0.2-0.4 % off, enough to bias the
    tracks by 0.02 px; ``global_gain`` measures each patch's gain with its shift where the point is
    and lands within 0.1 % of the truth."""
    from vo.frontend.track import global_gain, photometric_gain

    uv = grid_points(step=12)
    cfg = FrontendConfig(lk_photometric="global")
    for seed in (4, 5, 6):
        a, b = _exposed(texture(np.random.default_rng(seed)), (3.25, -1.75), 0.9)
        pa, pb = build_pyramid(a, cfg), build_pyramid(b, cfg)
        assert abs(photometric_gain(pa, pb, uv, uv) - 0.9) > 0.0015  # what the second step is for
        assert global_gain(pa, pb, uv, uv, cfg) == pytest.approx(0.9, abs=0.001)


def test_global_gain_is_exactly_a_no_op_without_an_exposure_change():
    """Within ``lk_gain_deadband`` (the image pair's ratio within 2 % of 1) ``"global"`` tracks
    exactly as ``"none"`` (same bits), so that data without exposure changes give the same poses."""
    from vo.frontend.track import global_gain

    uv = grid_points(step=12)
    glob, plain = FrontendConfig(lk_photometric="global"), FrontendConfig(lk_photometric="none")
    base = texture(np.random.default_rng(4))
    for gain in (1.0, 1.012, 0.99):
        a, b = _exposed(base, (3.3, -1.6), gain)
        pa, pb = build_pyramid(a, glob), build_pyramid(b, glob)
        assert global_gain(pa, pb, uv, uv, glob) == 1.0
        out_g, ok_g = track_points(pa, pb, uv, glob)
        out_n, ok_n = track_points(pa, pb, uv, plain)
        assert np.array_equal(out_g, out_n) and np.array_equal(ok_g, ok_n)
    # A change past the deadband is corrected; a deadband of 0 corrects every ratio.
    a, b = _exposed(base, (3.3, -1.6), 0.97)
    pa, pb = build_pyramid(a, glob), build_pyramid(b, glob)
    assert global_gain(pa, pb, uv, uv, glob) == pytest.approx(0.97, abs=0.001)
    a, b = _exposed(base, (3.3, -1.6), 0.99)
    pa, pb = build_pyramid(a, glob), build_pyramid(b, glob)
    assert global_gain(pa, pb, uv, uv, FrontendConfig(lk_gain_deadband=0.0)) == pytest.approx(0.99, abs=0.001)


def test_gain_deadband_is_validated():
    from vo.config import load_config
    from vo.errors import InputError

    assert load_config(None, ["frontend.lk_gain_deadband=0"]).frontend.lk_gain_deadband == 0.0
    for bad in ("-0.01", "1.5"):
        with pytest.raises(InputError, match="frontend.lk_gain_deadband"):
            load_config(None, [f"frontend.lk_gain_deadband={bad}"])
    with pytest.raises(InputError, match="frontend.lk_photometric"):
        load_config(None, ["frontend.lk_photometric=globl"])


def test_two_stage_lk_with_one_window_is_opencvs_single_call_bit_for_bit():
    """``frontend.lk_coarse_window_px``: the coarse levels (on the half-resolution images) and the
    finest one run as two OpenCV calls. With the coarse window equal to ``lk_window_px`` the two
    calls give OpenCV's single call exactly, positions and status, points at the border (where
    coarse levels fail) included, on a shift that only the coarse levels reach."""
    import vo.frontend.track as track

    base = texture(np.random.default_rng(11))
    a, b = to_u8(base, shifted(base, 17.3, -9.6))
    cfg = FrontendConfig()
    edge = np.array([[1.0, 1.0], [W - 2.0, 120.5]], np.float32)
    uv = np.concatenate([grid_points(step=12, margin=2), edge])
    pa, pb = build_pyramid(a, cfg), build_pyramid(b, cfg)
    for levels in (2, 4):
        one, ok_one = track._lk(a, b, uv, uv, cfg, levels - 1)
        two, ok_two = track._lk_two_stage(a, lambda: pa.half, b, lambda: pb.half, uv, uv, cfg, levels - 1,
                                          cfg.lk_window_px)
        assert ok_one.sum() > 0.5 * len(uv) and not ok_one.all()
        assert np.array_equal(ok_one, ok_two)
        assert np.array_equal(one[ok_one], two[ok_one])


def test_smaller_coarse_window_moves_only_where_the_finest_level_starts():
    """The default 9 px coarse window finds the 11 px window's sub-pixel answers on large shifts:
    the finest level, which fixes the track, is the same 11 px LK; only where it starts moves
    (measured at most 0.0027 px apart; the error against the true shift, 0.019-0.022 px median on
    this texture, is LK's own and the same for both)."""
    base = texture(np.random.default_rng(12))
    cfg = FrontendConfig()
    assert cfg.lk_coarse_window_px == 9 and cfg.lk_window_px == 11
    uv = grid_points(step=12)
    for shift in ((-14.4, 8.2), (23.6, -17.1), (5.3, 2.2)):
        a, b = to_u8(base, shifted(base, *shift))
        pa, pb = build_pyramid(a, cfg), build_pyramid(b, cfg)
        out, ok = track_points(pa, pb, uv, cfg)
        ref, ok_ref = track_points(pa, pb, uv, replace(cfg, lk_coarse_window_px=11))
        both = ok & ok_ref
        assert ok.mean() > 0.97 and abs(ok.mean() - ok_ref.mean()) < 0.01
        assert np.linalg.norm(out[both] - ref[both], axis=1).max() < 0.005
        err, err_ref = (np.linalg.norm(x[both] - (uv[both] + np.float32(shift)), axis=1) for x in (out, ref))
        assert abs(np.median(err) - np.median(err_ref)) < 0.001
