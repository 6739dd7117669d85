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
