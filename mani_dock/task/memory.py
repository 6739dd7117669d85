"""What the robot remembers of the pattern: its last detection and how long ago that was.

A memoryless policy that has lost the pattern, or never seen it, cannot tell which of the two
happened, nor on which side the pattern went; this short memory (no privileged state: only
past detections and the step counter) tells it.
"""

from __future__ import annotations

import torch

MEMORY_HORIZON = 100  # steps (10 s) after which "seen long ago" saturates at 1


class DetectionMemory:
    """Per env: the last detection vector that found the pattern and the step it came at."""

    size = 6  # features: [seen, cx/W, cy/H, w/W, h/H, steps since seen / horizon]

    def __init__(self, num_envs: int, device: torch.device | str):
        self.last = torch.zeros(num_envs, 6, device=device)
        self.step = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.seen = torch.zeros(num_envs, dtype=torch.bool, device=device)

    def reset(self, env_idx: torch.Tensor) -> None:
        """Forget everything in these envs (a new episode)."""
        self.last[env_idx] = 0
        self.step[env_idx] = 0
        self.seen[env_idx] = False

    def update(self, detection: torch.Tensor, elapsed: torch.Tensor) -> None:
        """Remember this step's detection (N, 6) `[found, ...]` where it found the pattern.
        Idempotent for one step, so a second observation of the same step changes nothing."""
        found = detection[:, 0] > 0.5
        self.last = torch.where(found[:, None], detection, self.last)
        self.step = torch.where(found, elapsed.long(), self.step)
        self.seen |= found

    def features(self, elapsed: torch.Tensor) -> torch.Tensor:
        """(N, 6): seen flag, the last box (centre and size, image fractions), and the time since
        it was seen (1 when never or long ago)."""
        since = ((elapsed.long() - self.step).float() / MEMORY_HORIZON).clamp(0, 1)
        since = torch.where(self.seen, since, torch.ones_like(since))
        return torch.cat([self.seen[:, None].float(), self.last[:, 1:5], since[:, None]], 1)
