"""COCO mAP of a detector with pycocotools, the field's reference implementation."""

from __future__ import annotations

import contextlib
import io
import time

import torch
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
from tqdm import tqdm


@torch.inference_mode()
def predict(model, dataset, device, image_ids: set[int] | None = None, progress: bool = True):
    """COCO-format detections (all boxes, all scores) and the seconds spent in the model."""
    model.eval().to(device)
    results, seconds = [], 0.0
    for image, target in tqdm(dataset, desc="eval", unit="img", disable=not progress, leave=False):
        if image_ids is not None and target["image_id"] not in image_ids:
            continue
        t0 = time.perf_counter()
        out = model([image.to(device)])[0]
        seconds += time.perf_counter() - t0
        for box, score, label in zip(
            out["boxes"].tolist(), out["scores"].tolist(), out["labels"].tolist(), strict=True
        ):
            x0, y0, x1, y1 = box
            results.append(
                dict(
                    image_id=target["image_id"],
                    category_id=int(label),
                    bbox=[x0, y0, x1 - x0, y1 - y0],
                    score=score,
                )
            )
    return results, seconds


def coco_map(
    annotation_file, detections: list[dict], image_ids: list[int] | None = None
) -> dict[str, float]:
    """mAP@[.5:.95] and mAP@.5 of `detections` against the ground truth file."""
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(annotation_file))
        if not detections:
            return dict(map=0.0, map50=0.0)
        dt = gt.loadRes(detections)
        ev = COCOeval(gt, dt, iouType="bbox")
        if image_ids is not None:
            ev.params.imgIds = sorted(image_ids)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return dict(map=float(ev.stats[0]), map50=float(ev.stats[1]))
