"""Noisy expert demonstrations (DART), offline behaviour cloning, and PPO started from it."""

import json

import numpy as np
import pytest
import torch

from mani_dock.bc import Args, main, split


def test_perturb_stays_in_the_action_box_and_is_seeded():
    from mani_dock.expert import perturb

    low, high = np.array([-0.5, -1.5, -0.35], np.float32), np.array([0.5, 1.5, 1.1], np.float32)
    action = np.array([0.5, 0.0, 1.0], np.float32)
    a = perturb(action, low, high, 0.3, np.random.default_rng(0))
    b = perturb(action, low, high, 0.3, np.random.default_rng(0))
    assert np.array_equal(a, b) and not np.array_equal(a, action)
    assert bool(((a >= low) & (a <= high)).all()) and a.dtype == np.float32
    many = np.stack([perturb(action, low, high, 0.3, np.random.default_rng(i)) for i in range(400)])
    assert abs(float(np.std(many[:, 1])) - 0.3 * 1.5) < 0.06  # omega never hits its limits


def test_split_holds_out_the_tail():
    assert split(100, 0.1) == (slice(0, 90), slice(90, 100))
    assert split(100, 0.0) == (slice(0, 100), slice(100, 100))
    with pytest.raises(ValueError, match="nothing to train"):
        split(1, 0.9)


@pytest.fixture(scope="module")
def dart_demos(tmp_path_factory):
    from mani_dock.expert import Args as ExpertArgs
    from mani_dock.expert import main as expert_main

    path = tmp_path_factory.mktemp("dart") / "dart.npz"
    summary = expert_main(
        ExpertArgs(
            episodes=2,
            seed=3,
            furniture=0,
            record=path,
            action_noise=0.3,
            detection_memory=True,  # as the recipe's PPO reads
            control_mode="pd_base_vel_tilt_pos",
        )
    )
    assert summary["success_rate"] == 1.0  # the expert recovers from its perturbed actions
    return path


def test_bc_fits_the_demos_resumes_and_seeds_ppo(tmp_path, dart_demos, capsys, ppo_args):
    from mani_dock.learning.demos import load_demos
    from mani_dock.learning.policies import PPOPolicy
    from mani_dock.ppo import main as ppo_main

    assert load_demos(dart_demos)["meta"]["action_noise"] == 0.3
    args = dict(demos=dart_demos, exp_name="bc", runs_dir=tmp_path, epochs=3, batch_size=32)
    args.update(near_range_m=1.5, near_weight=1.0)  # the laser proximity branch, all the way
    main(Args(**args, device="cpu"))
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    losses = [x["bc_loss"] for x in lines if "epoch" in x]
    assert len(losses) == 3 and losses[-1] < losses[0]  # it learns
    policy = tmp_path / "bc" / "policy.pt"
    assert PPOPolicy(policy).control_mode == "pd_base_vel_tilt_pos"
    assert "near_mlp.0.weight" in torch.load(policy, weights_only=True)["agent"]
    std = torch.load(policy, weights_only=True)["agent"]["log_std"].exp()
    assert bool((std >= 0.1 - 1e-6).all()) and bool((std < 0.6).all())  # its residual, not -0.5
    with pytest.raises(SystemExit, match="--resume"):
        main(Args(**args))
    with pytest.raises(SystemExit, match="near_weight=1.0"):
        main(Args(**{**args, "near_weight": 2.0}, resume=True))
    with pytest.raises(SystemExit, match="learning_rate=0.0003, not 50.0"):  # refused, not ignored
        main(Args(**{**args, "learning_rate": 50.0}, resume=True))
    main(Args(**{**args, "epochs": 4}, resume=True))
    assert torch.load(tmp_path / "bc" / "ckpt.pt", weights_only=True)["epoch"] == 4

    tiny = dict(exp_name="ft", total_timesteps=16, eval_every=0)
    with pytest.raises(SystemExit, match="made with"):
        ppo_main(
            ppo_args(tmp_path, **tiny, init_from=policy, control_mode="pd_base_vel_tilt_delta")
        )
    with pytest.raises(SystemExit, match="made with"):
        ppo_main(ppo_args(tmp_path, **tiny, init_from=policy))  # without the proximity branch
    tiny["near_range_m"] = 1.5
    with pytest.raises(SystemExit, match="--init-from starts a new run"):
        ppo_main(ppo_args(tmp_path, **tiny, init_from=policy, resume=True))
    ppo_main(ppo_args(tmp_path, **tiny, init_from=policy, learning_rate=1e-12))
    bc_w = torch.load(policy, weights_only=True)["agent"]["actor.weight"]
    ft_w = torch.load(tmp_path / "ft" / "policy.pt", weights_only=True)["agent"]["actor.weight"]
    assert torch.allclose(bc_w, ft_w, atol=1e-6)  # PPO started from the cloned weights

    with pytest.raises(SystemExit, match="--critic-warmup-iters"):
        ppo_main(ppo_args(tmp_path, **{**tiny, "exp_name": "w"}, critic_warmup_iters=-1))
    ppo_main(
        ppo_args(tmp_path, **{**tiny, "exp_name": "warm"}, init_from=policy, critic_warmup_iters=1)
    )
    cloned = torch.load(policy, weights_only=True)["agent"]
    warm = torch.load(tmp_path / "warm" / "policy.pt", weights_only=True)["agent"]
    moved = {k for k in cloned if not torch.equal(cloned[k], warm[k])}
    # the critic's head learnt; the policy (and the features it shares) did not move
    assert {"critic.weight", "critic.bias"} <= moved
    assert moved <= {"critic.weight", "critic.bias"} | {k for k in cloned if "state_norm" in k}
    assert any("state_norm" in k for k in moved)  # the observation statistics merged rollouts


def test_bc_refuses_bad_input_before_any_work(tmp_path):
    with pytest.raises(SystemExit, match="does not exist"):
        main(Args(demos=tmp_path / "none.npz", runs_dir=tmp_path))
    with pytest.raises(SystemExit, match="--val-fraction"):
        main(Args(val_fraction=1.0, runs_dir=tmp_path))
    with pytest.raises(SystemExit, match="positive"):
        main(Args(epochs=0, runs_dir=tmp_path))
    with pytest.raises(SystemExit, match="--near-weight needs"):
        main(Args(near_weight=2.0, runs_dir=tmp_path))
    assert not (tmp_path / "bc").exists()


def test_near_steps_are_drawn_more_often():
    from mani_dock.bc import step_weights

    state = torch.full((3, 100), 8.0)
    state[1, 50] = 0.9  # a return inside 1.5 m
    args = Args(near_range_m=1.5, near_weight=3.0)
    assert step_weights(state, [(4, 94)], args).tolist() == [1.0, 4.0, 1.0]
    assert step_weights(state, [(4, 94)], Args(near_range_m=1.5)) is None
    state[2, 97] = 0.5  # one beside the base, in the laser memory's columns only
    assert step_weights(state, [(4, 94), (94, 100)], args).tolist() == [1.0, 4.0, 4.0]


def test_a_killed_recording_resumes_where_it_stopped(tmp_path, dart_demos, monkeypatch):
    """Episodes are kept in parts as they finish; the rerun records only the rest, and the file
    is the one an uninterrupted recording writes."""
    from mani_dock import expert as expert_module
    from mani_dock.expert import Args as ExpertArgs
    from mani_dock.learning.demos import load_demos

    record = tmp_path / "dart.npz"
    args = dict(episodes=2, seed=3, furniture=0, record=record, action_noise=0.3)
    args.update(control_mode="pd_base_vel_tilt_pos", detection_memory=True, save_every=1)
    run, seeds = expert_module.run_episode, []

    def killed_at_the_second(env, expert, seed, *rest):
        seeds.append(seed)
        if len(seeds) == 2:
            raise KeyboardInterrupt
        return run(env, expert, seed, *rest)

    monkeypatch.setattr(expert_module, "run_episode", killed_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        expert_module.main(ExpertArgs(**args))
    assert not record.exists() and len(list(tmp_path.glob("dart.parts/part_*.npz"))) == 1
    (tmp_path / "dart.parts" / ".part_000001.tmp.npz").write_bytes(b"killed while writing")
    with pytest.raises(SystemExit, match="seed='3' there, '4' now"):
        expert_module.main(ExpertArgs(**{**args, "seed": 4}))  # refused before any episode
    assert seeds == [3, 4]

    monkeypatch.setattr(
        expert_module,
        "run_episode",
        lambda env, expert, seed, *rest: seeds.append(seed) or run(env, expert, seed, *rest),
    )
    summary = expert_module.main(ExpertArgs(**args))
    assert seeds == [3, 4, 4] and summary["episodes"] == 2 and summary["success_rate"] == 1.0
    assert not (tmp_path / "dart.parts").exists()
    resumed, whole = load_demos(record), load_demos(dart_demos)
    for key in ("rgb", "state", "actions"):
        assert torch.equal(resumed[key], whole[key])
    assert (
        resumed["meta"]["episodes"] == 2
        and resumed["meta"]["obs_spec"] == whole["meta"]["obs_spec"]
    )
    # a finished file is never overwritten: the same options are done, others refused
    with pytest.raises(SystemExit, match="already recorded with these options"):
        expert_module.main(ExpertArgs(**args))
    with pytest.raises(SystemExit, match="differs in: seed"):
        expert_module.main(ExpertArgs(**{**args, "seed": 4}))
    # nor is a parts folder this command did not make emptied
    stranger = tmp_path / "other.parts"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit, match="not a recording in progress"):
        expert_module.main(ExpertArgs(**{**args, "record": tmp_path / "other.npz"}))
    assert (stranger / "notes.txt").read_text() == "mine"
    assert seeds == [3, 4, 4]  # no episode ran for any of the three


def test_recording_with_the_detector_in_the_loop(tmp_path, dart_demos):
    """The expert drives by true poses, so the episode is the oracle recording's first one; only
    the detections in the state are the fine-tuned detector's."""
    from mani_dock.expert import Args as ExpertArgs
    from mani_dock.expert import main as expert_main
    from mani_dock.learning.demos import load_demos
    from mani_dock.learning.envs import laser_columns

    with pytest.raises(SystemExit, match="needs --record"):
        expert_main(ExpertArgs(episodes=1, detector="model"))
    record = tmp_path / "model.npz"
    args = dict(episodes=1, seed=3, furniture=0, record=record, action_noise=0.3)
    expert_main(ExpertArgs(**args, control_mode="pd_base_vel_tilt_pos", detector="model"))
    seen, oracle = load_demos(record), load_demos(dart_demos)
    n = len(seen["actions"])
    assert seen["meta"]["detector"] == "model" and 0 < n < len(oracle["actions"])
    assert torch.equal(seen["actions"], oracle["actions"][:n])
    assert torch.equal(seen["rgb"], oracle["rgb"][:n])
    start, stop = laser_columns()
    assert torch.equal(seen["state"][:, :stop], oracle["state"][:n, :stop])
    assert not torch.equal(seen["state"][:, stop:], oracle["state"][:n, stop:])
