"""The laser safety shield: its geometry alone, then wrapped round MobileDock-v1."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from mani_dock.task.robot import Giraff
from mani_dock.task.shield import (
    LaserShield,
    ScanMemory,
    arc_positions,
    escape_side,
    escape_turn,
    shielded_command,
    station_in_scan,
)


def test_arc_positions_straight_and_quarter_turn():
    times = torch.tensor([1.0, 2.0])
    straight = arc_positions(torch.tensor([0.5]), torch.tensor([0.0]), times)
    assert torch.allclose(straight[0], torch.tensor([[0.5, 0.0], [1.0, 0.0]]))
    # a quarter circle of radius 1 to the left ends at (1, 1)
    quarter = arc_positions(torch.tensor([math.pi / 2]), torch.tensor([math.pi / 2]), times[:1])
    assert torch.allclose(quarter[0, 0], torch.tensor([1.0, 1.0]), atol=1e-6)


def test_the_memory_stores_only_beams_that_saw_something():
    memory = ScanMemory(num_envs=1, capacity=8)
    points = torch.tensor([[[0.5, 0.0], [0.0, 0.5]]])
    memory.add(points, torch.zeros(1, 3), seen=torch.tensor([[True, False]]))
    assert int(memory.valid.sum()) == 1
    kept = memory.in_base_frame(torch.zeros(1, 3))
    assert torch.linalg.norm(kept[0] - points[0, 0], dim=-1).min() < 1e-6


def wall_ahead(distance: float) -> torch.Tensor:
    """(1, 41, 2) points of a wall across the way, `distance` ahead of the base's centre."""
    return torch.stack([torch.full((41,), distance), torch.linspace(-2, 2, 41)], 1)[None]


def command(points, v, omega):
    safe_v, safe_w = shielded_command(points, torch.tensor([v]), torch.tensor([omega]))
    return float(safe_v), float(safe_w)


def test_a_clear_way_keeps_the_command():
    assert command(wall_ahead(3.0), 0.5, 0.2) == pytest.approx((0.5, 0.2))


def test_a_wall_ahead_is_avoided_by_turning_or_slowing_never_by_reaching_it():
    r = Giraff.base_radius
    v, w = command(wall_ahead(r + 0.3), 0.5, 0.0)
    assert (v, w) != (0.5, 0.0)
    # the chosen arc stays 1 cm clear of the wall for 0.8 s
    path = arc_positions(torch.tensor([v]), torch.tensor([w]), torch.linspace(0.1, 0.8, 8))
    assert float(path[0, :, 0].max()) <= 0.3 - 0.01 + 1e-5
    # against it, only turning in place is left; reversing is never touched
    assert command(wall_ahead(r + 0.01), 0.5, 1.0) == (0.0, 1.0)
    assert command(wall_ahead(r + 0.01), -0.2, 0.0) == pytest.approx((-0.2, 0.0))


def test_an_obstacle_ahead_on_one_side_is_passed_at_speed_by_turning_away():
    # a post 0.5 m ahead of the centre, 0.2 m right of the way: a little left turn clears it
    assert command(torch.tensor([[[0.5, -0.2]]]), 0.5, 0.0) == pytest.approx((0.5, 0.25))
    assert command(torch.tensor([[[0.5, 0.2]]]), 0.5, 0.0) == pytest.approx((0.5, -0.25))


def test_moving_away_from_a_close_side_wall_is_allowed():
    # a wall 2 cm to the left (the margin is 1 cm): driving ahead while turning right opens the gap
    wall_left = torch.stack([torch.linspace(-2, 2, 41), torch.full((41,), 0.27)], 1)[None]
    assert command(wall_left, 0.3, -1.0) == pytest.approx((0.3, -1.0))
    v, w = command(wall_left, 0.3, 1.0)
    assert w < 1.0  # turning into it is not kept as asked


def test_a_blocked_robot_escapes_away_from_the_obstacle_and_left_when_it_is_dead_ahead():
    r = Giraff.base_radius
    post_right, post_left = torch.tensor([[[r + 0.05, -0.1]]]), torch.tensor([[[r + 0.05, 0.1]]])
    assert escape_side(post_right).tolist() == [1.0]
    assert escape_side(post_left).tolist() == [-1.0]
    assert escape_side(wall_ahead(r + 0.02)).tolist() == [1.0]
    # nothing within half a metre of the base's edge: no side wins, left
    assert escape_side(torch.tensor([[[3.0, -0.5]]])).tolist() == [1.0]


def test_a_blocked_robot_keeps_turning_one_way_until_it_is_clear():
    """The policy's turn swings to and fro in front of a wall; the escape turns one way only."""
    r = Giraff.base_radius
    wall = torch.cat([wall_ahead(r + 0.02), torch.tensor([[[0.1, -r - 0.05]]])], 1)  # right too

    def escape(escaping, points, omega, safe_v, safe_w):  # forward at 0.3 m/s asked
        as_1 = [torch.tensor([x]) for x in (0.3, omega, safe_v, safe_w)]
        return escape_turn(escaping, points, *as_1)

    escaping = torch.zeros(1)
    for omega in (0.3, -0.3, 0.1, -1.0):
        v, w = command(wall, 0.3, omega)
        assert v == 0.0  # the shield alone would turn in place as asked: to and fro
        w, escaping = escape(escaping, wall, omega, v, w)
        assert escaping.tolist() == [1.0] and float(w) >= 0.6 and float(w) >= abs(omega)
    # a free way: the shield's turn is kept; far from everything the escape ends
    w, escaping = escape(escaping, wall, -0.2, 0.3, -0.2)
    assert float(w) == pytest.approx(-0.2) and escaping.tolist() == [1.0]
    w, escaping = escape(escaping, wall + torch.tensor([1.0, 0.0]), -0.2, 0.3, -0.2)
    assert escaping.tolist() == [0.0]


def test_the_shield_stands_aside_only_where_the_laser_sees_a_station_that_large():
    """A pattern filling its docked view is about 0.4 m from the base's centre: a surface there in
    its bearing agrees; one nearer than the docked board can be, a farther one, or one off to
    the side does not; a smaller pattern may be farther."""

    def wall_at(distance: float, bearing: float) -> torch.Tensor:
        across = torch.linspace(-0.2, 0.2, 9)
        c, s = math.cos(bearing), math.sin(bearing)
        return torch.stack([distance * c - across * s, distance * s + across * c], 1)[None]

    def agrees(fill, distance, bearing=0.0, pattern_bearing=0.0):
        points = wall_at(distance, bearing)
        seen, station = station_in_scan(
            torch.tensor([fill]), torch.tensor([pattern_bearing]), points, 0.34
        )
        if seen:  # the return it names lies on the wall, in the pattern's bearing
            assert float(torch.linalg.norm(station[0])) == pytest.approx(distance, abs=0.05)
        return bool(seen[0])

    assert agrees(1.0, 0.45)
    assert not agrees(1.0, 0.30)  # nearer than the station's board can be: something else
    assert not agrees(1.0, 1.5)  # nothing near enough for a pattern that large
    assert agrees(0.3, 1.5)  # a third as large: it may be that far
    assert agrees(1.0, 0.45, bearing=0.4, pattern_bearing=0.4)
    assert not agrees(1.0, 0.45, bearing=-0.8, pattern_bearing=0.4)  # a wall, not in its bearing


def test_the_memory_keeps_returns_while_near_and_forgets_them_far_away():
    memory = ScanMemory(num_envs=2, capacity=64)
    home = torch.zeros(2, 3)
    leg = torch.tensor([[[0.3, 0.2]], [[5.0, 0.0]]])  # the second is beyond 2 m
    memory.add(leg, home)
    for _ in range(300):  # standing still, seeing nothing new: still remembered
        memory.add(torch.full((2, 1, 2), 1e3), home)
    kept = memory.in_base_frame(home)
    assert torch.linalg.norm(kept[0] - leg[0], dim=-1).min() < 1e-6
    assert torch.linalg.norm(kept[1], dim=-1).min() > 100
    # the same return seen again is not stored twice
    memory.add(leg[:1].expand(2, 1, 2), home)
    assert int(memory.valid[0].sum()) == 1
    # driven 3 m away it is forgotten; a reset of one env forgets only that env
    memory.add(torch.full((2, 1, 2), 1e3), torch.tensor([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert not memory.valid[0].any() and memory.valid[1].any()
    memory.forget(torch.tensor([1]))
    assert not memory.valid.any()


def test_the_shielded_robot_drives_at_an_obstacle_without_crashing():
    """Full speed straight ahead crashes into the obstacles of these starts; shielded, it stops."""
    outcomes = {}
    for shield in (False, True):
        env = gym.make("MobileDock-v1", obs_mode="rgb", obstacles=2)
        env = LaserShield(env) if shield else env
        crashed = []
        for seed in (1, 2):
            env.reset(seed=seed)
            for _ in range(50):
                _, _, terminated, _, info = env.step(np.array([0.5, 0.0, 0.25], np.float32))
                if bool(terminated):
                    break
            crashed.append(bool(info["fail"]))
        outcomes[shield] = (crashed, int(env.get_wrapper_attr("interventions")[0]) if shield else 0)
        if shield:  # a partial reset (ManiSkill's env_idx) starts that env's counts afresh
            env.reset(seed=5, options={"env_idx": torch.tensor([0])})
            assert int(env.get_wrapper_attr("interventions")[0]) == 0
            assert env.get_wrapper_attr("escaping").tolist() == [0.0]
        env.close()
    assert outcomes[False][0] == [True, True]
    assert outcomes[True][0] == [False, False] and outcomes[True][1] > 0


def test_new_returns_fill_the_free_slots_before_replacing_kept_ones():
    memory = ScanMemory(num_envs=1, capacity=6, spacing_m=0.01)
    home = torch.zeros(1, 3)
    kept = torch.tensor([[[0.1, 0.0], [0.2, 0.0], [0.3, 0.0], [0.4, 0.0]]])
    memory.add(kept, home)
    # one new return last among old ones: two slots are free, nothing kept is lost
    memory.add(torch.tensor([[[0.1, 0.0], [0.2, 0.0], [0.3, 0.0], [0.5, 0.5]]]), home)
    assert int(memory.valid.sum()) == 5
