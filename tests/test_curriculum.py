"""The start and obstacle curricula: their regions, their promotion rule, their state across a
resume."""

import inspect

import pytest

from mani_dock.learning.curriculum import (
    FULL_BEARING_DEG,
    FULL_DISTANCE,
    FULL_HEADING_DEG,
    FailureWeightedStarts,
    ObstacleCurriculum,
    StartCurriculum,
    obstacle_offset,
    start_ranges,
)
from mani_dock.task.dock_env import MobileDockEnv


def test_full_level_is_the_tasks_own_start_region():
    defaults = inspect.signature(MobileDockEnv.__init__).parameters
    assert start_ranges(1.0) == dict(
        distance=defaults["start_distance"].default,
        bearing_deg=defaults["start_bearing_deg"].default,
        heading_deg=defaults["start_heading_deg"].default,
    )
    assert FULL_DISTANCE == (1.0, 4.0) and (FULL_BEARING_DEG, FULL_HEADING_DEG) == (45.0, 60.0)


def test_region_widens_monotonically_from_close_and_facing():
    easy = start_ranges(0.0)
    assert easy["distance"][1] <= 1.0 and easy["heading_deg"][1] <= 5.0
    previous = None
    for f in (0.0, 0.25, 0.5, 0.75, 1.0):
        r = start_ranges(f)
        if previous is not None:
            assert r["distance"][1] > previous["distance"][1]
            assert r["bearing_deg"][1] > previous["bearing_deg"][1]
            assert r["heading_deg"][0] < previous["heading_deg"][0]
        previous = r
    with pytest.raises(ValueError, match="fraction"):
        start_ranges(1.5)


def test_first_level_can_start_farther_and_still_widens_to_the_full_region():
    c = StartCurriculum(levels=2, window=1, promote_at=1.0, first_distance=(0.3, 0.5))
    assert c.ranges()["distance"] == (0.3, 0.5)
    assert c.ranges()["heading_deg"] == start_ranges(0.0)["heading_deg"]
    c.record(True)
    assert c.ranges()["distance"] == pytest.approx((0.65, 2.25))  # halfway to (1, 4)
    c.record(True)
    assert c.ranges() == start_ranges(1.0)
    assert StartCurriculum().ranges() == start_ranges(0.0)  # the default first level
    for bad in ((0.05, 0.2), (0.3, 0.2), (0.1, 4.5)):
        with pytest.raises(ValueError, match="first_distance"):
            StartCurriculum(first_distance=bad)


def test_obstacles_move_from_beside_the_path_onto_the_tasks_own_offset():
    assert obstacle_offset(1.0) == MobileDockEnv.obstacle_offset == (0.0, 0.2)
    assert obstacle_offset(0.0)[0] >= 0.25 + 0.37  # a base's and an obstacle's radius clear
    offsets = [obstacle_offset(level / 5) for level in range(6)]
    assert all(a[0] > b[0] and a[1] > b[1] for a, b in zip(offsets, offsets[1:], strict=False))
    c = ObstacleCurriculum()
    assert c.offset() == obstacle_offset(0.0) and c.levels == 5
    with pytest.raises(ValueError, match="fraction"):
        obstacle_offset(-0.1)


def test_promotes_only_on_a_full_window_of_successes_and_stops_at_the_top():
    c = StartCurriculum(levels=2, promote_at=0.5, window=4)
    assert not any(c.record(True) for _ in range(1))  # 1 of 4: window not full
    assert not c.record(False) and not c.record(False)
    assert c.record(True) and c.level == 1  # 2 of 4 docked
    assert len(c.recent) == 0  # the new level is judged on its own episodes
    for _ in range(4):
        c.record(True)
    assert c.level == 2 and c.fraction == 1.0
    assert not any(c.record(True) for _ in range(8)) and c.level == 2


def test_demotes_on_a_full_window_of_failures_and_stops_at_the_bottom():
    c = StartCurriculum(levels=3, promote_at=0.5, window=4, demote_at=0.25, level=2)
    assert not any(c.record(False) for _ in range(3))  # window not full
    assert c.record(True) and c.level == 1  # 1 of 4 docked
    assert len(c.recent) == 0  # the level below is judged afresh
    assert not any(c.record(d) for d in (True, False, False)) and c.record(True)
    assert c.level == 2  # 2 of 4: promoted again
    c = StartCurriculum(levels=3, window=4, demote_at=0.25)
    assert not any(c.record(False) for _ in range(8)) and c.level == 0
    # without demote_at it only widens
    c = StartCurriculum(levels=3, window=4, level=2)
    assert not any(c.record(False) for _ in range(8)) and c.level == 2
    with pytest.raises(ValueError, match="demote_at"):
        StartCurriculum(promote_at=0.5, demote_at=0.5)


def test_state_round_trips_and_bad_states_are_refused():
    c = StartCurriculum(levels=5, window=3)
    c.level = 2
    c.record(True)
    d = StartCurriculum(levels=5, window=3)
    d.load_state_dict(c.state_dict())
    assert d.level == 2 and list(d.recent) == [True]
    with pytest.raises(ValueError, match="level"):
        d.load_state_dict(dict(level=9, recent=[]))
    with pytest.raises(ValueError, match="promote_at"):
        StartCurriculum(promote_at=0.0)


def test_env_start_ranges_are_checked_before_use():
    env = MobileDockEnv.__new__(MobileDockEnv)  # the check needs no simulator
    from mani_dock.task.scene import RoomSpec

    env.room = RoomSpec((5.0, 8.0), (5.0, 8.0))
    env.num_obstacles = 0
    env.success_distance = 0.05
    env.set_start_ranges((1.0, 2.0), (-10.0, 10.0), (-20.0, 20.0))
    assert env.start_distance == (1.0, 2.0)
    with pytest.raises(ValueError, match="room_depth"):
        env.set_start_ranges((1.0, 4.5), (-10.0, 10.0), (-20.0, 20.0))
    with pytest.raises(ValueError, match="start_bearing_deg"):
        env.set_start_ranges((1.0, 3.0), (-100.0, 10.0), (-20.0, 20.0))
    with pytest.raises(ValueError, match=r"start_distance must lie within \[0.1"):
        env.set_start_ranges((0.09, 0.2), (-5.0, 5.0), (-5.0, 5.0))  # nearer: docked at once
    assert env.start_distance == (1.0, 2.0)  # a refused call changes nothing
    env.set_start_ranges((0.1, 0.2), (-5.0, 5.0), (-5.0, 5.0))
    assert env.start_distance == (0.1, 0.2)


def test_failure_weighted_cells_tile_the_full_region():
    s = FailureWeightedStarts()
    full = start_ranges(1.0)
    cells = [s.ranges(c, side) for c in range(s.cells) for side in (1, -1)]
    assert all(c["heading_deg"] == full["heading_deg"] for c in cells)
    distances = sorted({c["distance"] for c in cells})
    assert distances == [(1.0, 2.0), (2.0, 3.0), (3.0, 4.0)]
    bearings = sorted({c["bearing_deg"] for c in cells})
    assert bearings[0][0] == full["bearing_deg"][0] and bearings[-1][1] == full["bearing_deg"][1]
    assert all(a[1] == b[0] for a, b in zip(bearings, bearings[1:], strict=False))  # no gaps
    assert s.ranges(8, 1) == dict(
        distance=(3.0, 4.0), bearing_deg=(30.0, 45.0), heading_deg=(-60.0, 60.0)
    )
    with pytest.raises(ValueError, match="no start cell 9"):
        s.ranges(9, 1)


def test_starts_fail_from_come_more_often_and_never_vanish():
    s = FailureWeightedStarts(uniform_share=0.5, window=10)
    assert s.weights() == pytest.approx([1 / 9] * 9)  # no episode yet: uniform
    for cell in range(9):
        for _ in range(10):
            s.record(cell, docked=cell != 8)  # only the far, wide cell fails
    w = s.weights()
    assert sum(w) == pytest.approx(1.0)
    assert w[8] == pytest.approx(0.5 / 9 + 0.5 * (11 / 12) / (11 / 12 + 8 / 12))
    assert min(w[:8]) >= 0.5 / 9  # the uniform share keeps every cell drawn
    picks = [s.draw()[0] for _ in range(2000)]
    assert picks.count(8) / 2000 == pytest.approx(w[8], abs=0.04)
    assert {side for _, side in (s.draw() for _ in range(50))} == {-1, 1}


def test_failure_weighted_draws_resume_where_they_left_off():
    a = FailureWeightedStarts(seed=3)
    for _ in range(5):
        a.record(a.draw()[0], docked=False)
    b = FailureWeightedStarts(seed=3)
    b.load_state_dict(a.state_dict())
    assert [a.draw() for _ in range(20)] == [b.draw() for _ in range(20)]
    assert a.state_dict() == b.state_dict()
    with pytest.raises(ValueError, match="2 cells of outcomes for a grid of 9"):
        b.load_state_dict(dict(draws=0, outcomes=[[], []]))
    with pytest.raises(ValueError, match="uniform_share"):
        FailureWeightedStarts(uniform_share=1.5)
