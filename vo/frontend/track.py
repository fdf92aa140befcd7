"""Pyramidal Lucas-Kanade tracking with a forward-backward check.

``cfg.pyramid_levels`` counts levels including the full-resolution one (``maxLevel = levels - 1``).

Pyramid reuse: the C++ API accepts pyramids from ``cv2.buildOpticalFlowPyramid``, but OpenCV's
Python bindings cannot pass them back (a list of Mats is rejected as ``prevImg``; opencv/opencv
issue #4777, still open, and so in OpenCV 5.1). ``Pyramid`` therefore holds the image and
``calcOpticalFlowPyrLK`` builds the levels itself on each call (about 1 ms per call at 1241x376,
measured in benchmarks/bench_vo.py under the "track" and "stereo" stages).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vo.config import FrontendConfig


@dataclass(frozen=True)
class Pyramid:
    """An image prepared for LK tracking (see the module docstring about pyramid reuse)."""

    image: np.ndarray
    width: int
    height: int


def build_pyramid(image: np.ndarray, cfg: FrontendConfig) -> Pyramid:
    image = np.ascontiguousarray(image, dtype=np.uint8)
    return Pyramid(image=image, width=image.shape[1], height=image.shape[0])


def _lk(src: Pyramid, dst: Pyramid, uv: np.ndarray, guess: np.ndarray, cfg: FrontendConfig):
    import cv2

    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.lk_max_iters, cfg.lk_eps_px)
    out, status, _ = cv2.calcOpticalFlowPyrLK(
        src.image,
        dst.image,
        uv.reshape(-1, 1, 2),
        guess.reshape(-1, 1, 2).copy(),
        winSize=(cfg.lk_window_px, cfg.lk_window_px),
        maxLevel=cfg.pyramid_levels - 1,
        criteria=criteria,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    return out.reshape(-1, 2), status.reshape(-1).astype(bool)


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
) -> tuple[np.ndarray, np.ndarray]:
    """Track ``uv_src`` (n, 2) from ``src`` into ``dst``.

    Returns the tracked positions (n, 2) float32 and a mask (n,) of points that LK tracked in both
    directions, whose backward track returns within ``cfg.fb_max_px`` of the start and that stay in
    the image. ``uv_guess`` (n, 2): initial positions in ``dst`` (e.g. a motion prediction); rows
    that are not finite or fall outside the image start from ``uv_src``.
    """
    uv_src = np.ascontiguousarray(uv_src, dtype=np.float32).reshape(-1, 2)
    n = uv_src.shape[0]
    if n == 0:
        return np.empty((0, 2), np.float32), np.empty(0, bool)
    if uv_guess is None:
        guess = uv_src.copy()
    else:
        guess = np.ascontiguousarray(uv_guess, dtype=np.float32).reshape(-1, 2).copy()
        bad = ~in_image(guess, dst.width, dst.height)
        guess[bad] = uv_src[bad]
    fwd, ok_f = _lk(src, dst, uv_src, guess, cfg)
    back, ok_b = _lk(dst, src, fwd, uv_src, cfg)
    fb = np.linalg.norm(back - uv_src, axis=1)
    ok = ok_f & ok_b & (fb <= cfg.fb_max_px) & in_image(fwd, dst.width, dst.height)
    return fwd.astype(np.float32), ok
