"""The scene that makes synthetic pattern images: MobileDock-v1's rooms and head camera, with
extra pattern boards on the walls and on stands, and look-alike distractors.

One room serves several images; for each image the robot, its head tilt, the furniture, the
boards and the distractors are placed anew from that image's own seed, so any image can be
re-made alone (which is what lets generation resume and shard).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sapien
import torch
from mani_skill.utils.structs import Actor, Pose

from mani_dock.task.detection import mask_boxes
from mani_dock.task.dock_env import MobileDockEnv
from mani_dock.task.geometry import yaw_to_quat
from mani_dock.task.projection import project_points
from mani_dock.task.robot import Giraff
from mani_dock.task.scene import (
    PARK_Z,
    WALL_HEIGHT,
    PatternSpec,
    _material,
    build_pattern,
    random_colour,
)

DISTRACTOR_KINDS = ("two_circles", "four_circles", "dot", "poster", "ball", "ring")


@dataclass(frozen=True)
class SceneRanges:
    """What each image randomizes, beyond the room itself."""

    boards: int = 10  # extra pattern boards per room (the station's own is always there)
    distractors: int = 6
    board_scale: tuple[float, float] = (0.6, 1.6)
    board_distance: tuple[float, float] = (0.5, 5.0)  # m from the camera, free-standing ones
    place_probability: float = 0.75  # each extra board / distractor is in view with this chance
    wall_fraction: float = 0.5  # of placed boards, how many hang on a wall
    max_roll_deg: float = 20.0
    max_yaw_deg: float = 65.0  # free-standing boards face the camera within this


def _build_distractor(scene, kind: str, env_i: int, name: str, rng) -> Actor:
    b = scene.create_actor_builder()
    dark = _material([rng.uniform(0, 0.15)] * 3 + [1])
    light = _material([rng.uniform(0.8, 1.0)] * 3 + [1])
    w, h = rng.uniform(0.2, 0.45), rng.uniform(0.1, 0.3)
    if kind in ("two_circles", "four_circles", "dot"):
        count = {"two_circles": 2, "four_circles": 4, "dot": 1}[kind]
        radius = rng.uniform(0.025, 0.05)
        spacing = rng.uniform(2.2, 3.2) * radius
        w = max(w, count * spacing + 2 * radius)
        b.add_box_visual(
            pose=sapien.Pose(p=[0.002, 0, 0]), half_size=[0.002, w / 2, h / 2], material=light
        )
        for k in range(count):
            y = (k - (count - 1) / 2) * spacing
            b.add_cylinder_visual(
                pose=sapien.Pose(p=[-0.001, y, 0]), radius=radius, half_length=0.001, material=dark
            )
    elif kind == "poster":
        b.add_box_visual(
            half_size=[0.002, w, h], material=_material(random_colour(rng, sat=(0.2, 0.9)))
        )
        for _ in range(3):
            b.add_box_visual(
                pose=sapien.Pose(
                    p=[-0.003, rng.uniform(-w / 2, w / 2), rng.uniform(-h / 2, h / 2)]
                ),
                half_size=[0.001, rng.uniform(0.02, w / 2), rng.uniform(0.01, h / 3)],
                material=_material(random_colour(rng, sat=(0.0, 1.0), val=(0.0, 1.0))),
            )
    elif kind == "ball":
        b.add_sphere_visual(
            radius=rng.uniform(0.05, 0.15), material=_material(random_colour(rng, val=(0.0, 0.4)))
        )
    elif kind == "ring":
        for k in range(3):  # three dark discs NOT in a row, on a light board
            b.add_cylinder_visual(
                pose=sapien.Pose(p=[-0.001, 0.07 * math.cos(2.1 * k), 0.07 * math.sin(2.1 * k)]),
                radius=0.035,
                half_length=0.001,
                material=dark,
            )
        b.add_box_visual(
            pose=sapien.Pose(p=[0.002, 0, 0]), half_size=[0.002, 0.14, 0.14], material=light
        )
    else:
        raise ValueError(f"unknown distractor kind {kind!r}")
    b.set_scene_idxs([env_i])
    b.set_initial_pose(sapien.Pose(p=[0, 0, PARK_Z]))
    return b.build_kinematic(name=f"{name}_{env_i}")


def is_labelled(pattern: dict, min_visible_fraction: float, min_box_px: float) -> bool:
    """Whether a rendered pattern (`render_patterns`) gets a box: visible enough, not too thin."""
    return (
        pattern["visible_fraction"] >= min_visible_fraction
        and min(pattern["bbox"][2:]) >= min_box_px
    )


class PatternDatasetScene(MobileDockEnv):
    """MobileDock-v1 with extra boards and distractors; renders labelled head-camera frames.
    Made directly (not through gym.make), one env on the CPU."""

    def __init__(self, *args, ranges: SceneRanges | None = None, **kwargs):
        self.ranges = ranges or SceneRanges()
        kwargs.setdefault("obs_mode", "none")
        kwargs.setdefault("reward_mode", "none")
        super().__init__(*args, detector="oracle", reconfiguration_freq=0, **kwargs)

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        rng = self._batched_episode_rng[0]
        self.boards, self.board_specs = [], []
        for k in range(self.ranges.boards):
            base = self.pattern_spec
            s = rng.uniform(*self.ranges.board_scale)
            spec = PatternSpec(
                base.board_width * s,
                base.board_height * s,
                base.circle_radius * s,
                base.circle_spacing * s,
                base.centre_height,
            )
            # board front surface at local x = 0, facing -x, centred on the actor's origin
            self.boards.append(
                build_pattern(
                    self.scene,
                    spec,
                    0.0,
                    0,
                    rng,
                    name=f"board_{k}",
                    pose=sapien.Pose(p=[0, 0, PARK_Z]),
                )
            )
            self.board_specs.append(spec)
        self.distractors = [
            _build_distractor(self.scene, rng.choice(DISTRACTOR_KINDS), 0, f"distractor_{k}", rng)
            for k in range(self.ranges.distractors)
        ]
        self.board_ids = [int(b.per_scene_id[0]) for b in self.boards]

    # ------------------------------------------------------------------ one image
    def _random_view_point(self, rng, cam_to_world: np.ndarray, distance: float):
        u = rng.uniform(0.1, 0.9) * self.head_camera.width
        v = rng.uniform(0.1, 0.9) * self.head_camera.height
        f = self.head_camera.focal_px
        ray_cam = np.array(
            [1.0, -(u - self.head_camera.width / 2) / f, -(v - self.head_camera.height / 2) / f]
        )
        ray = cam_to_world[:3, :3] @ ray_cam
        return cam_to_world[:3, 3], ray / np.linalg.norm(ray), distance

    def _wall_hit(self, origin, ray):
        """First of the room's four walls that the ray meets: point and inward normal."""
        lo, hi = self.room_min[0].cpu().numpy(), self.room_max[0].cpu().numpy()
        best = None
        for axis, value, normal in (
            (0, lo[0], (1, 0)),
            (0, hi[0], (-1, 0)),
            (1, lo[1], (0, 1)),
            (1, hi[1], (0, -1)),
        ):
            if abs(ray[axis]) < 1e-6:
                continue
            t = (value - origin[axis]) / ray[axis]
            if t > 0.3 and (best is None or t < best[0]):
                best = (t, normal)
        if best is None:
            return None
        t, normal = best
        return origin + t * ray, np.array([normal[0], normal[1], 0.0])

    def _place_actor(self, actor: Actor, p, yaw: float, roll: float) -> None:
        q_yaw = yaw_to_quat(torch.tensor([yaw]))[0].numpy()
        q_roll = np.array([math.cos(roll / 2), math.sin(roll / 2), 0, 0])  # about local x: in-plane
        w1, x1, y1, z1 = q_yaw
        w2, x2, y2, z2 = q_roll
        q = [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
        p = torch.tensor(np.asarray(p, np.float32)[None])
        actor.set_pose(Pose.create_from_pq(p, torch.tensor([q], dtype=torch.float32)))

    def _place_in_view(self, actor: Actor, rng, cam_to_world: np.ndarray, on_wall: bool) -> bool:
        r = self.ranges
        for _ in range(10):
            origin, ray, distance = self._random_view_point(
                rng, cam_to_world, rng.uniform(*r.board_distance)
            )
            if on_wall:
                hit = self._wall_hit(origin, ray)
                if hit is None:
                    continue
                point, normal = hit
                point = point + 0.012 * normal  # just off the wall's surface
                facing = math.atan2(normal[1], normal[0])  # the board's front (-x) faces the room
                yaw = facing + math.pi
            else:
                point = origin + distance * ray
                to_cam = origin - point
                yaw = (
                    math.atan2(to_cam[1], to_cam[0])
                    + math.pi
                    + math.radians(rng.uniform(-r.max_yaw_deg, r.max_yaw_deg))
                )
            lo, hi = self.room_min[0].cpu().numpy(), self.room_max[0].cpu().numpy()
            inside = (lo[0] - 0.05 <= point[0] <= hi[0] + 0.05) and (
                lo[1] - 0.05 <= point[1] <= hi[1] + 0.05
            )
            if inside and 0.15 <= point[2] <= WALL_HEIGHT - 0.3:
                self._place_actor(
                    actor, point, yaw, math.radians(rng.uniform(-r.max_roll_deg, r.max_roll_deg))
                )
                return True
        return False

    def arrange(self, seed: int) -> None:
        """Place robot, furniture, boards and distractors for one image, from its seed."""
        rng = np.random.RandomState(seed)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self._initialize_episode(torch.arange(1), {})
        # look anywhere: any heading, any tilt the head reaches
        qpos = self.agent.robot.get_qpos().clone()
        qpos[0, 2] = rng.uniform(-math.pi, math.pi)
        qpos[0, 3] = rng.uniform(*Giraff.tilt_limits)
        if rng.rand() < 0.4:  # often look towards the station, as a docking robot does
            x, y = qpos[0, 0].item(), qpos[0, 1].item()
            qpos[0, 2] = math.atan2(-y, -x) + rng.uniform(-0.5, 0.5)
            qpos[0, 3] = rng.uniform(-0.1, 0.6)
        self.agent.robot.set_qpos(qpos)
        cam = self.agent.head_camera_link.pose.to_transformation_matrix()[0].cpu().numpy()
        r = self.ranges
        for board in self.boards:
            placed = rng.rand() < r.place_probability and self._place_in_view(
                board, rng, cam, rng.rand() < r.wall_fraction
            )
            if not placed:
                board.set_pose(Pose.create_from_pq(torch.tensor([[0.0, 0.0, PARK_Z]])))
        for item in self.distractors:
            placed = rng.rand() < r.place_probability and self._place_in_view(
                item, rng, cam, rng.rand() < 0.5
            )
            if not placed:
                item.set_pose(Pose.create_from_pq(torch.tensor([[0.0, 0.0, PARK_Z]])))

    def pattern_instances(self) -> list[tuple[int, torch.Tensor]]:
        """(segmentation id, (4, 3) world corners) of every pattern board in the scene."""
        out = []
        st = self.station_spec
        base = self.pattern_spec
        hw, hh, z = base.board_width / 2, base.board_height / 2, base.centre_height
        x = st.pattern_x
        station_corners = torch.tensor(
            [[x, -hw, z - hh], [x, hw, z - hh], [x, hw, z + hh], [x, -hw, z + hh]]
        )
        out.append((int(self.pattern_ids[0]), station_corners))
        for board, spec, sid in zip(self.boards, self.board_specs, self.board_ids, strict=True):
            m = board.pose.to_transformation_matrix()[0]
            hw, hh = spec.board_width / 2, spec.board_height / 2
            local = torch.tensor(
                [[0.0, -hw, -hh, 1], [0, hw, -hh, 1], [0, hw, hh, 1], [0, -hw, hh, 1]]
            )
            out.append((sid, (local @ m.T)[:, :3]))
        return out

    def render_labelled(self, min_visible_fraction: float, min_box_px: float):
        """Render the head camera; return the RGB image (H, W, 3) uint8 and the labels: a list of
        dicts with `bbox` (x, y, w, h), `visible_fraction`, and the projected corners' box."""
        rgb, patterns = self.render_patterns()
        labels = [
            dict(p, visible_fraction=round(p["visible_fraction"], 4))
            for p in patterns
            if is_labelled(p, min_visible_fraction, min_box_px)
        ]
        return rgb, labels

    def render_patterns(self):
        """Render the head camera; return the RGB image and every pattern board with a pixel in
        view, labelled or not: `bbox` of its visible pixels, `visible_fraction` of its projected
        area (at most 1), `projected_box`."""
        head, _, _ = self._sense(dict(rgb=True, segmentation=True))
        rgb = head["rgb"][0].cpu().numpy()
        seg = head["segmentation"][0, ..., 0]
        cam = self.agent.head_camera_link.pose.to_transformation_matrix()
        w, h = self.head_camera.width, self.head_camera.height
        patterns = []
        for sid, corners in self.pattern_instances():
            mask = seg == sid
            pixels = int(mask.sum())
            if pixels == 0:
                continue
            uv, depth = project_points(corners[None], cam, self.head_camera.focal_px, w, h)
            if (depth <= 0).any():
                continue
            quad = uv[0].numpy()
            x, y = quad[:, 0], quad[:, 1]
            full_area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
            visible = pixels / max(full_area, 1.0)
            box = mask_boxes(mask[None]).boxes[0].tolist()
            patterns.append(
                dict(
                    bbox=[box[0], box[1], box[2] - box[0], box[3] - box[1]],
                    visible_fraction=float(min(visible, 1.0)),
                    projected_box=[float(x.min()), float(y.min()), float(x.max()), float(y.max())],
                )
            )
        return rgb, patterns
