"""The paper's evaluation protocol: start geometry, summaries, the Fig. 6 grid, the CLI."""

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scripts_loader import load_script

from mani_dock.evaluate import (
    Args,
    config_difference,
    heatmap_title,
    main,
    parse_shield_entry,
    shield_entry,
)
from mani_dock.learning.evaluation import (
    EPISODE_FIELDS,
    mcnemar_p,
    read_episodes,
    start_geometry,
    success_grid,
    summarize,
    wilson_interval,
    write_episodes,
)


def _row(episode=0, distance=2.0, heading=0.0, success=True, time_s=10.0):
    return dict(
        episode=episode,
        seed=episode,
        initial_distance_m=distance,
        initial_bearing_deg=0.0,
        initial_heading_offset_deg=heading,
        obstacles_placed=0,
        success=success,
        collision=not success,
        steps=int(10 * time_s),
        time_s=time_s,
        **{"return": 1.0 if success else 0.0},
    )


def test_start_geometry_matches_the_env_conventions():
    # straight in front of the docked pose (station normal is -x), looking at it
    assert start_geometry(np.array([-2.0, 0.0]), 0.0, np.zeros(2)) == pytest.approx((2, 0, 0))
    # 45 deg off the normal to the left of the station (+y), still facing +x
    d, bearing, offset = start_geometry(np.array([-1.0, 1.0]), 0.0, np.zeros(2))
    assert d == pytest.approx(math.sqrt(2)) and bearing == pytest.approx(45)
    assert offset == pytest.approx(-45)  # the station is to its right
    assert abs(start_geometry(np.array([-1.0, 0.0]), math.pi, np.zeros(2))[2]) == pytest.approx(180)


def test_summary_and_grid():
    rows = [_row(0, 1.0, -60.0), _row(1, 4.0, 60.0, success=False), _row(2, 1.2, -50.0)]
    s = summarize(rows)
    assert s["episodes"] == 3 and s["success_rate"] == pytest.approx(2 / 3)
    assert s["collision_rate"] == pytest.approx(1 / 3) and s["mean_time_s"] == 10.0
    assert s["median_collision_time_s"] == 10.0
    rows[1]["obstacles_placed"] = 2
    assert summarize(rows)["docked_by_obstacles_placed"] == {"0": [2, 2], "2": [0, 1]}
    rows[0]["obstacles_placed"], rows[1]["initial_bearing_deg"] = 1, 30.0
    sides = summarize(rows)["docked_with_obstacles_by_start_side"]
    assert sides == {"left": [0, 1], "right": [1, 1]}
    rows[0]["obstacles_placed"] = 0
    rate, count = success_grid(rows)
    assert count.sum() == 3 and count[0, 0] == 2 and count[-1, -1] == 1  # edges go to end bins
    assert rate[0, 0] == 1.0 and rate[-1, -1] == 0.0 and np.isnan(rate[2, 2])
    with pytest.raises(ValueError):
        summarize([])


def test_episode_csv_drops_a_row_cut_short(tmp_path):
    path = tmp_path / "episodes.csv"
    write_episodes(path, [_row(0), _row(1)])
    with path.open("a") as f:
        f.write("2,2,1.5,0.0")  # a kill in the middle of a row
    rows = read_episodes(path)
    assert [r["episode"] for r in rows] == [0, 1] and rows[0]["success"] is True
    assert set(rows[0]) == set(EPISODE_FIELDS)


def test_a_task_on_file_twice_counts_once(tmp_path):
    path = tmp_path / "episodes.csv"
    write_episodes(path, [_row(0), _row(1), {**_row(1), "success": False}])
    rows = read_episodes(path)
    assert [r["episode"] for r in rows] == [0, 1] and rows[1] == _row(1)


def test_a_second_job_into_one_folder_is_refused(tmp_path):
    from mani_dock.runs import folder_lock

    refused = pytest.raises(SystemExit, match="in use by another job")
    with folder_lock(tmp_path / "eval"), refused:
        main(Args(policy="expert", episodes=1, out=tmp_path / "eval"))
    with folder_lock(tmp_path / "eval"):  # released with its holder
        pass


def test_expert_protocol_resumes_and_refuses_another_config(tmp_path, capsys):
    out = tmp_path / "expert"
    base = dict(policy="expert", episodes=2, seed=3, out=out, time_limit_s=40.0, furniture=0)
    summary = main(Args(**base))
    assert summary["episodes"] == 2 and summary["success_rate"] == 1.0
    assert (out / "heatmap.png").stat().st_size > 0
    capsys.readouterr()
    summary = main(Args(**{**base, "episodes": 3}))  # extends: only task 3 runs
    printed = capsys.readouterr().out
    assert "2 of 3 tasks done" in printed and printed.count("task ") == 1
    assert summary["episodes"] == 3 and json.loads(printed.splitlines()[-1])["episodes"] == 3
    assert len(read_episodes(out / "episodes.csv")) == 3
    summary = main(Args(**{**base, "episodes": 1}))  # the first task only, nothing run or lost
    assert summary["episodes"] == 1 and len(read_episodes(out / "episodes.csv")) == 3
    assert json.loads((out / "summary.json").read_text())["episodes"] == 3
    with pytest.raises(SystemExit, match="another evaluation"):
        main(Args(**{**base, "seed": 4}))


def test_workers_run_the_same_tasks(tmp_path):
    base = dict(policy="expert", episodes=3, seed=5, time_limit_s=3.0, furniture=1, obstacles=1)
    main(Args(**base, out=tmp_path / "one"))
    main(Args(**base, out=tmp_path / "two", workers=2))
    one = read_episodes(tmp_path / "one" / "episodes.csv")
    two = sorted(read_episodes(tmp_path / "two" / "episodes.csv"), key=lambda r: r["episode"])
    assert [r["episode"] for r in two] == [0, 1, 2] and two == one


def test_align_and_drive_runs_the_protocol(tmp_path):
    summary = main(
        Args(policy="align-and-drive", episodes=1, out=tmp_path / "ad", time_limit_s=2.0)
    )
    assert summary["episodes"] == 1 and summary["detector"] == "oracle"
    assert 0.1 <= read_episodes(tmp_path / "ad" / "episodes.csv")[0]["time_s"] <= 2.0


def test_videos_of_the_first_tasks_only(tmp_path):
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "v"
    main(
        Args(
            checkpoint=root / "models/bc_sd.pt",
            episodes=2,
            videos=1,
            time_limit_s=1.0,
            furniture=0,
            out=out,
        )
    )
    assert len(list((out / "videos").glob("*.mp4"))) == 1


def test_bad_options_fail_before_any_work(tmp_path):
    with pytest.raises(SystemExit, match="--checkpoint"):
        main(Args(policy="ppo", out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="does not exist"):
        main(Args(policy="ppo", checkpoint=tmp_path / "none.pt", out=tmp_path / "a"))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit, match="not a readable"):
        main(Args(policy="ppo", checkpoint=bad, out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="episodes"):
        main(Args(policy="expert", episodes=0, out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="--workers"):
        main(Args(policy="expert", workers=0, out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="--shield-margin"):
        main(Args(policy="expert", shield=True, shield_margin=-0.1, out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="--workers 1"):
        main(Args(policy="expert", workers=2, videos=1, out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="--detector-threshold"):
        main(Args(policy="expert", detector_threshold=1.5, out=tmp_path / "a"))
    with pytest.raises(SystemExit, match="detector checkpoint"):
        missing = bad.with_name("x.pt")
        main(Args(policy="align-and-drive", detector="model", detector_checkpoint=missing))
    assert not (tmp_path / "a").exists()


def test_a_shielded_evaluation_is_its_own_evaluation(tmp_path):
    root = Path(__file__).resolve().parents[1]
    base = dict(
        checkpoint=root / "models/bc_sd.pt",
        episodes=1,
        time_limit_s=1.0,
        obstacles=2,
        out=tmp_path / "s",
    )
    summary = main(Args(**base, shield=True))
    assert summary["episodes"] == 1
    assert summary["shield"] == "margin 0.01 m, escape, aside for the station"
    with pytest.raises(SystemExit, match="another evaluation"):
        main(Args(**base))
    with pytest.raises(SystemExit, match="another evaluation"):
        main(Args(**base, shield=True, shield_margin=0.05))


def test_a_copy_of_the_weights_resumes_the_folder_and_other_weights_do_not(tmp_path):
    root = Path(__file__).resolve().parents[1]
    shipped = tmp_path / "models" / "ppo_paper.pt"
    shipped.parent.mkdir()
    shutil.copyfile(root / "models/ppo_paper.pt", shipped)  # a run's policy.pt, shipped
    base = dict(episodes=1, seed=3, time_limit_s=1.0, out=tmp_path / "e")
    main(Args(checkpoint=root / "models/ppo_paper.pt", **base))
    summary = main(Args(checkpoint=shipped, **{**base, "episodes": 2}))
    assert summary["episodes"] == 2 and summary["checkpoint"] == str(root / "models/ppo_paper.pt")
    other = tmp_path / "models" / "ppo_sparse.pt"
    shutil.copyfile(root / "models/ppo_sparse.pt", other)
    shipped.write_bytes(other.read_bytes())  # retrained under the same name
    with pytest.raises(SystemExit, match="another evaluation.*checkpoint_sha256"):
        main(Args(checkpoint=shipped, **base))


def config_difference_of(**changes):
    saved = {"checkpoint": "runs/x/policy.pt", "checkpoint_sha256": "ab", "seed": "1"}
    return config_difference(saved, {**saved, **changes})


def test_config_difference_counts_the_weights_by_their_digest():
    assert config_difference_of(checkpoint="models/x.pt") == {}
    assert config_difference_of(seed="2") == {"seed": ("1", "2")}
    assert set(config_difference_of(checkpoint="models/x.pt", checkpoint_sha256="cd")) == {
        "checkpoint",
        "checkpoint_sha256",
    }
    assert config_difference({"seed": "1"}, {"seed": "1", "shield": "on"}) == {
        "shield": (None, "on")
    }


def test_sampled_actions_are_their_own_evaluation_and_repeat_task_by_task(tmp_path):
    root = Path(__file__).resolve().parents[1]
    base = dict(checkpoint=root / "models/ppo_paper.pt", episodes=2, seed=3, time_limit_s=1.0)
    sampled = main(Args(**base, sample_actions=True, out=tmp_path / "one"))
    assert sampled["actions"] == "sampled"
    main(Args(**base, sample_actions=True, workers=2, out=tmp_path / "two"))
    one = read_episodes(tmp_path / "one" / "episodes.csv")
    two = sorted(read_episodes(tmp_path / "two" / "episodes.csv"), key=lambda r: r["episode"])
    assert two == one  # a task's draws follow its seed, not its process
    with pytest.raises(SystemExit, match="another evaluation"):
        main(Args(**base, out=tmp_path / "one"))
    by_mean = main(Args(**base, out=tmp_path / "mean"))
    means = read_episodes(tmp_path / "mean" / "episodes.csv")
    assert "actions" not in by_mean and [r["return"] for r in means] != [r["return"] for r in one]
    with pytest.raises(SystemExit, match="--sample-actions draws from a trained policy"):
        main(Args(policy="expert", sample_actions=True, out=tmp_path / "x"))


def test_the_heatmap_names_the_policy_file_and_the_shield():
    shielded = Args(checkpoint=Path("models/bc_sd.pt"), shield=True, obstacles=2)
    assert heatmap_title(shielded, "model", 0.974, 500) == (
        "models/bc_sd.pt through the shield, model detector, 2 obstacles: 97.4% of 500 tasks"
    )
    assert heatmap_title(Args(policy="expert"), "oracle", 1.0, 3).startswith("expert, oracle")


def test_the_heatmap_names_a_threshold_and_a_drift_that_are_not_the_defaults():
    """Folders that differ only by the detector's threshold or the odometry read apart."""
    low = Args(checkpoint=Path("models/ppo_shield.pt"), detector_threshold=0.5)
    assert "model (score 0.5) detector," in heatmap_title(low, "model", 0.958, 500)
    shipped = heatmap_title(Args(checkpoint=Path("models/ppo_shield.pt")), "model", 0.9, 5)
    assert "score" not in shipped and "odometry" not in shipped
    drifting = Args(checkpoint=Path("models/ppo_shield.pt"), odometry_noise=(0.02, 0.0175))
    title = heatmap_title(drifting, "oracle", 0.94, 200)
    assert "oracle detector, odometry drift 0.02 m/m 0.0175 rad/rad, 0 obstacles" in title


def test_the_shield_entry_reads_back_as_written():
    for margin in (0.01, 0.05):
        assert parse_shield_entry(shield_entry(margin)) == (True, margin)
    assert parse_shield_entry(None) == (False, Args.shield_margin)
    with pytest.raises(ValueError, match="unreadable shield entry"):
        parse_shield_entry("margin 1 cm")


def test_a_folders_config_reads_back_as_its_options_and_old_tasks_are_refused(tmp_path):
    from mani_dock.evaluate import _config, args_from_config

    args = Args(
        checkpoint=Path("models/bc_sd.pt"),
        obstacles=2,
        seed=9,
        shield=True,
        shield_margin=0.05,
        odometry_noise=(0.02, 0.0175),
    )
    config = _config(args)
    assert config["task_revision"] == "2" and config["odometry_noise"] == "(0.02, 0.0175)"
    back = args_from_config(config)
    assert _config(back) == config and back.odometry_noise == (0.02, 0.0175)
    assert "odometry_noise" not in _config(Args(checkpoint=Path("models/bc_sd.pt")))
    # the model detector's threshold: recorded unless it is the 0.5 older folders ran at
    for threshold in (0.5, 0.8):
        model = _config(
            Args(checkpoint=Path("models/bc_sd.pt"), detector="model", detector_threshold=threshold)
        )
        assert ("detector_threshold" in model) == (threshold != 0.5)
        assert args_from_config(model).detector_threshold == threshold
    old = {k: v for k, v in config.items() if k != "task_revision"}
    with pytest.raises(ValueError, match="task revision 1"):
        args_from_config(old)
    # an evaluate run into a folder of the old task is refused by name
    folder = tmp_path / "old"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps(old))
    with pytest.raises(SystemExit, match="task_revision"):
        main(dataclasses.replace(args, out=folder, episodes=1))


def test_two_evaluations_of_the_same_tasks_compare_task_by_task(tmp_path):
    compare = load_script("compare_evals")
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    write_episodes(tmp_path / "a" / "episodes.csv", [_row(0), _row(1, success=False), _row(2)])
    write_episodes(tmp_path / "b" / "episodes.csv", [_row(0, success=False), _row(1)])
    result = compare.main(compare.Args(tmp_path / "a", tmp_path / "b"))
    assert result["tasks"] == 2 and result["changed"] == 2
    assert result["pairs"] == {"crash -> docked": 1, "docked -> crash": 1}
    assert (result["docked_only_before"], result["docked_only_after"]) == (1, 1)
    assert result["mcnemar_p"] == 1.0
    assert "both_docked" not in result  # no task docked in both
    write_episodes(tmp_path / "b" / "episodes.csv", [_row(0, time_s=8.0), _row(1), _row(2)])
    result = compare.main(compare.Args(tmp_path / "a", tmp_path / "b"))
    assert result["both_docked"] == 2 and result["median_time_s_after"] == 9.0
    assert (result["docked_sooner_after"], result["docked_later_after"]) == (1, 0)
    assert result["median_time_s_before"] == 10.0 and result["time_sign_p"] == 1.0
    assert compare.main(compare.Args(tmp_path / "a", tmp_path / "b", episodes=1))["tasks"] == 1
    with pytest.raises(SystemExit, match="no episodes.csv"):
        compare.main(compare.Args(tmp_path / "a", tmp_path / "c"))


def test_the_wilson_interval_holds_its_rate_and_stays_inside_0_and_1():
    low, high = wilson_interval(428, 500)  # the shipped policy's 85.6 %
    assert low < 0.856 < high and high - low == pytest.approx(0.0616, abs=1e-3)
    assert wilson_interval(0, 10) == (0.0, pytest.approx(0.2775, abs=1e-4))
    assert wilson_interval(10, 10) == (pytest.approx(0.7225, abs=1e-4), 1.0)
    assert wilson_interval(90, 100)[1] - wilson_interval(90, 100)[0] > (
        wilson_interval(900, 1000)[1] - wilson_interval(900, 1000)[0]
    )
    with pytest.raises(ValueError, match="docked <= tasks"):
        wilson_interval(11, 10)


def test_mcnemar_p_is_the_two_sided_binomial_tail_of_the_discordant_tasks():
    assert mcnemar_p(0, 6) == pytest.approx(2 / 64)  # all 6 one way: 2 x (1/2)^6
    assert mcnemar_p(6, 0) == mcnemar_p(0, 6)
    assert mcnemar_p(1, 5) == pytest.approx(2 * 7 / 64)
    assert mcnemar_p(5, 5) == 1.0 and mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(73, 46) < 0.05 < mcnemar_p(36, 48)
    with pytest.raises(ValueError, match=">= 0"):
        mcnemar_p(-1, 3)
