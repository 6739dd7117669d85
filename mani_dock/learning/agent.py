"""The paper's policy network: the CNN of Mnih et al. on the head camera, a small MLP on the
laser ranges, detection vector and proprioception, then actor and critic heads. Optionally a
second MLP on the laser's proximity (how far inside `near_range_m` each beam's return is), and
a privileged MLP that only the critic reads (an asymmetric actor-critic)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical, Normal


def layer_init(layer: nn.Module, std: float = np.sqrt(2), bias: float = 0.0) -> nn.Module:
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


class RunningNorm(nn.Module):
    """Standardizes vector observations by their running mean and variance (what ML-Agents'
    `normalize` does): laser ranges in metres would otherwise saturate the first layer and drown
    the detection vector. The statistics are buffers, so they travel with the weights."""

    def __init__(self, dim: int, clip: float = 5.0):
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.tensor(1e-4))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch (N, dim) into the statistics (Chan et al.'s parallel update)."""
        n = x.shape[0]
        mean, var = x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        self.var.copy_(
            (self.var * self.count + var * n + delta**2 * self.count * n / total) / total
        )
        self.mean.add_(delta * n / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + 1e-8)).clamp(-self.clip, self.clip)


def proximity(ranges: torch.Tensor, near_range_m: float) -> torch.Tensor:
    """0 for a return at or beyond `near_range_m`, rising linearly to 1 at the scanner."""
    return ((near_range_m - ranges) / near_range_m).clamp(0.0, 1.0)


class NatureCNN(nn.Module):
    """Three convolutions (8x8/4, 4x4/2, 3x3/1) and a fully connected layer."""

    def __init__(self, height: int, width: int, out_features: int = 256):
        super().__init__()
        self.convs = nn.Sequential(
            layer_init(nn.Conv2d(3, 32, 8, stride=4)),
            nn.ReLU(),
            layer_init(nn.Conv2d(32, 64, 4, stride=2)),
            nn.ReLU(),
            layer_init(nn.Conv2d(64, 64, 3, stride=1)),
            nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n = self.convs(torch.zeros(1, 3, height, width)).shape[1]
        self.fc = nn.Sequential(layer_init(nn.Linear(n, out_features)), nn.ReLU())

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """rgb: (N, H, W, 3) uint8."""
        return self.fc(self.convs(rgb.permute(0, 3, 1, 2).float() / 255.0))


class DockingAgent(nn.Module):
    """Actor-critic over {"rgb", "state"} observations. Continuous actions: a diagonal Gaussian
    whose mean stays in the action box (a tanh), its samples sent clipped (`env_action`);
    discrete: one categorical per branch.

    With `near_range_m` > 0 the laser ranges (state columns `laser`) also feed a proximity MLP:
    standardized ranges in metres barely move when one obstacle comes within a metre of a
    mostly open scan, and a clone then drives straight into it; proximity is 0 for the open
    scan and grows to 1 at the robot. With `laser_memory` columns too (the env's memory of
    recent scans all round the base), their proximity joins the laser's in that MLP.

    With `privileged_dim` > 0 the critic also reads `obs["privileged"]` (the robot's true pose
    at the station, in training only) through its own MLP, as in asymmetric actor-critic (Pinto
    et al., 2018): the value of a pose the camera sees only as a skewed pattern is then learned
    from the pose itself. The actor never reads it, so the policy deploys on its sensors alone,
    and `act` without it returns no value."""

    def __init__(
        self,
        image_hw: tuple[int, int],
        state_dim: int,
        action_space,
        hidden: int = 256,
        near_range_m: float = 0.0,
        laser: tuple[int, int] | None = None,
        laser_memory: tuple[int, int] | None = None,
        privileged_dim: int = 0,
    ):
        super().__init__()
        if privileged_dim < 0:
            raise ValueError(f"privileged_dim must be >= 0, got {privileged_dim}")
        if near_range_m < 0 or (near_range_m > 0 and laser is None):
            raise ValueError("near_range_m must be >= 0, and > 0 needs the laser's columns")
        if laser_memory is not None and near_range_m <= 0:
            raise ValueError("the laser memory's columns feed the proximity MLP: near_range_m > 0")
        self.near_range_m, self.laser, self.laser_memory = near_range_m, laser, laser_memory
        self.encoder = NatureCNN(*image_hw, out_features=hidden)
        self.state_norm = RunningNorm(state_dim)
        self.state_mlp = nn.Sequential(layer_init(nn.Linear(state_dim, 128)), nn.Tanh())
        width = hidden + 128
        if near_range_m > 0:
            beams = sum(stop - start for start, stop in self.range_columns())
            self.near_mlp = nn.Sequential(layer_init(nn.Linear(beams, 128)), nn.Tanh())
            width += 128
        self.trunk = nn.Sequential(layer_init(nn.Linear(width, hidden)), nn.ReLU())
        self.privileged_dim = privileged_dim
        critic_width = hidden
        if privileged_dim:
            self.privileged_norm = RunningNorm(privileged_dim)
            self.privileged_mlp = nn.Sequential(
                layer_init(nn.Linear(privileged_dim, 128)),
                nn.Tanh(),
                layer_init(nn.Linear(128, 128)),
                nn.Tanh(),
            )
            critic_width += 128
        self.critic = layer_init(nn.Linear(critic_width, 1), std=1.0)
        self.discrete = hasattr(action_space, "nvec")
        if self.discrete:
            self.branches = [int(n) for n in np.asarray(action_space.nvec).reshape(-1)]
            self.actor = layer_init(nn.Linear(hidden, sum(self.branches)), std=0.01)
        else:
            low, high = (
                torch.as_tensor(np.asarray(b, np.float32)).reshape(-1)
                for b in (action_space.low, action_space.high)
            )
            self.register_buffer("action_center", (high + low) / 2)
            self.register_buffer("action_scale", (high - low) / 2)
            self.actor = layer_init(nn.Linear(hidden, low.numel()), std=0.01)
            self.log_std = nn.Parameter(torch.full((low.numel(),), -0.5))

    def features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.encoder(obs["rgb"]), self.state_mlp(self.state_norm(obs["state"]))]
        if self.near_range_m > 0:
            ranges = torch.cat([obs["state"][:, a:b] for a, b in self.range_columns()], 1)
            parts.append(self.near_mlp(proximity(ranges, self.near_range_m)))
        return self.trunk(torch.cat(parts, 1))

    def range_columns(self) -> list[tuple[int, int]]:
        """The state's columns of ranges in metres the proximity MLP reads."""
        return [c for c in (self.laser, self.laser_memory) if c is not None]

    def value(self, obs, detach_features: bool = False) -> torch.Tensor:
        """The critic's estimate; `detach_features` trains the critic head alone (its warm-up
        on a cloned policy's features, which it must not move)."""
        h = self.features(obs)
        return self._value(h.detach() if detach_features else h, obs)

    def _value(self, h: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.privileged_dim:
            if "privileged" not in obs:
                raise KeyError("this critic reads obs['privileged'] (EnvConfig.privileged)")
            p = self.privileged_mlp(self.privileged_norm(obs["privileged"]))
            h = torch.cat([h, p], 1)
        return self.critic(h).squeeze(-1)

    def update_norms(self, obs: dict[str, torch.Tensor]) -> None:
        """Merge a batch of observations into the running statistics of the vector inputs."""
        self.state_norm.update(obs["state"])
        if self.privileged_dim:
            self.privileged_norm.update(obs["privileged"])

    def _dist(self, h: torch.Tensor):
        if self.discrete:
            return [
                Categorical(logits=lg) for lg in torch.split(self.actor(h), self.branches, dim=-1)
            ]
        mean = self.action_center + self.action_scale * torch.tanh(self.actor(h))
        return Normal(mean, self.action_scale * self.log_std.exp())

    def bc_loss(self, obs, actions: torch.Tensor) -> torch.Tensor:
        """Behaviour cloning towards demonstrated actions, as ML-Agents does it: squared error of
        the policy's mean in units of the action range (continuous), cross-entropy over the
        branches (discrete: `actions` holds branch indices)."""
        h = self.features(obs)
        if self.discrete:
            logits = torch.split(self.actor(h), self.branches, dim=-1)
            return sum(
                nn.functional.cross_entropy(lg, actions[:, i].long()) for i, lg in enumerate(logits)
            )
        return (self._mean_error(h, actions) ** 2).sum(-1).mean()

    def mean_error(self, obs, actions: torch.Tensor) -> torch.Tensor:
        """(N, A): the policy's mean minus the demonstrated action, in half action ranges
        (continuous actions only)."""
        return self._mean_error(self.features(obs), actions)

    def _mean_error(self, h: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        target = ((actions - self.action_center) / self.action_scale).clamp(-1, 1)
        return torch.tanh(self.actor(h)) - target

    def env_action(self, action: torch.Tensor) -> torch.Tensor:
        """The action to send for a sampled one: clipped to the box (continuous), as CleanRL and
        ManiSkill's PPO do. The sample itself is kept for its log-prob: a squashed (tanh)
        Gaussian would change the density PPO's ratio and the BC loss are taken on."""
        if self.discrete:
            return action
        low = self.action_center - self.action_scale
        return torch.clamp(action, low, self.action_center + self.action_scale)

    def act(self, obs, action: torch.Tensor | None = None, deterministic: bool = False):
        """(action, log-prob, entropy, value); with `action` given, that action's log-prob.
        The value is None for a privileged critic given no `obs["privileged"]` (deployment)."""
        h = self.features(obs)
        dist = self._dist(h)
        if self.discrete:
            if action is None:
                action = torch.stack(
                    [d.probs.argmax(-1) if deterministic else d.sample() for d in dist], -1
                )
            logp = sum(d.log_prob(action[:, i]) for i, d in enumerate(dist))
            entropy = sum(d.entropy() for d in dist)
        else:
            if action is None:
                action = dist.mean if deterministic else dist.sample()
            logp = dist.log_prob(action).sum(-1)
            entropy = dist.entropy().sum(-1)
        value = None if self.privileged_dim and "privileged" not in obs else self._value(h, obs)
        return action, logp, entropy, value
