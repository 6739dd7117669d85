import numpy as np

from mani_dock.planning import OccupancyGrid, astar, fence_beside


def test_astar_goes_around_a_box():
    grid = OccupancyGrid.empty((-2.0, -2.0), (2.0, 2.0), resolution=0.05)
    grid.add_box((0.0, 0.0), 0.0, (0.2, 1.0), inflate=0.3)
    path = astar(grid, (-1.5, 0.0), (1.5, 0.0))
    assert path is not None
    pts = np.array(path)
    assert np.allclose(pts[0], (-1.5, 0.0), atol=0.05) and np.allclose(
        pts[-1], (1.5, 0.0), atol=0.05
    )
    # every point keeps out of the inflated box
    gap = np.hypot(np.maximum(np.abs(pts[:, 0]) - 0.2, 0), np.maximum(np.abs(pts[:, 1]) - 1.0, 0))
    assert gap.min() > 0.3 - 0.05


def test_astar_reports_no_path():
    grid = OccupancyGrid.empty((-2.0, -2.0), (2.0, 2.0), resolution=0.1)
    grid.add_box((0.0, 0.0), 0.0, (0.1, 3.0), inflate=0.1)  # a wall across the room
    assert astar(grid, (-1.5, 0.0), (1.5, 0.0)) is None


def test_rotated_box_and_walls():
    grid = OccupancyGrid.empty((0.0, 0.0), (4.0, 4.0), resolution=0.1)
    grid.add_walls((0.0, 0.0), (4.0, 4.0), inflate=0.3)
    assert grid.occupied[grid.to_cell((0.1, 2.0))] and not grid.occupied[grid.to_cell((2.0, 2.0))]
    grid.add_box((2.0, 2.0), np.pi / 4, (1.0, 0.05), inflate=0.0)
    assert grid.occupied[grid.to_cell((2.5, 2.5))] and not grid.occupied[grid.to_cell((2.5, 1.5))]


def _side(path, obstacle, ahead) -> float:
    """> 0: the path's point nearest the obstacle lies left of the driving direction."""
    pts = np.array(path)
    d = pts[np.argmin(np.linalg.norm(pts - obstacle, axis=1))] - obstacle
    return ahead[0] * d[1] - ahead[1] * d[0]


def test_fence_makes_the_path_pass_obstacles_on_their_left():
    """An obstacle just left of the straight line: the shortest path passes it on its right,
    the fenced one on its left, whichever way the robot drives."""
    for heading, obstacle in ((0.0, (0.0, 0.05)), (np.pi, (0.0, -0.05))):
        grid = OccupancyGrid.empty((-2.0, -2.0), (2.0, 2.0), resolution=0.05)
        grid.add_box(obstacle, 0.0, (0.15, 0.15), inflate=0.3)
        ahead = np.array([np.cos(heading), np.sin(heading)])
        start, goal = -1.5 * ahead, 1.5 * ahead
        assert _side(astar(grid, start, goal), obstacle, ahead) < 0
        fenced = fence_beside(grid, [obstacle], heading, inflate=0.3)
        assert _side(astar(fenced, start, goal), obstacle, ahead) > 0
        assert not grid.occupied[grid.to_cell(obstacle - 1.0 * np.array([-ahead[1], ahead[0]]))]


def test_a_start_too_close_to_an_obstacle_gets_out_by_the_near_side():
    grid = OccupancyGrid.empty((-2.0, -2.0), (2.0, 2.0), resolution=0.05)
    grid.add_box((0.0, 0.0), 0.0, (0.2, 0.2), inflate=0.5)
    start = (0.45, 0.0)  # 0.25 m from the box's right face, deep in its inflation
    assert astar(grid, start, (-1.5, 0.0), escape_cost=1e9) is not None  # out, then round
    path = np.array(astar(grid, start, (-1.5, 0.0)))
    inside = np.array([grid.occupied[grid.to_cell(p)] for p in path])
    first_free = int(np.argmin(inside))
    assert not inside[first_free:].any()  # once out it stays out
    assert first_free <= 7  # the nearest way out (0.25 m), not the 0.9 m through the box
    core = (np.abs(path[:, 0]) <= 0.2) & (np.abs(path[:, 1]) <= 0.2)
    assert not core.any()


def test_segment_free_sees_a_thin_box_across_the_line():
    grid = OccupancyGrid.empty((-2.0, -2.0), (2.0, 2.0), resolution=0.05)
    grid.add_box((0.0, 0.0), 0.0, (0.01, 0.5), inflate=0.0)  # one cell thick
    assert not grid.segment_free((-1.0, 0.0), (1.0, 0.0))
    assert not grid.segment_free((-1.0, -0.3), (1.0, 0.3))  # crossing it at a slant
    assert grid.segment_free((-1.0, 0.8), (1.0, 0.8))  # passing beyond its end
