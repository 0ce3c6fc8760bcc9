"""The width gate of the border shaping: a side road's mouth does not pull the border outward.

A straight road, borders at +3.5 and -3.5 m (ego frame), points every 0.1 m with 0.03 m of noise, from
5 to 60 m on one side and from 5 to 30 m on the other, where the ego is about to pass a mouth: over its
first 10 m (x = 5-15 m) that side's points run 3 m outward, as the segmented road runs out into the side
road (the stiff-spline screening keeps them: they are a third of that border's points, at its end). The digital map's borders are given with a lateral error of the
matched pose (the whole digital course shifted), up to 2 m: more than half the mouth's 3 m, which the
gate's estimate of that error (the median offset of all shape points from the digital borders, then a line
through the offsets of the points that one keeps) takes off. Last, the gate's memory of its verdicts over
frames (``OpticalMapper``).
"""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.fusion.shaping import OpticalMapper, shape_borders
from roadpred.perception.optical_map import ShapingConfig
from roadpred.records.streams import RoadMeta

META = RoadMeta(lane_count=2, lane_width_m=3.5)
X_GRID = np.arange(0.0, 101.0, 1.0)
MOUTH = (X_GRID >= 6.0) & (X_GRID <= 14.0)


def _points(side: str, mouth_side: str, rng: np.random.Generator, shift_m: float = 3.0) -> np.ndarray:
    x = np.arange(5.0, 30.0 if side == mouth_side else 60.0, 0.1)
    sign = 1.0 if side == "left" else -1.0
    y = sign * 3.5 + rng.normal(0.0, 0.03, len(x))
    if side == mouth_side:
        y = np.where(x <= 15.0, y + sign * shift_m, y)
    return np.column_stack([x, y])


@pytest.mark.parametrize("mouth_side", ["left", "right"])
@pytest.mark.parametrize("pose_error_m", [-2.0, 0.0, 2.0])
def test_a_mouth_does_not_pull_its_border_outward(mouth_side: str, pose_error_m: float):
    rng = np.random.default_rng(3)
    left, right = _points("left", mouth_side, rng), _points("right", mouth_side, rng)
    digital = (np.full(len(X_GRID), 3.25 + pose_error_m), np.full(len(X_GRID), -3.25 + pose_error_m))
    gated = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=7.0, digital_borders_m=digital)
    plain = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=7.0, digital_borders_m=digital,
                          config=ShapingConfig(width_gate_k=0.0))
    bulged, other = (gated.left, gated.right) if mouth_side == "left" else (gated.right, gated.left)
    bulged_plain = plain.left if mouth_side == "left" else plain.right
    true = 3.5 if mouth_side == "left" else -3.5
    # without the gate the border follows the mouth; with it the border stays on the main road
    assert np.nanmax(np.abs(bulged_plain.y_m[MOUTH] - true)) > 2.0
    assert np.nanmax(np.abs(bulged.y_m[MOUTH] - true)) < 0.15
    assert np.nanmax(np.abs(other.y_m[MOUTH] + true)) < 0.1
    # the centre of the ego lane stays where it is
    assert np.nanmax(np.abs(gated.centre.y_m[MOUTH] - (-1.75))) < 0.1


def test_the_gate_leaves_a_road_of_constant_width_alone():
    """No mouth: the gate drops nothing, whatever the reference width's error within its sigma."""
    rng = np.random.default_rng(4)
    left, right = _points("left", "none", rng), _points("right", "none", rng)
    digital = (np.full(len(X_GRID), 3.25), np.full(len(X_GRID), -3.25))
    for ref in (6.5, 7.0, 7.5):
        gated = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=ref, digital_borders_m=digital)
        plain = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=ref)
        np.testing.assert_array_equal(gated.left_shape.reliable, plain.left_shape.reliable)
        np.testing.assert_array_equal(gated.right_shape.reliable, plain.right_shape.reliable)
        np.testing.assert_array_equal(gated.centre.y_m, plain.centre.y_m)


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_border_seen_inside_the_road_is_dropped(side: str):
    """The same with the first 10 m of one border misdetected 2.5 m inside the road: the gate drops them
    (too narrow), and that border follows the other one moved by the road's width."""
    rng = np.random.default_rng(5)
    left, right = _points("left", side, rng, -2.5), _points("right", side, rng, -2.5)
    digital = (np.full(len(X_GRID), 3.25 + 1.0), np.full(len(X_GRID), -3.25 + 1.0))
    gated = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=7.0, digital_borders_m=digital)
    plain = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=7.0,
                          config=ShapingConfig(width_gate_k=0.0))
    true = 3.5 if side == "left" else -3.5
    dent, dent_plain = (gated.left, plain.left) if side == "left" else (gated.right, plain.right)
    assert np.nanmax(np.abs(dent_plain.y_m[MOUTH] - true)) > 1.5
    assert np.nanmax(np.abs(dent.y_m[MOUTH] - true)) < 0.15


def test_a_mouth_next_to_the_ego_where_the_digital_map_is_bent():
    """A right-hand mouth next to the ego (the points of one bin at 0.5-1.5 m, 3 m out, carried in by the
    tracker; nothing more of the right border until 9 m), as on C's frame 111, while the digital map near
    the ego is off by a heading error (1.3 m at 0 m, 0 at 20 m), so its offsets alone do not tell which
    border bulges; each border's own course away from the mouth does."""
    rng = np.random.default_rng(6)
    x = np.arange(1.5, 60.0, 0.1)
    left = np.column_stack([x, 3.5 + rng.normal(0.0, 0.03, len(x))])
    xr = np.concatenate([np.arange(0.5, 1.5, 0.1), np.arange(9.0, 60.0, 0.1)])
    right = np.column_stack([xr, np.where(xr <= 1.5, -6.5, -3.5) + rng.normal(0.0, 0.03, len(xr))])
    bend = np.clip(1.3 * (1.0 - X_GRID / 20.0), 0.0, None)
    digital = (3.25 - 2.0 * bend, -3.25 - 1.0 * bend)
    gated = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=7.0, digital_borders_m=digital)
    plain = shape_borders(left, right, META, x_grid_m=X_GRID, road_width_m=7.0,
                          config=ShapingConfig(width_gate_k=0.0))
    near = X_GRID <= 3.0
    assert np.nanmax(np.abs(plain.right.y_m[near] + 3.5)) > 2.0
    assert np.nanmax(np.abs(gated.right.y_m[near] + 3.5)) < 0.2
    assert np.nanmax(np.abs(gated.left.y_m[near] - 3.5)) < 0.1


def _frame_points(x0: float, rng: np.random.Generator, mouth=(13.0, 28.0), reach_m: float = 45.0):
    """Both borders' points in the ego frame of an ego at ``x0`` on the straight road (map frame = road),
    from 5 m on at ``x0 = 0`` (the first frame: nothing tracked yet) else from 0 (carried in): the left
    border 3 m out over the mouth at map x in ``mouth``."""
    x = np.arange(max(0.0, 5.0 - x0), reach_m, 0.1) if x0 == 0.0 else np.arange(0.0, reach_m, 0.1)
    xm = x + x0
    left = 3.5 + np.where((xm >= mouth[0]) & (xm <= mouth[1]), 3.0, 0.0) + rng.normal(0.0, 0.03, len(x))
    right = -3.5 + rng.normal(0.0, 0.03, len(x))
    return np.column_stack([x, left]), np.column_stack([x, right])


def test_a_mouth_judged_ahead_stays_a_mouth_next_to_the_ego():
    """The gate's memory (``OpticalMapper``, ``width_gate_memory_s``): a left-hand mouth first seen 13-28 m
    ahead, where the digital map is right, is dropped on that evidence. 0.6 s later the ego is 15 m on, the
    mouth from behind the ego to 13 m ahead, and the digital map near the ego is 1.5 m off towards the
    mouth (a local shape error, or the pose's), so the offsets no longer tell which border runs off, and
    the left border's own course 5 m on is still mouth up to 8 m. The remembered verdict still drops those
    points; a mapper without the memory (no pose) keeps them and pulls the left border 3 m out there."""
    rng = np.random.default_rng(7)
    digital = (np.full(len(X_GRID), 3.25), np.full(len(X_GRID), -3.25))
    bump = np.interp(X_GRID, [0.0, 12.0, 20.0], [1.5, 1.5, 0.0])
    digital_near = (digital[0] + bump, digital[1] + bump)
    first = _frame_points(0.0, rng)
    second = _frame_points(15.0, rng)
    mouth_now = X_GRID <= 6.0
    results = {}
    for name, poses in (("memory", ((0.0, 0.0, 0.0), (15.0, 0.0, 0.0))), ("none", (None, None))):
        mapper = OpticalMapper()
        one = mapper.update(*first, META, X_GRID, digital_borders_m=digital, pose=poses[0], time_s=0.0)
        assert np.nanmax(np.abs(one.left.y_m[(X_GRID >= 13.0) & (X_GRID <= 28.0)] - 3.5)) < 0.15
        results[name] = mapper.update(*second, META, X_GRID, digital_borders_m=digital_near, pose=poses[1],
                                      time_s=0.6)
    assert np.nanmax(np.abs(results["none"].left.y_m[mouth_now] - 3.5)) > 2.0
    assert np.nanmax(np.abs(results["memory"].left.y_m[mouth_now] - 3.5)) < 0.15
    assert np.nanmax(np.abs(results["memory"].right.y_m[mouth_now] + 3.5)) < 0.1


def test_the_memory_forgets_and_needs_a_road_too_wide():
    """A remembered verdict drops nothing where the road has its width (the mouth passed, a wrong
    verdict), is forgotten after ``width_gate_memory_s`` and after a step back in time."""
    rng = np.random.default_rng(8)
    digital = (np.full(len(X_GRID), 3.25), np.full(len(X_GRID), -3.25))
    bump = np.interp(X_GRID, [0.0, 12.0, 20.0], [1.5, 1.5, 0.0])
    digital_near = (digital[0] + bump, digital[1] + bump)
    first, second = _frame_points(0.0, rng), _frame_points(15.0, rng)
    mouth_now = X_GRID <= 6.0
    plain = _frame_points(15.0, rng, mouth=(-1.0, -1.0))  # the same place without a mouth
    for t2, gone in ((0.6, False), (1.5, True)):
        mapper = OpticalMapper()
        mapper.update(*first, META, X_GRID, digital_borders_m=digital, pose=(0.0, 0.0, 0.0), time_s=0.0)
        kept = mapper.update(*plain, META, X_GRID, digital_borders_m=digital_near, pose=(15.0, 0.0, 0.0),
                             time_s=t2)
        assert kept.left_shape.reliable[kept.left_shape.x_m < 30.0].all() or gone
        mapper.reset()
        mapper.update(*first, META, X_GRID, digital_borders_m=digital, pose=(0.0, 0.0, 0.0), time_s=0.0)
        late = mapper.update(*second, META, X_GRID, digital_borders_m=digital_near, pose=(15.0, 0.0, 0.0),
                             time_s=t2)
        assert (np.nanmax(np.abs(late.left.y_m[mouth_now] - 3.5)) > 2.0) == gone
    mapper = OpticalMapper()
    mapper.update(*first, META, X_GRID, digital_borders_m=digital, pose=(0.0, 0.0, 0.0), time_s=5.0)
    back = mapper.update(*second, META, X_GRID, digital_borders_m=digital_near, pose=(15.0, 0.0, 0.0), time_s=1.0)
    assert np.nanmax(np.abs(back.left.y_m[mouth_now] - 3.5)) > 2.0
