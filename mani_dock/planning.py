"""Pure 2D planning for the privileged expert: an occupancy grid of the room and A* on it."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class OccupancyGrid:
    """Free (False) / occupied (True) cells over [x_min, x_max] x [y_min, y_max]."""

    occupied: np.ndarray  # (rows along y, cols along x) bool
    origin: tuple[float, float]  # world (x, y) of cell (0, 0)'s centre
    resolution: float

    @classmethod
    def empty(cls, xy_min, xy_max, resolution: float = 0.05) -> OccupancyGrid:
        cols = int(math.ceil((xy_max[0] - xy_min[0]) / resolution)) + 1
        rows = int(math.ceil((xy_max[1] - xy_min[1]) / resolution)) + 1
        return cls(np.zeros((rows, cols), bool), (float(xy_min[0]), float(xy_min[1])), resolution)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = self.occupied.shape
        x = self.origin[0] + np.arange(cols) * self.resolution
        y = self.origin[1] + np.arange(rows) * self.resolution
        return np.meshgrid(x, y)

    def to_cell(self, xy) -> tuple[int, int]:
        col = int(round((xy[0] - self.origin[0]) / self.resolution))
        row = int(round((xy[1] - self.origin[1]) / self.resolution))
        rows, cols = self.occupied.shape
        return min(max(row, 0), rows - 1), min(max(col, 0), cols - 1)

    def to_world(self, cell) -> np.ndarray:
        return np.array(
            [self.origin[0] + cell[1] * self.resolution, self.origin[1] + cell[0] * self.resolution]
        )

    def segment_free(self, a_xy, b_xy) -> bool:
        """Whether every cell the straight segment from a to b crosses is free (sampled at
        half the resolution)."""
        a, b = np.asarray(a_xy, float), np.asarray(b_xy, float)
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / (self.resolution / 2))) + 1)
        return not any(self.occupied[self.to_cell(a + t * (b - a))] for t in np.linspace(0, 1, n))

    def add_box(self, centre, yaw: float, half_size, inflate: float) -> None:
        """Mark an oriented rectangle, grown by `inflate` (a rounded Minkowski sum)."""
        gx, gy = self.cell_centres()
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = gx - centre[0], gy - centre[1]
        lx, ly = np.abs(c * dx + s * dy), np.abs(-s * dx + c * dy)
        ox, oy = np.maximum(lx - half_size[0], 0), np.maximum(ly - half_size[1], 0)
        self.occupied |= ox**2 + oy**2 <= inflate**2

    def add_walls(self, xy_min, xy_max, inflate: float) -> None:
        gx, gy = self.cell_centres()
        self.occupied |= (gx < xy_min[0] + inflate) | (gx > xy_max[0] - inflate)
        self.occupied |= (gy < xy_min[1] + inflate) | (gy > xy_max[1] - inflate)


def fence_beside(
    grid: OccupancyGrid,
    obstacles_xy,
    heading: float,
    inflate: float,
    reach: float = 10.0,
) -> OccupancyGrid:
    """A copy of `grid` with a wall from each obstacle to the right of `heading` (rad), so a
    path going that way passes every obstacle on its left: a rule a policy can copy from what
    its laser sees, where the shorter side of an obstacle near the line only the map shows."""
    fenced = OccupancyGrid(grid.occupied.copy(), grid.origin, grid.resolution)
    right = np.array([math.sin(heading), -math.cos(heading)])
    for xy in obstacles_xy:
        fenced.add_box(np.asarray(xy) + right * reach / 2, heading, (0.01, reach / 2), inflate)
    return fenced


def astar(
    grid: OccupancyGrid, start_xy, goal_xy, escape_cost: float = 20.0
) -> list[np.ndarray] | None:
    """Shortest 8-connected path of world points from start to goal, or None. A goal inside an
    occupied cell is allowed; from a start inside the occupied region (the robot closer to
    something than the inflation, as another driver may leave it) the path first gets out,
    each occupied cell crossed costing `escape_cost` free ones, so it leaves by the nearest
    side instead of through the obstacle; it never enters the region from free space."""
    start, goal = grid.to_cell(start_xy), grid.to_cell(goal_xy)
    rows, cols = grid.occupied.shape
    moves = [
        (-1, 0, 1.0),
        (1, 0, 1.0),
        (0, -1, 1.0),
        (0, 1, 1.0),
        (-1, -1, math.sqrt(2)),
        (-1, 1, math.sqrt(2)),
        (1, -1, math.sqrt(2)),
        (1, 1, math.sqrt(2)),
    ]
    h = lambda cell: math.hypot(cell[0] - goal[0], cell[1] - goal[1])
    best = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    frontier = [(h(start), 0.0, start)]
    while frontier:
        _, cost, cell = heapq.heappop(frontier)
        if cell == goal:
            path = [cell]
            while path[-1] in parent:
                path.append(parent[path[-1]])
            return [grid.to_world(c) for c in reversed(path)]
        if cost > best[cell]:
            continue
        for dr, dc, step in moves:
            nxt = (cell[0] + dr, cell[1] + dc)
            if not (0 <= nxt[0] < rows and 0 <= nxt[1] < cols):
                continue
            if grid.occupied[nxt] and nxt != goal:
                if not grid.occupied[cell]:
                    continue
                step *= escape_cost  # still getting out of where the start was
            new_cost = cost + step
            if new_cost < best.get(nxt, math.inf):
                best[nxt] = new_cost
                parent[nxt] = cell
                heapq.heappush(frontier, (new_cost + h(nxt), new_cost, nxt))
    return None
