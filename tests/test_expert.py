from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mani_dock.expert import Args, DockingExpert, main


@pytest.mark.parametrize(
    ("detour", "smooth_dock"),
    [(None, False), ("left", False), ("left", True)],
)
def test_expert_docks_around_obstacles(capsys, detour, smooth_dock):
    summary = main(
        Args(
            episodes=3,
            obstacles=2,  # two in every task: a free way round them is always left
            seed=0,
            detour_left=detour == "left",
            smooth_dock=smooth_dock,
        )
    )
    assert summary["episodes"] == 3
    assert summary["success_rate"] == 1.0 and summary["collision_rate"] == 0.0
    assert summary["mean_obstacles_placed"] == 2.0
    assert 3.0 < summary["mean_time_s"] < 100.0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("{")


def _funnel_expert(pose, phase="drive"):
    """A smooth-dock expert on a stub env: docked at x = 0 facing +x, nothing in the way."""
    from mani_dock.planning import OccupancyGrid

    expert = DockingExpert.__new__(DockingExpert)
    base = SimpleNamespace(base_pose_2d=torch.tensor([pose]))
    expert.env = SimpleNamespace(
        agent=base, docking_heading=0.0, docked_base_xy=torch.tensor([0.0, 0.0])
    )
    expert.grids = [OccupancyGrid.empty((-3.0, -2.0), (1.0, 2.0))]
    expert.staging, expert.phase, expert.smooth_dock = np.array([-0.8, 0.0]), phase, True
    return expert


@pytest.mark.parametrize(
    ("pose", "inside"),
    [
        ([-0.8, 0.0, 0.0], True),  # the staging point
        ([-1.0, 0.35, -0.8], True),  # off the line, turning in: no need to stop
        ([-0.05, 0.02, 0.05], True),  # touching the station
        ([-1.5, 0.0, 0.0], False),  # too far
        ([-0.5, 0.5, 0.0], False),  # too far to the side for that distance
        ([-0.8, 0.0, 1.3], False),  # facing away
    ],
)
def test_the_docking_funnel(pose, inside):
    expert = _funnel_expert(pose)
    assert expert.in_funnel(*pose) is inside


def test_the_funnel_needs_a_free_line_to_the_station():
    expert = _funnel_expert([-1.0, 0.3, 0.0])
    assert expert.in_funnel(-1.0, 0.3, 0.0)
    expert.grids[-1].add_box((-0.6, 0.15), 0.0, (0.05, 0.05), inflate=0.0)
    assert not expert.in_funnel(-1.0, 0.3, 0.0)


def test_a_blocked_looking_line_at_the_staging_point_still_docks_in():
    """The grid's margins may cover the way in from the staging point (the env keeps the lane
    free): aligned there, the smooth expert drives in instead of replanning in a loop."""
    expert = _funnel_expert([-0.8, 0.0, 0.0], phase="align")
    expert.grids[-1].add_box((-0.5, 0.0), 0.0, (0.05, 0.05), inflate=0.0)
    expert.env.agent.head_tilt = torch.tensor([0.3])
    expert.env.station_spec = SimpleNamespace(pattern_x=0.3)
    expert.env.pattern_spec = SimpleNamespace(centre_height=0.5)
    action = expert._act()
    assert expert.phase == "approach" and action[0] > 0
