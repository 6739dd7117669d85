"""The one place that builds MobileDock-v1 envs for every command (`make_dock_env`), and the
vectorized ones learning runs on (`DockVectorEnv`).

CPU: one ManiSkill env per process (`CPUGymWrapper`) in a gymnasium `AsyncVectorEnv`;
GPU: `num_envs` parallel envs on `physx_cuda` with batched rendering (`ManiSkillVectorEnv`).
Both give the same thing above them: dict observations `{"rgb": (N, H, W, 3) uint8,
"state": (N, D) float}` as torch tensors on the learner's device (with `EnvConfig.privileged`,
`"privileged": (N, 4)`, the task's true `dock_pose`, which only a critic may read), auto-reset in
the same step (the observations the step ended on, the finished episodes' last ones, in
`final_obs`), and per-episode metrics.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from mani_dock.task.laser_memory import SECTORS as LASER_MEMORY_SECTORS
from mani_dock.task.sensors import LidarSpec

DOCK_ENV_ID = "MobileDock-v1"


@dataclass
class EnvConfig:
    env_id: str = DOCK_ENV_ID
    """MobileDock-v1, or any ManiSkill env with rgb observations (then only num_envs,
    reward_mode, control_mode, sim_backend, obs_mode, env_kwargs, video_dir apply)"""
    num_envs: int = 2
    obstacles: int = 0
    reward_mode: str = "normalized_dense"
    """normalized_dense: the paper's shaped reward; sparse: +1 on docking only"""
    detector: str = "oracle"
    discrete: bool = False
    """the paper's discrete actions (translate / rotate / tilt branches)"""
    sim_backend: str = "auto"
    """auto: physx_cuda with a GPU and num_envs > 1, else physx_cpu (one env per process)"""
    control_mode: str | None = "pd_base_vel_tilt_delta"
    """the robot's controller (the discrete actions need the delta one; None: the env's own)"""
    detection_memory: bool = False
    """add the robot's memory of its last detection to the state (MobileDock-v1's option)"""
    laser_memory: bool = False
    """add the last seconds of scans, read all round the base (MobileDock-v1's option)"""
    shield: bool = False
    """drive the nearest command that keeps clear of what the laser has seen
    (`mani_dock.task.shield.LaserShield`)"""
    shield_margin: float = 0.01
    """m the shield keeps between the base and what the laser has seen"""
    privileged: bool = False
    """`DockVectorEnv` adds the robot's true pose at the station (MobileDock-v1's info
    `dock_pose`) to its observations as "privileged", for an asymmetric critic"""
    obs_mode: str = "rgb"
    """MobileDock-v1's obs mode (the learning envs flatten "rgb" into {"rgb", "state"})"""
    env_kwargs: dict = field(default_factory=dict)
    worker_threads: int = 1
    """torch threads in each CPU env process (0: torch's default, one per core)"""
    video_dir: str | None = None
    """record every episode's video here (ManiSkill's RecordEpisode)"""


# MobileDock-v1's agent observations (head tilt, its velocity, base v and omega) flatten to
# these first columns of the state; the laser ranges come next (tests/test_agent.py checks it)
PROPRIOCEPTION_COLUMNS = 4
# MobileDock-v1's info keys about a whole episode, copied into each finished episode's metrics
EPISODE_TASK_KEYS = ("obstacles_placed",)


def _episode_metrics(final: dict, i: int) -> dict:
    """Env `i`'s finished episode in a final info: its ManiSkill "episode" stats and the task's
    whole-episode keys."""
    done = {k: float(v[i]) for k, v in final["episode"].items() if not k.startswith("_")}
    done.update({key: float(final[key][i]) for key in EPISODE_TASK_KEYS if key in final})
    return done


def laser_columns(beams: int = LidarSpec.beams) -> tuple[int, int]:
    """[start, stop) of the laser ranges in the flattened state of the learning envs."""
    return PROPRIOCEPTION_COLUMNS, PROPRIOCEPTION_COLUMNS + beams


def detection_columns(beams: int = LidarSpec.beams) -> tuple[int, int]:
    """[start, stop) of the detection vector ``[found, cx/W, cy/H, w/W, h/H, score]`` in the
    flattened state of the learning envs: it follows the laser ranges."""
    start = laser_columns(beams)[1]
    return start, start + 6


def laser_memory_columns(state_dim: int, sectors: int = LASER_MEMORY_SECTORS) -> tuple[int, int]:
    """[start, stop) of the laser memory's sectors in a flattened state of `state_dim` columns:
    the last extra MobileDock-v1 adds in its sensor obs modes."""
    return state_dim - sectors, state_dim


def resolve_control_mode(
    control_mode: str, discrete: bool, env_id: str = DOCK_ENV_ID
) -> str | None:
    """PPO's controller: "auto" is a tilt target for continuous actions, tilt steps for the
    paper's discrete ones (which need them); another env's own default (None)."""
    if env_id != DOCK_ENV_ID:
        return None if control_mode == "auto" else control_mode
    if control_mode == "auto":
        return "pd_base_vel_tilt_delta" if discrete else "pd_base_vel_tilt_pos"
    if discrete and control_mode != "pd_base_vel_tilt_delta":
        raise SystemExit("--discrete needs --control-mode pd_base_vel_tilt_delta (or auto)")
    return control_mode


def make_dock_env(config: EnvConfig, flat: bool = True, **make_kwargs) -> gym.Env:
    """MobileDock-v1 as `config` says, through the laser shield if it asks; with
    `config.video_dir`, ManiSkill's RecordEpisode writes a video of every episode there.
    `flat`: observations flattened to {"rgb", "state"} (and the discrete actions, if asked),
    as the learned policies read them; otherwise the env's own dict observations."""
    from mani_skill.utils.wrappers.flatten import FlattenRGBDObservationWrapper
    from mani_skill.utils.wrappers.record import RecordEpisode

    import mani_dock  # noqa: F401  (also inside worker processes)
    from mani_dock.task.actions import DiscreteDockActions
    from mani_dock.task.shield import LaserShield

    if config.video_dir is not None:
        make_kwargs["render_mode"] = "rgb_array"
    if config.env_id != DOCK_ENV_ID:
        if config.control_mode is not None:
            make_kwargs["control_mode"] = config.control_mode
        env = gym.make(
            config.env_id,
            obs_mode=config.obs_mode,
            reward_mode=config.reward_mode,
            **make_kwargs,
            **config.env_kwargs,
        )
        if config.video_dir is not None:
            env = RecordEpisode(env, config.video_dir, save_trajectory=False)
        return (
            FlattenRGBDObservationWrapper(env, rgb=True, depth=False, state=True) if flat else env
        )
    env = gym.make(
        "MobileDock-v1",
        obs_mode=config.obs_mode,
        reward_mode=config.reward_mode,
        obstacles=config.obstacles,
        detector=config.detector,
        control_mode=config.control_mode,
        detection_memory=config.detection_memory,
        laser_memory=config.laser_memory,
        **make_kwargs,
        **config.env_kwargs,
    )
    if config.shield:
        # on the env itself: it reads the scan in the dict observations
        env = LaserShield(env, margin=config.shield_margin)
    if config.video_dir is not None:
        env = RecordEpisode(env, config.video_dir, save_trajectory=False, video_fps=10)
    if not flat:
        return env
    env = FlattenRGBDObservationWrapper(env, rgb=True, depth=False, state=True)
    return DiscreteDockActions(env) if config.discrete else env


def _cpu_env(config: EnvConfig):
    """A constructor of one CPU env for a worker process."""

    def thunk():
        from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

        # one torch thread per worker: the renderer already uses every core, and oversubscribed
        # workers run 2-3x slower (scripts/bench_vector_env.py); not in the learner's process,
        # where AsyncVectorEnv builds a first env to read the spaces and PPO's update needs both
        if config.worker_threads and multiprocessing.parent_process() is not None:
            torch.set_num_threads(config.worker_threads)

        # auto-resets draw their episode seeds from the main RNG the first seeded reset set
        # (ManiSkill's enhanced determinism); without it they read the worker's global torch RNG,
        # which torch seeds at random in each process, and one seed trained different policies.
        # Not on the GPU: there a partial reset would seed every env with env 0's episode seed
        env = CPUGymWrapper(make_dock_env(config, enhanced_determinism=True), record_metrics=True)
        # the outermost wrapper's space, as ManiSkillVectorEnv reads it (CPUGymWrapper reads the
        # base env's, which is the continuous box under DiscreteDockActions)
        env.action_space = env.env.get_wrapper_attr("single_action_space")
        return env

    return thunk


def _rows(mask: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A per-env (N,) mask shaped to broadcast over `like` (N, ...)."""
    return mask.reshape(-1, *[1] * (like.dim() - 1))


class DockVectorEnv:
    """Vectorized MobileDock-v1 with torch in and out, on either backend."""

    def __init__(self, config: EnvConfig, device: torch.device):
        self.config, self.device, self.num_envs = config, device, config.num_envs
        self.gpu = config.sim_backend == "physx_cuda" or (
            config.sim_backend == "auto" and torch.cuda.is_available() and config.num_envs > 1
        )
        if self.gpu:
            from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

            env = make_dock_env(config, num_envs=config.num_envs, sim_backend="physx_cuda")
            self.env = ManiSkillVectorEnv(
                env, config.num_envs, auto_reset=True, record_metrics=True
            )
        else:
            self.env = gym.vector.AsyncVectorEnv(
                [_cpu_env(config) for _ in range(config.num_envs)],
                context="forkserver",
                autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
            )
        self.single_action_space = self.env.single_action_space
        self.single_observation_space = self.env.single_observation_space

    def _to_torch(self, obs) -> dict[str, torch.Tensor]:
        return {k: self._tensor(v) for k, v in obs.items()}

    def reset(self, seed: int):
        obs, info = self.env.reset(
            seed=[seed + i for i in range(self.num_envs)] if not self.gpu else seed
        )
        return self._with_privileged(self._to_torch(obs), info)

    def _with_privileged(self, obs: dict[str, torch.Tensor], info) -> dict[str, torch.Tensor]:
        """`obs` with the info's true `dock_pose` as "privileged", when the config asks for it."""
        if self.config.privileged:
            obs["privileged"] = self._tensor(info["dock_pose"]).float()
        return obs

    def _tensor(self, value) -> torch.Tensor:
        return torch.as_tensor(np.asarray(value) if not torch.is_tensor(value) else value).to(
            self.device
        )

    def step(self, action: torch.Tensor):
        act = action if self.gpu else action.cpu().numpy()
        obs, reward, terminated, truncated, info = self.env.step(act)
        out = dict(
            obs=self._with_privileged(self._to_torch(obs), info),
            reward=torch.as_tensor(
                np.asarray(reward.cpu() if torch.is_tensor(reward) else reward), dtype=torch.float32
            ).to(self.device),
            terminated=torch.as_tensor(
                np.asarray(terminated.cpu() if torch.is_tensor(terminated) else terminated)
            ).to(self.device),
            truncated=torch.as_tensor(
                np.asarray(truncated.cpu() if torch.is_tensor(truncated) else truncated)
            ).to(self.device),
            episodes=self._finished(info),
        )
        out["final_obs"] = self._final_obs(out["obs"], info)
        return out

    def _final_obs(self, obs: dict[str, torch.Tensor], info) -> dict[str, torch.Tensor]:
        """The observations the step ended on: where an episode ended (and the env reset in the
        same step), its last observation instead of the new episode's first."""
        if self.gpu:
            if "final_observation" not in info:
                return obs
            mask = torch.as_tensor(info["_final_observation"], device=self.device)
            final = self._with_privileged(
                self._to_torch(info["final_observation"]), info["final_info"]
            )
            return {k: torch.where(_rows(mask, v), final[k], v) for k, v in obs.items()}
        finals = info.get("final_obs")
        if finals is None:
            return obs
        out = {k: v.clone() for k, v in obs.items()}
        for i, last in enumerate(finals):
            if last is not None:
                for k in last:
                    out[k][i] = torch.as_tensor(np.asarray(last[k])).to(self.device)
                if self.config.privileged:
                    out["privileged"][i] = self._tensor(info["final_info"]["dock_pose"][i])
        return out

    def _finished(self, info) -> list[dict]:
        """Metrics of the episodes that ended this step: return, length, success, fail, and
        on MobileDock-v1 the obstacles it placed."""
        done = []
        if self.gpu:
            if "final_info" in info:
                mask = info["_final_info"]
                final = info["final_info"]
                for i in torch.nonzero(mask).flatten().tolist():
                    done.append(_episode_metrics(final, i))
            return done
        final = info.get("final_info", {})
        if "episode" in final:
            for i in np.nonzero(final["_episode"])[0]:
                done.append(_episode_metrics(final, i))
        return done

    def task_attr(self, name: str):
        """An attribute of the (first) MobileDock-v1 task, e.g. its reward's Max_a."""
        if self.gpu:
            return getattr(self.env.unwrapped, name)
        return self.env.get_attr(name)[0]

    def set_task(self, method: str, *args, **kwargs) -> None:
        """Calls a MobileDock-v1 setter (set_start_ranges, set_obstacle_offset: a curriculum's)
        in every env; it applies from their next reset."""
        if self.gpu:
            getattr(self.env.unwrapped, method)(*args, **kwargs)
        else:
            self.env.call(method, *args, **kwargs)

    def set_obstacles_enabled(self, enabled: list[bool]) -> None:
        """MobileDock-v1.obstacles_enabled, one per env; it applies from their next reset."""
        if self.gpu:
            self.env.unwrapped.obstacles_enabled = torch.as_tensor(enabled)
        else:
            self.env.set_attr("obstacles_enabled", list(enabled))

    def close(self):
        self.env.close()
