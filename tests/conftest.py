import gymnasium as gym
import pytest

import mani_dock  # noqa: F401


@pytest.fixture(scope="session")
def state_env():
    """A state-mode env shared by the tests that only read physics (creating one costs seconds)."""
    env = gym.make(
        "MobileDock-v1", obs_mode="state", furniture=0, reward_mode="sparse", detector="none"
    )
    yield env
    env.close()


@pytest.fixture(scope="session")
def rgb_env():
    env = gym.make("MobileDock-v1", obs_mode="rgb", render_mode="rgb_array")
    yield env
    env.close()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Eight small synthetic images, made once for the detector tests."""
    from mani_dock.gen_dataset import Generate, generate

    out = tmp_path_factory.mktemp("tiny") / "patterns"
    generate(
        Generate(
            out=out, num_images=8, seed=5, width=64, height=48, images_per_room=4, val_fraction=0.25
        )
    )
    return out


@pytest.fixture
def ppo_args():
    """`ppo_args(runs_dir, **options)`: a PPO run of a few 16-step iterations on two CPU envs."""
    from mani_dock.ppo import Args

    def make(runs_dir, **kw):
        base = dict(
            exp_name="tiny",
            runs_dir=runs_dir,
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

    return make
