"""The aged feature set on constructed tracks, with exact expected ages; the flow outlier filter on
known flows; the stop detector's unit."""

from __future__ import annotations

import numpy as np
import pytest

from vo.frontend.rafset import (
    FeatureSet,
    RafsetParams,
    flow_inliers,
    mean_flow_mrad,
    predicted_uv,
    refill,
    thin,
    track_update,
)

P = RafsetParams(overlap_radius_px=3.0, reappear_radius_px=3.0, reappear_max_frames=3, max_features=100)
W = 640  # image width for the refill grid
CELL = 40.0


def step(fs: FeatureSet, shift=(2.0, 0.0), fail=(), params=P) -> FeatureSet:
    """Track every active feature by ``shift``; the rows (feature ids) in ``fail`` fail."""
    uv = fs.uv + np.asarray(shift, np.float32)
    ok = fs.active & ~np.isin(fs.ids, list(fail))
    return track_update(fs, uv, ok, params)


def row(fs: FeatureSet, fid: int) -> int:
    (r,) = np.flatnonzero(fs.ids == fid)
    return int(r)


def three() -> FeatureSet:
    return FeatureSet.empty().with_new([[100, 100], [200, 100], [300, 100]], frame=0)


def test_aging_counts_tracked_frames():
    fs = three()
    assert fs.age.tolist() == [1, 1, 1]
    for _ in range(4):
        fs = step(fs)
    assert fs.age.tolist() == [5, 5, 5]
    assert fs.uv[0].tolist() == [108.0, 100.0] and fs.flow[0].tolist() == [2.0, 0.0]
    fs = step(fs, fail=[1])
    assert fs.age[row(fs, 0)] == 6 and fs.age[row(fs, 2)] == 6


def test_no_aging_keeps_every_age_at_one():
    p = RafsetParams(aging=False)
    fs = three()
    for _ in range(3):
        fs = step(fs, params=p)
    fs = step(fs, fail=[0], params=p)
    assert fs.age.tolist() == [1, 1, 1]


def test_de_aging_divides_the_saved_age_by_num_failed():
    fs = three()
    for _ in range(5):
        fs = step(fs)  # age 6
    fs = step(fs, fail=[1])
    r = row(fs, 1)
    assert (fs.lost_frames[r], fs.num_failed[r], fs.saved_age[r], fs.age[r]) == (1, 1, 6.0, 6.0)
    fs = step(fs, fail=[1])
    r = row(fs, 1)
    assert (fs.lost_frames[r], fs.num_failed[r], fs.age[r]) == (2, 2, 3.0)
    fs = step(fs, fail=[1])
    assert fs.age[row(fs, 1)] == 2.0  # 6 / 3
    fs = step(fs, fail=[1])  # lost for 4 > reappear_max_frames = 3 frames: dropped
    assert 1 not in fs.ids
    assert fs.age[row(fs, 0)] == 10


def test_lost_feature_moves_with_its_last_flow():
    fs = three()
    fs = step(fs, shift=(2.0, -1.0))
    fs = step(fs, shift=(2.0, -1.0), fail=[2])
    fs = step(fs, fail=[2])
    r = row(fs, 2)
    # last seen at (302, 99) + 2 frames lost * flow (2, -1)
    assert predicted_uv(fs)[r].tolist() == [306.0, 97.0]


def test_reappearance_restores_id_and_age():
    fs = three()
    for _ in range(3):
        fs = step(fs)  # age 4, at x + 6
    fs = step(fs, fail=[1])  # lost at (206, 100), flow (2, 0); age 4 / 1
    fs = step(fs, fail=[1])  # age 4 / 2 = 2, predicted at (210, 100)
    assert fs.age[row(fs, 1)] == 2.0
    active = fs.uv[fs.active]
    dets = np.vstack([active, [[210.5, 100.5]]])
    out, counts = refill(fs, dets, 6, P, CELL, 4, W)
    r = row(out, 1)
    assert counts == {"overlap": 2, "reappeared": 1, "new": 0}
    assert out.lost_frames[r] == 0 and out.age[r] == 4.0 and out.num_failed[r] == 2
    assert out.uv[r].tolist() == [210.5, 100.5]
    assert len(out) == 3
    # The active ones were re-detected on the spot: overlap bonus (+1 each).
    assert out.age[row(out, 0)] == 7 and out.age[row(out, 2)] == 7


def test_reappearance_off_or_far_gives_a_new_feature():
    fs = three()
    for _ in range(3):
        fs = step(fs)
    fs = step(fs, fail=[1])
    far = np.array([[220.0, 100.0]])
    out, counts = refill(fs, far, 5, P, CELL, 4, W)
    assert counts["reappeared"] == 0 and counts["new"] == 1 and out.lost_frames[row(out, 1)] == 1
    assert out.age[row(out, 3)] == 1 and out.born[row(out, 3)] == 5
    p_off = RafsetParams(reappearance=False)
    fs2 = step(step(three(), params=p_off), fail=[1], params=p_off)
    assert 1 not in fs2.ids  # without reappearance a lost feature is dropped at once


def test_overlap_check_ages_instead_of_duplicating():
    fs = three()
    fs = step(fs)  # age 2, at (102, 100), ...
    det = np.array([[103.0, 101.0], [103.5, 100.0]])  # two detections on the same corner
    out, counts = refill(fs, det, 2, P, CELL, 4, W)
    assert counts == {"overlap": 2, "reappeared": 0, "new": 0}
    assert out.age[row(out, 0)] == 3.0  # one bonus per feature however many detections land on it
    assert len(out) == 3
    off = RafsetParams(overlap_check=False)
    out2, counts2 = refill(fs, det[:1], 2, off, CELL, 4, W)
    assert counts2["new"] == 1 and len(out2) == 4 and out2.age[row(out2, 0)] == 2.0


def test_refill_respects_the_cell_capacity():
    fs = FeatureSet.empty().with_new([[5, 5], [15, 5]], frame=0)  # cell (0, 0) holds two
    det = np.array([[25.0, 25.0], [35.0, 5.0], [45.0, 5.0]])  # two in cell (0, 0), one in (0, 1)
    out, counts = refill(fs, det, 1, P, CELL, 2, W)
    assert counts["new"] == 1 and out.uv[-1].tolist() == [45.0, 5.0]
    out, counts = refill(fs, det, 1, P, CELL, 3, W)
    assert counts["new"] == 2 and out.uv[2].tolist() == [25.0, 25.0]  # strongest (first) of the cell


def test_thinning_keeps_the_older():
    fs = three()
    for _ in range(2):
        fs = step(fs)  # ages 3
    fs = fs.with_new([[105.0, 101.0], [400.0, 100.0]], frame=2)  # a duplicate of feature 0 and one more
    out = thin(fs, P)
    assert sorted(out.ids.tolist()) == [0, 1, 2, 4]
    capped = thin(fs, RafsetParams(max_features=3))
    assert sorted(capped.ids.tolist()) == [0, 1, 2]  # the three oldest


def test_flow_filter_uses_mean_plus_population_std():
    # 2.4 lies above mean + population std (2.390) and below mean + sample std (2.441) of these flows.
    e = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 4.0, 2.4])
    assert e.mean() + e.std() < 2.4 < e.mean() + e.std(ddof=1)
    mask = flow_inliers(e)
    assert mask.tolist() == [True] * 8 + [False, False]
    assert flow_inliers(np.array([2.0, 2.0, 2.0])).all()  # no spread: nothing dropped
    assert flow_inliers(np.array([1.0, 2.0]), k_std=2.0).all()
    assert flow_inliers(np.empty(0)).size == 0


def test_mean_flow_is_an_angle():
    assert mean_flow_mrad(np.array([0.5, 1.0, 1.5]) * 0.718856, 718.856) == pytest.approx(1.0)
    # The same motion at half resolution: half the pixels, half the focal length.
    assert mean_flow_mrad(np.array([0.5, 1.0, 1.5]) * 0.359428, 359.428) == pytest.approx(1.0)
    assert mean_flow_mrad(np.empty(0), 700.0) == float("inf")
