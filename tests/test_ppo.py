"""PPO end to end on two CPU env processes: a few iterations, evaluation, resume."""

import json
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from mani_dock.perception.model import SCORE_THRESHOLD
from mani_dock.ppo import Args, env_config, main, run_options


def test_ppo_trains_evaluates_and_resumes(tmp_path, capsys, ppo_args):
    # one of the two envs holds its obstacles back until the curriculum's last level, then
    # places them off the line (the obstacle curriculum's first level)
    clutter = dict(obstacles=2, obstacle_envs=1, obstacle_curriculum=True)
    threads = torch.get_num_threads()
    main(ppo_args(tmp_path, **clutter))
    assert torch.get_num_threads() == threads  # the workers' one thread stays in the workers
    ckpt = tmp_path / "tiny" / "ckpt.pt"
    state = torch.load(ckpt, weights_only=True)
    assert state["iteration"] == 2 and state["global_step"] == 32
    assert state["curriculum"]["level"] == 0  # the start curriculum travels with the run
    assert json.loads((tmp_path / "tiny" / "args.json").read_text())["reward"] == "shaped"
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    assert any("success_once" in x for x in lines)  # an evaluation ran
    assert (tmp_path / "tiny" / "policy_32.pt").exists()  # and its weights were kept
    with pytest.raises(SystemExit, match="--resume"):
        main(ppo_args(tmp_path, **clutter))
    main(ppo_args(tmp_path, total_timesteps=48, resume=True, eval_every=0, **clutter))
    state = torch.load(ckpt, weights_only=True)
    assert state["iteration"] == 3 and state["global_step"] == 48
    with pytest.raises(SystemExit, match="reward"):
        main(ppo_args(tmp_path, total_timesteps=64, resume=True, reward="sparse", **clutter))
    for changed in (dict(learning_rate=0.01), dict(gamma=0.5), dict(seed=99), dict(obstacles=1)):
        with pytest.raises(SystemExit, match=f"made with {next(iter(changed))}="):
            main(ppo_args(tmp_path, total_timesteps=64, resume=True, **{**clutter, **changed}))
    assert torch.load(ckpt, weights_only=True)["global_step"] == 48
    # at the last level the full region's starts come first, then the obstacles
    state["curriculum"]["level"] = 10
    torch.save(state, ckpt)
    main(ppo_args(tmp_path, total_timesteps=96, resume=True, eval_every=0, **clutter))
    state = torch.load(ckpt, weights_only=True)
    assert state["curriculum"]["level"] == 10 and state["obstacle_curriculum"]["level"] == 0
    logged = EventAccumulator(str(tmp_path / "tiny")).Reload().Tags()["scalars"]
    assert "train_obstacles/success_once" in logged  # the cluttered env placed its obstacles


def test_failure_weighted_starts_take_over_at_the_full_region_and_resume(tmp_path, ppo_args):
    weighted = dict(failure_weighted_starts=True, curriculum_demote_at=0.0, eval_every=0)
    main(ppo_args(tmp_path, **weighted))
    ckpt = tmp_path / "tiny" / "ckpt.pt"
    state = torch.load(ckpt, weights_only=True)
    assert state["starts"]["draws"] == 0  # the curriculum has not reached the full region
    state["curriculum"]["level"] = 10
    torch.save(state, ckpt)
    main(ppo_args(tmp_path, total_timesteps=96, resume=True, **weighted))
    state = torch.load(ckpt, weights_only=True)
    # every episode of the resumed part began in a drawn cell and is counted there; a cell is
    # drawn at the start and after each step that ended an episode
    events = EventAccumulator(str(tmp_path / "tiny")).Reload()
    ended = [e for e in events.Scalars("train/success_once") if e.step >= 32]
    assert len(ended) >= 5  # 2 envs x 32 steps of episodes of at most 6
    assert sum(len(c) for c in state["starts"]["outcomes"]) == len(ended)
    assert len({e.step for e in ended}) + 1 == state["starts"]["draws"]
    assert "starts/weight_cell8" in events.Tags()["scalars"]
    with pytest.raises(SystemExit, match="made with failure_weighted_starts=True"):
        main(
            ppo_args(
                tmp_path, total_timesteps=128, resume=True, eval_every=0, curriculum_demote_at=0.0
            )
        )


def test_the_curriculum_steps_back_where_the_policy_stops_docking(tmp_path, ppo_args):
    demoting = dict(eval_every=0)  # the recipe's curriculum steps back at 0.2
    main(ppo_args(tmp_path, **demoting))
    ckpt = tmp_path / "tiny" / "ckpt.pt"
    state = torch.load(ckpt, weights_only=True)
    state["curriculum"] = dict(level=10, recent=[])
    torch.save(state, ckpt)
    # 6-step episodes never dock: 20 of them step the curriculum back from the full region
    main(ppo_args(tmp_path, total_timesteps=32 + 144, resume=True, **demoting))
    assert torch.load(ckpt, weights_only=True)["curriculum"]["level"] == 9
    levels = EventAccumulator(str(tmp_path / "tiny")).Reload().Scalars("charts/curriculum_level")
    assert levels[-1].value == 9
    # a run saved before stepping back was the default ran without it: resuming it as today's is
    # refused by name
    state = torch.load(ckpt, weights_only=True)
    del state["args"]["curriculum_demote_at"]
    torch.save(state, ckpt)
    with pytest.raises(SystemExit, match="curriculum_demote_at"):
        main(ppo_args(tmp_path, total_timesteps=32 + 160, resume=True, **demoting))


def test_the_same_seed_trains_the_same_policy(tmp_path, ppo_args):
    # 6-step episodes: the envs' auto-resets, not only their first seeded ones, follow the seed
    for name in ("a", "b"):
        main(ppo_args(tmp_path, exp_name=name, eval_every=0))
    a, b = (torch.load(tmp_path / name / "ckpt.pt", weights_only=True)["agent"] for name in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_ppo_trains_on_another_maniskill_env(tmp_path, ppo_args):
    """ManiSkill's PPO baseline, extended: the same PPO and network on PushCube-v1's rgb."""
    with pytest.raises(SystemExit, match="--no-detection-memory"):
        main(ppo_args(tmp_path, env_id="PushCube-v1", env_kwargs={}))
    push = dict(env_id="PushCube-v1", curriculum=False, detection_memory=False)
    main(ppo_args(tmp_path, env_kwargs=dict(max_episode_steps=8), **push))
    policy = torch.load(tmp_path / "tiny" / "policy.pt", weights_only=True)
    assert policy["obs_spec"]["rgb"][:2] == [128, 128]  # PushCube's camera, not the head's
    assert policy["agent"]["actor.weight"].shape[0] == 8  # Panda's joint deltas and gripper


def test_ppo_rejects_bad_options(tmp_path, ppo_args):
    with pytest.raises(SystemExit, match="minibatches"):
        main(ppo_args(tmp_path, num_steps=7, num_minibatches=4))
    with pytest.raises(SystemExit, match="does not exist"):
        main(ppo_args(tmp_path, exp_name="none", resume=True))
    with pytest.raises(SystemExit, match="--obstacle-envs must be in"):
        main(ppo_args(tmp_path, obstacles=2, obstacle_envs=3))
    with pytest.raises(SystemExit, match="it needs --obstacles"):
        main(ppo_args(tmp_path, obstacle_envs=1))
    with pytest.raises(SystemExit, match="--obstacle-curriculum moves --obstacles"):
        main(ppo_args(tmp_path, obstacle_curriculum=True))
    for alone in (dict(obstacles=2), dict(curriculum=False)):
        with pytest.raises(SystemExit, match="--failure-weighted-starts take over"):
            main(ppo_args(tmp_path, failure_weighted_starts=True, curriculum_demote_at=0, **alone))
    with pytest.raises(SystemExit, match="--curriculum-demote-at must be in"):
        main(ppo_args(tmp_path, curriculum_demote_at=0.6))
    with pytest.raises(SystemExit, match="would step it back: add --curriculum-demote-at 0"):
        main(ppo_args(tmp_path, failure_weighted_starts=True))
    with pytest.raises(SystemExit, match="--curriculum-first-distance: .* got \\(0.05, 0.2\\)"):
        main(ppo_args(tmp_path, curriculum_first_distance=(0.05, 0.2)))
    with pytest.raises(SystemExit, match="--curriculum-first-distance needs the start curr"):
        main(ppo_args(tmp_path, curriculum=False, curriculum_first_distance=(0.3, 0.5)))
    with pytest.raises(SystemExit, match="less than one iteration"):
        main(ppo_args(tmp_path, total_timesteps=4))
    with pytest.raises(SystemExit, match="--learning-rate must be > 0"):
        main(ppo_args(tmp_path, learning_rate=-1.0))
    with pytest.raises(SystemExit, match="--gamma"):
        main(ppo_args(tmp_path, gamma=1.5))
    with pytest.raises(SystemExit, match="it needs --detector model"):
        main(ppo_args(tmp_path, detector_checkpoint=Path("models/detector_240.pt")))
    with pytest.raises(SystemExit, match="no detector at"):
        main(ppo_args(tmp_path, detector="model", detector_checkpoint=tmp_path / "none.pt"))
    with pytest.raises(SystemExit, match="--detector-miss-rate must be in"):
        main(ppo_args(tmp_path, detector_miss_rate=1.0))
    with pytest.raises(SystemExit, match="needs --detector oracle"):
        main(ppo_args(tmp_path, detector="model", detector_miss_rate=0.2))
    assert not (tmp_path / "tiny").exists()  # refused before any work


def test_the_training_envs_run_the_chosen_detector():
    fast = Path("models/detector_240.pt")
    config = env_config(Args(detector="model", detector_checkpoint=fast), "pd_base_vel_tilt_pos")
    assert config.detector == "model"
    assert config.env_kwargs["detector_kwargs"] == {
        "checkpoint": str(fast),
        "score_threshold": SCORE_THRESHOLD,
    }
    assert "detector_kwargs" not in env_config(Args(), "pd_base_vel_tilt_pos").env_kwargs
    missing = env_config(Args(detector_miss_rate=0.2), "pd_base_vel_tilt_pos")
    assert missing.detector == "oracle"
    assert missing.env_kwargs["detector_kwargs"] == {"miss_rate": 0.2}


def test_the_shaped_rewards_max_s_reaches_the_training_envs(tmp_path, ppo_args):
    assert env_config(Args(), "pd_base_vel_tilt_pos").env_kwargs["reward_max_steps"] == 1000
    config = env_config(Args(reward_max_steps=5000), "pd_base_vel_tilt_pos")
    assert config.env_kwargs["reward_max_steps"] == 5000
    with pytest.raises(SystemExit, match="--reward-max-steps must be positive"):
        main(ppo_args(tmp_path, reward_max_steps=0))
    with pytest.raises(SystemExit, match="reward-max-steps is MobileDock-v1"):
        push = dict(env_id="PushCube-v1", curriculum=False, detection_memory=False)
        main(ppo_args(tmp_path, reward_max_steps=5000, **push))
    assert not (tmp_path / "tiny").exists()  # refused before any work


def test_a_run_shaped_by_the_model_detector_keeps_its_score_threshold(tmp_path, ppo_args):
    assert run_options(Args(detector="model"))["detector_threshold"] == str(SCORE_THRESHOLD)
    assert "detector_threshold" not in run_options(Args())
    # a run whose boxes counted from another score is not resumed at today's
    args = ppo_args(tmp_path, detector="model", resume=True)
    (tmp_path / "tiny").mkdir()
    torch.save(
        {"args": run_options(args) | {"detector_threshold": "0.5"}}, tmp_path / "tiny" / "ckpt.pt"
    )
    with pytest.raises(SystemExit, match="made with detector_threshold=0.5"):
        main(args)


def test_ppo_trains_the_papers_discrete_actions_on_cpu_envs(tmp_path, ppo_args):
    """The CPU workers' envs expose the discrete wrapper's space, not the base env's box."""
    from mani_dock.evaluate import Args as EvalArgs
    from mani_dock.evaluate import main as evaluate

    main(ppo_args(tmp_path, discrete=True, eval_every=0, total_timesteps=16))
    policy = tmp_path / "tiny" / "policy.pt"
    state = torch.load(policy, weights_only=True)
    assert state["agent"]["actor.weight"].shape[0] == 9  # 3 branches of 3 choices
    summary = evaluate(
        EvalArgs(checkpoint=policy, episodes=1, time_limit_s=1.0, out=tmp_path / "e")
    )
    assert summary["episodes"] == 1


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from mani_dock.expert import Args as ExpertArgs
    from mani_dock.expert import main as expert_main

    path = tmp_path_factory.mktemp("demos") / "expert.npz"
    expert_main(
        ExpertArgs(
            episodes=1,
            seed=1,
            furniture=0,
            detection_memory=True,
            control_mode="pd_base_vel_tilt_delta",
            record=path,
        )
    )
    return path


def test_ppo_with_behaviour_cloning_and_its_policy_evaluates(tmp_path, demos, ppo_args):
    from mani_dock.evaluate import Args as EvalArgs
    from mani_dock.evaluate import main as evaluate
    from mani_dock.learning.demos import load_demos
    from mani_dock.learning.policies import PPOPolicy

    data = load_demos(demos)
    assert len(data["actions"]) > 50 and data["rgb"].dtype == torch.uint8
    with pytest.raises(SystemExit, match="pd_base_vel_tilt_delta actions"):
        main(ppo_args(tmp_path, bc_demos=demos, bc_coef=0.5))  # auto: a tilt target
    bc = dict(bc_demos=demos, bc_coef=0.5, control_mode="pd_base_vel_tilt_delta")
    main(ppo_args(tmp_path, reward="sparse", eval_every=0, shield=True, **bc))  # shielded
    with pytest.raises(SystemExit, match="shield=True"):
        main(ppo_args(tmp_path, reward="sparse", eval_every=0, resume=True, **bc))
    policy = tmp_path / "tiny" / "policy.pt"
    summary = evaluate(
        EvalArgs(checkpoint=policy, episodes=1, time_limit_s=1.0, out=tmp_path / "e")
    )
    assert summary["episodes"] == 1 and summary["policy"] == "ppo"
    assert PPOPolicy(policy).control_mode == "pd_base_vel_tilt_delta"
    state = torch.load(policy, weights_only=True)
    state["agent"]["actor.bias"] += 1.0
    torch.save(state, policy)  # retrained under the same name: not the same evaluation
    with pytest.raises(SystemExit, match="another evaluation"):
        evaluate(EvalArgs(checkpoint=policy, episodes=1, time_limit_s=1.0, out=tmp_path / "e"))
    state["obs_spec"]["state"] = [3]
    torch.save(state, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match="trained on observations"):
        evaluate(EvalArgs(checkpoint=tmp_path / "other.pt", episodes=1, out=tmp_path / "f"))


def test_a_privileged_critic_trains_and_its_policy_deploys_on_sensors_alone(tmp_path, ppo_args):
    from mani_dock.evaluate import Args as EvalArgs
    from mani_dock.evaluate import main as evaluate

    main(ppo_args(tmp_path, privileged_critic=True))  # its periodic evaluation runs too
    state = torch.load(tmp_path / "tiny" / "ckpt.pt", weights_only=True)
    assert state["agent"]["privileged_norm.count"] > 32  # the rollouts' poses reached the critic
    with pytest.raises(SystemExit, match="made with privileged_critic="):
        main(ppo_args(tmp_path, total_timesteps=48, resume=True))
    summary = evaluate(
        EvalArgs(
            checkpoint=tmp_path / "tiny" / "policy.pt",
            episodes=1,
            time_limit_s=1.0,
            out=tmp_path / "e",
        )
    )  # the evaluation's env has no privileged pose: the actor does not need one
    assert summary["episodes"] == 1
    with pytest.raises(SystemExit, match="--privileged-critic trains its critic from scratch"):
        main(
            ppo_args(tmp_path / "b", privileged_critic=True, init_from=Path("models/ppo_paper.pt"))
        )


def test_behaviour_cloning_options_are_checked(tmp_path, demos, ppo_args):
    with pytest.raises(SystemExit, match="--bc-demos"):
        main(ppo_args(tmp_path, bc_coef=0.5))
    with pytest.raises(SystemExit, match="--bc-demos"):
        main(ppo_args(tmp_path, bc_demos=demos))
    with pytest.raises(SystemExit, match="does not exist"):
        main(ppo_args(tmp_path, bc_demos=tmp_path / "none.npz", bc_coef=0.5))
    assert not (tmp_path / "tiny").exists()


def test_bc_strength_anneals_to_zero_and_stays_there(ppo_args):
    from mani_dock.ppo import bc_strength

    assert bc_strength(0.5, 0, 10**6) == 0.5
    assert bc_strength(0.5, 100, 0) == 0.5
    assert bc_strength(0.5, 100, 50) == pytest.approx(0.25)
    assert bc_strength(0.5, 100, 150) == 0.0
    with pytest.raises(SystemExit, match="--bc-steps"):
        main(ppo_args(Path("/nonexistent"), bc_steps=-1))


def test_expert_records_tilt_targets_for_the_tilt_target_controller(tmp_path):
    from mani_dock.expert import Args as ExpertArgs
    from mani_dock.expert import main as expert_main
    from mani_dock.learning.demos import load_demos
    from mani_dock.task.robot import Giraff

    path = tmp_path / "pos.npz"
    summary = expert_main(
        ExpertArgs(
            episodes=1, seed=1, furniture=0, record=path, control_mode="pd_base_vel_tilt_pos"
        )
    )
    assert summary["success_rate"] == 1.0  # the expert docks with either controller
    data = load_demos(path)
    assert data["meta"]["control_mode"] == "pd_base_vel_tilt_pos"
    tilt = data["actions"][:, 2]
    lo, hi = Giraff.tilt_limits
    assert bool(((tilt >= lo) & (tilt <= hi)).all())
    assert float(tilt.max()) > Giraff.max_tilt_step  # targets (about 1 rad when docked), not steps


def test_control_mode_follows_the_action_kind():
    from mani_dock.learning.envs import resolve_control_mode

    assert resolve_control_mode("auto", discrete=False) == "pd_base_vel_tilt_pos"
    assert resolve_control_mode("auto", discrete=True) == "pd_base_vel_tilt_delta"
    with pytest.raises(SystemExit, match="--discrete"):
        resolve_control_mode("pd_base_vel_tilt_pos", discrete=True)
