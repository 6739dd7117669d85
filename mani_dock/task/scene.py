"""The docking scene: a procedural domestic room, the charging station with its pattern,
furniture and obstacles, all built from primitives (cheap for the CPU renderer).

World frame of every sub-scene: the station's wall is the plane x = 0 (the wall is at x > 0),
the station is centred on y = 0 and faces -x; the room spans x in [-depth, 0].
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np
import sapien
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs import Actor

WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.5
PARK_Z = -5.0  # unplaced furniture waits under the floor, out of every sensor's sight


@dataclass(frozen=True)
class PatternSpec:
    """The station's visual marker: three dark circles in a row on a white rectangle."""

    board_width: float = 0.34
    board_height: float = 0.14
    circle_radius: float = 0.04
    circle_spacing: float = 0.11  # centre to centre
    centre_height: float = 0.50  # above the floor

    def __post_init__(self):
        for name in ("board_width", "board_height", "circle_radius", "circle_spacing"):
            if getattr(self, name) <= 0:
                raise ValueError(f"pattern {name} must be positive, got {getattr(self, name)}")
        if 2 * self.circle_spacing + 2 * self.circle_radius > self.board_width:
            raise ValueError("pattern circles do not fit on the board: widen board_width")
        if 2 * self.circle_radius > self.board_height:
            raise ValueError("pattern circles are taller than the board: raise board_height")


@dataclass(frozen=True)
class StationSpec:
    """The charging station: a low base against the wall, a docking face at its front where the
    robot's contacts touch, and an upright panel carrying the pattern."""

    width: float = 0.40
    depth: float = 0.12
    base_height: float = 0.10
    face_width: float = 0.30
    face_thickness: float = 0.01
    upright_height: float = 0.70
    upright_depth: float = 0.03
    contact_height: float = 0.06

    @property
    def dock_x(self) -> float:
        """x of the docking face's front surface."""
        return -(self.depth + self.face_thickness)

    @property
    def pattern_x(self) -> float:
        """x of the pattern board's front surface."""
        return -(self.upright_depth + 0.008)


@dataclass(frozen=True)
class RoomSpec:
    """Ranges the room is drawn from at every reconfiguration."""

    depth: tuple[float, float] = (5.0, 8.0)
    width: tuple[float, float] = (5.0, 8.0)
    station_side_margin: float = 2.3  # room extends at least this far on the -y side

    def __post_init__(self):
        for name in ("depth", "width"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"room_{name} must satisfy 0 < min <= max, got {(lo, hi)}")
        if self.width[0] < self.station_side_margin + 1.0:
            raise ValueError(f"room_width min must be >= {self.station_side_margin + 1.0}")


def random_colour(rng: np.random.RandomState, hue=(0.0, 1.0), sat=(0.0, 0.3), val=(0.6, 0.95)):
    h, s, v = rng.uniform(*hue), rng.uniform(*sat), rng.uniform(*val)
    return [*colorsys.hsv_to_rgb(h, s, v), 1.0]


def _material(colour, roughness=0.8) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=colour, roughness=roughness, metallic=0.0)


FLOOR_TEXTURES = ("planks", "tiles", "carpet", "plain")
WALL_TEXTURES = ("stripes", "plaster", "plain")


def procedural_texture(kind: str, rng: np.random.RandomState, size: int = 64) -> np.ndarray:
    """A (size, size) brightness pattern in [0.6, 1]: the room's texture, made from the seed
    (no image files). Multiplied with a colour by `textured_material`."""
    y, x = np.mgrid[0:size, 0:size] / size
    if kind == "planks":
        rows = rng.randint(5, 10)
        plank = np.floor(y * rows)
        shade = rng.uniform(0.75, 1.0, rows + 1)[plank.astype(int)]
        grain = 0.05 * np.sin(
            2 * np.pi * (x * rng.uniform(2, 6) + rng.rand(rows + 1)[plank.astype(int)])
        )
        img = shade + grain - 0.25 * ((y * rows) % 1 < 0.06)
    elif kind == "tiles":
        n = rng.randint(4, 9)
        img = 1.0 - 0.35 * (((x * n) % 1 < 0.06) | ((y * n) % 1 < 0.06))
    elif kind == "carpet":
        img = 0.85 + 0.1 * rng.standard_normal((size, size))
    elif kind == "stripes":
        n = rng.randint(6, 16)
        img = 0.9 + 0.1 * np.sign(np.sin(2 * np.pi * n * x))
    elif kind == "plaster":
        coarse = rng.standard_normal((8, 8))
        img = 0.9 + 0.05 * np.kron(coarse, np.ones((size // 8, size // 8)))
    elif kind == "plain":
        img = np.ones((size, size))
    else:
        raise ValueError(f"unknown texture kind {kind!r}")
    return np.clip(img, 0.6, 1.0)


def textured_material(colour, pattern: np.ndarray, roughness: float = 0.8):
    rgba = np.empty((*pattern.shape, 4), np.uint8)
    rgba[..., :3] = np.clip(255 * np.asarray(colour[:3])[None, None] * pattern[..., None], 0, 255)
    rgba[..., 3] = 255
    material = _material([1.0, 1.0, 1.0, 1.0], roughness)
    material.base_color_texture = sapien.render.RenderTexture2D(rgba, "R8G8B8A8Unorm", srgb=True)
    return material


def build_room(
    scene: ManiSkillScene, env_i: int, depth: float, width: float, y_min: float, rng
) -> list[Actor]:
    """Floor and four walls of env `env_i`'s room."""
    floor_colour = random_colour(rng, hue=(0.05, 0.12), sat=(0.2, 0.6), val=(0.3, 0.8))
    wall_colour = random_colour(rng)
    cx, cy = -depth / 2, y_min + width / 2
    t, h = WALL_THICKNESS, WALL_HEIGHT
    floor = textured_material(floor_colour, procedural_texture(rng.choice(FLOOR_TEXTURES), rng))
    wall = textured_material(wall_colour, procedural_texture(rng.choice(WALL_TEXTURES), rng))
    parts = {
        "floor": ([depth / 2 + t, width / 2 + t, 0.05], [cx, cy, -0.05], floor),
        "wall_station": ([t / 2, width / 2 + t, h / 2], [t / 2, cy, h / 2], wall),
        "wall_back": ([t / 2, width / 2 + t, h / 2], [-depth - t / 2, cy, h / 2], wall),
        "wall_left": ([depth / 2, t / 2, h / 2], [cx, y_min + width + t / 2, h / 2], wall),
        "wall_right": ([depth / 2, t / 2, h / 2], [cx, y_min - t / 2, h / 2], wall),
    }
    actors = []
    # the ceiling: a plane facing down, so the robot's camera sees it and the render camera above
    # the room sees through it (back faces are culled)
    ceiling = scene.create_actor_builder()
    ceiling.add_plane_visual(
        pose=sapien.Pose(p=[cx, cy, h - 0.01], q=[0.7071068, 0, 0.7071068, 0]),  # overlap the walls
        scale=[1, depth / 2 + t, width / 2 + t],
        material=_material(random_colour(rng, sat=(0.0, 0.1), val=(0.8, 1.0))),
    )
    ceiling.set_scene_idxs([env_i])
    ceiling.set_initial_pose(sapien.Pose())
    actors.append(ceiling.build_static(name=f"ceiling_{env_i}"))
    for name, (half, pos, material) in parts.items():
        builder = scene.create_actor_builder()
        builder.add_box_collision(half_size=half)
        builder.add_box_visual(half_size=half, material=material)
        builder.set_scene_idxs([env_i])
        builder.set_initial_pose(sapien.Pose(p=pos))
        actors.append(builder.build_static(name=f"{name}_{env_i}"))
    return actors


def build_station(
    scene: ManiSkillScene, station: StationSpec, env_i: int, rng
) -> tuple[Actor, Actor]:
    """The station body (base + upright) and its docking face, as two actors so that a touch
    of the face can be told from a crash into the body."""
    body_colour = random_colour(rng, sat=(0.0, 0.15), val=(0.15, 0.5))
    body = scene.create_actor_builder()
    base_half = [station.depth / 2, station.width / 2, station.base_height / 2]
    base_pos = sapien.Pose(p=[-station.depth / 2, 0, station.base_height / 2])
    up_half = [station.upright_depth / 2, station.width / 2 + 0.02, station.upright_height / 2]
    up_pos = sapien.Pose(p=[-station.upright_depth / 2, 0, station.upright_height / 2])
    for half, pose in ((base_half, base_pos), (up_half, up_pos)):
        body.add_box_collision(pose=pose, half_size=half)
        body.add_box_visual(pose=pose, half_size=half, material=_material(body_colour))
    body.set_scene_idxs([env_i])
    body.set_initial_pose(sapien.Pose())
    body_actor = body.build_static(name=f"station_{env_i}")

    face = scene.create_actor_builder()
    face_half = [station.face_thickness / 2, station.face_width / 2, station.base_height / 2 - 0.01]
    face_pose = sapien.Pose(
        p=[station.dock_x + station.face_thickness / 2, 0, station.base_height / 2]
    )
    face.add_box_collision(pose=face_pose, half_size=face_half)
    face.add_box_visual(
        pose=face_pose, half_size=face_half, material=_material([0.7, 0.45, 0.2, 1])
    )
    face.set_scene_idxs([env_i])
    face.set_initial_pose(sapien.Pose())
    return body_actor, face.build_static(name=f"dock_face_{env_i}")


def build_pattern(
    scene: ManiSkillScene,
    pattern: PatternSpec,
    x_front: float,
    env_i: int,
    rng,
    name: str = "pattern",
    pose: sapien.Pose | None = None,
) -> Actor:
    """The pattern as one visual-only actor (board + three discs), facing -x, its board's front
    surface at x = `x_front`. One actor gives one segmentation id for the whole pattern."""
    board_white = [rng.uniform(0.85, 1.0)] * 3 + [1.0]
    circle_dark = [rng.uniform(0.0, 0.12)] * 3 + [1.0]
    builder = scene.create_actor_builder()
    board_t = 0.004
    builder.add_box_visual(
        pose=sapien.Pose(p=[x_front + board_t / 2, 0, 0]),
        half_size=[board_t / 2, pattern.board_width / 2, pattern.board_height / 2],
        material=_material(board_white, roughness=0.9),
    )
    # cylinder axis is local x: a disc facing -x
    for k in (-1, 0, 1):
        builder.add_cylinder_visual(
            pose=sapien.Pose(p=[x_front - 0.001, k * pattern.circle_spacing, 0]),
            radius=pattern.circle_radius,
            half_length=0.001,
            material=_material(circle_dark, roughness=0.9),
        )
    builder.set_scene_idxs([env_i])
    builder.set_initial_pose(pose or sapien.Pose(p=[0, 0, pattern.centre_height]))
    return builder.build_kinematic(name=f"{name}_{env_i}")


# Furniture: (kind, footprint half sizes x, y, height range). Built from a few boxes/cylinders.
FURNITURE_KINDS = ("sofa", "table", "chair", "shelf", "plant", "cabinet", "armchair", "stool")
OBSTACLE_KINDS = ("chair", "plant", "stool", "box")
# the largest footprint circle of an obstacle kind (a chair or stool of half size 0.26 m)
OBSTACLE_MAX_RADIUS = math.hypot(0.26, 0.26)


def build_furniture(
    scene: ManiSkillScene, kind: str, env_i: int, name: str, rng
) -> tuple[Actor, tuple[float, float]]:
    """One piece of furniture as a kinematic actor (moved each episode). Returns the actor and
    the half sizes (x, y) of its footprint in its own frame."""
    b = scene.create_actor_builder()
    colour = random_colour(rng, sat=(0.1, 0.7), val=(0.2, 0.9))
    second = random_colour(rng, sat=(0.0, 0.5), val=(0.1, 0.8))

    def box(half, pos, c=colour, collide=True):
        pose = sapien.Pose(p=pos)
        if collide:
            b.add_box_collision(pose=pose, half_size=half)
        b.add_box_visual(pose=pose, half_size=half, material=_material(c))

    def post(radius, height, pos, c=colour):
        # an upright cylinder (SAPIEN cylinders lie along x)
        pose = sapien.Pose(p=pos, q=[0.7071068, 0, 0.7071068, 0])
        b.add_cylinder_collision(pose=pose, radius=radius, half_length=height / 2)
        b.add_cylinder_visual(
            pose=pose, radius=radius, half_length=height / 2, material=_material(c)
        )

    if kind == "sofa":
        hx, hy = rng.uniform(0.4, 0.5), rng.uniform(0.8, 1.1)
        box([hx, hy, 0.22], [0, 0, 0.22])
        box([0.1, hy, 0.2], [hx - 0.1, 0, 0.62])  # back rest, at +x (the wall side)
        for s in (-1, 1):
            box([hx, 0.1, 0.12], [0, s * (hy - 0.1), 0.56], c=second)
    elif kind == "table":
        hx, hy, h = rng.uniform(0.35, 0.6), rng.uniform(0.35, 0.8), rng.uniform(0.7, 0.78)
        box([hx, hy, 0.02], [0, 0, h - 0.02])
        for sx in (-1, 1):
            for sy in (-1, 1):
                box(
                    [0.025, 0.025, (h - 0.04) / 2],
                    [sx * (hx - 0.05), sy * (hy - 0.05), (h - 0.04) / 2],
                    c=second,
                )
    elif kind in ("chair", "stool"):
        hx = hy = rng.uniform(0.2, 0.26)
        seat = rng.uniform(0.42, 0.48)
        box([hx, hy, 0.025], [0, 0, seat])
        for sx in (-1, 1):
            for sy in (-1, 1):
                box(
                    [0.02, 0.02, seat / 2], [sx * (hx - 0.03), sy * (hy - 0.03), seat / 2], c=second
                )
        if kind == "chair":
            box([0.02, hy, 0.22], [hx - 0.02, 0, seat + 0.24])
    elif kind == "shelf":
        hx, hy, h = rng.uniform(0.15, 0.22), rng.uniform(0.4, 0.7), rng.uniform(1.2, 2.0)
        box([hx, hy, h / 2], [0, 0, h / 2])
        for z in np.linspace(0.3, h - 0.2, 3):
            box([0.01, hy - 0.03, 0.12], [-hx - 0.005, 0, z], c=second, collide=False)
    elif kind == "plant":
        r = rng.uniform(0.12, 0.2)
        hx = hy = r
        post(r, 0.35, [0, 0, 0.175], c=second)
        b.add_sphere_visual(
            pose=sapien.Pose(p=[0, 0, 0.35 + r * 1.3]),
            radius=r * 1.5,
            material=_material(random_colour(rng, hue=(0.22, 0.4), sat=(0.5, 0.9), val=(0.2, 0.6))),
        )
    elif kind == "cabinet":
        hx, hy, h = rng.uniform(0.2, 0.3), rng.uniform(0.3, 0.6), rng.uniform(0.5, 1.0)
        box([hx, hy, h / 2], [0, 0, h / 2])
    elif kind == "armchair":
        hx = hy = rng.uniform(0.38, 0.45)
        box([hx, hy, 0.22], [0, 0, 0.22])
        box([0.1, hy, 0.2], [hx - 0.1, 0, 0.62])
    elif kind == "box":
        hx, hy, h = rng.uniform(0.12, 0.25), rng.uniform(0.12, 0.25), rng.uniform(0.3, 0.7)
        box([hx, hy, h / 2], [0, 0, h / 2])
    else:
        raise ValueError(
            f"unknown furniture kind {kind!r}; choose from {FURNITURE_KINDS + ('box',)}"
        )
    b.set_scene_idxs([env_i])
    b.set_initial_pose(sapien.Pose(p=[0, 0, PARK_Z]))
    return b.build_kinematic(name=f"{name}_{env_i}"), (float(hx), float(hy))
