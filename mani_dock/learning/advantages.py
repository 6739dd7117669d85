"""Generalized advantage estimation over a rollout, with time limits bootstrapped.

An episode cut by a time limit did not end: its last step's target is the reward plus
gamma * V(final observation), as ManiSkill's PPO baselines do; one that terminated (docked,
crashed) has no future. Both still start a new episode at the next step.
"""

from __future__ import annotations

import torch


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    starts: torch.Tensor,
    next_value: torch.Tensor,
    next_start: torch.Tensor,
    final_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(advantages, returns), each (T, N), of a rollout of T steps in N envs.

    `rewards`, `values` (T, N): each step's reward and V(observation); `starts` (T, N): 1 where
    that step's observation began a new episode; `next_value`, `next_start` (N,): the same for
    the observation after the rollout; `final_values` (T, N): gamma-free V(final observation) of
    the episodes a time limit cut at that step (0 elsewhere, and where the episode terminated)."""
    t_len = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(t_len)):
        following_start = next_start if t == t_len - 1 else starts[t + 1]
        following = next_value if t == t_len - 1 else values[t + 1]
        not_done = 1.0 - following_start
        target = rewards[t] + gamma * (following * not_done + final_values[t])
        last = target - values[t] + gamma * lam * not_done * last
        advantages[t] = last
    return advantages, advantages + values
