"""scripts/success_by_start.py: docking and crash shares by the start's geometry."""

import pytest
from scripts_loader import load_script

success_by_start = load_script("success_by_start")


def task(bearing: float, success: bool, collision: bool = False) -> dict:
    return dict(
        initial_bearing_deg=bearing,
        initial_heading_offset_deg=0.0,
        initial_distance_m=2.0,
        success=success,
        collision=collision,
        time_s=5.0,
    )


def test_bins_count_both_sides_of_the_docking_line_and_the_upper_edge():
    rows = [
        task(-10, True),
        task(12, False, collision=True),
        task(-40, False, collision=True),
        task(45, True),  # on the last edge: the last bin
        task(20, True),
    ]
    near, middle, far = success_by_start.rates_by_bin(rows, "initial_bearing_deg", (0, 15, 30, 45))
    assert (near["tasks"], near["docked"], near["crashed"]) == (2, 0.5, 0.5)
    assert (middle["tasks"], middle["docked"], middle["crashed"]) == (1, 1.0, 0.0)
    assert (far["tasks"], far["docked"], far["crashed"]) == (2, 0.5, 0.5)


def test_an_empty_bin_has_no_rates_and_the_summary_has_the_speed_of_docked_tasks():
    rows = [task(5, True), task(6, False)]
    s = success_by_start.summary(rows)
    assert s["tasks"] == 2 and s["docked"] == 0.5
    assert s["median_docked_speed_m_s"] == pytest.approx(2.0 / 5.0)
    assert s["initial_bearing_deg"][2] == dict(
        low=30.0, high=45.0, tasks=0, docked=None, crashed=None
    )


def test_a_folder_without_episodes_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="holds no episodes"):
        success_by_start.main(success_by_start.Args(folders=(tmp_path,)))


def test_episodes_keeps_the_first_tasks_of_a_folder(tmp_path):
    from mani_dock.learning.evaluation import write_episodes

    rows = [  # tasks 0-1 docked, tasks 2-3 crashed
        dict(
            task(5.0, i < 2, collision=i >= 2),
            episode=i,
            seed=100000 + i,
            obstacles_placed=0,
            steps=50,
            **{"return": 1.0},
        )
        for i in range(4)
    ]
    write_episodes(tmp_path / "episodes.csv", rows)
    every = success_by_start.main(success_by_start.Args(folders=(tmp_path,)))[str(tmp_path)]
    first = success_by_start.main(success_by_start.Args(folders=(tmp_path,), episodes=2))
    assert every["tasks"] == 4 and every["docked"] == 0.5
    assert first[str(tmp_path)]["tasks"] == 2 and first[str(tmp_path)]["docked"] == 1.0
    with pytest.raises(SystemExit, match="--episodes must be positive"):
        success_by_start.main(success_by_start.Args(folders=(tmp_path,), episodes=0))
