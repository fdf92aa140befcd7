"""The optical-flow front end (``--mode stereo``): FAST per grid cell, pyramidal LK, stereo LK.

Each image is prepared once (``prepare``; the right one on first use) and serves the temporal
tracking (previous left -> current left), the stereo matching (current left -> current right) and, at
the next frame, the source of the temporal tracking. OpenCV's Python bindings cannot take prebuilt
pyramids, so each LK call builds its own (see ``vo.frontend.track``); the pipeline keeps the number of
calls to two forward/backward pairs per frame instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from vo.backend.camera import StereoCamera
from vo.config import VOConfig
from vo.dataset import StereoFrame
from vo.frontend import Tracks
from vo.frontend.detect import detect_grid
from vo.frontend.stereo import match_stereo_lk
from vo.frontend.track import Pyramid, build_pyramid, track_points


@dataclass
class FlowView:
    """A frame prepared for flow tracking; the right pyramid is built on first use."""

    frame: StereoFrame
    left: Pyramid
    _right: Pyramid | None = field(default=None, repr=False)

    def right(self, cfg) -> Pyramid:
        if self._right is None:
            self._right = build_pyramid(self.frame.right, cfg)
        return self._right


def fb_weight(fb_px: np.ndarray, scale_px: float) -> np.ndarray | None:
    """Weight of a track's new observation from its forward-backward distance ``fb_px``:
    ``(s / (s + fb))^2`` with ``s = scale_px``, the inverse variance of a track error that grows as
    ``s + fb`` (relative to a perfect track); None (all 1) when ``scale_px`` is 0.

    Measured on the demo render against the ground truth (one-frame tracks, their distance from
    the true epipolar line, median): forward-backward distance 0-0.02 / 0.02-0.05 / 0.05-0.1 /
    0.1-0.2 px, error 0.047 / 0.078 / 0.136 / 0.21 px: about 0.042 px + 1.2 fb."""
    if not scale_px > 0:
        return None
    s = float(scale_px)
    return (s / (s + np.asarray(fb_px, float))) ** 2


class FlowFrontend:
    """FAST per grid cell + pyramidal LK with forward-backward check + stereo LK (``--mode stereo``)."""

    with_desc = False

    def __init__(self, cfg: VOConfig, cam: StereoCamera):
        self.cfg = cfg
        self.cam = cam

    def prepare(self, frame: StereoFrame) -> FlowView:
        return FlowView(frame, build_pyramid(frame.left, self.cfg.frontend))

    def track(self, prev: FlowView, cur: FlowView, tracks: Tracks, guess_uv: np.ndarray | None) -> Tracks:
        f = self.cfg.frontend
        uv, ok, fb = track_points(prev.left, cur.left, tracks.uv, f, guess_uv, with_fb=True)
        out = tracks.subset(ok)
        return replace(out, uv=uv[ok], u_right=np.full(int(ok.sum()), np.nan),
                       weight=fb_weight(fb[ok], f.fb_weight_px))

    def stereo(self, cur: FlowView, tracks: Tracks, disparity_guess_px: np.ndarray | None) -> Tracks:
        u_right = match_stereo_lk(
            cur.left, cur.right(self.cfg.frontend), tracks.uv, self.cam, self.cfg.frontend, self.cfg.stereo,
            disparity_guess_px,
        )
        return replace(tracks, u_right=u_right)

    def detect(self, cur: FlowView, tracks: Tracks) -> Tracks:
        """New corners in empty grid cells (ids -1, no right-image match yet)."""
        uv = detect_grid(cur.frame.left, tracks.uv, self.cfg.frontend)
        return Tracks(np.full(len(uv), -1, np.int64), uv, np.full(len(uv), np.nan))
