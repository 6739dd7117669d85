import numpy as np

from mani_dock.planning import OccupancyGrid, astar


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
