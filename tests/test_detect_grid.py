"""Corner selection's compiled distance test to existing tracks (vo.frontend.kernels.near_any)
gives exactly what scipy's k-d tree gives, and so does ``detect_grid`` with it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from vo.config import FrontendConfig
from vo.frontend import detect
from vo.frontend.kernels import near_any


def _kdtree_near_any(existing, pts, radius):
    if len(existing) == 0 or len(pts) == 0:
        return np.zeros(len(pts), bool)
    d, _ = cKDTree(existing).query(pts, k=1, distance_upper_bound=radius)
    return np.isfinite(d)


def test_near_any_is_the_kdtree_test_including_points_on_the_radius():
    rng = np.random.default_rng(3)
    for trial in range(100):
        m, n = int(rng.integers(0, 400)), int(rng.integers(0, 2000))
        existing = rng.uniform(-20, 1260, (m, 2))
        pts = rng.integers(-30, 1270, (n, 2)).astype(np.float64)
        if m and n:
            k = min(n, 60)  # on the circle of radius 10 and a hair inside and outside it
            idx = rng.integers(0, m, k)
            ang = rng.uniform(0, 2 * np.pi, k)
            rad = 10.0 + rng.choice([-1e-9, 0.0, 1e-9], k)
            pts[:k] = existing[idx] + rad[:, None] * np.c_[np.cos(ang), np.sin(ang)]
        np.testing.assert_array_equal(near_any(existing, pts, 10.0), _kdtree_near_any(existing, pts, 10.0),
                                      err_msg=f"trial {trial}")
    on_and_inside = np.array([[10.0, 0.0], [9.999999, 0.0]])
    assert near_any(np.zeros((1, 2)), on_and_inside, 10.0).tolist() == [False, True]


def _textured(rng, h=188, w=620, contrast=60.0):
    import cv2

    t = cv2.GaussianBlur(rng.standard_normal((h, w)), (0, 0), 1.5)
    return np.clip(128 + contrast * t / t.std() + rng.normal(0, 1.0, (h, w)), 0, 255).round().astype(np.uint8)


@pytest.mark.parametrize("contrast, weak", [(60.0, False), (3.0, True)])
def test_detect_grid_equals_the_kdtree_selection(monkeypatch, contrast, weak):
    rng = np.random.default_rng(11)
    img = _textured(rng, contrast=contrast)
    cfg = FrontendConfig(weak_min_corners=400 if weak else 160)
    h, w = img.shape
    existing = np.c_[rng.uniform(0, w, 150), rng.uniform(0, h, 150)]
    got = detect.detect_grid(img, existing, cfg)

    monkeypatch.setattr(detect, "near_any", _kdtree_near_any)
    want = detect.detect_grid(img, existing, cfg)
    assert len(want) > 100
    np.testing.assert_array_equal(got, want)
    if weak:  # the weak-corner pass ran: more points than FAST alone gives
        assert len(want) > len(detect.detect_grid(img, existing, FrontendConfig(weak_min_corners=0)))
