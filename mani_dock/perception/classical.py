"""The classical baseline detector: OpenCV finds three dark circles in a row."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from mani_dock.task.detection import CameraFrame, Detections
from mani_dock.task.scene import PatternSpec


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
