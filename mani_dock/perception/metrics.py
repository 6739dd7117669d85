"""COCO mAP of a detector with pycocotools, the field's reference implementation."""

from __future__ import annotations

import contextlib
import io
import time

import torch
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
from torchvision.ops import box_iou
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


def area_bands(edges: list[float]) -> dict[str, list[float]]:
    """Box-area bands (px²) from their edges: [150, 600] -> <150, 150-600, >=600."""
    if not edges or list(edges) != sorted(edges) or edges[0] <= 0 or len(set(edges)) < len(edges):
        raise ValueError(f"area band edges must be positive and increasing, got {list(edges)}")
    names = [f"<{edges[0]:g}"]
    names += [f"{a:g}-{b:g}" for a, b in zip(edges[:-1], edges[1:], strict=False)]
    names += [f">={edges[-1]:g}"]
    bounds = [0.0, *edges, 1e10]
    return {name: [bounds[i], bounds[i + 1]] for i, name in enumerate(names)}


def map50_by_area(
    annotation_file, detections: list[dict], bands: dict[str, list[float]]
) -> dict[str, dict]:
    """mAP@.5 of the ground-truth boxes in each area band (`area_bands`) and how many there are:
    pycocotools' area ranges set to ours (its own small/medium/large suit 640-px photos)."""
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(annotation_file))
        counts = {name: 0 for name in bands}
        for ann in gt.dataset["annotations"]:
            for name, (lo, hi) in bands.items():
                counts[name] += lo <= ann["area"] < hi
        if not detections:
            return {name: dict(map50=0.0, boxes=counts[name]) for name in bands}
        ev = COCOeval(gt, gt.loadRes(detections), iouType="bbox")
        ev.params.areaRng = [[0.0, 1e10], *bands.values()]
        ev.params.areaRngLbl = ["all", *bands]
        ev.evaluate()
        ev.accumulate()
    # precision[iou, recall, class, area, max_dets] at IoU 0.5 and the most detections
    precision = ev.eval["precision"][0, :, :, :, -1]
    out = {}
    for a, name in enumerate(bands, start=1):
        p = precision[..., a]
        out[name] = dict(
            map50=float(p[p > -1].mean()) if (p > -1).any() else None, boxes=counts[name]
        )
    return out


def _xyxy(boxes: list[list[float]]) -> torch.Tensor:
    t = torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4)
    return torch.cat([t[:, :2], t[:, :2] + t[:, 2:]], 1)


def match_detections(
    labelled: list[dict], detections: list[dict], iou: float = 0.5
) -> tuple[list[bool], list[float]]:
    """COCO boxes (x, y, w, h) of one image, matched greedily by score as mAP does: each
    detection takes the unmatched labelled box it overlaps most, if by >= `iou`. Returns which
    labelled boxes were found, and the best IoU of each detection left unmatched."""
    taken = torch.zeros(len(labelled), dtype=torch.bool)
    if not detections:
        return taken.tolist(), []
    ious = box_iou(_xyxy([d["bbox"] for d in detections]), _xyxy([g["bbox"] for g in labelled]))
    unmatched = []
    for k in sorted(range(len(detections)), key=lambda k: -detections[k]["score"]):
        row = ious[k].clone()
        best = float(row.max()) if row.numel() else 0.0
        row[taken] = -1.0  # each labelled box is found once; a second box on it is a false alarm
        if row.numel() and float(row.max()) >= iou:
            taken[int(row.argmax())] = True
        else:
            unmatched.append(best)
    return taken.tolist(), unmatched
