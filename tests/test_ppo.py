"""PPO end to end on two CPU env processes: a few iterations, evaluation, resume."""

import json

import pytest
import torch

from mani_dock.ppo import Args, main


def _args(tmp_path, **kw):
    base = dict(
        exp_name="tiny",
        runs_dir=tmp_path,
        num_envs=2,
        num_steps=8,
        total_timesteps=32,
        num_minibatches=2,
        update_epochs=1,
        eval_every=1,
        eval_episodes=1,
        env_kwargs=dict(max_episode_steps=6),
    )
    return Args(**{**base, **kw})


def test_ppo_trains_evaluates_and_resumes(tmp_path, capsys):
    main(_args(tmp_path))
    state = torch.load(tmp_path / "tiny" / "ckpt.pt", weights_only=True)
    assert state["iteration"] == 2 and state["global_step"] == 32
    assert json.loads((tmp_path / "tiny" / "args.json").read_text())["reward"] == "shaped"
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    assert any("success_once" in x for x in lines)  # an evaluation ran
    with pytest.raises(SystemExit, match="--resume"):
        main(_args(tmp_path))
    main(_args(tmp_path, total_timesteps=48, resume=True, eval_every=0))
    state = torch.load(tmp_path / "tiny" / "ckpt.pt", weights_only=True)
    assert state["iteration"] == 3 and state["global_step"] == 48
    with pytest.raises(SystemExit, match="reward"):
        main(_args(tmp_path, total_timesteps=64, resume=True, reward="sparse"))


def test_ppo_rejects_bad_options(tmp_path):
    with pytest.raises(SystemExit, match="minibatches"):
        main(_args(tmp_path, num_steps=7, num_minibatches=4))
    with pytest.raises(SystemExit, match="does not exist"):
        main(_args(tmp_path, exp_name="none", resume=True))
