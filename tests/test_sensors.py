import math

import numpy as np
import pytest
import torch

from mani_dock.task.sensors import (
    HeadCameraSpec,
    LidarSpec,
    beam_pixel_lookup,
    resample_beams,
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


def test_beam_lookup_covers_every_beam_in_order():
    spec = LidarSpec(beams=90, fov_deg=180)
    camera, pixel, weight = beam_pixel_lookup(spec)
    assert camera.min() == 0 and camera.max() == spec.num_cameras - 1
    assert (pixel >= 0).all() and (pixel + 1 < spec.pixels_per_camera).all()
    assert ((weight >= 0) & (weight <= 1)).all()
    # reconstruct each beam's angle from its pixel coordinate
    u = pixel + weight + 0.5
    angle = spec.camera_yaws()[camera] - np.arctan((u - spec.pixels_per_camera / 2) / spec.focal_px)
    error = np.abs(angle - spec.beam_angles())
    # beams beyond the outermost pixel centres (the scan's two ends) take the edge pixel
    inner = (pixel > 0) & (pixel < spec.pixels_per_camera - 2)
    assert error[inner].max() < 1e-6
    assert np.degrees(error.max()) < 0.2


def test_resample_flat_wall_matches_geometry():
    """A wall 2 m ahead of every camera: pixel ranges 2/cos(pixel angle), beams 2/cos(local)."""
    spec = LidarSpec(beams=90, fov_deg=180, max_range=8.0)
    w = spec.pixels_per_camera
    u = np.arange(w) + 0.5
    local = np.arctan((u - w / 2) / spec.focal_px)
    pixel_ranges = torch.tensor(2.0 / np.cos(local), dtype=torch.float32).repeat(
        1, spec.num_cameras, 1
    )
    camera, pixel, weight = (torch.as_tensor(a) for a in beam_pixel_lookup(spec))
    ranges = resample_beams(
        pixel_ranges, camera, pixel, weight.float(), spec.min_range, spec.max_range
    )
    beam_local = spec.beam_angles() - spec.camera_yaws()[camera.numpy()]
    expected = np.minimum(2.0 / np.cos(beam_local), spec.max_range)
    assert np.abs(ranges[0].numpy() - expected).max() < 0.01


def test_no_return_reads_max_range():
    spec = LidarSpec(beams=10, fov_deg=90, max_range=5.0)
    camera, pixel, weight = (torch.as_tensor(a) for a in beam_pixel_lookup(spec))
    pixel_ranges = strip_ranges(torch.zeros(1, 1, spec.pixels_per_camera, 3, dtype=torch.int16))
    ranges = resample_beams(
        pixel_ranges, camera, pixel, weight.float(), spec.min_range, spec.max_range
    )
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
