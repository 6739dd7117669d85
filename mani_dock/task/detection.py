"""What the task asks of a pattern detector, and the one detector it has itself.

A detector takes a batch of head-camera frames (`CameraFrame`) and returns at most one pattern
box per frame (`Detections`). The task builds one by name (`make_detector`, the env's
``detector=`` kwarg):
- ``oracle`` (here): the exact visible box from the segmentation render, optionally with misses
  and box noise to mimic a learned detector;
- ``classical`` and ``model``: the backends of `mani_dock.perception` (an OpenCV baseline, a
  fine-tuned torchvision detector), which register themselves when ``mani_dock`` is imported
  (`register_detector`), so the task does not depend on perception.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch

DETECTION_DIM = 6  # found, cx/W, cy/H, w/W, h/H, score


@dataclass
class Detections:
    """One best box per frame. `boxes` are (x0, y0, x1, y1) pixels; meaningless where not found."""

    found: torch.Tensor  # (N,) bool
    boxes: torch.Tensor  # (N, 4) float
    scores: torch.Tensor  # (N,) float

    @property
    def centers(self) -> torch.Tensor:
        return (self.boxes[:, :2] + self.boxes[:, 2:]) / 2

    @property
    def areas(self) -> torch.Tensor:
        wh = (self.boxes[:, 2:] - self.boxes[:, :2]).clamp_min(0)
        return wh[:, 0] * wh[:, 1]

    def to_vector(self, width: int, height: int) -> torch.Tensor:
        """(N, 6) `[found, cx/W, cy/H, w/W, h/H, score]`, all zeros where nothing was found."""
        size = torch.tensor([width, height], device=self.boxes.device, dtype=torch.float32)
        wh = (self.boxes[:, 2:] - self.boxes[:, :2]).clamp_min(0)
        vec = torch.cat(
            [self.found[:, None].float(), self.centers / size, wh / size, self.scores[:, None]], 1
        )
        return vec * self.found[:, None]

    @classmethod
    def none(cls, n: int, device) -> Detections:
        return cls(
            torch.zeros(n, dtype=torch.bool, device=device),
            torch.zeros(n, 4, device=device),
            torch.zeros(n, device=device),
        )


@dataclass
class CameraFrame:
    """What a detector may read of one batched head-camera frame."""

    rgb: torch.Tensor | None = None  # (N, H, W, 3) uint8
    segmentation: torch.Tensor | None = None  # (N, H, W, 1) int, per-scene actor ids
    pattern_ids: torch.Tensor | None = None  # (N,) segmentation id of each env's pattern


class PatternDetector(Protocol):
    needs: str  # the texture the detector reads: "rgb" or "segmentation"

    def __call__(self, frame: CameraFrame) -> Detections: ...

    def seed(self, seed: int) -> None: ...


def mask_boxes(mask: torch.Tensor) -> Detections:
    """(N, H, W) bool -> tight pixel boxes (x1, y1 exclusive) around each mask, score 1."""
    n, h, w = mask.shape
    cols, rows = mask.any(1), mask.any(2)
    found = cols.any(1)
    xs = torch.arange(w, device=mask.device)
    ys = torch.arange(h, device=mask.device)
    big = torch.iinfo(torch.int64).max
    x0 = torch.where(cols, xs, big).min(1).values
    x1 = torch.where(cols, xs, -1).max(1).values + 1
    y0 = torch.where(rows, ys, big).min(1).values
    y1 = torch.where(rows, ys, -1).max(1).values + 1
    boxes = torch.stack([x0, y0, x1, y1], 1).float() * found[:, None]
    return Detections(found, boxes, found.float())


class OracleDetector:
    """The pattern's visible box from the segmentation render: ground truth, no learning.

    `miss_rate` drops a found box with that probability; `box_noise` jitters each box edge by a
    normal of that many box sizes. Both draw from the detector's own seeded generator.
    """

    needs = "segmentation"

    def __init__(self, miss_rate: float = 0.0, box_noise: float = 0.0, min_pixels: int = 4):
        if not 0.0 <= miss_rate <= 1.0:
            raise ValueError(f"miss_rate must be in [0, 1], got {miss_rate}")
        if box_noise < 0:
            raise ValueError(f"box_noise must be >= 0, got {box_noise}")
        self.miss_rate, self.box_noise, self.min_pixels = miss_rate, box_noise, min_pixels
        self._generator: torch.Generator | None = None
        self._seed = 0

    def seed(self, seed: int) -> None:
        self._seed = int(seed)
        self._generator = None  # made lazily on the frames' device

    def __call__(self, frame: CameraFrame) -> Detections:
        seg = frame.segmentation[..., 0]
        mask = seg == frame.pattern_ids.to(seg.dtype)[:, None, None]
        det = mask_boxes(mask)
        det.found &= mask.flatten(1).sum(1) >= self.min_pixels
        if self.miss_rate > 0 or self.box_noise > 0:
            device = det.boxes.device
            if self._generator is None or self._generator.device != device:
                self._generator = torch.Generator(device=device).manual_seed(self._seed)
            g = self._generator
            if self.miss_rate > 0:
                det.found &= (
                    torch.rand(det.found.shape, generator=g, device=device) >= self.miss_rate
                )
            if self.box_noise > 0:
                wh = (det.boxes[:, 2:] - det.boxes[:, :2]).repeat(1, 2)
                noise = torch.randn(det.boxes.shape, generator=g, device=device)
                det.boxes = det.boxes + noise * self.box_noise * wh
                det.boxes[:, 2:] = torch.maximum(det.boxes[:, 2:], det.boxes[:, :2] + 1)
        det.boxes = det.boxes * det.found[:, None]
        det.scores = det.found.float()
        return det


# name -> factory(**kwargs) of each backend (`register_detector`)
_BACKENDS: dict[str, Callable[..., PatternDetector]] = {"oracle": OracleDetector}


def register_detector(name: str, factory: Callable[..., PatternDetector]) -> None:
    """Make `factory(**detector_kwargs)` the backend `detector=name` builds."""
    if name in ("none", "oracle"):
        raise ValueError(f"detector name {name!r} is the task's own")
    _BACKENDS[name] = factory


def make_detector(name: str | PatternDetector, **kwargs) -> PatternDetector:
    """Build a detector backend by name ("oracle", or one registered: "classical", "model");
    a detector object is returned as it is."""
    if not isinstance(name, str):
        return name
    if name not in _BACKENDS:
        known = ", ".join(repr(n) for n in [*_BACKENDS, "none"])
        raise ValueError(f"detector={name!r} is not one of {known}")
    return _BACKENDS[name](**kwargs)
