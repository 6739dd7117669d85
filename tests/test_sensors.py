import math

import numpy as np
import pytest
import torch

from mani_dock.task.sensors import (
    HeadCameraSpec,
    LidarSpec,
    beam_sector_pixels,
    pool_beams,
    strip_ranges,
)


def test_head_camera_fov_is_horizontal():
    spec = HeadCameraSpec(128, 96, 60.0)
    assert math.isclose(2 * math.atan((spec.width / 2) / spec.focal_px), math.radians(60))
    assert spec.fovy < math.radians(60)


@pytest.mark.parametrize("fov,cams", [(90, 1), (180, 2), (270, 3), (360, 3)])
def test_lidar_camera_split(fov, cams):
    spec = LidarSpec(beams=91, fov_deg=fov)
    assert spec.num_cameras == cams
    assert math.degrees(spec.camera_fov) <= 120 + 1e-9


def test_pooled_flat_wall_reads_the_nearest_point_of_each_sector():
    """A wall 2 m ahead of every camera: each beam reads 2 / cos of its sector's smallest
    angle off the camera's axis."""
    spec = LidarSpec(beams=90, fov_deg=180, max_range=8.0)
    w = spec.pixels_per_camera
    local = np.arctan((np.arange(w) + 0.5 - w / 2) / spec.focal_px)
    pixel_ranges = torch.tensor(2.0 / np.cos(local), dtype=torch.float32).repeat(
        1, spec.num_cameras, 1
    )
    sectors = beam_sector_pixels(spec)
    ranges = pool_beams(pixel_ranges, torch.as_tensor(sectors), spec.min_range, spec.max_range)
    expected = (2.0 / np.cos(np.tile(local, spec.num_cameras)))[sectors].min(1)
    assert np.abs(ranges[0].numpy() - expected).max() < 1e-5
    assert (ranges[0].numpy() >= 2.0 - 1e-5).all()


def test_no_return_reads_max_range():
    spec = LidarSpec(beams=10, fov_deg=90, max_range=5.0)
    pixel_ranges = strip_ranges(torch.zeros(1, 1, spec.pixels_per_camera, 3, dtype=torch.int16))
    sectors = torch.as_tensor(beam_sector_pixels(spec))
    ranges = pool_beams(pixel_ranges, sectors, spec.min_range, spec.max_range)
    assert torch.all(ranges == 5.0)


@pytest.mark.parametrize(
    "kwargs,word",
    [
        (dict(beams=1), "lidar_beams"),
        (dict(fov_deg=0), "lidar_fov_deg"),
        (dict(max_range=-1), "min_range"),
    ],
)
def test_lidar_spec_rejects_bad_values(kwargs, word):
    with pytest.raises(ValueError, match=word):
        LidarSpec(**kwargs)


@pytest.mark.parametrize("fov,beams", [(180, 90), (360, 120), (90, 10), (180, 400)])
def test_beam_sectors_tile_the_scan(fov, beams):
    """Each beam's sector holds the pixels within half a beam spacing of its ray (at least the
    nearest), and every pixel inside the scan belongs to some beam."""
    spec = LidarSpec(beams=beams, fov_deg=fov)
    sectors = beam_sector_pixels(spec)
    flat = spec.pixel_angles().reshape(-1)
    assert sectors.shape[0] == beams
    offset = flat[sectors] - spec.beam_angles()[:, None]
    if fov >= 360:
        offset = (offset + np.pi) % (2 * np.pi) - np.pi
    nearest = np.abs(flat[None, :] - spec.beam_angles()[:, None]).min(1) if fov < 360 else 0
    limit = np.maximum(spec.beam_spacing() / 2, nearest)
    assert (np.abs(offset) <= limit[..., None] + 1e-9).all()
    covered = np.zeros(flat.size, bool)
    covered[sectors.reshape(-1)] = True
    half = np.radians(fov) / 2 - spec.beam_spacing() / 2 if fov < 360 else np.inf
    assert covered[np.abs(flat) <= half].all()


def test_min_pooling_sees_a_leg_between_beam_rays():
    """A 4 cm post 3 m away, centred between two beam rays: the pixels nearest the two rays
    miss it, the pooled beams read its distance."""
    spec = LidarSpec(beams=90, fov_deg=180, max_range=8.0)
    angles = spec.pixel_angles()
    between = (spec.beam_angles()[44] + spec.beam_angles()[45]) / 2
    on_post = np.abs(np.sin(angles - between)) * 3.0 < 0.02
    assert on_post.any()
    pixel_ranges = torch.tensor(np.where(on_post, 3.0, 6.0), dtype=torch.float32)[None]
    pooled = pool_beams(
        pixel_ranges, torch.as_tensor(beam_sector_pixels(spec)), spec.min_range, spec.max_range
    )[0]
    flat = angles.reshape(-1)
    for beam in (44, 45):  # a scan read along the rays only would see the background there
        assert not on_post.reshape(-1)[np.abs(flat - spec.beam_angles()[beam]).argmin()]
    assert pooled.min() == pytest.approx(3.0) and (pooled < 5.9).sum() <= 2
    assert torch.all(pooled[:40] == 6.0)  # away from the post, the background
