"""Pattern detectors: a batch of head-camera frames in, at most one pattern box per frame out.

Backends (pick one with `make_detector` or the env's `detector=` kwarg):
- `oracle`: the exact visible box from the segmentation render, optionally with misses and
  box noise to mimic a learned detector;
- `classical`: an OpenCV baseline that finds three dark circles in a row;
- `model`: a fine-tuned torchvision detector checkpoint (see `mani_dock.perception.model`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import torch

from mani_dock.task.scene import PatternSpec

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


@dataclass(frozen=True)
class CircleRowGeometry:
    """Shape ratios of the pattern, from which a circle triplet implies the board's box."""

    board_width_per_spacing: float
    board_height_per_radius: float
    spacing_per_radius: float

    @classmethod
    def of(cls, pattern: PatternSpec) -> CircleRowGeometry:
        return cls(
            pattern.board_width / pattern.circle_spacing,
            pattern.board_height / pattern.circle_radius,
            pattern.circle_spacing / pattern.circle_radius,
        )


class ClassicalDetector:
    """An OpenCV baseline: dark round blobs, then the best triplet of alike, evenly spaced,
    collinear blobs; the board's box is inferred from the triplet. The kind of hand-tuned
    method the paper's introduction compares against."""

    needs = "rgb"

    def __init__(
        self,
        geometry: CircleRowGeometry | None = None,
        block_size: int = 15,
        offset: int = 12,
        min_circularity: float = 0.55,
        min_area: float = 3.0,
    ):
        self.geometry = geometry or CircleRowGeometry.of(PatternSpec())
        self.block_size, self.offset = block_size, offset
        self.min_circularity, self.min_area = min_circularity, min_area

    def seed(self, seed: int) -> None:  # deterministic
        pass

    def _blobs(self, gray: np.ndarray) -> list[tuple[float, float, float]]:
        binary = cv2.adaptiveThreshold(
            gray,
            255,
            cv2.ADAPTIVE_THRESH_MEAN_C,
            cv2.THRESH_BINARY_INV,
            self.block_size,
            self.offset,
        )
        contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        blobs = []
        for c in contours:
            area = cv2.contourArea(c)
            if area < self.min_area:
                continue
            perimeter = cv2.arcLength(c, True)
            if perimeter <= 0 or 4 * math.pi * area / perimeter**2 < self.min_circularity:
                continue
            m = cv2.moments(c)
            blobs.append((m["m10"] / m["m00"], m["m01"] / m["m00"], math.sqrt(area / math.pi)))
        return blobs[:40]

    def detect_one(self, rgb: np.ndarray) -> tuple[bool, np.ndarray, float]:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        blobs = self._blobs(gray)
        g = self.geometry
        best, best_cost = None, math.inf
        for a, b, c in itertools.combinations(sorted(blobs), 3):
            (xa, ya, ra), (xb, yb, rb), (xc, yc, rc) = a, b, c
            radii = np.array([ra, rb, rc])
            if radii.max() > 1.6 * radii.min():
                continue
            span = math.hypot(xc - xa, yc - ya)
            r = radii.mean()
            spacing = span / 2
            if not 0.6 * g.spacing_per_radius < spacing / r < 1.6 * g.spacing_per_radius:
                continue
            mid_err = math.hypot(xb - (xa + xc) / 2, yb - (ya + yc) / 2) / spacing
            if mid_err > 0.25:
                continue
            cost = mid_err + abs(math.log(spacing / r / g.spacing_per_radius)) + np.std(radii) / r
            if cost < best_cost:
                best, best_cost = (xa, ya, xc, yc, r, spacing), cost
        if best is None:
            return False, np.zeros(4, np.float32), 0.0
        xa, ya, xc, yc, r, spacing = best
        cx, cy = (xa + xc) / 2, (ya + yc) / 2
        ux, uy = (xc - xa) / (2 * spacing), (yc - ya) / (2 * spacing)
        half_w = spacing * g.board_width_per_spacing / 2
        half_h = r * g.board_height_per_radius / 2
        corners = np.array(
            [
                [cx + sx * half_w * ux - sy * half_h * uy, cy + sx * half_w * uy + sy * half_h * ux]
                for sx in (-1, 1)
                for sy in (-1, 1)
            ]
        )
        h, w = gray.shape
        x0, y0 = np.clip(corners.min(0), 0, [w, h])
        x1, y1 = np.clip(corners.max(0), 0, [w, h])
        # a pattern is a dark row on a bright board: check the contrast around the circles
        board = gray[int(y0) : int(math.ceil(y1)), int(x0) : int(math.ceil(x1))]
        if board.size == 0 or float(np.percentile(board, 75)) - float(board.min()) < 40:
            return False, np.zeros(4, np.float32), 0.0
        return True, np.array([x0, y0, x1, y1], np.float32), float(math.exp(-best_cost))

    def __call__(self, frame: CameraFrame) -> Detections:
        rgb = frame.rgb.cpu().numpy()
        results = [self.detect_one(img) for img in rgb]
        device = frame.rgb.device
        return Detections(
            torch.tensor([r[0] for r in results], device=device),
            torch.as_tensor(np.stack([r[1] for r in results]), device=device),
            torch.tensor([r[2] for r in results], device=device, dtype=torch.float32),
        )


def make_detector(name: str | PatternDetector, **kwargs) -> PatternDetector:
    """Build a detector backend by name: "oracle", "classical" or "model" (`checkpoint`, by
    default the repository's models/detector.pt)."""
    if not isinstance(name, str):
        return name
    if name == "oracle":
        return OracleDetector(**kwargs)
    if name == "classical":
        return ClassicalDetector(**kwargs)
    if name == "model":
        from mani_dock.paths import SHIPPED_DETECTOR
        from mani_dock.perception.model import ModelDetector

        checkpoint = Path(kwargs.pop("checkpoint", SHIPPED_DETECTOR))
        if not checkpoint.is_file():
            raise ValueError(
                f"detector='model': no checkpoint at {checkpoint}; pass "
                "detector_kwargs=dict(checkpoint=PATH) (a checkout ships models/detector.pt)"
            )
        return ModelDetector(checkpoint, **kwargs)
    raise ValueError(f"detector={name!r} is not one of 'oracle', 'classical', 'model', 'none'")
