"""Front ends: they turn stereo frames into tracks (persistent id, left pixel, right-image u).

``FlowFrontend`` (``--mode stereo``, vo.frontend.flow): FAST per grid cell + pyramidal LK.
``DescriptorFrontend`` (``--mode descriptor``, vo.frontend.descriptor): ORB matched by descriptor.
Both expose ``prepare(frame)``, ``warps(uv_prev, points_w, T_w_prev, T_w_pred)`` (the predicted
patch warps ``track`` corrects for, or None), ``track(prev, cur, tracks, guess_uv, warps)``,
``stereo(cur, tracks, disparity_guess_px)``, ``detect(cur, tracks)`` and ``effective()`` (what
they measured of the rig, for the stats) and feed the same back end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tracks:
    """Points followed through the images, one row per track.

    ids : (n,) int64 landmark/track id (-1 before the back end assigns one).
    uv : (n, 2) float32 left-image pixel in the current frame.
    u_right : (n,) float64 right-image u of the same point, NaN when not matched in the right image.
    desc : (n, 32) uint8 ORB descriptors (descriptor mode) or None.
    weight : (n,) float64 weight of the current observation in pose estimation and bundle adjustment
        (the inverse of its variance relative to a perfect track, ``frontend.fb_weight_px``), or None
        (every observation 1).
    """

    ids: np.ndarray
    uv: np.ndarray
    u_right: np.ndarray
    desc: np.ndarray | None = None
    weight: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @staticmethod
    def empty(with_desc: bool = False) -> Tracks:
        return Tracks(
            np.empty(0, np.int64),
            np.empty((0, 2), np.float32),
            np.empty(0),
            np.empty((0, 32), np.uint8) if with_desc else None,
        )

    def subset(self, sel: np.ndarray) -> Tracks:
        return Tracks(
            self.ids[sel], self.uv[sel], self.u_right[sel], None if self.desc is None else self.desc[sel],
            None if self.weight is None else self.weight[sel],
        )

    def weights(self) -> np.ndarray:
        """The observation weights (n,), ones where none were given."""
        return np.ones(len(self)) if self.weight is None else np.asarray(self.weight, float)

    def concat(self, other: Tracks) -> Tracks:
        desc = None
        if self.desc is not None and other.desc is not None:
            desc = np.concatenate([self.desc, other.desc])
        return Tracks(
            np.concatenate([self.ids, other.ids]),
            np.concatenate([self.uv, other.uv]).astype(np.float32),
            np.concatenate([self.u_right, other.u_right]),
            desc,
            None if self.weight is None and other.weight is None
            else np.concatenate([self.weights(), other.weights()]),
        )
