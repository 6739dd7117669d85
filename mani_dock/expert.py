"""A privileged scripted expert for MobileDock-v1: plans around the furniture and obstacles it
knows the true poses of and drives in to dock. The demonstrations of PPO + BC and of the clones
come from it.

    python -m mani_dock.expert --episodes 20 --obstacles 2 --seed 0       # how well it docks
    python -m mani_dock.expert --episodes 300 --action-noise 0.3 --detection-memory \
        --record data/demos/expert.npz                                   # demonstrations (DART)

By default it acts as a mapless policy can copy: it finds an out-of-view station by turning
left on the spot (`--no-blind-search`: the shorter way its map shows), passes every obstacle on
its left (`--no-detour-left`: on the shorter side), keeps 15 cm between the base and anything
(`--clearance`), and steers in from anywhere in a funnel in front of the station
(`--no-smooth-dock`: stops at a staging pose, aligns, drives in); `evaluate --policy expert`
measures this one. `--record` writes the observations PPO sees and the expert's actions (docked
episodes only); with `--action-noise` the robot executes a perturbed action while the clean one
is recorded (DART, Laskey et al. 2017), so the demonstrations also show how to recover from a
clone's small errors. `--detection-memory` / `--laser-memory` record the memories a policy with
those options reads; `--detector model` records the fine-tuned detector's detections instead of
the oracle's. A killed recording, rerun with the same options, goes on from its last saved
episodes. Prints a line per episode and, last, a JSON summary.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import tyro

import mani_dock  # noqa: F401  (registers MobileDock-v1)
from mani_dock.learning.demos import EpisodeParts
from mani_dock.learning.envs import EnvConfig, make_dock_env
from mani_dock.paths import SHIPPED_DETECTOR
from mani_dock.planning import OccupancyGrid, astar, fence_beside
from mani_dock.runs import file_digest
from mani_dock.task.dock_env import MobileDockEnv
from mani_dock.task.geometry import wrap_angle
from mani_dock.task.robot import Giraff


class DockingExpert:
    """Acts on a single-env MobileDock-v1 (`env.unwrapped`), one action at a time."""

    staging_distance = 0.8  # m in front of the docked pose
    clearance = 0.15  # m kept between the base and anything, on top of its radius
    cruise_speed = 0.4
    approach_speed = 0.2
    lookahead = 0.35
    search_yaw_rate = 1.2  # rad/s, turning left on the spot while the pattern is out of view
    in_view = math.radians(25.0)  # pattern bearing that ends the search (the camera sees +-30)
    funnel_depth = 1.2  # m in front of the docked pose
    funnel_width = (0.1, 0.35)  # half-width at the docked pose (m), and its growth per m ahead
    funnel_heading = 1.0  # rad, at most, between the robot's and the docking heading
    funnel_exit = 1.3  # the funnel grown by this much before a robot in it counts as out

    def __init__(
        self,
        env: MobileDockEnv,
        blind_search: bool = True,
        detour_left: bool = True,
        clearance: float | None = None,
        smooth_dock: bool = True,
    ):
        if env.num_envs != 1:
            raise ValueError("the expert drives one env at a time (num_envs=1)")
        self.env = env
        if clearance is not None:
            self.clearance = clearance
        self.blind_search = blind_search
        self.detour_left = detour_left
        self.smooth_dock = smooth_dock
        self.path: list[np.ndarray] = []
        self.phase = "drive"

    def reset(self) -> None:
        env = self.env
        room_min, room_max = env.room_min[0].cpu().numpy(), env.room_max[0].cpu().numpy()
        grid = OccupancyGrid.empty(room_min, room_max)
        inflate = Giraff.base_radius + self.clearance
        grid.add_walls(room_min, room_max, inflate)
        st = env.station_spec
        grid.add_box(
            (-st.depth / 2, 0.0),
            0.0,
            (st.depth / 2 + st.face_thickness, st.width / 2 + 0.02),
            inflate,
        )
        obstacles = []
        for actors, halves in (
            (env.furniture, env.furniture_half),
            (env.obstacles, env.obstacle_half),
        ):
            for k, actor in enumerate(actors):
                p = actor.pose.p[0].cpu().numpy()
                if p[2] < -1:  # parked under the floor
                    continue
                q = actor.pose.q[0].cpu().numpy()
                yaw = 2 * math.atan2(q[3], q[0])
                grid.add_box(p[:2], yaw, halves[0, k].cpu().numpy(), inflate)
                if actors is env.obstacles:
                    obstacles.append(p[:2])
        self.staging = env.docked_base_xy.cpu().numpy() - np.array([self.staging_distance, 0.0])
        start = env.agent.base_pose_2d[0, :2].cpu().numpy()
        self.grids = [grid]  # tried in turn: the fenced one first, if there is one
        if self.detour_left and obstacles:
            ahead = self.staging - start
            heading = math.atan2(ahead[1], ahead[0])
            self.grids.insert(0, fence_beside(grid, obstacles, heading, inflate))
        self._plan()
        self.phase = "search" if self.blind_search and not self._pattern_in_view() else "drive"

    def _plan(self) -> None:
        here = self.env.agent.base_pose_2d[0, :2].cpu().numpy()
        path = None
        for grid in self.grids:
            path = astar(grid, here, self.staging)
            if path is not None:
                break
        # from within the staging point's cell the plan is that one cell: aim at the point itself
        self.path = path[1:] if path and len(path) > 1 else [self.staging]

    def in_funnel(
        self, x: float, y: float, yaw: float, grow: float = 1.0, free_line: bool = True
    ) -> bool:
        """Whether the robot is in front of the docked pose, near its centre line, facing the
        station and (`free_line`) with a free line to it in the planner's grid: where
        `smooth_dock` steers straight in (`grow` widens the funnel, for leaving it)."""
        ahead = float(self.env.docked_base_xy[0]) - x
        half_width = grow * (self.funnel_width[0] + self.funnel_width[1] * ahead)
        if not (ahead < grow * self.funnel_depth and abs(y) < half_width):
            return False
        if abs(wrap_angle(self.env.docking_heading - yaw)) > grow * self.funnel_heading:
            return False
        # the last 0.35 m lie within the station's inflated margin in the grid (and the env keeps
        # the lane in front of the station free): the line is checked up to there
        lane_end = (float(self.env.docked_base_xy[0]) - 0.35, 0.0)
        return not free_line or ahead < 0.35 or self.grids[-1].segment_free((x, y), lane_end)

    def _pattern_in_view(self) -> bool:
        x, y, yaw = (float(v) for v in self.env.agent.base_pose_2d[0])
        bearing = wrap_angle(math.atan2(-y, self.env.station_spec.pattern_x - x) - yaw)
        return abs(bearing) < self.in_view

    def _tilt_action(self, x: float, y: float, yaw: float, tilt: float) -> float:
        """Keep the pattern in the middle of the image (privileged: its true height)."""
        cam_height = 0.97  # head joint 0.9 + camera offset, near enough
        pattern = self.env.pattern_spec
        dist = max(math.hypot(self.env.station_spec.pattern_x - x, y) - 0.1, 0.05)
        want = math.atan2(cam_height - pattern.centre_height, dist)
        return float(np.clip(want - tilt, -Giraff.max_tilt_step, Giraff.max_tilt_step))

    def act(self) -> np.ndarray:
        """[v, omega, tilt step], or [v, omega, tilt target] for the env's tilt-target
        controller (the target is where the step would take the head)."""
        action = self._act()
        if self.env.control_mode == "pd_base_vel_tilt_pos":
            tilt = float(self.env.agent.head_tilt[0])
            action[2] = np.clip(tilt + action[2], *Giraff.tilt_limits)
        return action

    def _act(self) -> np.ndarray:
        x, y, yaw = (float(v) for v in self.env.agent.base_pose_2d[0])
        tilt = float(self.env.agent.head_tilt[0])
        d_tilt = self._tilt_action(x, y, yaw, tilt)
        if self.phase == "search":
            # a policy without a map cannot know the shorter way round: always turn left
            if self._pattern_in_view():
                self.phase = "drive"
                return self._act()
            return np.array([0.0, self.search_yaw_rate, d_tilt], np.float32)
        if self.phase == "drive" and self.smooth_dock and self.in_funnel(x, y, yaw):
            self.phase = "approach"
        if self.phase == "drive":
            # drop waypoints already reached, aim at the first one beyond the lookahead
            while (
                len(self.path) > 1
                and math.hypot(self.path[0][0] - x, self.path[0][1] - y) < self.lookahead
            ):
                self.path.pop(0)
            target = self.path[0]
            dist = math.hypot(target[0] - x, target[1] - y)
            if len(self.path) == 1 and dist < 0.05:
                self.phase = "align"
                return self._act()
            err = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)
            v = self.cruise_speed * max(0.0, math.cos(err)) ** 4 if abs(err) < 0.8 else 0.0
            if len(self.path) == 1:
                v = min(v, 1.5 * dist)
            return np.array(
                [v, np.clip(2.5 * err, -Giraff.max_yaw_rate, Giraff.max_yaw_rate), d_tilt],
                np.float32,
            )
        if self.phase == "align":
            err = wrap_angle(self.env.docking_heading - yaw)
            # at the staging point the way in is free (the grid's margins may cover it)
            if abs(err) < 0.03 or (self.smooth_dock and self.in_funnel(x, y, yaw, free_line=False)):
                self.phase = "approach"
                return self._act()
            return np.array(
                [0.0, np.clip(2.5 * err, -Giraff.max_yaw_rate, Giraff.max_yaw_rate), d_tilt],
                np.float32,
            )
        # approach: steer onto the station's centre line y = 0 while driving in
        # leaving asks only the grown funnel: a line entered free stays free
        if self.smooth_dock and not self.in_funnel(x, y, yaw, self.funnel_exit, free_line=False):
            self.phase = "drive"
            self._plan()
            return self._act()
        distance_left = float(self.env.docked_base_xy[0]) - x
        heading_wanted = math.atan(-2.5 * y)
        err = wrap_angle(heading_wanted - yaw)
        omega = np.clip(3.0 * err, -Giraff.max_yaw_rate, Giraff.max_yaw_rate)
        v = self.approach_speed if distance_left > 0.15 else 0.1
        if self.smooth_dock:  # turn more, drive less, while far off the heading wanted
            v *= max(math.cos(err), 0.0) ** 2
        return np.array([v, omega, d_tilt], np.float32)


@dataclass
class Args:
    episodes: int = 20
    """docking tasks to run"""
    obstacles: int = 0
    """obstacles between the start and the station"""
    seed: int = 0
    """episode i is reset with seed + i"""
    furniture: int = 6
    """furniture pieces in each room"""
    obs_mode: str = "state"
    """observation mode of the env (the expert reads true poses; 'state' renders least)"""
    record: Path | None = None
    """write demonstrations here (.npz) in PPO's observation format (rgb + state, the detections
    of --detector); --obs-mode is then PPO's"""
    control_mode: Literal["pd_base_vel_tilt_delta", "pd_base_vel_tilt_pos"] = "pd_base_vel_tilt_pos"
    """the robot's controller, and so the actions recorded: PPO's continuous one (a tilt target)
    by default; the paper's discrete actions need tilt steps (pd_base_vel_tilt_delta)"""
    action_noise: float = 0.0
    """execute the expert's action plus Gaussian noise of this many half action ranges and
    record the clean one (DART); 0: none"""
    blind_search: bool = True
    """when the pattern is out of view at the start, turn left on the spot until it is in view
    (what a policy without a map can copy) instead of taking the shorter way the map shows"""
    detour_left: bool = True
    """pass every obstacle on its left (it stays on the robot's right) instead of on the shorter
    side, which only the map tells when an obstacle sits near the straight line"""
    detection_memory: bool = False
    """record the env's detection memory in the state (for PPO/BC with --detection-memory)"""
    laser_memory: bool = False
    """record the env's memory of recent scans in the state (for PPO/BC with --laser-memory)"""
    clearance: float = DockingExpert.clearance
    """m the expert's plans keep between the base and anything: more leaves a clone room for
    its errors"""
    smooth_dock: bool = True
    """steer in from anywhere in a funnel in front of the station (a function of the pose a
    camera sees) instead of stopping at a staging point to within 5 cm and turning on the spot"""
    detector: Literal["oracle", "model"] = "oracle"
    """with --record, the detections the recorded state holds: the oracle's, or the fine-tuned
    detector's (what a policy meets with it in the loop; the expert itself reads true poses)"""
    detector_checkpoint: Path = SHIPPED_DETECTOR
    """the detector for --detector model"""
    save_every: int = 10
    """with --record, keep the episodes so far in RECORD's `.parts/` folder every this many: a
    killed recording, rerun with the same options, goes on from there"""


def perturb(
    action: np.ndarray, low: np.ndarray, high: np.ndarray, noise: float, rng: np.random.Generator
) -> np.ndarray:
    """`action` plus Gaussian noise of `noise` times half the action range, kept in the range."""
    half = (high - low) / 2
    return np.clip(action + noise * half * rng.standard_normal(action.shape), low, high).astype(
        action.dtype
    )


def run_episode(
    env: gym.Env,
    expert: DockingExpert,
    seed: int,
    trace: list | None = None,
    action_noise: float = 0.0,
) -> dict:
    """One task; with `trace`, append (obs, expert action) of every step to it. With
    `action_noise`, the env executes a perturbed action (seeded by `seed`)."""
    rng = np.random.default_rng(seed)
    space = expert.env.single_action_space
    low, high = (np.asarray(b, np.float32).reshape(-1) for b in (space.low, space.high))
    obs, _ = env.reset(seed=seed)
    expert.reset()
    u = expert.env
    start = u.agent.base_pose_2d[0]
    distance0 = float(torch.linalg.norm(start[:2] - u.docked_base_xy))
    result = dict(
        seed=seed,
        success=False,
        collision=False,
        steps=0,
        initial_distance=distance0,
        obstacles_placed=int(u.obstacles_placed[0]),
    )
    while True:
        action = expert.act()
        if trace is not None:
            trace.append((obs, action))
        if action_noise:
            action = perturb(action, low, high, action_noise, rng)
        obs, _, terminated, truncated, info = env.step(action)
        result["steps"] += 1
        if bool(terminated) or bool(truncated):
            result["success"] = bool(info["success"])
            result["collision"] = bool(info["fail"])
            break
    result["time_s"] = result["steps"] / u.control_freq
    return result


def _steps(trace: list) -> dict[str, np.ndarray]:
    """An episode's (obs, action) pairs as rgb, state and action arrays, one row per step."""
    return dict(
        rgb=torch.cat([o["rgb"] for o, _ in trace]).cpu().numpy(),
        state=torch.cat([o["state"] for o, _ in trace]).cpu().numpy(),
        actions=np.stack([a for _, a in trace]).astype(np.float32),
    )


def main(args: Args) -> dict:
    if args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    if not 0 <= args.action_noise <= 1:
        raise SystemExit(f"--action-noise must be in [0, 1], got {args.action_noise}")
    if args.record is not None and args.record.suffix != ".npz":
        raise SystemExit(f"--record {args.record}: demonstrations are written as .npz")
    if args.detection_memory and args.record is None:
        raise SystemExit("--detection-memory is an observation option: it needs --record")
    if args.laser_memory and args.record is None:
        raise SystemExit("--laser-memory is an observation option: it needs --record")
    if args.clearance < 0:
        raise SystemExit(f"--clearance must be >= 0, got {args.clearance}")
    if args.detector == "model" and args.record is None:
        raise SystemExit("--detector model sets the recorded detections: it needs --record")
    if args.detector == "model" and not args.detector_checkpoint.is_file():
        raise SystemExit(f"--detector model: no detector checkpoint at {args.detector_checkpoint}")
    if args.save_every <= 0:
        raise SystemExit(f"--save-every must be positive, got {args.save_every}")
    parts, done = None, []
    if args.record is not None:
        # everything but how many episodes and how often to save defines the recording
        options = {
            k: str(v) for k, v in asdict(args).items() if k not in ("episodes", "save_every")
        }
        if args.detector == "model":
            options["detector_sha256"] = file_digest(args.detector_checkpoint)
        parts = EpisodeParts(args.record, options, args.save_every)
        done = parts.resume()
        if len(done) > args.episodes:
            raise SystemExit(
                f"{parts.dir} already holds {len(done)} episodes, more than --episodes"
                f" {args.episodes}"
            )
        if done:
            print(f"resuming {args.record}: {len(done)} episodes recorded before", flush=True)
    if args.record is not None:
        config = EnvConfig(
            num_envs=1,
            obstacles=args.obstacles,
            detector=args.detector,
            control_mode=args.control_mode,
            detection_memory=args.detection_memory,
            laser_memory=args.laser_memory,
        )
        detector_kwargs = (
            dict(checkpoint=str(args.detector_checkpoint)) if args.detector == "model" else {}
        )
        env = make_dock_env(config, furniture=args.furniture, detector_kwargs=detector_kwargs)
    else:
        config = EnvConfig(
            num_envs=1,
            obstacles=args.obstacles,
            detector="none",  # the expert reads true poses: no need to render the head camera
            reward_mode="sparse",
            control_mode=args.control_mode,
            obs_mode=args.obs_mode,
        )
        env = make_dock_env(config, flat=False, furniture=args.furniture)
    expert = DockingExpert(
        env.unwrapped,
        blind_search=args.blind_search,
        detour_left=args.detour_left,
        clearance=args.clearance,
        smooth_dock=args.smooth_dock,
    )
    control_mode = env.unwrapped.control_mode
    results = list(done)
    t0 = time.time()
    try:
        for i in range(len(done), args.episodes):
            trace = [] if parts is not None else None
            r = run_episode(env, expert, args.seed + i, trace, args.action_noise)
            results.append(r)
            if parts is not None:
                parts.add(r, _steps(trace) if r["success"] else None)
            rate = sum(x["success"] for x in results) / len(results)
            print(
                f"episode {i + 1}/{args.episodes} seed={r['seed']} success={r['success']} "
                f"collision={r['collision']} time={r['time_s']:.1f}s "
                f"start={r['initial_distance']:.2f}m "
                f"| success rate {rate:.3f} | {time.time() - t0:.0f}s elapsed",
                flush=True,
            )
    finally:
        env.close()
    if parts is not None:
        steps = parts.finish(
            dict(
                episodes=sum(r["success"] for r in results),
                control_mode=control_mode,
                seed=args.seed,
                obstacles=args.obstacles,
                action_noise=args.action_noise,
                blind_search=args.blind_search,
                detour_left=args.detour_left,
                detection_memory=args.detection_memory,
                laser_memory=args.laser_memory,
                clearance=args.clearance,
                smooth_dock=args.smooth_dock,
                detector=args.detector,
            )
        )
        print(f"recorded {steps} steps to {args.record}", flush=True)
    wins = [r for r in results if r["success"]]
    summary = dict(
        episodes=len(results),
        obstacles=args.obstacles,
        seed=args.seed,
        success_rate=len(wins) / len(results),
        collision_rate=sum(r["collision"] for r in results) / len(results),
        mean_obstacles_placed=float(np.mean([r["obstacles_placed"] for r in results])),
        mean_time_s=float(np.mean([r["time_s"] for r in wins])) if wins else None,
    )
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
    sys.exit(0)
