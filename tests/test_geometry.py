import math

import pytest
import torch

from mani_dock.task import geometry


def test_wrap_angle_range_and_identity():
    a = torch.linspace(-10, 10, 101)
    w = geometry.wrap_angle(a)
    assert (w >= -math.pi).all() and (w < math.pi).all()
    assert torch.allclose(torch.cos(w), torch.cos(a), atol=1e-5)


def test_yaw_to_quat_rotates_x_axis():
    q = geometry.yaw_to_quat(torch.tensor([math.pi / 2]))
    assert torch.allclose(q, torch.tensor([[math.sqrt(0.5), 0, 0, math.sqrt(0.5)]]), atol=1e-6)


def test_point_segment_distance():
    a, b = torch.tensor([0.0, 0.0]), torch.tensor([2.0, 0.0])
    p = torch.tensor([[1.0, 1.0], [-1.0, 0.0], [3.0, 4.0]])
    d = geometry.point_segment_distance(p, a, b)
    assert torch.allclose(d, torch.tensor([1.0, 1.0, math.sqrt(17)]))


def test_world_to_robot():
    pose = torch.tensor([[1.0, 1.0, math.pi / 2]])
    local = geometry.world_to_robot(torch.tensor([[1.0, 3.0]]), pose)
    assert torch.allclose(local, torch.tensor([[2.0, 0.0]]), atol=1e-6)


def test_dock_errors():
    d, h = geometry.dock_errors(
        torch.tensor([[0.03, 0.04]]), torch.tensor([0.1]), torch.zeros(2), 0.0
    )
    assert torch.allclose(d, torch.tensor([0.05])) and torch.allclose(h, torch.tensor([0.1]))


def test_sample_start_poses_respects_ranges_and_room():
    torch.manual_seed(0)
    n = 500
    docked = torch.tensor([-0.38, 0.0])
    room_min = torch.tensor([[-8.0, -4.0]]).expand(n, 2)
    room_max = torch.tensor([[0.0, 4.0]]).expand(n, 2)
    xy, yaw = geometry.sample_start_poses(
        docked, room_min, room_max, (1.0, 4.0), (-0.7, 0.7), (-0.5, 0.5), margin=0.4
    )
    dist = torch.linalg.norm(xy - docked, dim=1)
    assert (dist >= 1.0 - 1e-5).all() and (dist <= 4.0 + 1e-5).all()
    assert (xy >= room_min + 0.4 - 1e-6).all() and (xy <= room_max - 0.4 + 1e-6).all()
    facing = torch.atan2(docked[1] - xy[:, 1], docked[0] - xy[:, 0])
    offset = geometry.wrap_angle(yaw - facing)
    assert offset.abs().max() <= 0.5 + 1e-5
    assert offset.abs().max() > 0.4  # the full range is used


def test_place_clear_of_picks_first_clear_candidate():
    candidates = torch.tensor([[[0.0, 0.0], [1.2, 0.0], [3.0, 0.0]]])
    keep = torch.tensor([[[0.0, 0.0]]])
    xy, found, idx = geometry.place_clear_of(
        candidates, torch.tensor([0.5]), keep, torch.tensor([[0.6]])
    )
    assert found.item() and idx.item() == 1 and torch.equal(xy, torch.tensor([[1.2, 0.0]]))
    # a corridor from x = -1 to 1.5 (plus 1 m and the radius) rules out the second candidate too
    seg = (torch.tensor([[-1.0, 0.0]]), torch.tensor([[1.5, 0.0]]))
    xy, found, idx = geometry.place_clear_of(
        candidates, torch.tensor([0.5]), keep, torch.tensor([[0.6]]), seg, 1.0
    )
    assert found.item() and idx.item() == 2
    # empty slots (radius < 0) never block
    _, found, idx = geometry.place_clear_of(
        candidates, torch.tensor([0.5]), keep, torch.tensor([[-1.0]])
    )
    assert found.item() and idx.item() == 0


@pytest.mark.parametrize("n_blocked", [3])
def test_place_clear_of_reports_not_found(n_blocked):
    candidates = torch.zeros(1, n_blocked, 2)
    _, found, _ = geometry.place_clear_of(
        candidates, torch.tensor([0.5]), torch.zeros(1, 1, 2), torch.tensor([[1.0]])
    )
    assert not found.item()


def test_nearest_point_on_a_rotated_box():
    centre, half = torch.tensor([[1.0, 1.0]] * 3), torch.tensor([[0.5, 0.25]] * 3)
    yaw = torch.tensor([0.0, math.pi / 2, 0.0])
    points = torch.tensor([[3.0, 1.0], [1.0, 3.0], [1.1, 0.9]])
    near = geometry.nearest_point_on_box(points, centre, yaw, half)
    # the long side along x; turned a quarter, along y; a point inside is its own nearest
    assert torch.allclose(near, torch.tensor([[1.5, 1.0], [1.0, 1.5], [1.1, 0.9]]), atol=1e-6)


def test_an_obstacle_row_fits_its_path_with_every_gap_kept():
    torch.manual_seed(0)
    radii = 0.1 + 0.27 * torch.rand(200, 2)
    need = geometry.obstacle_row_length(radii, start_gap=0.45, end_gap=1.41, gap=0.06)
    assert torch.allclose(need, 0.45 + 1.41 + 2 * radii.sum(1) + 0.06)
    length = need + 1.5 * torch.rand(200)
    along = geometry.obstacle_row_offsets(
        length, radii, 0.45, 1.41, 0.06, uniform=torch.rand(200, 3)
    )
    assert (along[:, 0] - radii[:, 0] >= 0.45 - 1e-5).all()
    assert (along[:, 1] - along[:, 0] >= radii.sum(1) + 0.06 - 1e-5).all()
    assert (length - along[:, 1] - radii[:, 1] >= 1.41 - 1e-5).all()
    # the slack is shared out: rows sit anywhere, not always packed at one end
    assert (along[:, 0] - radii[:, 0] - 0.45).max() > 0.5
    # an exactly long enough path packs the row
    tight = geometry.obstacle_row_offsets(need, radii, 0.45, 1.41, 0.06, torch.rand(200, 3))
    assert torch.allclose(tight[:, 0], 0.45 + radii[:, 0], atol=1e-5)


def test_start_poses_keep_each_envs_minimum_distance():
    torch.manual_seed(1)
    n = 300
    docked = torch.tensor([-0.38, 0.0])
    room_min = torch.tensor([[-8.0, -4.0]]).expand(n, 2)
    room_max = torch.tensor([[0.0, 4.0]]).expand(n, 2)
    least = torch.linspace(1.0, 3.5, n)
    xy, _ = geometry.sample_start_poses(
        docked, room_min, room_max, (1.0, 4.0), (-0.7, 0.7), (-0.5, 0.5), 0.4, min_distance=least
    )
    dist = torch.linalg.norm(xy - docked, dim=1)
    assert (dist >= least - 1e-5).all() and (dist <= 4.0 + 1e-5).all()
