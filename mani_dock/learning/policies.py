"""Who drives in an evaluation: a trained PPO policy, the privileged expert, or the classical
align-and-drive controller, which sees only what the robot sees (detection, laser, head tilt).

Each policy says which env it needs (`obs_mode`, `flat`, `detector`), is reset at the start of
every episode with that env, and maps an observation to a batched action.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from mani_dock.learning.agent import DockingAgent
from mani_dock.learning.envs import (
    laser_columns,
    laser_memory_columns,
)
from mani_dock.learning.obs_spec import ObsSpec
from mani_dock.task.dock_env import DOCK_POSE_DIM
from mani_dock.task.robot import Giraff

POLICY_FORMAT = "mani_dock.policy/1"


def policy_payload(agent: DockingAgent, args: dict, spec: ObsSpec) -> dict:
    """What a policy file holds: the weights, the run's options and its observation spec."""
    return dict(format=POLICY_FORMAT, agent=agent.state_dict(), args=args, obs_spec=spec.to_dict())


def network_options(
    near_range_m: float,
    laser_memory: bool = False,
    state_dim: int = 0,
    privileged_critic: bool = False,
) -> dict:
    """`DockingAgent`'s options for a laser proximity branch of `near_range_m` (0: none), which
    with `laser_memory` also reads the memory's sectors of a `state_dim`-column state, and for a
    critic that also reads the task's true `dock_pose`."""
    if laser_memory and near_range_m <= 0:
        raise SystemExit("--laser-memory feeds the proximity branch: it needs --near-range-m")
    return dict(
        near_range_m=near_range_m,
        laser=laser_columns() if near_range_m > 0 else None,
        laser_memory=laser_memory_columns(state_dim) if laser_memory else None,
        privileged_dim=DOCK_POSE_DIM if privileged_critic else 0,
    )


def saved_near_range(args: dict) -> float:
    """The proximity range a saved run used (files from before the option had none)."""
    return float(args.get("near_range_m", 0.0))


def load_policy_file(path: Path, device: torch.device | str = "cpu") -> dict:
    """A policy file (`policy.pt`, `models/ppo_shield.pt`) or a PPO run's `ckpt.pt`."""
    path = Path(path)
    if not path.is_file():
        raise SystemExit(f"policy checkpoint {path} does not exist")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # truncated or not a torch file
        raise SystemExit(f"{path} is not a readable policy checkpoint: {exc}") from None
    keys = set(state if isinstance(state, dict) else ())
    missing = {"agent", "args"} - keys
    if not keys & {"obs_spec", "obs_shapes"}:  # the spec, or the shapes older files kept
        missing.add("obs_spec")
    if missing:
        raise SystemExit(f"{path} is not a mani_dock policy: it lacks {sorted(missing)}")
    return state


class PPOPolicy:
    """A trained `DockingAgent`, acting deterministically (the mean or the most likely action)
    or, with `sample`, by drawing from its distribution as in training (clipped to the action
    box), from a generator seeded at each reset."""

    flat = True
    obs_mode = "rgb"

    def __init__(self, path: Path, device: torch.device | str = "cpu", sample: bool = False):
        self.sample = sample
        self._rng = torch.Generator().manual_seed(0).get_state()
        self.state = load_policy_file(path, device)
        self.args = self.state["args"]
        self.spec = ObsSpec.of_saved(self.state)
        self.discrete, self.control_mode = self.spec.discrete, self.spec.control_mode
        self.detection_memory = self.spec.detection_memory
        self.laser_memory = self.spec.laser_memory
        self.device = torch.device(device)
        self.agent: DockingAgent | None = None

    def build(self, env) -> None:
        """Make the network for this env; refuse an env whose observations differ."""
        space = env.unwrapped.single_observation_space  # FlattenRGBD updates the base env's
        # the discrete wrapper, when there, is outermost and has its own action space
        actions = getattr(env, "single_action_space", env.unwrapped.single_action_space)
        env_spec = ObsSpec.of_space(space, **self.spec.options())
        if env_spec != self.spec:
            raise SystemExit(
                f"the policy was trained on observations other than this env's "
                f"({self.spec.differences(env_spec)})"
            )
        self.agent = DockingAgent(
            tuple(space["rgb"].shape[:2]),
            space["state"].shape[0],
            actions,
            **network_options(
                saved_near_range(self.args),
                self.laser_memory,
                space["state"].shape[0],
                str(self.args.get("privileged_critic", False)) == "True",
            ),
        ).to(self.device)
        self.agent.load_state_dict(self.state["agent"])
        self.agent.eval()

    def reset(self, env, seed: int | None = None) -> None:
        if self.agent is None:
            self.build(env)
        if seed is not None:  # the same task draws the same actions in any process
            self._rng = torch.Generator().manual_seed(seed).get_state()

    @torch.no_grad()
    def act(self, obs: dict) -> torch.Tensor:
        obs = {k: torch.as_tensor(v).to(self.device) for k, v in obs.items()}
        if not self.sample:
            action = self.agent.act(obs, deterministic=True)[0]
        else:
            with torch.random.fork_rng(devices=[]):  # its own draws, not the global stream's
                torch.set_rng_state(self._rng)
                action = self.agent.env_action(self.agent.act(obs)[0])
                self._rng = torch.get_rng_state()
        return action.long() if self.discrete else action


class ExpertPolicy:
    """`mani_dock.expert.DockingExpert`: plans with the true poses (an upper bound, not a peer)."""

    control_mode = "pd_base_vel_tilt_pos"  # the expert the demonstrations come from
    flat = False
    obs_mode = "state"
    discrete = False

    def reset(self, env, seed: int | None = None) -> None:
        from mani_dock.expert import DockingExpert

        self.expert = DockingExpert(env.unwrapped)
        self.expert.reset()

    def act(self, obs) -> np.ndarray:
        return self.expert.act()[None]


class AlignAndDrive:
    """Classical visual servoing: turn until the detector finds the pattern, keep it centred
    (yaw) and mid-image (tilt), drive at it more slowly as it grows, stop for anything the laser
    sees close ahead. No map and no privileged state, so it arrives along its line of sight and
    fails the 10-degree docking tolerance when it starts far off the station's normal."""

    control_mode = "pd_base_vel_tilt_delta"
    flat = False
    obs_mode = "rgb"
    discrete = False
    yaw_gain = 3.0  # rad/s per unit of horizontal image offset
    tilt_gain = 0.4  # rad per unit of vertical image offset, per step
    search_rate = 0.8  # rad/s while the pattern is out of sight
    cruise_speed = 0.4
    creep_speed = 0.08
    stop_range = 0.12  # m between the base's edge and whatever the front beams see

    def reset(self, env, seed: int | None = None) -> None:
        u = env.unwrapped
        self.max_fill = u.max_pattern_area / (u.head_camera.width * u.head_camera.height)
        angles = u.lidar.beam_angles()
        self.front = torch.as_tensor(np.abs(angles) < math.radians(20))
        self.search_direction = 1.0

    def act(self, obs: dict) -> torch.Tensor:
        det, lidar = obs["extra"]["detection"], obs["extra"]["lidar"]
        tilt = obs["agent"]["head_tilt"][:, 0]
        found = det[:, 0] > 0.5
        dx, dy = det[:, 1] - 0.5, det[:, 2] - 0.5
        fill = det[:, 3] * det[:, 4] / self.max_fill
        if bool(found[0]):
            self.search_direction = -1.0 if float(dx[0]) > 0 else 1.0  # turn where it was last
        omega = torch.where(found, -self.yaw_gain * dx, torch.full_like(dx, self.search_rate))
        omega = torch.where(found, omega, omega * self.search_direction)
        v = self.cruise_speed * (1 - fill).clamp(0.2, 1.0) * (1 - 4 * dx.abs()).clamp(0.0, 1.0)
        v = torch.where(fill > 0.6, torch.full_like(v, self.creep_speed), v)
        blocked = lidar[:, self.front.to(lidar.device)].min(1).values < (
            Giraff.base_radius + self.stop_range
        )
        v = torch.where(found & ~(blocked & (fill < 0.3)), v, torch.zeros_like(v))
        d_tilt = torch.where(found, self.tilt_gain * dy, 0.25 - tilt)
        d_tilt = d_tilt.clamp(-Giraff.max_tilt_step, Giraff.max_tilt_step)
        omega = omega.clamp(-Giraff.max_yaw_rate, Giraff.max_yaw_rate)
        return torch.stack([v, omega, d_tilt], 1)


def make_policy(name: str, checkpoint: Path | None, device: str = "cpu", sample: bool = False):
    if sample and name != "ppo":
        raise SystemExit(f"--sample-actions draws from a trained policy: --policy ppo, not {name}")
    if name == "ppo":
        if checkpoint is None:
            raise SystemExit("--policy ppo needs --checkpoint (a policy.pt or ckpt.pt)")
        return PPOPolicy(checkpoint, device, sample)
    if checkpoint is not None:
        raise SystemExit(f"--checkpoint is for --policy ppo, not {name}")
    if name == "expert":
        return ExpertPolicy()
    if name == "align-and-drive":
        return AlignAndDrive()
    raise SystemExit(f"unknown policy {name!r}: ppo, expert or align-and-drive")
