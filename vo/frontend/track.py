"""Pyramidal Lucas-Kanade tracking with a forward-backward check.

``cfg.pyramid_levels`` counts levels including the full-resolution one (``maxLevel = levels - 1``).

Brightness (``cfg.lk_photometric`` for tracking in time, ``cfg.lk_photometric_stereo`` for the
left -> right match). OpenCV's LK assumes that a point keeps its gray level from one image to the
other; an exposure change breaks that for the whole image, vignetting and a left/right gain
difference for parts of it. On band-limited textures a gain of 0.99 between the images moves
OpenCV's tracks by 0.26 px rms (0.03 px without), and at 0.95 the forward-backward check rejects
half of them (tests/test_frontend_track.py).

``"global"``: one gain for the whole image pair (``global_gain``), the source image scaled by it
(8-bit, rounded), then OpenCV's pyramidal LK in both directions on the scaled source, as with
``"none"``. A first gain is the median brightness ratio around the points at their predicted
positions (``photometric_gain``); when it is within ``cfg.lk_gain_deadband`` of 1 the images are
left as they are, so that without an exposure change the tracks are exactly those of ``"none"``.
Otherwise the gain is measured again where the points are: OpenCV's LK on the half-resolution
images with the first gain tracks them, and each patch's gain is solved together with a small
shift (``patch_gains``; the median is the answer). The first ratio alone is 0.2-0.4 % off when the
predictions are 3-4 px off, and 0.3 % moves the tracks by 0.02 px; the plain ratio at the tracks of
a wrong gain confirms that gain (LK moves each point to where the brightness fits it), which the
shift solved with the gain undoes.

With ``"gain"`` or ``"affine"`` a track is found in two
steps: OpenCV's pyramidal LK on the half-resolution images (every level but the finest), with the
source image scaled by the brightness ratio of the two images around the points
(``photometric_gain``) so that a global change does not mislead the coarse levels; then Gauss-Newton
at full resolution on the position with a gain (``"gain"``: dst ~ a src, what an exposure time,
an analogue gain or a lens's falloff does) or a gain and a bias (``"affine"``: dst ~ a src + b) of
each patch solved at every iteration (``refine_photometric``). The bias costs information: a patch
that is a ramp along x (an edge blurred by a horizontal motion) shifted along x is a bias change,
so the model cannot tell the two apart. ``"none"``: OpenCV's LK on every level, nothing else.

Pyramid reuse: the C++ API accepts pyramids from ``cv2.buildOpticalFlowPyramid``, but OpenCV's
Python bindings cannot pass them back (a list of Mats is rejected as ``prevImg``; opencv/opencv
issue #4777, still open, and so in OpenCV 5.1). ``Pyramid`` therefore holds the image (and, made on
first use, its half-resolution and float copies) and ``calcOpticalFlowPyrLK`` builds the levels
itself on each call (about 1 ms per call at 1241x376, measured in benchmarks/bench_vo.py under the
"track" and "stereo" stages).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np

from vo.config import FrontendConfig


@dataclass(frozen=True)
class Pyramid:
    """An image prepared for LK tracking (see the module docstring about pyramid reuse)."""

    image: np.ndarray
    width: int
    height: int

    @cached_property
    def image_f32(self) -> np.ndarray:
        """The image as float32, for the bilinear patches of ``refine_photometric``."""
        return self.image.astype(np.float32)

    @cached_property
    def half(self) -> np.ndarray:
        """The image at half resolution (``cv2.pyrDown``, as OpenCV's own pyramid makes level 1)."""
        import cv2

        return cv2.pyrDown(self.image)

    @cached_property
    def quarter(self) -> np.ndarray:
        """The image at a quarter of the resolution (``cv2.pyrDown`` twice), for the coarse block
        matching of ``vo.frontend.stereo.coarse_disparity_guess``."""
        import cv2

        return cv2.pyrDown(self.half)

    @cached_property
    def eighth_mean3(self) -> np.ndarray:
        """The image at an eighth of the resolution (float32), each pixel the mean of its 3x3
        neighbourhood (edges replicated), for ``photometric_gain``."""
        import cv2

        eighth = cv2.pyrDown(self.quarter).astype(np.float32)
        return cv2.blur(eighth, (3, 3), borderType=cv2.BORDER_REPLICATE)


def build_pyramid(image: np.ndarray, cfg: FrontendConfig) -> Pyramid:
    image = np.ascontiguousarray(image, dtype=np.uint8)
    return Pyramid(image=image, width=image.shape[1], height=image.shape[0])


def _lk(src: np.ndarray, dst: np.ndarray, uv: np.ndarray, guess: np.ndarray, cfg: FrontendConfig,
        max_level: int, window_px: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    w = cfg.lk_window_px if window_px is None else int(window_px)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.lk_max_iters, cfg.lk_eps_px)
    out, status, _ = cv2.calcOpticalFlowPyrLK(
        src,
        dst,
        np.ascontiguousarray(uv, dtype=np.float32).reshape(-1, 1, 2),
        np.ascontiguousarray(guess, dtype=np.float32).reshape(-1, 1, 2).copy(),
        winSize=(w, w),
        maxLevel=max_level,
        criteria=criteria,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    return out.reshape(-1, 2), status.reshape(-1).astype(bool)


def _lk_split(src: np.ndarray, src_half, dst: np.ndarray, dst_half, uv: np.ndarray, guess: np.ndarray,
              cfg: FrontendConfig, max_level: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's pyramidal LK on ``max_level + 1`` levels, the coarse ones (every level but the finest)
    with a ``cfg.lk_coarse_window_px`` window (``_lk_two_stage``); one call when that is
    ``lk_window_px`` or there is one level."""
    if max_level == 0 or cfg.lk_coarse_window_px == cfg.lk_window_px:
        return _lk(src, dst, uv, guess, cfg, max_level)
    return _lk_two_stage(src, src_half, dst, dst_half, uv, guess, cfg, max_level, cfg.lk_coarse_window_px)


def _lk_two_stage(src: np.ndarray, src_half, dst: np.ndarray, dst_half, uv: np.ndarray, guess: np.ndarray,
                  cfg: FrontendConfig, max_level: int, coarse_px: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's LK in two calls: levels 1..``max_level`` with a ``coarse_px`` window on the
    half-resolution images (``src_half``, ``dst_half``: callables that return them), then level 0
    from there with ``cfg.lk_window_px``. OpenCV's level 1 is ``cv2.pyrDown`` of its level 0 and its
    level coordinates are the full-resolution ones halved, so with ``coarse_px = lk_window_px`` this
    is OpenCV's single call bit for bit, status included: a coarse level that fails (window out of
    the image, too little texture) leaves the guess as it was, and only level 0 decides the status
    (tests/test_frontend_track.py)."""
    half = np.float32(0.5)
    coarse, _ = _lk(src_half(), dst_half(), np.asarray(uv, np.float32) * half,
                    np.asarray(guess, np.float32) * half, cfg, max_level - 1, coarse_px)
    return _lk(src, dst, uv, coarse * np.float32(2.0), cfg, 0)


def _half_of(p: Pyramid, image: np.ndarray):
    """A callable that returns ``image`` at half resolution: ``p.half`` when ``image`` is ``p``'s own,
    else its ``cv2.pyrDown`` (a gain-scaled copy), made on the first call."""
    if image is p.image:
        return lambda: p.half
    import cv2

    return cache(lambda: cv2.pyrDown(image))


def pyramid_reach_px(cfg: FrontendConfig) -> float:
    """How far (px) from its guess a temporal track can be found: the coarsest level's half window
    (``lk_coarse_window_px``) at that level's scale, ``2^(pyramid_levels - 1)`` (32 px by default;
    ``lk_window_px`` with one level)."""
    if cfg.pyramid_levels == 1:
        return float(cfg.lk_window_px // 2)
    return float((cfg.lk_coarse_window_px // 2) * 2 ** (cfg.pyramid_levels - 1))


def in_image(uv: np.ndarray, width: int, height: int, margin_px: float = 0.0) -> np.ndarray:
    return (
        np.isfinite(uv).all(axis=1)
        & (uv[:, 0] >= margin_px)
        & (uv[:, 0] <= width - 1 - margin_px)
        & (uv[:, 1] >= margin_px)
        & (uv[:, 1] <= height - 1 - margin_px)
    )


def track_points(
    src: Pyramid,
    dst: Pyramid,
    uv_src: np.ndarray,
    cfg: FrontendConfig,
    uv_guess: np.ndarray | None = None,
    photometric: str | None = None,
    levels: int | None = None,
    with_fb: bool = False,
    accept=None,
    gain: float | None = None,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Track ``uv_src`` (n, 2) from ``src`` into ``dst``.

    Returns the tracked positions (n, 2) float32 and a mask (n,) of points that LK tracked in both
    directions, whose backward track returns within ``cfg.fb_max_px`` of the start and that stay in
    the image. ``uv_guess`` (n, 2): initial positions in ``dst`` (e.g. a motion prediction); rows
    that are not finite or fall outside the image start from ``uv_src``. ``photometric``: the
    brightness model (``"none"``, ``"global"``, ``"gain"``, ``"affine"``; see the module docstring),
    by default ``cfg.lk_photometric``. ``levels``: pyramid levels of OpenCV's LK in both directions
    (``"none"`` and ``"global"``), by default ``cfg.pyramid_levels``; fewer suit good guesses.
    ``with_fb``: also return each point's forward-backward distance (n,) px (inf where LK failed
    or the forward track was rejected). ``gain`` (``"global"`` only): the brightness ratio dst / src
    to use, known beforehand (the stereo rig's, ``FlowFrontend.stereo``), instead of measuring it
    per call with ``global_gain``; 1.0 gives exactly the tracks of ``"none"``. ``accept``: a
    further test ``accept(uv_src, fwd) -> (n,) bool`` of the forward tracks (the stereo match's
    epipolar and disparity check). The backward track, which costs as much as the forward one,
    runs only on the points whose forward track succeeded, stayed in the image and passes
    ``accept`` (each LK point is independent, so the others' results are unchanged); the rest are
    rejected. On the snippet 52 % of the new corners' stereo matches and 6.6 % of the temporal
    tracks fail there.
    """
    model = cfg.lk_photometric if photometric is None else photometric
    if model not in PHOTOMETRIC_MODELS:
        raise ValueError(f"unknown brightness model {model!r}")
    uv_src = np.ascontiguousarray(uv_src, dtype=np.float32).reshape(-1, 2)
    n = uv_src.shape[0]
    if n == 0:
        empty = np.empty((0, 2), np.float32), np.empty(0, bool)
        return (*empty, np.empty(0)) if with_fb else empty
    if uv_guess is None:
        guess = uv_src.copy()
    else:
        guess = np.ascontiguousarray(uv_guess, dtype=np.float32).reshape(-1, 2).copy()
        bad = ~in_image(guess, dst.width, dst.height)
        guess[bad] = uv_src[bad]
    if model in ("none", "global"):
        src_img = src.image
        if model == "global":
            gain = global_gain(src, dst, uv_src, guess, cfg) if gain is None else float(gain)
            if gain != 1.0:
                src_img = scaled(src.image, gain)
        max_level = (cfg.pyramid_levels if levels is None else int(levels)) - 1
        src_half = _half_of(src, src_img)
        fwd, ok_f = _lk_split(src_img, src_half, dst.image, lambda: dst.half, uv_src, guess, cfg, max_level)
    else:
        gain = photometric_gain(src, dst, uv_src, guess)
        fwd, ok_f = _track_photometric(src, dst, uv_src, guess, cfg, gain, model)
    ok_f = ok_f & in_image(fwd, dst.width, dst.height)
    if accept is not None:
        ok_f &= np.asarray(accept(uv_src, fwd), bool)
    back = np.full_like(uv_src, np.nan)
    ok_b = np.zeros(n, bool)
    sel = np.flatnonzero(ok_f)
    if sel.size:
        if model in ("none", "global"):
            back[sel], ok_b[sel] = _lk_split(dst.image, lambda: dst.half, src_img, src_half, fwd[sel],
                                             uv_src[sel], cfg, max_level)
        else:
            back[sel], ok_b[sel] = _track_photometric(dst, src, fwd[sel], uv_src[sel], cfg, 1.0 / gain, model)
    fb = np.linalg.norm(back - uv_src, axis=1)
    ok = ok_f & ok_b & (fb <= cfg.fb_max_px)
    if with_fb:
        return fwd.astype(np.float32), ok, np.where(ok_f & ok_b, fb, np.inf)
    return fwd.astype(np.float32), ok


def _track_photometric(src: Pyramid, dst: Pyramid, uv: np.ndarray, guess: np.ndarray, cfg: FrontendConfig,
                       gain: float, model: str) -> tuple[np.ndarray, np.ndarray]:
    """One direction of ``"gain"`` / ``"affine"`` tracking: the coarse levels by OpenCV at half
    resolution on the gain-compensated source, then ``refine_photometric`` at full resolution."""
    if abs(gain - 1.0) <= GAIN_DEADBAND:
        gain = 1.0
    coarse, ok = _lk_coarse(src, dst, uv, guess, cfg, gain)
    fine, ok_fine = refine_photometric(src, dst, uv, np.where(ok[:, None], coarse, np.nan), cfg, model)
    ok &= ok_fine
    fine[~ok] = coarse[~ok]
    return fine, ok


def _lk_coarse(src: Pyramid, dst: Pyramid, uv: np.ndarray, guess: np.ndarray, cfg: FrontendConfig,
               gain: float) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's LK on every level but the finest (on the half-resolution images; with a single level
    the full-resolution one), the source scaled by ``gain``: full-resolution positions and status."""
    if cfg.pyramid_levels == 1:
        return _lk(scaled(src.image, gain), dst.image, uv, guess, cfg, 0)
    out, ok = _lk(scaled(src.half, gain), dst.half, _to_half(uv), _to_half(guess), cfg,
                  cfg.pyramid_levels - 2)
    return (out + np.float32(0.5)) * np.float32(2.0) - np.float32(0.5), ok


def _to_half(uv: np.ndarray) -> np.ndarray:
    """Full-resolution pixel -> half-resolution pixel (pixel centres at integers in both)."""
    return (uv + np.float32(0.5)) * np.float32(0.5) - np.float32(0.5)


PHOTOMETRIC_MODELS = ("none", "global", "gain", "affine")

GAIN_DEADBAND = 0.01
"""``"gain"`` / ``"affine"``: ``photometric_gain`` ratios within 1 +- this leave the source of the
coarse levels as it is: OpenCV's coarse levels land well within ``refine_photometric``'s reach at
such gains."""

MIN_GAIN_POINTS = 10
"""``photometric_gain`` and ``global_gain`` need this many usable points; with fewer the gain is 1
(``global_gain``: the first estimate)."""

MAX_GAIN_POINTS = 100
"""``global_gain`` tracks and measures at most this many of the points (evenly spread over them)."""


def well_exposed(*gray: np.ndarray) -> np.ndarray:
    """Where every one of the arrays ``gray`` (gray levels, same shape) is neither (nearly) black
    nor saturated: within 8 < g < 247, where a brightness ratio means a gain."""
    return np.logical_and.reduce([(g > 8) & (g < 247) for g in gray])


def scaled(image: np.ndarray, gain: float) -> np.ndarray:
    """``image`` (8-bit) times ``gain``, rounded to the nearest gray level and saturated; the image
    itself at a gain of exactly 1."""
    if gain == 1.0:
        return image
    import cv2

    return cv2.convertScaleAbs(image, alpha=float(gain))


def global_gain(src: Pyramid, dst: Pyramid, uv_src: np.ndarray, uv_guess: np.ndarray,
                cfg: FrontendConfig) -> float:
    """The brightness ratio dst / src of the whole image pair for ``"global"`` (module docstring);
    exactly 1.0 when it is within ``cfg.lk_gain_deadband`` of 1.

    First ``photometric_gain`` at the predicted positions ``uv_guess``. When that is outside the
    deadband, OpenCV's LK on the half-resolution images (the source scaled by that first ratio)
    tracks up to ``MAX_GAIN_POINTS`` of the points and the answer is the median of their
    ``patch_gains`` at the tracks (the first ratio when fewer than ``MIN_GAIN_POINTS`` have one).
    """
    gain = photometric_gain(src, dst, uv_src, uv_guess)
    if abs(gain - 1.0) <= cfg.lk_gain_deadband:
        return 1.0
    step = -(-uv_src.shape[0] // MAX_GAIN_POINTS)  # every step-th point: at most MAX_GAIN_POINTS
    uv_src, uv_guess = uv_src[::step], uv_guess[::step]
    tracked, ok = _lk_coarse(src, dst, uv_src, uv_guess, cfg, gain)
    a = patch_gains(src, dst, uv_src[ok], tracked[ok], cfg.lk_window_px // 2)
    a = a[np.isfinite(a)]
    if a.size >= MIN_GAIN_POINTS:
        gain = float(np.median(a))
    return 1.0 if abs(gain - 1.0) <= cfg.lk_gain_deadband else gain


def patch_gains(src: Pyramid, dst: Pyramid, uv_src: np.ndarray, uv_dst: np.ndarray,
                half_px: int) -> np.ndarray:
    """Per point, the gain a of dst(uv_dst + d + w) ~ a src(uv_src + w) over the (2 half_px + 1)^2
    window w, solved jointly with a small shift d (one Gauss-Newton step from ``uv_dst``): (n,),
    NaN where a patch has no texture, leaves the image or holds (nearly) black or saturated pixels.

    Solving for the shift too keeps the gain free of the error of ``uv_dst``: LK with the wrong
    gain moves a point to where dst matches that gain times src, and the plain brightness ratio at
    such a track confirms the wrong gain (tests/test_frontend_track.py)."""
    import cv2

    n = uv_src.shape[0]
    out = np.full(n, np.nan)
    if n == 0:
        return out
    k = np.arange(-half_px - 1, half_px + 2, dtype=np.float32)
    oy, ox = (g.reshape(1, -1) for g in np.meshgrid(k, k, indexing="ij"))
    s = k.size

    def patches(p: Pyramid, uv: np.ndarray) -> np.ndarray:
        uv = np.ascontiguousarray(uv, dtype=np.float32)
        return cv2.remap(p.image_f32, uv[:, 0:1] + ox, uv[:, 1:2] + oy, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).reshape(n, s, s)

    t = patches(src, uv_src)[:, 1:-1, 1:-1].reshape(n, -1).astype(np.float64)
    d_ext = patches(dst, uv_dst).astype(np.float64)
    d = d_ext[:, 1:-1, 1:-1].reshape(n, -1)
    cols = (0.5 * (d_ext[:, 1:-1, 2:] - d_ext[:, 1:-1, :-2]).reshape(n, -1),
            0.5 * (d_ext[:, 2:, 1:-1] - d_ext[:, :-2, 1:-1]).reshape(n, -1), t)
    # d + gx dx + gy dy = a t in the least-squares sense: the normal equations in (dx, dy, -a)
    m = np.empty((n, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            m[:, i, j] = m[:, j, i] = np.einsum("np,np->n", cols[i], cols[j])
    rhs = np.stack([np.einsum("np,np->n", c, d) for c in cols], axis=1)
    good = (in_image(uv_src, src.width, src.height, half_px + 1)
            & in_image(uv_dst, dst.width, dst.height, half_px + 1)
            & well_exposed(t.min(axis=1), t.max(axis=1), d.min(axis=1), d.max(axis=1))
            & (np.linalg.det(m) > 1e-9 * np.einsum("nkk->n", m) ** 3))
    if good.any():
        a = -np.linalg.solve(m[good], -rhs[good][:, :, None])[:, 2, 0]
        out[np.flatnonzero(good)] = np.where((a > 0.2) & (a < 5.0), a, np.nan)
    return out


def photometric_gain(src: Pyramid, dst: Pyramid, uv_src: np.ndarray, uv_dst: np.ndarray) -> float:
    """Median over the points of dst's brightness around ``uv_dst`` over src's around ``uv_src``.

    Brightness: a 3x3 sample of the eighth-resolution image at the point (it spans ~24 px), so that
    a motion prediction or a disparity guess a few pixels off hardly changes it. Points in (nearly)
    black or saturated areas are left out; with fewer than ``MIN_GAIN_POINTS`` left the gain is 1.
    """
    import cv2

    def brightness(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
        # the mean of bilinear samples at the 9 offsets -1..1 (eighth-resolution pixels) of the point
        # is the bilinear sample of the 3x3 mean image
        e = (uv.astype(np.float32) + np.float32(0.5)) * np.float32(0.125) - np.float32(0.5)
        return cv2.remap(img, e[:, 0:1], e[:, 1:2], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[:, 0]

    bs, bd = brightness(src.eighth_mean3, uv_src), brightness(dst.eighth_mean3, uv_dst)
    good = well_exposed(bs, bd)
    if good.sum() < MIN_GAIN_POINTS:
        return 1.0
    return float(np.median(bd[good] / bs[good]))


REFINE_MAX_STEP_PX = 2.0
"""``refine_photometric`` gives up on a point that it moves farther than this from its start."""


def refine_photometric(src: Pyramid, dst: Pyramid, uv_src: np.ndarray, uv_dst: np.ndarray,
                       cfg: FrontendConfig, model: str = "gain") -> tuple[np.ndarray, np.ndarray]:
    """``uv_dst`` refined so that dst(uv_dst + w) ~ a src(uv_src + w) (+ b with ``model="affine"``)
    over the LK window.

    Gauss-Newton on the position with the gain a (and bias b) of each patch eliminated: at every
    iteration a (and b) are the least-squares fit of the destination patch to the template, so that
    the residual is orthogonal to span{template} (span{template, 1}), and the position step uses
    the template's gradients with that span projected out (Hager and Belhumeur 1998; the
    inverse-compositional normal matrix, made once per point, scaled by a^2). Patches are bilinear
    samples of the float images (``cv2.remap``), gradients Scharr derivatives of the template.

    Returns the positions (n, 2) float32 (the start where the refinement failed) and a mask (n,) of
    points that converged: a template with texture after the projection (its smallest eigenvalue
    per pixel above ``cfg.lk_min_eig_per_px``), a gain in 0.2..5 and a final position within
    ``REFINE_MAX_STEP_PX`` of the start.
    """
    import cv2

    uv_src = np.ascontiguousarray(uv_src, dtype=np.float32).reshape(-1, 2)
    n = uv_src.shape[0]
    half = cfg.lk_window_px // 2
    k = np.arange(-half - 1, half + 2, dtype=np.float32)
    oy, ox = (g.reshape(1, -1) for g in np.meshgrid(k, k, indexing="ij"))
    s = k.size
    ext = cv2.remap(src.image_f32, uv_src[:, 0:1] + ox, uv_src[:, 1:2] + oy, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE).reshape(n, s, s)
    tmpl = ext[:, 1:-1, 1:-1].reshape(n, -1)
    npx = tmpl.shape[1]
    with_bias = model == "affine"
    if with_bias:
        tmpl = tmpl - tmpl.mean(axis=1, keepdims=True)
    # Scharr derivatives (as OpenCV's LK), then the part orthogonal to span{template} (span{1, template})
    ddx = ext[:, :, 2:] - ext[:, :, :-2]
    ddy = ext[:, 2:, :] - ext[:, :-2, :]
    g = np.empty((n, 2, npx), np.float32)
    g[:, 0] = ((3.0 / 32) * (ddx[:, :-2] + ddx[:, 2:]) + (10.0 / 32) * ddx[:, 1:-1]).reshape(n, -1)
    g[:, 1] = ((3.0 / 32) * (ddy[:, :, :-2] + ddy[:, :, 2:]) + (10.0 / 32) * ddy[:, :, 1:-1]).reshape(n, -1)
    stt = np.einsum("ij,ij->i", tmpl, tmpl)
    inv_stt = np.divide(1.0, stt, out=np.zeros_like(stt), where=stt > 0)
    if with_bias:
        g -= g.mean(axis=2, keepdims=True)
    g -= (np.einsum("nkp,np->nk", g, tmpl) * inv_stt[:, None])[:, :, None] * tmpl[:, None, :]
    m = np.einsum("nkp,nlp->nkl", g, g).astype(np.float64)  # (n, 2, 2) normal matrices
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] ** 2
    tr = m[:, 0, 0] + m[:, 1, 1]
    min_eig = 0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0))) / npx
    q = np.array(uv_dst, dtype=np.float32).reshape(-1, 2)
    start = q.copy()
    inside = in_image(q, dst.width, dst.height, half + 1) & in_image(uv_src, src.width, src.height, half + 1)
    ok = inside & (min_eig > cfg.lk_min_eig_per_px) & (stt > 0)
    # One operator per point: rows 0-1 map a patch to -(normal matrix)^-1 g^T patch (the step times
    # the gain), row 2 to the gain (g is orthogonal to the template (and 1): aT (+ b) drops out).
    inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=ok).astype(np.float32)[:, None]
    i00, i01, i11 = m[:, 1, 1, None] * inv_det, -m[:, 0, 1, None] * inv_det, m[:, 0, 0, None] * inv_det
    op = np.empty((n, 3, npx), np.float32)
    np.multiply(g[:, 0], -i00, out=op[:, 0])
    op[:, 0] -= i01 * g[:, 1]
    np.multiply(g[:, 0], -i01, out=op[:, 1])
    op[:, 1] -= i11 * g[:, 1]
    np.multiply(tmpl, inv_stt[:, None], out=op[:, 2])
    k2 = np.arange(-half, half + 1, dtype=np.float32)
    wy, wx = (v.reshape(1, -1) for v in np.meshgrid(k2, k2, indexing="ij"))
    active = np.flatnonzero(ok)
    for _ in range(cfg.lk_max_iters):
        if active.size == 0:
            break
        qa = q[active]
        patch = cv2.remap(dst.image_f32, qa[:, 0:1] + wx, qa[:, 1:2] + wy, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
        u = np.einsum("nkp,np->nk", op[active], patch)
        a = u[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            step = u[:, :2] / a[:, None]
        bad = ~(np.isfinite(step).all(axis=1) & (a > 0.2) & (a < 5.0))
        step[bad] = 0.0
        qa += step
        q[active] = qa
        bad |= ~(np.abs(qa - start[active]).max(axis=1) <= REFINE_MAX_STEP_PX)
        ok[active[bad]] = False
        active = active[~bad & (np.hypot(step[:, 0], step[:, 1]) >= cfg.lk_eps_px)]
    ok &= in_image(q, dst.width, dst.height, half + 1)
    q[~ok] = start[~ok]
    return q, ok


def global_shift(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """The image motion (2,) px, (du, dv), that best aligns ``dst`` with ``src`` as a whole (``dst``
    about ``src`` moved by it): phase correlation (``cv2.phaseCorrelate``, Hanning window) of the two
    images at an eighth of their resolution, scaled back. A guess for tracks that the motion
    prediction lost (a swing of the camera between two frames: ``vo.pipeline``, the backend's
    ``track_retry_fraction``), not a measurement: it ignores parallax and roll. None when the images
    differ in size or are too small (under 16 px at an eighth) or the peak is not finite."""
    import cv2

    src, dst = np.asarray(src), np.asarray(dst)
    if src.shape != dst.shape or src.ndim != 2:
        return None
    a, b = src, dst
    for _ in range(3):
        a, b = cv2.pyrDown(a), cv2.pyrDown(b)
    if min(a.shape) < 16:
        return None
    a, b = a.astype(np.float32), b.astype(np.float32)
    window = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_32F)
    (du, dv), _ = cv2.phaseCorrelate(a, b, window)
    shift = np.array([du * src.shape[1] / a.shape[1], dv * src.shape[0] / a.shape[0]])
    return shift if np.all(np.isfinite(shift)) else None
