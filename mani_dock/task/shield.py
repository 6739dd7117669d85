"""A laser safety shield for any driver of MobileDock-v1: when the command asked for would bring
the round base, driven along its arc for a short horizon, against what the laser has seen, it
drives the nearest command that does not: a little more turn or a little less speed, at worst
turning in place (a round base turning in place cannot hit anything).

    env = LaserShield(gym.make("MobileDock-v1", obs_mode="rgb", obstacles=2))

It reads only the robot's own sensors: the scans, kept by wheel odometry in a local map while within
2 m (`ScanMemory`: an obstacle just passed leaves the laser's front half but can still be hit by
the base's side), and the detected pattern, so a shielded policy stays a policy without
privileged state. Near the station it stands aside for the station alone: docking means
touching it, so the returns on it stop counting as obstacles while everything else still does.
Near means a detection the laser agrees with: the pattern fills `docking_fill` of its docked
view or more, no more than the station can, and in its bearing the laser sees a surface where
a pattern that large can be (`station_in_scan`). Reversing is not checked: the laser sees only
the front half.
"""

from __future__ import annotations

import math

import gymnasium as gym
import torch

from mani_dock.task import laser_memory
from mani_dock.task.geometry import world_to_robot
from mani_dock.task.robot import Giraff

SPEED_SCALES = (1.0, 0.75, 0.5, 0.25, 0.0)  # fractions of the commanded speed tried
TURN_OFFSETS = (0.0, 0.25, -0.25, 0.5, -0.5, 1.0, -1.0, 1.5, -1.5)  # rad/s added, left first
ESCAPE_YAW_RATE = 0.6  # rad/s: turning away from a blocked way
ESCAPE_CLEAR_M = 0.25  # m between the base and the nearest return that ends an escape
# A detection the shield stands aside for (measured on the shipped detector's real detections
# of the station while docking, fill 0.3-1.47: its range from the base centre times sqrt(fill)
# was 0.40-0.81 m; `docs/experiments.md`).
MAX_DOCKING_FILL = 1.6  # the pattern never looks larger than this many docked views
PATTERN_REACH_M = 1.0  # a pattern filling f of its docked view is within this / sqrt(f) m
BEARING_WINDOW_RAD = math.radians(15.0)  # beams either side of the pattern's bearing read
STATION_REACH_M = 0.3  # m around that return that are the station (0.40 m wide, 0.13 m deep)


def arc_positions(v: torch.Tensor, omega: torch.Tensor, times: torch.Tensor) -> torch.Tensor:
    """(..., T, 2): where a unicycle starting at the origin facing +x is after each of `times`
    (T,) seconds at constant forward speed `v` and yaw rate `omega` (both (...))."""
    v, omega = v[..., None], omega[..., None]
    heading = omega * times
    turning = omega.abs() > 1e-6
    safe_omega = torch.where(turning, omega, torch.ones_like(omega))
    x = torch.where(turning, v * torch.sin(heading) / safe_omega, v * times)
    y = torch.where(turning, v * (1 - torch.cos(heading)) / safe_omega, torch.zeros_like(x))
    return torch.stack([x, y], -1)


def clearance_along(points: torch.Tensor, path: torch.Tensor, radius: float) -> torch.Tensor:
    """(B, S, T): the gap between a disc of `radius` at each of `path`'s (B, S, T, 2) positions
    and the nearest of `points` (B, P, 2)."""
    b, c, t, _ = path.shape
    gaps = torch.cdist(
        path.reshape(b, c * t, 2), points, compute_mode="donot_use_mm_for_euclid_dist"
    )
    return gaps.min(-1).values.reshape(b, c, t) - radius


def shielded_command(
    points: torch.Tensor,
    v: torch.Tensor,
    omega: torch.Tensor,
    radius: float = Giraff.base_radius,
    horizon_s: float = 0.8,
    dt: float = 0.1,
    margin: float = 0.01,
    max_yaw_rate: float = Giraff.max_yaw_rate,
    nearest: int = 256,
) -> tuple[torch.Tensor, torch.Tensor]:
    """((B,), (B,)): the command nearest to (`v`, `omega`) whose arc keeps the base at least
    `margin` from every point (B, P, 2, base frame) for `horizon_s`, or, already closer, no
    closer than it is now. Tried: `SPEED_SCALES` of `v` with `omega` plus `TURN_OFFSETS`, at a
    cost of the speed given up plus the turn added (both in fractions of their range), ties to
    the left; turning in place with `omega` always qualifies. Reverse commands pass unchanged."""
    b = v.shape[0]
    scales = torch.tensor(SPEED_SCALES, dtype=v.dtype, device=v.device)
    offsets = torch.tensor(TURN_OFFSETS, dtype=v.dtype, device=v.device)
    cand_v = (v[:, None, None] * scales[None, :, None]).expand(b, len(scales), len(offsets))
    # the offsets themselves kept within the yaw limits, so equal turns cost exactly the same
    turn = torch.maximum(
        torch.minimum(offsets, max_yaw_rate - omega[:, None]), -max_yaw_rate - omega[:, None]
    )[:, None, :]
    cand_w = (omega[:, None, None] + turn).expand(b, len(scales), len(offsets))
    cost = (1 - scales)[None, :, None] + turn.abs() / max_yaw_rate
    cand_v, cand_w, cost = cand_v.reshape(b, -1), cand_w.reshape(b, -1), cost.reshape(b, -1)
    # only the points the base could reach within the horizon matter
    reach = torch.linalg.norm(points, dim=-1)
    points = points.gather(
        1,
        reach.topk(min(nearest, points.shape[1]), largest=False)
        .indices[..., None]
        .expand(-1, -1, 2),
    )
    times = torch.arange(1, round(horizon_s / dt) + 1, dtype=v.dtype, device=v.device) * dt
    ahead = clearance_along(points, arc_positions(cand_v, cand_w, times), radius).min(-1).values
    origin = torch.zeros(b, 1, 1, 2, dtype=v.dtype, device=v.device)
    now = clearance_along(points, origin, radius)[:, 0, 0]
    ok = ahead >= torch.minimum(now, torch.full_like(now, margin))[:, None] - 1e-6
    stop = (len(scales) - 1) * len(offsets) + TURN_OFFSETS.index(0.0)
    ok[:, stop] = True  # turning in place as asked
    best = cost.masked_fill(~ok, math.inf).argmin(1)[:, None]  # the first of equal costs
    safe_v, safe_w = cand_v.gather(1, best)[:, 0], cand_w.gather(1, best)[:, 0]
    safe_w = torch.where(best[:, 0] == 0, omega, safe_w)  # a clear way: the command as it was
    forward = v > 0
    return torch.where(forward, safe_v, v), torch.where(forward, safe_w, omega)


def escape_side(points: torch.Tensor, radius: float = Giraff.base_radius) -> torch.Tensor:
    """(B,) +1 (left) or -1 (right): the side to turn to when every way ahead is blocked, away
    from the returns (B, P, 2, base frame) within half a metre of the base's edge, the closer
    ones counting more; left when they are even, as the expert passes obstacles."""
    gap = torch.linalg.norm(points, dim=-1) - radius
    weight = torch.where(gap < 0.5, 1 / gap.clamp_min(0.02), torch.zeros_like(gap))
    lean = (weight * points[..., 1]).sum(-1)  # > 0: the blocking returns lie to the left
    return torch.where(lean > 1e-6, -1.0, 1.0).to(points.dtype)


def escape_turn(
    escaping: torch.Tensor,
    points: torch.Tensor,
    v: torch.Tensor,
    omega: torch.Tensor,
    safe_v: torch.Tensor,
    safe_w: torch.Tensor,
    radius: float = Giraff.base_radius,
) -> tuple[torch.Tensor, torch.Tensor]:
    """((B,), (B,)): the turn to drive and each env's escape side (0: none, +1 left, -1 right).
    Where forward was asked (`v`) and the shield stopped it (`safe_v` 0), the policy's own turn
    in place can swing to and fro in front of an obstacle for ever; turn to one side instead,
    at least at `ESCAPE_YAW_RATE`, and keep that side until the base is `ESCAPE_CLEAR_M` clear
    of `points`, so a way opens and the shield's arcs then skirt the obstacle."""
    clear = torch.linalg.norm(points, dim=-1).min(-1).values - radius
    escaping = torch.where(clear > ESCAPE_CLEAR_M, torch.zeros_like(escaping), escaping)
    blocked = (v > 0) & (safe_v == 0)
    side = torch.where(escaping != 0, escaping, escape_side(points, radius))
    escaping = torch.where(blocked, side, escaping)
    turn = torch.where(blocked, escaping * omega.abs().clamp_min(ESCAPE_YAW_RATE), safe_w)
    return turn, escaping


def station_in_scan(
    fill: torch.Tensor,
    bearing: torch.Tensor,
    points: torch.Tensor,
    nearest_m: float,
    reach_m: float = PATTERN_REACH_M,
    window: float = BEARING_WINDOW_RAD,
) -> tuple[torch.Tensor, torch.Tensor]:
    """((B,), (B, 2)): where the laser's returns (B, P, 2, base frame; far ones for beams that saw
    nothing) agree with a pattern filling `fill` (B,) of its docked view at `bearing` (B,) rad
    from the base's front, and that return: the nearest within `window` of the bearing, which
    must lie no nearer the base's centre than the pattern board can ever be (`nearest_m`,
    docked) and no farther than `reach_m` / sqrt(fill)."""
    angle = torch.atan2(points[..., 1], points[..., 0])
    off = torch.remainder(angle - bearing[:, None] + math.pi, 2 * math.pi) - math.pi
    reach = torch.linalg.norm(points, dim=-1).masked_fill(off.abs() > window, math.inf)
    nearest, k = reach.min(-1)
    seen = (nearest >= nearest_m) & (nearest <= reach_m / fill.clamp_min(1e-6).sqrt())
    return seen, points.gather(1, k[:, None, None].expand(-1, 1, 2))[:, 0]


class ScanMemory:
    """The laser returns seen near the base, kept in the world frame (by odometry) for as long
    as they stay within `keep_m` of it: a local map, so an obstacle passed, or one seen once and
    then stood beside for a long time, is still there. Batched over envs: (B, capacity) points,
    a new return only stored `spacing_m` or farther from every kept one, over the kept point
    farthest from the base."""

    def __init__(
        self, num_envs: int, capacity: int = 2048, keep_m: float = 2.0, spacing_m: float = 0.03
    ):
        self.keep_m, self.spacing_m = keep_m, spacing_m
        self.points = torch.zeros(num_envs, capacity, 2)
        self.valid = torch.zeros(num_envs, capacity, dtype=torch.bool)

    def forget(self, env_idx: torch.Tensor | None = None) -> None:
        if env_idx is None:
            self.valid[:] = False
        else:
            self.valid[torch.as_tensor(env_idx, dtype=torch.long).cpu()] = False

    def add(self, world_points: torch.Tensor, pose: torch.Tensor, seen=None) -> None:
        """Store the new returns (B, P, 2, world frame) seen from `pose` (B, 3); `seen` (B, P)
        marks the real ones (a beam at its maximum range saw nothing)."""
        base = pose[:, None, :2]
        self.valid &= torch.linalg.norm(self.points - base, dim=-1) < self.keep_m
        near = torch.linalg.norm(world_points - base, dim=-1) < self.keep_m
        if seen is not None:
            near &= seen
        gaps = (
            torch.cdist(world_points, self.points, compute_mode="donot_use_mm_for_euclid_dist")
            .masked_fill(~self.valid[:, None], math.inf)
            .min(-1)
            .values
        )
        novel = near & (gaps >= self.spacing_m)
        # the new returns first, so they take the free (then the farthest) slots in order
        order = (~novel).to(torch.uint8).argsort(dim=1, stable=True)
        world_points = world_points.gather(1, order[..., None].expand(-1, -1, 2))
        novel = novel.gather(1, order)
        distance = torch.linalg.norm(self.points - base, dim=-1).masked_fill(~self.valid, math.inf)
        slots = distance.topk(world_points.shape[1], dim=1).indices  # invalid ones first
        old = self.points.gather(1, slots[..., None].expand(-1, -1, 2))
        self.points.scatter_(
            1, slots[..., None].expand(-1, -1, 2), torch.where(novel[..., None], world_points, old)
        )
        self.valid.scatter_(1, slots, novel | self.valid.gather(1, slots))

    def in_base_frame(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, capacity, 2) the kept points in the base frame of `pose`; the empty slots far."""
        far = torch.full_like(self.points, 1e3)
        return world_to_robot(torch.where(self.valid[..., None], self.points, far), pose)


class LaserShield(gym.Wrapper):
    """Wraps MobileDock-v1 (the base env or a wrapper keeping its dict observations): each
    action's speed and turn pass through `shielded_command` on the remembered scans.
    `interventions` counts the steps it slowed since each env's last reset."""

    def __init__(
        self,
        env: gym.Env,
        horizon_s: float = 0.8,
        margin: float = 0.01,
        docking_fill: float = 0.3,
    ):
        super().__init__(env)
        u = env.unwrapped
        self.horizon_s, self.margin, self.docking_fill = horizon_s, margin, docking_fill
        # per env: 0, or the side (+1 left, -1 right) it turns to while its way ahead is blocked
        self.escaping = torch.zeros(u.num_envs)
        self.memory = ScanMemory(u.num_envs)
        self._angles = torch.as_tensor(u.lidar.beam_angles(), dtype=torch.float32)
        self._max_range = float(u.lidar.max_range)
        self._max_fill = u.max_pattern_area / (u.head_camera.width * u.head_camera.height)
        self._tan_half_fov = math.tan(math.radians(u.head_camera.fov_deg) / 2)
        # the pattern board is never nearer the base's centre than when docked
        self._board_nearest_m = u.station_spec.pattern_x - (
            u.station_spec.dock_x - Giraff.base_radius
        )
        self._laser_mount = torch.tensor([Giraff.laser_mount], dtype=torch.float32)
        self._low, self._high = (
            torch.as_tensor(b, dtype=torch.float32)
            for b in (u.single_action_space.low, u.single_action_space.high)
        )
        self._obs = None
        self.interventions = torch.zeros(u.num_envs, dtype=torch.int64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        env_idx = (kwargs.get("options") or {}).get("env_idx")  # ManiSkill's partial reset
        self.memory.forget(env_idx)
        envs = slice(None) if env_idx is None else torch.as_tensor(env_idx, dtype=torch.long).cpu()
        self.interventions[envs] = 0
        self.escaping[envs] = 0
        self._remember(obs)
        return obs, info

    def step(self, action):
        action = self.shield(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._remember(obs)
        return obs, reward, terminated, truncated, info

    def _pose(self) -> torch.Tensor:
        return self.env.unwrapped.odometry_pose.float().cpu()

    def _remember(self, obs) -> None:
        """Keep the observation and add its scan, placed by odometry, to the memory."""
        self._obs = obs
        ranges = torch.as_tensor(obs["extra"]["lidar"], dtype=torch.float32).cpu()
        pose = self._pose()
        laser = self.env.unwrapped.laser_odometry_pose().float().cpu()
        points = laser_memory.scan_points(ranges, self._angles, laser)
        self.memory.add(points, pose, seen=ranges < self._max_range * 0.999)

    def pattern_fill(self) -> torch.Tensor:
        """(B,) the detected pattern's area in the last observation, as a fraction of its area
        in the docked view (0 where none is detected)."""
        det = torch.as_tensor(self._obs["extra"]["detection"], dtype=torch.float32).cpu()
        return torch.where(det[:, 0] > 0.5, det[:, 3] * det[:, 4] / self._max_fill, 0.0)

    def docking_station(self) -> tuple[torch.Tensor, torch.Tensor]:
        """((B,), (B, 2)): where the shield stands aside for docking, and a laser return on the
        station there (base frame): the pattern fills `docking_fill` of its docked view or more,
        at most `MAX_DOCKING_FILL`, and the last scan sees it where a pattern that large can be
        (`station_in_scan`)."""
        fill = self.pattern_fill()
        det = torch.as_tensor(self._obs["extra"]["detection"], dtype=torch.float32).cpu()
        # the camera looks along the base's heading from above its centre
        bearing = torch.atan((0.5 - det[:, 1]) * 2 * self._tan_half_fov)
        ranges = torch.as_tensor(self._obs["extra"]["lidar"], dtype=torch.float32).cpu()
        points = laser_memory.scan_points(
            ranges.masked_fill(ranges >= self._max_range * 0.999, 1e3),
            self._angles,
            self._laser_mount.expand(ranges.shape[0], 3),
        )
        seen, station = station_in_scan(fill, bearing, points, self._board_nearest_m)
        return (fill >= self.docking_fill) & (fill <= MAX_DOCKING_FILL) & seen, station

    def standing_aside(self) -> torch.Tensor:
        """(B,) where the shield lets the base touch the station (`docking_station`)."""
        if "detection" not in self._obs["extra"]:
            return torch.zeros(self.escaping.shape[0], dtype=torch.bool)
        return self.docking_station()[0]

    def shield(self, action):
        extra = self._obs["extra"]
        a = torch.as_tensor(action)
        # the command the robot will drive: the env clips to the action box, so check that one
        command = torch.clamp(a.reshape(-1, a.shape[-1]).float().cpu(), self._low, self._high)
        points = self.memory.in_base_frame(self._pose())
        if "detection" in extra:
            # docking is touching the station: its returns are no obstacle, the rest still are
            docking, station = self.docking_station()
            on_station = torch.linalg.norm(points - station[:, None], dim=-1) <= STATION_REACH_M
            points = points.masked_fill((docking[:, None] & on_station)[..., None], 1e3)
        safe_v, safe_w = shielded_command(
            points, command[:, 0], command[:, 1], horizon_s=self.horizon_s, margin=self.margin
        )
        safe_w, self.escaping = escape_turn(
            self.escaping, points, command[:, 0], command[:, 1], safe_v, safe_w
        )
        changed = (safe_v != command[:, 0]) | (safe_w != command[:, 1])
        if not changed.any():
            return action
        self.interventions += changed.to(self.interventions.dtype)
        command = command.clone()
        command[:, 0], command[:, 1] = safe_v, safe_w
        command = command.reshape(a.shape).to(a.dtype)
        if isinstance(action, torch.Tensor):
            return command.to(action.device)
        return command.numpy()
