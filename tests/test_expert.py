import pytest

from mani_dock.expert import Args, main


@pytest.mark.parametrize("detour_left", [False, True])
def test_expert_docks_around_obstacles(capsys, detour_left):
    summary = main(Args(episodes=3, obstacles=1, seed=0, detour_left=detour_left))
    assert summary["episodes"] == 3
    assert summary["success_rate"] == 1.0 and summary["collision_rate"] == 0.0
    assert 3.0 < summary["mean_time_s"] < 100.0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("{")
