"""The robot's memory of its last detection, the expert's blind search, and demo sets."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from mani_dock.task.memory import MEMORY_HORIZON, DetectionMemory


def _detection(found: bool, cx: float = 0.0) -> torch.Tensor:
    return torch.tensor([[1.0, cx, 0.5, 0.2, 0.1, 0.9]]) if found else torch.zeros(1, 6)


def test_memory_keeps_the_last_sighting_and_counts_time_since():
    memory = DetectionMemory(1, "cpu")
    never = memory.features(torch.tensor([0]))
    assert never.tolist() == [[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]
    memory.update(_detection(True, cx=0.9), torch.tensor([3]))
    memory.update(_detection(False), torch.tensor([13]))
    memory.update(_detection(False), torch.tensor([13]))  # the same step twice: no change
    seen = memory.features(torch.tensor([13]))[0]
    assert seen[0] == 1.0 and seen[1] == pytest.approx(0.9)
    assert seen[5] == pytest.approx(10 / MEMORY_HORIZON)
    assert memory.features(torch.tensor([3 + 5 * MEMORY_HORIZON]))[0, 5] == 1.0
    memory.reset(torch.tensor([0]))
    assert memory.features(torch.tensor([0])).tolist() == never.tolist()


def test_env_adds_the_memory_to_the_state_and_forgets_it_on_reset():
    env = gym.make("MobileDock-v1", obs_mode="rgb", furniture=0, detection_memory=True)
    try:
        obs, _ = env.reset(seed=2)
        for _ in range(3):
            det, mem = obs["extra"]["detection"][0], obs["extra"]["detection_memory"][0]
            assert mem[0] >= det[0]  # seen now means seen
            if det[0]:
                assert torch.allclose(mem[1:5], det[1:5]) and mem[5] == 0
            obs, *_ = env.step(torch.tensor([[0.0, 1.5, 0.0]]))
        # spinning on the spot for 3 s shows the pattern at some point
        for _ in range(30):
            obs, *_ = env.step(torch.tensor([[0.0, 1.5, 0.0]]))
        assert obs["extra"]["detection_memory"][0, 0] == 1.0
        obs, _ = env.reset(seed=2)
        mem = obs["extra"]["detection_memory"][0]
        assert mem[0] == obs["extra"]["detection"][0, 0]
    finally:
        env.close()
    with pytest.raises(ValueError, match="detection_memory=True needs a detector"):
        gym.make("MobileDock-v1", detector="none", reward_mode="sparse", detection_memory=True)


def test_blind_search_turns_left_on_the_spot_then_docks(state_env):
    from mani_dock.expert import DockingExpert, run_episode

    env = state_env.unwrapped
    expert = DockingExpert(env, blind_search=True)
    for seed in range(40):  # a start with the pattern out of view
        state_env.reset(seed=seed)
        expert.reset()
        if expert.phase == "search":
            break
    else:
        pytest.fail("no start out of view in 40 seeds")
    first = expert.act()
    assert first[0] == 0.0 and first[1] == pytest.approx(expert.search_yaw_rate)
    result = run_episode(state_env, DockingExpert(env, blind_search=True), seed)
    assert result["success"] and not result["collision"]


def _fake_demos(
    path,
    memory: bool,
    steps: int = 5,
    control_mode="pd_base_vel_tilt_pos",
):
    from mani_dock.learning.demos import save_demos

    state_dim = 10 + 6 * memory
    save_demos(
        path,
        rgb=np.zeros((steps, 4, 4, 3), np.uint8),
        state=np.full((steps, state_dim), float(steps), np.float32),
        actions=np.zeros((steps, 3), np.float32),
        meta=dict(
            episodes=1,
            control_mode=control_mode,
            detection_memory=memory,
            obs_shapes=dict(rgb=[4, 4, 3], state=[state_dim]),
        ),
    )
    return path


def test_several_demo_files_are_one_set_if_they_agree(tmp_path):
    from mani_dock.learning.demos import load_demos

    a = _fake_demos(tmp_path / "a.npz", memory=True, steps=5)
    b = _fake_demos(tmp_path / "b.npz", memory=True, steps=7)
    both = load_demos([a, b])
    assert len(both["actions"]) == 12 and both["meta"]["steps"] == 12
    assert both["meta"]["episodes"] == 2 and len(both["meta"]["files"]) == 2
    assert both["state"][0, 0] == 5 and both["state"][-1, 0] == 7  # in the order given
    assert load_demos(a)["meta"]["steps"] == 5
    with pytest.raises(SystemExit, match="detection_memory"):
        load_demos([a, _fake_demos(tmp_path / "c.npz", memory=False)])
    with pytest.raises(SystemExit, match="control_mode"):
        load_demos(
            [a, _fake_demos(tmp_path / "d.npz", True, control_mode="pd_base_vel_tilt_delta")]
        )


def test_ppo_refuses_demos_or_weights_with_other_memory(tmp_path, ppo_args):
    from mani_dock.ppo import main

    demos = _fake_demos(tmp_path / "m.npz", memory=False)  # PPO reads the memory by default
    with pytest.raises(SystemExit, match="detection_memory: False != True"):
        main(
            ppo_args(tmp_path, bc_demos=(demos,), bc_coef=0.5, control_mode="pd_base_vel_tilt_pos")
        )
    assert not (tmp_path / "tiny").exists()


def test_a_set_of_demo_files_is_saved_as_one_string():
    from dataclasses import dataclass

    from mani_dock.runs import arg_strings

    @dataclass
    class Options:
        demos: tuple[Path, ...] = (Path("a.npz"), Path("b.npz"))
        one: tuple[Path, ...] = (Path("a.npz"),)
        steps: tuple[int, ...] = (1, 2)

    saved = arg_strings(Options())
    assert saved == dict(demos="a.npz b.npz", one="a.npz", steps="(1, 2)")
