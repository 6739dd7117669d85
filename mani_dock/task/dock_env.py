"""MobileDock-v1: a mobile robot docks at its charging station in a procedural room."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Actor, Pose
from mani_skill.utils.structs.types import GPUMemoryConfig, SimConfig

from mani_dock.task import geometry
from mani_dock.task.detection import (
    CameraFrame,
    Detections,
    PatternDetector,
    make_detector,
)
from mani_dock.task.laser_memory import LaserMemory
from mani_dock.task.memory import DetectionMemory
from mani_dock.task.odometry import WheelOdometry, check_noise, compose
from mani_dock.task.projection import docked_view
from mani_dock.task.reward import extrinsic_reward
from mani_dock.task.robot import Giraff
from mani_dock.task.scene import (
    FURNITURE_KINDS,
    OBSTACLE_KINDS,
    OBSTACLE_MAX_RADIUS,
    PARK_Z,
    PatternSpec,
    RoomSpec,
    StationSpec,
    build_furniture,
    build_pattern,
    build_room,
    build_station,
)
from mani_dock.task.sensors import (
    HEAD_CAMERA_UID,
    LIDAR_UID_PREFIX,
    HeadCameraSpec,
    LidarSpec,
    beam_sector_pixels,
    pool_beams,
    strip_ranges,
)

CONTROL_FREQ = 10  # Hz
EPISODE_SECONDS = 100.0  # the paper's evaluation budget per docking task
MAX_EPISODE_STEPS = int(EPISODE_SECONDS * CONTROL_FREQ)
DOCK_POSE_DIM = 4  # MobileDock-v1.dock_pose: the station's x, y in the robot's frame, cos, sin
# 2: actions clipped to the box, every obstacle placed, scans placed by odometry
TASK_REVISION = 2


def _check_finite(**values) -> None:
    for name, value in values.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")


def _check_size(**values) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer (pixels), got {value!r}")


def _check_range(name: str, value, lower: float | None = None, upper: float | None = None):
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (min, max) pair, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {(lo, hi)}")
    if lo > hi:
        raise ValueError(f"{name}: min {lo} is greater than max {hi}")
    if (lower is not None and lo < lower) or (upper is not None and hi > upper):
        raise ValueError(f"{name} must lie within [{lower}, {upper}], got {(lo, hi)}")
    return lo, hi


@register_env("MobileDock-v1", max_episode_steps=MAX_EPISODE_STEPS)
class MobileDockEnv(BaseEnv):
    """
    **Task Description:**
    A Giraff-like robot with a tilting RGB head camera and a front 2D laser scanner must drive to
    its charging station, marked by three dark circles on a white rectangle, and dock: bring its
    front charging contacts onto the station's docking face, square to it.

    **Randomizations:**
    - at each reconfiguration: room size, wall and floor colours, station colour, pattern
      contrast, the kind, size and colours of `furniture` pieces and `obstacles`, lighting
      (ambient level, a directional and a point light of random direction, colour, intensity)
    - at each episode: the robot's start, 1-4 m from the docked pose, at a bearing of +-45 deg
      off the station's normal, facing the station with a +-60 deg heading offset (so the
      pattern is sometimes off-centre or out of view), head tilt 0.1-0.4 rad; `obstacles`
      placed in every task, in a row between the start and the station, each within 0.2 m of
      the straight line and clear of the final 1 m lane (starts are drawn far enough out for
      the row: with 2 obstacles, about 3-4 m; for a training curriculum, `obstacles_enabled`
      holds them back, under the floor, per sub-scene, and `set_obstacle_offset` stands them
      further off the line); furniture placed clear of the start, the
      station and a corridor 1.1 m either side of the line, so a way round them stays free

    **Success Conditions:**
    - the charging contacts are within `success_distance` (5 cm) of the docking point and the
      robot's heading within `success_heading_deg` (10 deg) of the docking heading
    - failure: any contact of the robot with anything but the station's docking face
    - time limit: 100 s of simulated time (1000 steps at 10 Hz)

    **Rewards:**
    - ``sparse``: +1 on docking.
    - ``dense`` and ``normalized_dense`` (the same: the paper's reward is normalized already):
      the paper's extrinsic reward from the pattern detection every step
      (`mani_dock.task.reward.extrinsic_reward`, with Max_s = `reward_max_steps`, by default the
      1000-step limit, and Max_a the pattern's area in the docked view) plus +1 on docking, and
      -`collision_penalty` (0.1) for the crash that ends an episode. The paper does not say what
      a crash costs; without a cost, ending the episode on a wall beats -1/Max_s per step of
      searching, and PPO learns to crash; at 1, PPO learned to keep away from the station.

    **Detection:** `detector=` picks who finds the pattern in the head camera ("oracle": the
    segmentation render; "classical": OpenCV; "model": a fine-tuned checkpoint, the shipped
    models/detector.pt unless ``detector_kwargs=dict(checkpoint=PATH)``; "none"). The result is in
    ``obs["extra"]["detection"]`` as ``[found, cx/W, cy/H, w/W, h/H, score]``, in every obs mode.
    With ``detection_memory=True``, ``obs["extra"]["detection_memory"]`` adds what the robot
    remembers: ``[seen, cx/W, cy/H, w/W, h/H, time since seen]`` of its last detection
    (`mani_dock.task.memory`), so a policy can tell "never seen" from "just lost, to the left".

    **Odometry:** the laser memory and `mani_dock.task.shield.LaserShield` place scans by the
    base's wheel odometry (`odometry_pose`, integrated from the measured base velocities at the
    physics rate; `mani_dock.task.odometry`), not by the simulator's true pose, and
    ``odometry_noise=(per_m, per_rad)`` makes it drift as a real base's does. State obs modes
    still give the true pose.

    **Laser:** ``obs["extra"]["lidar"]`` holds `lidar_beams` ranges over `lidar_fov_deg`. Each
    beam reads the nearest return within half a beam spacing of its ray, as a scan downsampled
    for a policy should: a 4 cm chair leg falls between 2-degree beam rays beyond ~1.2 m.
    With ``laser_memory=True``, ``obs["extra"]["laser_memory"]`` adds the nearest return of the
    last 3 s of scans in each of 24 sectors all round the base (metres, 2 at most; sector 0
    straight behind, counter-clockwise; `mani_dock.task.laser_memory`): what is beside the base,
    where the front scanner cannot see.
    """

    SUPPORTED_ROBOTS = ["giraff"]
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    agent: Giraff

    docking_heading = 0.0  # the robot faces +x, towards the station's wall, when docked
    collision_force_threshold = 1.0  # N of contact force with anything but the docking face
    furniture_corridor_half_width = 1.1  # m kept free around the start-to-station line
    obstacle_offset = (0.0, 0.2)  # m of an obstacle's centre off that line, either side
    approach_lane_length = 1.0  # m in front of the docked pose kept free for the final approach
    start_clearance = 0.15  # m kept free around the start's base
    obstacle_gap = 0.06  # m, at least, between neighbouring obstacles of the row

    def __init__(
        self,
        *args,
        robot_uids: str = "giraff",
        obstacles: int = 0,
        furniture: int = 6,
        start_distance: tuple[float, float] = (1.0, 4.0),
        start_bearing_deg: tuple[float, float] = (-45.0, 45.0),
        start_heading_deg: tuple[float, float] = (-60.0, 60.0),
        start_tilt: tuple[float, float] = (0.1, 0.4),
        success_distance: float = 0.05,
        success_heading_deg: float = 10.0,
        collision_penalty: float = 0.1,
        reward_max_steps: int = MAX_EPISODE_STEPS,
        camera_width: int = 128,
        camera_height: int = 96,
        camera_fov_deg: float = 60.0,
        lidar_beams: int = 90,
        lidar_fov_deg: float = 180.0,
        lidar_max_range: float = 8.0,
        room_depth: tuple[float, float] = (5.0, 8.0),
        room_width: tuple[float, float] = (5.0, 8.0),
        pattern: PatternSpec | dict | None = None,
        detector: str | PatternDetector | None = "oracle",
        detector_kwargs: dict | None = None,
        detection_memory: bool = False,
        laser_memory: bool = False,
        odometry_noise: tuple[float, float] = (0.0, 0.0),
        reconfiguration_freq: int | None = None,
        num_envs: int = 1,
        **kwargs,
    ):
        if robot_uids != "giraff":
            raise ValueError(f"robot_uids={robot_uids!r}: MobileDock-v1 supports only 'giraff'")
        control_mode = kwargs.get("control_mode")
        modes = ("pd_base_vel_tilt_delta", "pd_base_vel_tilt_pos")
        if control_mode is not None and control_mode not in modes:
            raise ValueError(f"control_mode={control_mode!r} is not one of {modes}")
        if int(obstacles) != obstacles or obstacles < 0:
            raise ValueError(f"obstacles must be a non-negative integer, got {obstacles!r}")
        if int(furniture) != furniture or furniture < 0:
            raise ValueError(f"furniture must be a non-negative integer, got {furniture!r}")
        self.num_obstacles = int(obstacles)
        self._obstacles_enabled = torch.ones(1, dtype=torch.bool)  # one for all, or (N,)
        self.num_furniture = int(furniture)
        self.start_tilt = _check_range("start_tilt", start_tilt, *Giraff.tilt_limits)
        _check_finite(
            success_distance=success_distance,
            success_heading_deg=success_heading_deg,
            collision_penalty=collision_penalty,
            camera_fov_deg=camera_fov_deg,
            lidar_fov_deg=lidar_fov_deg,
            lidar_max_range=lidar_max_range,
        )
        _check_size(camera_width=camera_width, camera_height=camera_height, lidar_beams=lidar_beams)
        if success_distance <= 0 or not 0 < success_heading_deg <= 180:
            raise ValueError(
                "success_distance must be > 0 and success_heading_deg in (0, 180], got "
                f"{success_distance}, {success_heading_deg}"
            )
        self.success_distance = float(success_distance)
        self.success_heading = math.radians(success_heading_deg)
        if collision_penalty < 0:
            raise ValueError(f"collision_penalty must be >= 0, got {collision_penalty}")
        self.collision_penalty = float(collision_penalty)
        self.head_camera = HeadCameraSpec(camera_width, camera_height, camera_fov_deg)
        self.lidar = LidarSpec(lidar_beams, lidar_fov_deg, lidar_max_range)
        self.room = RoomSpec(
            _check_range("room_depth", room_depth, lower=0.1),
            _check_range("room_width", room_width, lower=0.1),
        )
        self.set_start_ranges(start_distance, start_bearing_deg, start_heading_deg)
        if isinstance(pattern, dict):
            pattern = PatternSpec(**pattern)
        self.pattern_spec = pattern or PatternSpec()
        self.station_spec = StationSpec()
        if detector in (None, "none"):
            self.detector = None
            if kwargs.get("reward_mode") in (None, "dense", "normalized_dense"):
                raise ValueError(
                    "reward_mode dense needs a detector: detector='none' allows sparse"
                )
        else:
            self.detector = make_detector(detector, **(detector_kwargs or {}))
        # Max_a and the tilt that centres the pattern when docked, from the camera model
        self.docked_tilt, self.max_pattern_area, _ = docked_view(
            self.head_camera, self.pattern_spec, self.station_spec
        )
        if int(reward_max_steps) != reward_max_steps or reward_max_steps <= 0:
            raise ValueError(
                f"reward_max_steps must be a positive integer, got {reward_max_steps!r}"
            )
        self.reward_max_steps = int(reward_max_steps)  # Max_s
        self._pending_detection: Detections | None = None
        self._last_detection: Detections | None = None
        if detection_memory and self.detector is None:
            raise ValueError("detection_memory=True needs a detector (detector='none' given)")
        self.detection_memory = bool(detection_memory)
        self._memory: DetectionMemory | None = None
        self.laser_memory = bool(laser_memory)
        self._laser_memory: LaserMemory | None = None
        self.odometry_noise = check_noise(odometry_noise)
        self._odometry: WheelOdometry | None = None
        self.laser_mount = torch.tensor(Giraff.laser_mount)
        if reconfiguration_freq is None:
            # one CPU env: a new room every episode (cheap with primitives); GPU: keep the batch
            reconfiguration_freq = 1 if num_envs == 1 else 0
        # numpy; torch copies made once per device in _read_lidar
        self._beam_sectors = beam_sector_pixels(self.lidar)
        self._beam_sectors_torch: dict[str, torch.Tensor] = {}  # by device
        self._pending_lidar: torch.Tensor | None = None
        super().__init__(
            *args,
            robot_uids=robot_uids,
            reconfiguration_freq=reconfiguration_freq,
            num_envs=num_envs,
            **kwargs,
        )

    def set_start_ranges(
        self,
        distance: tuple[float, float],
        bearing_deg: tuple[float, float],
        heading_deg: tuple[float, float],
    ) -> None:
        """Where the next episodes start (a training curriculum changes this between resets):
        distance to the docked pose (m, at least twice `success_distance`), bearing from the
        station's normal and heading offset (degrees)."""
        # all checked before any is set, so a refused call leaves the env as it was; a start
        # twice the docking radius out is never docked already
        distance = _check_range("start_distance", distance, lower=2 * self.success_distance)
        bearing = _check_range("start_bearing_deg", bearing_deg, -90, 90)
        heading = _check_range("start_heading_deg", heading_deg, -180, 180)
        if self.room.depth[0] < distance[1] + 1.0:
            raise ValueError(
                f"room_depth min {self.room.depth[0]} leaves no room for start_distance max "
                f"{distance[1]}: keep room_depth min >= start_distance max + 1"
            )
        if self.num_obstacles and self._obstacles_enabled.any():
            self._check_row_fits(distance[1])
        self.start_distance = distance
        self.start_bearing = tuple(math.radians(v) for v in bearing)
        self.start_heading = tuple(math.radians(v) for v in heading)

    def set_obstacle_offset(self, offset_m: tuple[float, float]) -> None:
        """How far (min, max, metres) each obstacle's centre stands off the start-to-station line,
        either side, from the next reset (a training curriculum moves them onto the line; the
        task's own is (0, 0.2): the row blocks the straight approach)."""
        self.obstacle_offset = _check_range("obstacle_offset_m", offset_m, lower=0.0)

    def _check_row_fits(self, max_distance: float) -> None:
        need = self.obstacle_row_length(torch.full((1, self.num_obstacles), OBSTACLE_MAX_RADIUS))
        if need.item() > max_distance:
            raise ValueError(
                f"obstacles={self.num_obstacles} cannot fit between start and station: the "
                f"row needs starts up to {need.item():.2f} m out, start_distance max is "
                f"{max_distance}"
            )

    @property
    def obstacles_enabled(self) -> torch.Tensor:
        """(N,) bool: whether each sub-scene places its `obstacles` from its next reset (True
        unless set; a training curriculum holds them back while its starts are too near for
        the row). Set a bool for all or one per sub-scene."""
        return self._obstacles_enabled.expand(self.num_envs).clone()

    @obstacles_enabled.setter
    def obstacles_enabled(self, value) -> None:
        enabled = torch.as_tensor(value, dtype=torch.bool).cpu().flatten()
        if len(enabled) not in (1, self.num_envs):
            raise ValueError(
                f"obstacles_enabled takes a bool or {self.num_envs} of them, got {len(enabled)}"
            )
        if self.num_obstacles and enabled.any():
            self._check_row_fits(self.start_distance[1])
        self._obstacles_enabled = enabled

    def _row_gaps(self) -> dict[str, float]:
        """The obstacle row's gaps (`geometry.obstacle_row_length`): clear of the start's and
        the final lane's keep-out circles by the 5 cm every placement keeps."""
        r = Giraff.base_radius
        return dict(
            start_gap=r + self.start_clearance + 0.05,
            end_gap=self.approach_lane_length + r + 0.15 + 0.01,
            gap=self.obstacle_gap,
        )

    def obstacle_row_length(self, radii: torch.Tensor) -> torch.Tensor:
        """(N,) the start distance a row of obstacles of `radii` (N, K) needs."""
        return geometry.obstacle_row_length(radii, **self._row_gaps())

    # ------------------------------------------------------------------ sensors and sim
    @property
    def _default_sim_config(self):
        return SimConfig(
            sim_freq=50,
            control_freq=CONTROL_FREQ,
            spacing=20,  # rooms are up to 8 m: keep GPU sub-scenes apart
            gpu_memory_config=GPUMemoryConfig(max_rigid_contact_count=2**20),
        )

    @property
    def _default_sensor_configs(self):
        return [self.head_camera.config(self.agent.head_camera_link)] + self.lidar.configs(
            self.agent.laser_link
        )

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=[-4.2, -2.2, 3.4], target=[-1.6, 0.1, 0.0])
        return CameraConfig("render_camera", pose=pose, width=512, height=384, fov=1.1)

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        # The root stays at the origin: the base moves through its x / y / yaw joints.
        super()._load_agent(options, sapien.Pose())

    def _load_scene(self, options: dict):
        n = self.num_envs
        rooms, stations, faces, patterns = [], [], [], []
        furniture = [[] for _ in range(self.num_furniture)]
        obstacles = [[] for _ in range(self.num_obstacles)]
        room_min, room_max = np.zeros((n, 2)), np.zeros((n, 2))
        furniture_half = np.zeros((n, self.num_furniture, 2))
        obstacle_half = np.zeros((n, self.num_obstacles, 2))
        for i in range(n):
            rng = self._batched_episode_rng[i]
            depth = rng.uniform(*self.room.depth)
            width = rng.uniform(*self.room.width)
            y_min = rng.uniform(-(width - 1.0), -self.room.station_side_margin)
            room_min[i], room_max[i] = (-depth, y_min), (0.0, y_min + width)
            rooms += build_room(self.scene, i, depth, width, y_min, rng)
            body, face = build_station(self.scene, self.station_spec, i, rng)
            stations.append(body)
            faces.append(face)
            patterns.append(
                build_pattern(self.scene, self.pattern_spec, self.station_spec.pattern_x, i, rng)
            )
            for k in range(self.num_furniture):
                actor, furniture_half[i, k] = build_furniture(
                    self.scene, rng.choice(FURNITURE_KINDS), i, f"furniture_{k}", rng
                )
                furniture[k].append(actor)
            for k in range(self.num_obstacles):
                actor, obstacle_half[i, k] = build_furniture(
                    self.scene, rng.choice(OBSTACLE_KINDS), i, f"obstacle_{k}", rng
                )
                obstacles[k].append(actor)
        self.room_actors = rooms
        self.station = Actor.merge(stations, name="station")
        self.dock_face = Actor.merge(faces, name="dock_face")
        self.pattern = Actor.merge(patterns, name="pattern")
        self.pattern_ids = self.pattern.per_scene_id.to(self.device)
        self.furniture = [Actor.merge(f, name=f"furniture_{k}") for k, f in enumerate(furniture)]
        self.obstacles = [Actor.merge(o, name=f"obstacle_{k}") for k, o in enumerate(obstacles)]
        as_tensor = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)
        self.room_min, self.room_max = as_tensor(room_min), as_tensor(room_max)
        # footprints: half sizes in each piece's frame, and the circle around them for placement
        self.furniture_half, self.obstacle_half = (
            as_tensor(furniture_half),
            as_tensor(obstacle_half),
        )
        self.furniture_radius = torch.linalg.norm(self.furniture_half, dim=-1)
        self.obstacle_radius = torch.linalg.norm(self.obstacle_half, dim=-1)
        self.obstacles_placed = torch.zeros(n, dtype=torch.int32, device=self.device)
        st = self.station_spec
        self.dock_xy = torch.tensor([st.dock_x, 0.0], device=self.device)
        self.docked_base_xy = self.dock_xy - torch.tensor(
            [Giraff.base_radius, 0.0], device=self.device
        )

    def _load_lighting(self, options: dict):
        ambient = self._batched_episode_rng[0].uniform(0.15, 0.45)
        self.scene.set_ambient_light([ambient] * 3)
        # a rough measure of each room's brightness: ambient + sun + lamp (seen from ~2 m)
        self.light_levels = np.full(self.num_envs, ambient)
        for i in range(self.num_envs):
            rng = self._batched_episode_rng[i]
            tint = np.array([1.0, rng.uniform(0.85, 1.0), rng.uniform(0.7, 1.0)])
            if rng.rand() < 0.5:
                tint = tint[::-1]  # cool light as often as warm
            direction = [rng.uniform(-1, 1), rng.uniform(-1, 1), -1.0]
            sun = tint * rng.uniform(0.3, 1.2)
            self.scene.add_directional_light(direction, sun.tolist(), scene_idxs=[i])
            x = rng.uniform(self.room_min[i, 0].item() + 1, -1.0)
            y = rng.uniform(self.room_min[i, 1].item() + 1, self.room_max[i, 1].item() - 1)
            lamp = tint * rng.uniform(0.5, 4.0)
            self.scene.add_point_light([x, y, 2.3], lamp.tolist(), scene_idxs=[i])
            self.light_levels[i] += sun.mean() + lamp.mean() / 4

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        if self.detector is not None:
            self.detector.seed(int(self._episode_seed[0]))
        if self.detection_memory:
            if self._memory is None:
                self._memory = DetectionMemory(self.num_envs, self.device)
            self._memory.reset(env_idx)
        if self.laser_memory:
            if self._laser_memory is None:
                angles = torch.as_tensor(self.lidar.beam_angles(), dtype=torch.float32)
                self._laser_memory = LaserMemory(
                    self.num_envs, angles.to(self.device), self.lidar.max_range
                )
            self._laser_memory.reset(env_idx)
        with torch.device(self.device):
            b = len(env_idx)
            room_min, room_max = self.room_min[env_idx], self.room_max[env_idx]
            r = Giraff.base_radius
            placing = self._obstacles_enabled.to(self.device).expand(self.num_envs)[env_idx]
            radii = self.obstacle_radius[env_idx]
            need = torch.where(placing, self.obstacle_row_length(radii), 0.0)
            start_xy, start_yaw = self._sample_starts(room_min, room_max, need)
            lo, hi = self.start_tilt
            tilt = lo + (hi - lo) * torch.rand(b)
            self.agent.robot.set_qpos(
                torch.stack([start_xy[:, 0], start_xy[:, 1], start_yaw, tilt], 1)
            )
            self.agent.robot.set_qvel(torch.zeros(b, 4))

            # keep-out circles: the start, the station, the lane of the final straight approach;
            # then each object placed
            docked = self.docked_base_xy.expand(b, 2)
            keep_xy = [start_xy, torch.zeros(b, 2)]
            keep_r = [torch.full((b,), r + self.start_clearance), torch.full((b,), 0.5)]
            for back in np.linspace(0.0, self.approach_lane_length, 5):
                keep_xy.append(docked - torch.tensor([back, 0.0]))
                keep_r.append(torch.full((b,), r + 0.1))
            if self.num_obstacles:  # no draws without: obstacle-free tasks stay as they were
                # the obstacles in a row along the path, each within the lateral offset of the line
                path = docked - start_xy
                length = torch.linalg.norm(path, dim=1)
                uniform = torch.rand(b, self.num_obstacles + 1)
                gaps = self._row_gaps()
                along = geometry.obstacle_row_offsets(length, radii, **gaps, uniform=uniform)
                unit = path / length[:, None]
                normal = torch.stack([-unit[:, 1], unit[:, 0]], 1)
                # |offset| uniform in [lo, hi], either side: with lo = 0 the draw the task has
                # always made
                u = 2 * torch.rand(b, self.num_obstacles) - 1
                lo, hi = self.obstacle_offset
                side = torch.sign(u) * lo + u * (hi - lo)
                for k, obstacle in enumerate(self.obstacles):
                    xy = start_xy + along[:, k : k + 1] * unit + side[:, k : k + 1] * normal
                    yaw = torch.rand(b) * 2 * math.pi
                    self._place(obstacle, xy, yaw, placing)
                    keep_xy.append(xy)
                    keep_r.append(torch.where(placing, radii[:, k], -1.0))
            self.obstacles_placed[env_idx] = self.num_obstacles * placing.int()
            for k, piece in enumerate(self.furniture):
                radius = self.furniture_radius[env_idx, k]
                xy, yaw = self._furniture_candidates(room_min, room_max, radius, 32)
                chosen, found, first = geometry.place_clear_of(
                    xy,
                    radius,
                    torch.stack(keep_xy, 1),
                    torch.stack(keep_r, 1) + 0.05,
                    segment=(start_xy, docked),
                    segment_clearance=self.furniture_corridor_half_width,
                )
                self._place(piece, chosen, yaw[torch.arange(b), first], found)
                keep_xy.append(chosen)
                keep_r.append(torch.where(found, radius, -torch.ones(b)))
            # last, so that its noise draws leave every task as it is without noise
            if self._odometry is None:
                self._odometry = WheelOdometry(self.num_envs, self.device, self.odometry_noise)
            self._odometry.reset(env_idx)

    def _sample_starts(self, room_min, room_max, need: torch.Tensor, rounds: int = 16):
        """Start poses (B, 2), (B,) at least `need` (B,) m from the docked pose (room for the
        obstacles' row); starts the room pushed nearer are drawn again, from the same stream."""
        r = Giraff.base_radius
        docked = self.docked_base_xy
        xy = torch.zeros_like(room_min)
        yaw = torch.zeros(len(room_min), device=room_min.device)
        todo = torch.arange(len(room_min), device=room_min.device)
        for _ in range(rounds):
            new_xy, new_yaw = geometry.sample_start_poses(
                docked,
                room_min[todo],
                room_max[todo],
                self.start_distance,
                self.start_bearing,
                self.start_heading,
                margin=r + self.start_clearance,
                min_distance=need[todo] if self.num_obstacles else None,
            )
            xy[todo], yaw[todo] = new_xy, new_yaw
            short = torch.linalg.norm(new_xy - docked, dim=1) < need[todo] - 1e-4
            todo = todo[short]
            if len(todo) == 0:
                return xy, yaw
        raise RuntimeError(
            f"no start with room for {self.num_obstacles} obstacles in {rounds} draws: "
            "widen room_width or start_bearing_deg"
        )

    def _furniture_candidates(self, room_min, room_max, radius, m: int):
        """Candidate poses: half against a wall, back to it; half anywhere, any yaw."""
        b = radius.shape[0]
        lo, hi = (
            room_min[:, None] + radius[:, None, None],
            room_max[:, None] - radius[:, None, None],
        )
        xy = lo + (hi - lo) * torch.rand(b, m, 2)
        yaw = torch.rand(b, m) * 2 * math.pi
        wall = torch.randint(0, 4, (b, m))
        against = torch.rand(b, m) < 0.5
        # wall 0: x = room_min (back), 1: y = room_min, 2: y = room_max, 3: x = 0 (station wall)
        snap_x = torch.where(wall == 0, lo[..., 0], hi[..., 0])
        snap_y = torch.where(wall == 1, lo[..., 1], hi[..., 1])
        wall_yaw = torch.tensor([math.pi, -math.pi / 2, math.pi / 2, 0.0])[wall]
        use_x = against & ((wall == 0) | (wall == 3))
        use_y = against & ((wall == 1) | (wall == 2))
        xy = torch.stack(
            [torch.where(use_x, snap_x, xy[..., 0]), torch.where(use_y, snap_y, xy[..., 1])], -1
        )
        return xy, torch.where(against, wall_yaw, yaw)

    def _place(self, actor: Actor, xy: torch.Tensor, yaw: torch.Tensor, found: torch.Tensor):
        z = torch.where(found, torch.zeros_like(yaw), torch.full_like(yaw, PARK_Z))
        p = torch.cat([xy, z[:, None]], 1)
        actor.set_pose(Pose.create_from_pq(p, geometry.yaw_to_quat(yaw)))

    def _after_simulation_step(self):
        super()._after_simulation_step()
        if self._odometry is not None:
            self._odometry.update(self._measured_base_velocity(), 1.0 / self.sim_freq)

    def _measured_base_velocity(self) -> torch.Tensor:
        """(N, 3) the base's velocity in its own frame, as its wheels and gyro read it: forward
        and leftward speed (m/s; leftward is the skid of a turn within one control step, as
        ManiSkill's base controller drives) and yaw rate (rad/s)."""
        qpos, qvel = self.agent.robot.get_qpos(), self.agent.robot.get_qvel()
        c, s = torch.cos(qpos[:, 2]), torch.sin(qpos[:, 2])
        forward = qvel[:, 0] * c + qvel[:, 1] * s
        left = -qvel[:, 0] * s + qvel[:, 1] * c
        return torch.stack([forward, left, qvel[:, 2]], 1)

    @property
    def odometry_pose(self) -> torch.Tensor:
        """(N, 3) x, y, yaw of the base by wheel odometry, in the frame of the episode's start."""
        return self._odometry.pose

    def laser_odometry_pose(self) -> torch.Tensor:
        """(N, 3) the laser scanner's pose in the odometry frame (its mount on the base is
        known, as a robot's URDF says it)."""
        return compose(self.odometry_pose, self.laser_mount.to(self.odometry_pose.device))

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict[str, torch.Tensor]:
        pose2d = self.agent.base_pose_2d
        contacts_xy = self.agent.charging_contacts_link.pose.p[:, :2]
        distance, heading = geometry.dock_errors(
            contacts_xy, pose2d[:, 2], self.dock_xy, self.docking_heading
        )
        link_forces = self.agent.robot.get_net_contact_forces(self.agent.body_link_names)
        dock_push = self.scene.get_pairwise_contact_forces(self.agent.base_link, self.dock_face)
        other_force = torch.linalg.norm(link_forces.sum(1) - dock_push, dim=-1)
        collision = other_force > self.collision_force_threshold
        success = (distance < self.success_distance) & (heading.abs() < self.success_heading)
        return dict(
            success=success & ~collision,
            fail=collision,
            dock_distance=distance,
            dock_heading_error=heading,
            dock_pose=self.dock_pose(),
            collision_force=other_force,
            obstacles_placed=self.obstacles_placed,
        )

    # ------------------------------------------------------------------ observations
    def _lidar_sensors(self):
        return [s for uid, s in self._sensors.items() if uid.startswith(LIDAR_UID_PREFIX)]

    def _read_lidar(self) -> torch.Tensor:
        strips = [
            s.get_obs(rgb=False, depth=False, segmentation=False, position=True)["position"]
            for s in self._lidar_sensors()
        ]
        # each strip: (N, 1, W, 3) int16 millimetres in the camera's OpenGL frame
        pixel_ranges = torch.stack([strip_ranges(s[:, 0]) for s in strips], 1)
        key = str(pixel_ranges.device)
        if key not in self._beam_sectors_torch:
            self._beam_sectors_torch[key] = torch.as_tensor(self._beam_sectors, device=key)
        sectors = self._beam_sectors_torch[key]
        ranges = pool_beams(pixel_ranges, sectors, self.lidar.min_range, self.lidar.max_range)
        return ranges.to(self.device)

    def _sense(self, head_textures: dict[str, bool] | None, apply_texture_transforms: bool = True):
        """Render once and read what this step needs: the head camera's requested textures (or
        None), the lidar ranges, and the pattern detection (or None without a detector)."""
        need_head = head_textures is not None or self.detector is not None
        sensors = list(self._sensors.values()) if need_head else self._lidar_sensors()
        for obj in self._hidden_objects:
            obj.hide_visual()
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        for sensor in sensors:
            sensor.capture()
        lidar = self._read_lidar()
        head_obs, detection = None, None
        if need_head:
            head = self._sensors[HEAD_CAMERA_UID]
            wanted = dict(rgb=False, depth=False, position=False, segmentation=False)
            wanted.update(head_textures or {})
            read = dict(wanted)
            if self.detector is not None:
                read[self.detector.needs] = True
            data = head.get_obs(**read, apply_texture_transforms=True)
            if self.detector is not None:
                frame = CameraFrame(data.get("rgb"), data.get("segmentation"), self.pattern_ids)
                detection = self.detector(frame)
            if head_textures is not None:
                if apply_texture_transforms:
                    head_obs = {k: v for k, v in data.items() if wanted.get(k)}
                else:
                    head_obs = head.get_obs(**wanted, apply_texture_transforms=False)
        if self.backend.render_device.is_cuda():
            torch.cuda.synchronize()
        return head_obs, lidar, detection

    def _get_obs_sensor_data(self, apply_texture_transforms: bool = True) -> dict:
        """The head camera's images; the lidar and detection of the same render go to `extra`."""
        visual = self.obs_mode_struct.visual
        if self.obs_mode in ("state", "state_dict"):
            textures = dict(rgb=True, depth=True)
        else:
            textures = dict(
                rgb=visual.rgb,
                depth=visual.depth,
                position=visual.position,
                segmentation=visual.segmentation,
                normal=visual.normal,
                albedo=visual.albedo,
            )
        head_obs, self._pending_lidar, self._pending_detection = self._sense(
            textures, apply_texture_transforms
        )
        return {HEAD_CAMERA_UID: head_obs}

    def get_sensor_params(self) -> dict[str, dict[str, torch.Tensor]]:
        return {HEAD_CAMERA_UID: self._sensors[HEAD_CAMERA_UID].get_params()}

    def _get_obs_with_sensor_data(self, info: dict, apply_texture_transforms: bool = True) -> dict:
        sensor_data = self._get_obs_sensor_data(apply_texture_transforms)  # renders everything
        return dict(
            agent=self._get_obs_agent(),
            extra=self._get_obs_extra(info),
            sensor_param=self.get_sensor_params(),
            sensor_data=sensor_data,
        )

    def lidar_ranges(self) -> torch.Tensor:
        """(N, beams) laser ranges in metres, rendering only the laser's cameras."""
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        for sensor in self._lidar_sensors():
            sensor.capture()
        return self._read_lidar()

    def detect_pattern(self) -> Detections:
        """The detector's result on a fresh head-camera render."""
        if self.detector is None:
            raise RuntimeError("this env was made with detector='none'")
        return self._sense(None)[2]

    def _get_obs_agent(self) -> dict[str, torch.Tensor]:
        """State modes: the full joint state, as ManiSkill gives it (privileged: the base joints
        are the robot's pose in a world whose station always sits at the origin). Sensor modes:
        only what the robot feels, the head tilt and the base's odometry velocities, so a visual
        policy has to find the station with its sensors."""
        if self.obs_mode_struct.use_state:
            return super()._get_obs_agent()
        qpos, qvel = self.agent.robot.get_qpos(), self.agent.robot.get_qvel()
        return dict(
            head_tilt=qpos[:, 3:4],
            head_tilt_vel=qvel[:, 3:4],
            base_vel=self._measured_base_velocity()[:, [0, 2]],
        )

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        if self._pending_lidar is None:  # state modes: nothing rendered yet this step
            _, self._pending_lidar, self._pending_detection = self._sense(None)
        extra = dict(lidar=self._pending_lidar)
        if self._pending_detection is not None:
            w, h = self.head_camera.width, self.head_camera.height
            extra["detection"] = self._pending_detection.to_vector(w, h)
            self._last_detection = self._pending_detection
            if self._memory is not None:
                self._memory.update(extra["detection"], self.elapsed_steps)
                extra["detection_memory"] = self._memory.features(self.elapsed_steps)
        if self._laser_memory is not None:
            laser = self.laser_odometry_pose()
            self._laser_memory.update(extra["lidar"], laser, self.elapsed_steps)
            extra["laser_memory"] = self._laser_memory.features(self.odometry_pose)
        self._pending_lidar = self._pending_detection = None
        if self.obs_mode_struct.use_state:
            extra["dock_pose"] = self.dock_pose()
        return extra

    def dock_pose(self) -> torch.Tensor:
        """(N, 4) privileged: the station in the robot's frame (x, y in metres) and the cos and
        sin of the turn still to make onto the docking heading. In the state obs modes' `extra`
        and in every step's info (for an asymmetric critic; a sensor policy never reads it)."""
        pose2d = self.agent.base_pose_2d
        heading = geometry.wrap_angle(self.docking_heading - pose2d[:, 2])
        return torch.cat(
            [
                geometry.world_to_robot(self.dock_xy.expand(self.num_envs, 2), pose2d),
                torch.cos(heading)[:, None],
                torch.sin(heading)[:, None],
            ],
            1,
        )

    # ------------------------------------------------------------------ rewards
    def compute_sparse_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        """+1 on docking, 0 otherwise (a crash ends the episode with nothing)."""
        return info["success"].float()

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        """The paper's reward: the extrinsic term from this step's detection, +1 on docking;
        minus the collision penalty on a crash."""
        if isinstance(obs, dict) and "detection" in obs.get("extra", {}):
            detection = self._last_detection
        else:  # obs_mode "none" renders nothing: detect now
            detection = self.detect_pattern()
        shaped = extrinsic_reward(
            detection.centers,
            detection.areas,
            detection.found,
            (self.head_camera.width, self.head_camera.height),
            self.max_pattern_area,
            self.reward_max_steps,
        )
        return shaped + info["success"].float() - self.collision_penalty * info["fail"].float()

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """Equal to the dense reward: eq. 3 is normalized by Max_s already (returns <= ~2)."""
        return self.compute_dense_reward(obs, action, info)
