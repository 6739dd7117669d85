"""How well SSDlite's default boxes fit the labelled patterns, by box size.

    .venv/bin/python scripts/anchor_coverage.py --data data/patterns
    .venv/bin/python scripts/anchor_coverage.py --data data/patterns --input-hw 240 320 \
        --anchor-scales 0.06 0.2 0.35 0.5 0.65 0.8 1.0

For every labelled box of a COCO split, the IoU of the default box that fits it best (what
SSD's matcher trains that box's detection from), in the frame's own pixels; prints, per range
of box area, the median of that IoU and the share of boxes with one of >= 0.5, as JSON.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro
from torchvision.models.detection.image_list import ImageList
from torchvision.ops import box_iou

from mani_dock.perception.coco import load_coco
from mani_dock.perception.model import SSD_INPUT_HW, build_model

AREA_BINS = ((0, 50), (50, 150), (150, 400), (400, 1500), (1500, float("inf")))  # px^2


@dataclass
class Args:
    data: Path
    """a gen_dataset folder"""
    split: str = "train"
    input_hw: tuple[int, int] = SSD_INPUT_HW
    anchor_scales: tuple[float, ...] | None = None
    """None: torchvision's"""


def main(args: Args) -> dict:
    coco = load_coco(args.data / "annotations" / f"{args.split}.json")
    image = coco["images"][0]
    frame_w, frame_h = image["width"], image["height"]
    boxes = torch.tensor([a["bbox"] for a in coco["annotations"]], dtype=torch.float32)
    if not len(boxes):
        raise SystemExit(f"{args.data}: no labelled boxes in {args.split}")
    boxes[:, 2:] += boxes[:, :2]
    kwargs: dict = dict(input_hw=list(args.input_hw))
    if args.anchor_scales is not None:
        kwargs["anchor_scales"] = list(args.anchor_scales)
    model = build_model("ssdlite320_mobilenet_v3_large", kwargs).eval()
    h, w = args.input_hw
    x = torch.zeros(1, 3, h, w)
    with torch.no_grad():
        features = list(model.backbone(x).values())
    anchors = model.anchor_generator(ImageList(x, [(h, w)]), features)[0]
    anchors = anchors / torch.tensor([w / frame_w, h / frame_h] * 2)  # to frame pixels
    best = box_iou(boxes, anchors).max(1).values
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    rows = []
    for lo, hi in AREA_BINS:
        m = (area >= lo) & (area < hi)
        if m.any():
            rows.append(
                dict(
                    area_px=[lo, None if hi == float("inf") else hi],
                    boxes=int(m.sum()),
                    median_best_iou=round(float(best[m].median()), 3),
                    share_iou_ge_05=round(float((best[m] >= 0.5).float().mean()), 3),
                )
            )
    summary = dict(
        input_hw=list(args.input_hw),
        anchor_scales=None if args.anchor_scales is None else list(args.anchor_scales),
        anchors=len(anchors),
        by_area=rows,
    )
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
