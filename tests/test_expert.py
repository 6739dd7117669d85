from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mani_dock import expert as expert_module
from mani_dock.expert import Args, DockingExpert, main


@pytest.mark.parametrize("detour_left", [False, True])
def test_expert_docks_around_obstacles(capsys, detour_left):
    summary = main(Args(episodes=3, obstacles=1, seed=0, detour_left=detour_left))
    assert summary["episodes"] == 3
    assert summary["success_rate"] == 1.0 and summary["collision_rate"] == 0.0
    assert 3.0 < summary["mean_time_s"] < 100.0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("{")


def test_replanning_from_the_staging_cell_aims_at_the_staging_point(monkeypatch):
    """A learner that drove to the staging point leaves the expert a one-cell plan (DAgger)."""
    staging = np.array([1.0, 0.0])
    expert = DockingExpert.__new__(DockingExpert)  # no env: the planner is stubbed
    expert.env = SimpleNamespace(agent=SimpleNamespace(base_pose_2d=torch.tensor([[1.0, 0.0, 0]])))
    expert.grids, expert.staging, expert.phase = [None], staging, "drive"
    monkeypatch.setattr(expert_module, "astar", lambda grid, start, goal: [staging.copy()])
    expert.replan()
    assert len(expert.path) == 1 and np.allclose(expert.path[0], staging)
