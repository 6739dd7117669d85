"""COCO detection files for the pattern dataset: building, splitting, writing atomically."""

from __future__ import annotations

import json
from pathlib import Path

CATEGORY = {"id": 1, "name": "charging_pattern", "supercategory": "marker"}


def coco_document(images: list[dict], annotations: list[dict], info: dict) -> dict:
    """A COCO detection document; annotation ids are renumbered 1.. in image order."""
    anns = []
    for k, ann in enumerate(sorted(annotations, key=lambda a: (a["image_id"], a["bbox"])), 1):
        x, y, w, h = ann["bbox"]
        anns.append({**ann, "id": k, "category_id": CATEGORY["id"], "area": w * h, "iscrowd": 0})
    return dict(
        info=info,
        licenses=[],
        images=sorted(images, key=lambda im: im["id"]),
        annotations=anns,
        categories=[CATEGORY],
    )


def split_ids(num_images: int, val_fraction: float, seed: int) -> set[int]:
    """Which image ids go to validation: a seeded random subset of the given fraction."""
    import numpy as np

    n_val = int(round(val_fraction * num_images))
    return set(np.random.RandomState(seed).permutation(num_images)[:n_val].tolist())


def load_coco(path: Path) -> dict:
    """Read and check a COCO detection file; a clear error when it is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such COCO annotation file")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not JSON: {e}") from e
    missing = [k for k in ("images", "annotations", "categories") if k not in doc]
    if not isinstance(doc, dict) or missing:
        raise ValueError(f"{path} is not a COCO detection file (missing {missing})")
    return doc
