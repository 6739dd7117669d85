"""The paper's discrete action set as a wrapper over the continuous controller."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from mani_dock.task.robot import Giraff

DEFAULT_STEPS = (0.3, 0.6, 0.05)  # m/s, rad/s, rad per step: one branch's command


class DiscreteDockActions(gym.ActionWrapper):
    """Three branches, as the paper's ML-Agents policy: translation, rotation, tilt.

    Each branch takes 0 = no-op, 1 = forward / turn left / tilt down, 2 = backward / turn right /
    tilt up, mapped to fixed commands of the `pd_base_vel_tilt_delta` controller. Actions may be
    a single (3,) or a batched (N, 3) integer array or tensor. Wrap the ManiSkill env (before
    CPUGymWrapper or ManiSkillVectorEnv).
    """

    def __init__(
        self,
        env: gym.Env,
        forward_speed: float = DEFAULT_STEPS[0],
        yaw_rate: float = DEFAULT_STEPS[1],
        tilt_step: float = DEFAULT_STEPS[2],
    ):
        super().__init__(env)
        base = env.unwrapped
        if base.control_mode != "pd_base_vel_tilt_delta":
            raise ValueError(
                "DiscreteDockActions needs control_mode='pd_base_vel_tilt_delta', "
                f"got {base.control_mode!r}"
            )
        limits = (Giraff.max_forward_speed, Giraff.max_yaw_rate, Giraff.max_tilt_step)
        for name, value, limit in zip(
            ("forward_speed", "yaw_rate", "tilt_step"),
            (forward_speed, yaw_rate, tilt_step),
            limits,
            strict=True,
        ):
            if not 0 < value <= limit:
                raise ValueError(f"{name} must be in (0, {limit}], got {value}")
        step = torch.tensor([forward_speed, yaw_rate, tilt_step], device=base.device)
        # branch value -> command sign: no-op, +, -
        self._commands = torch.stack([torch.zeros(3, device=base.device), step, -step])
        n = base.num_envs
        self.single_action_space = gym.spaces.MultiDiscrete([3, 3, 3])
        self.action_space = (
            self.single_action_space if n == 1 else gym.spaces.MultiDiscrete(np.full((n, 3), 3))
        )

    def action(self, action) -> torch.Tensor:
        index = torch.as_tensor(
            np.asarray(action) if not torch.is_tensor(action) else action,
            device=self._commands.device,
        ).long()
        if index.shape[-1] != 3 or index.min() < 0 or index.max() > 2:
            raise ValueError(
                f"discrete actions are 3 branch indices in {{0, 1, 2}}, got {action!r}"
            )
        return self._commands[index, torch.arange(3, device=index.device)]
