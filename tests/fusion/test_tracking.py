"""Border point tracking in the map frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from roadpred.fusion.tracking import BorderTracker, ego_to_map, map_to_ego

finite = st.floats(-1e3, 1e3, allow_nan=False)


def test_known_transform():
    pose = np.array([10.0, 5.0, np.pi / 2])
    np.testing.assert_allclose(ego_to_map(np.array([[1.0, 0.0], [0.0, 2.0]]), pose), [[10.0, 6.0], [8.0, 5.0]])
    np.testing.assert_allclose(map_to_ego(np.array([[10.0, 6.0]]), pose), [[1.0, 0.0]], atol=1e-12)


@given(finite, finite, st.floats(-7.0, 7.0), st.lists(st.tuples(finite, finite), min_size=1, max_size=5))
def test_map_to_ego_inverts_ego_to_map(px, py, heading, points):
    pose = np.array([px, py, heading])
    pts = np.array(points)
    np.testing.assert_allclose(map_to_ego(ego_to_map(pts, pose), pose), pts, atol=1e-8)


def test_ego_motion_moves_old_points():
    tracker = BorderTracker(max_age_s=1.0, max_frames=10)
    left = np.array([[10.0, 3.0], [20.0, 3.0]])
    right = np.array([[10.0, -2.0]])
    tracker.add(0.0, (0.0, 0.0, 0.0), left, right)
    same = tracker.points_in_ego((0.0, 0.0, 0.0))
    np.testing.assert_allclose(same.left_m, left)
    np.testing.assert_allclose(same.right_m, right)
    # Drive 5 m forward: the points are 5 m closer.
    moved = tracker.points_in_ego((5.0, 0.0, 0.0), time_s=0.25)
    np.testing.assert_allclose(moved.left_m, left - [5.0, 0.0])
    np.testing.assert_allclose(moved.left_age_s, [0.25, 0.25])
    # Turned 90 degrees left at the origin: a point ahead is now on the right.
    turned = tracker.points_in_ego((0.0, 0.0, np.pi / 2))
    np.testing.assert_allclose(turned.right_m, [[-2.0, -10.0]], atol=1e-12)


def test_frames_from_moving_poses_agree_in_the_current_frame():
    """The same world border seen from three poses lands on the same place in the current ego frame."""
    world_border = np.column_stack([np.linspace(0, 100, 51), np.full(51, 3.0)])
    tracker = BorderTracker(max_age_s=5.0, max_frames=10)
    poses = [(0.0, 0.0, 0.0), (2.0, 0.1, 0.01), (4.0, 0.15, 0.02)]
    for k, pose in enumerate(poses):
        tracker.add(0.1 * k, pose, map_to_ego(world_border, np.array(pose)), np.zeros((0, 2)))
    now = np.array([5.0, 0.2, 0.03])
    tracked = tracker.points_in_ego(now)
    expected = map_to_ego(np.vstack([world_border] * 3), now)
    np.testing.assert_allclose(tracked.left_m, expected, atol=1e-9)
    assert tracked.right_m.shape == (0, 2)
    np.testing.assert_allclose(np.unique(tracked.left_age_s), [0.0, 0.1, 0.2], atol=1e-12)


def test_retention_by_frames_and_age():
    tracker = BorderTracker(max_age_s=0.35, max_frames=3)
    point = np.array([[10.0, 1.0]])
    for k in range(5):
        tracker.add(0.1 * k, (0.0, 0.0, 0.0), point * (k + 1), point)
    assert len(tracker) == 3  # frames 2, 3, 4
    np.testing.assert_allclose(tracker.points_in_ego((0.0, 0.0, 0.0)).left_m[:, 0], [30.0, 40.0, 50.0])
    # Later query time forgets frames older than max_age_s.
    tracked = tracker.points_in_ego((0.0, 0.0, 0.0), time_s=0.7)
    np.testing.assert_allclose(tracked.left_m[:, 0], [50.0])
    assert len(tracker) == 1
    # Time running backwards (a new sequence) clears the store.
    tracker.add(0.0, (0.0, 0.0, 0.0), point, point)
    assert len(tracker) == 1
    tracker.clear()
    assert len(tracker) == 0
    empty = tracker.points_in_ego((0.0, 0.0, 0.0))
    assert empty.left_m.shape == (0, 2) and empty.left_age_s.shape == (0,)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="max_age_s"):
        BorderTracker(max_age_s=0.0)
    with pytest.raises(ValueError, match="max_frames"):
        BorderTracker(max_frames=0)
    tracker = BorderTracker()
    with pytest.raises(ValueError, match="pose"):
        tracker.add(0.0, (0.0, 0.0), np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="pose"):
        tracker.add(0.0, (np.nan, 0.0, 0.0), np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="left"):
        tracker.add(0.0, (0.0, 0.0, 0.0), np.zeros((3, 3)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="time_s"):
        tracker.add(np.inf, (0.0, 0.0, 0.0), np.zeros((0, 2)), np.zeros((0, 2)))
