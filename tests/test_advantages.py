import torch

from mani_dock.learning.advantages import gae


def test_a_time_limit_is_bootstrapped_and_a_termination_is_not():
    # two envs, two steps; both episodes end at step 0: env 0 cut by the time limit, env 1
    # terminated (its final value is given as 0, as PPO passes it)
    rewards = torch.tensor([[1.0, 1.0], [0.0, 0.0]])
    values = torch.tensor([[0.5, 0.5], [2.0, 2.0]])
    starts = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    final = torch.tensor([[3.0, 0.0], [0.0, 0.0]])
    adv, ret = gae(rewards, values, starts, torch.zeros(2), torch.zeros(2), final, 0.9, 1.0)
    # step 0: env 0's target is 1 + 0.9 * 3 (its cut episode's future), env 1's just 1
    assert torch.allclose(ret[0], torch.tensor([1.0 + 0.9 * 3.0, 1.0]))
    # the new episodes do not leak back across the boundary
    assert torch.allclose(adv[0], ret[0] - values[0])
    assert torch.allclose(ret[1], torch.tensor([0.0, 0.0]))


def test_within_an_episode_it_is_the_usual_lambda_return():
    torch.manual_seed(0)
    rewards, values = torch.rand(5, 3), torch.rand(5, 3)
    nxt = torch.rand(3)
    zeros = torch.zeros(5, 3)
    adv, ret = gae(rewards, values, zeros, nxt, torch.zeros(3), zeros, 0.99, 1.0)
    # lambda = 1: the discounted sum of rewards plus the bootstrapped tail
    expect = nxt.clone()
    for t in reversed(range(5)):
        expect = rewards[t] + 0.99 * expect
        assert torch.allclose(ret[t], expect, atol=1e-5)
    lam0, _ = gae(rewards, values, zeros, nxt, torch.zeros(3), zeros, 0.99, 0.0)
    following = torch.cat([values[1:], nxt[None]])
    assert torch.allclose(lam0, rewards + 0.99 * following - values, atol=1e-6)


def test_the_vector_env_gives_the_last_observation_of_an_episode_it_reset():
    from mani_dock.learning.envs import DockVectorEnv, EnvConfig

    config = EnvConfig(
        num_envs=1, privileged=True, env_kwargs=dict(max_episode_steps=3, furniture=0)
    )
    envs = DockVectorEnv(config, torch.device("cpu"))
    try:
        obs = envs.reset(seed=4)
        assert obs["privileged"].shape == (1, 4)  # the station in the robot's frame, cos, sin
        assert torch.allclose(obs["privileged"][:, 2:].norm(dim=1), torch.ones(1))
        forward = torch.tensor([[0.5, 0.0, 0.0]])
        poses = [obs["privileged"]]
        for _ in range(2):
            out = envs.step(forward)
            assert torch.equal(out["final_obs"]["state"], out["obs"]["state"])  # no episode ended
            assert torch.equal(out["final_obs"]["privileged"], out["obs"]["privileged"])
            poses.append(out["obs"]["privileged"])
        out = envs.step(forward)
        assert bool(out["truncated"][0]) and not bool(out["terminated"][0])
        # the new episode's first observation in obs, where the old one got to in final_obs
        assert not torch.equal(out["final_obs"]["rgb"], out["obs"]["rgb"])
        assert not torch.equal(out["final_obs"]["state"], out["obs"]["state"])
        assert not torch.equal(obs["rgb"], out["final_obs"]["rgb"])  # it drove 1.5 s
        # the pose the old episode ended at: one more 0.1 s step from the last (<= 5 cm at
        # 0.5 m/s), where the new start is elsewhere
        step = (out["final_obs"]["privileged"][:, :2] - poses[-1][:, :2]).norm()
        assert 0 < step < 0.06 < (out["obs"]["privileged"][:, :2] - poses[-1][:, :2]).norm()
    finally:
        envs.close()
