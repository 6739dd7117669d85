"""Where a detector's mAP goes: the patterns it misses and the boxes it finds that are none.

    .venv/bin/python scripts/detector_errors.py --checkpoint models/detector.pt \
        --data data/patterns_val --split train [--ignore-hidden]

At `--score-threshold`, detections are matched to the labelled patterns greedily by score
(IoU >= 0.5, as mAP@0.5 does). Prints counts of the misses by box area and by visible fraction,
and of the false alarms by what they overlap; with `--ignore-hidden`, it also renders the
generator's scenes again and gives mAP@0.5 with the patterns it left unlabelled (less visible
than its `min_visible_fraction`, or thinner than `min_box_px`) as COCO ignore regions, so a
detection of one counts neither way. Last line: JSON (also written to `--results`).
"""

from __future__ import annotations

import json
import tempfile
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

from mani_dock.gen_dataset import GENERATOR_VERSION, Generate, arranged_scenes
from mani_dock.perception.coco import load_coco
from mani_dock.perception.data import PatternDataset
from mani_dock.perception.dataset_scene import is_labelled
from mani_dock.perception.metrics import coco_map, match_detections, predict
from mani_dock.perception.model import load_checkpoint
from mani_dock.runs import write_json_atomic


@dataclass
class Args:
    checkpoint: Path
    data: Path
    """dataset folder made by gen_dataset"""
    split: str = "val"
    score_threshold: float = 0.5
    area_edges: tuple[float, float] = (50.0, 150.0)
    """px² edges of the miss counts by box area"""
    ignore_hidden: bool = False
    """render the scenes again for the patterns the generator left unlabelled"""
    results: Path | None = None


def hidden_patterns(data: Path, labelled: dict[int, list[dict]]) -> list[dict]:
    """The patterns the generator of `data` rendered but did not label, as COCO ignore regions.
    Checks on the way that the same generator remakes every labelled box."""
    options = json.loads((data / "generator.json").read_text())
    if options.pop("generator_version") != GENERATOR_VERSION:
        raise SystemExit(f"{data} was made by another generator version: cannot remake it")
    args = Generate(out=data, **options)
    hidden = []
    for i, scene in arranged_scenes(args, sorted(labelled)):
        _, patterns = scene.render_patterns()
        kept = [p for p in patterns if is_labelled(p, args.min_visible_fraction, args.min_box_px)]
        remade = sorted(tuple(round(v, 2) for v in p["bbox"]) for p in kept)
        if remade != sorted(tuple(a["bbox"]) for a in labelled[i]):
            raise SystemExit(f"image {i}: the generator does not remake its labels")
        hidden += [dict(image_id=i, bbox=p["bbox"]) for p in patterns if p not in kept]
    return hidden


def main(args: Args) -> dict:
    model, _ = load_checkpoint(args.checkpoint)
    dataset = PatternDataset(args.data, args.split)
    doc = load_coco(dataset.annotation_file)
    torch.set_num_threads(1)
    detections, _ = predict(model, dataset, torch.device("cpu"))
    gts, dets = defaultdict(list), defaultdict(list)
    for a in doc["annotations"]:
        gts[a["image_id"]].append(a)
    for d in detections:
        if d["score"] >= args.score_threshold:
            dets[d["image_id"]].append(d)
    lo, hi = args.area_edges
    missed = dict(total=0, area={f"<{lo:g}": 0, f"{lo:g}-{hi:g}": 0, f">={hi:g}": 0})
    missed["visible_under_0.6"] = 0
    false_alarms = dict(total=0, near_a_pattern=0)  # IoU 0.1-0.5: a loose box or a duplicate
    for image in doc["images"]:
        g = gts[image["id"]]
        found, unmatched = match_detections(g, dets[image["id"]])
        for ann, ok in zip(g, found, strict=True):
            if ok:
                continue
            missed["total"] += 1
            a = ann["area"]
            band = f"<{lo:g}" if a < lo else (f"{lo:g}-{hi:g}" if a < hi else f">={hi:g}")
            missed["area"][band] += 1
            missed["visible_under_0.6"] += ann.get("visible_fraction", 1.0) < 0.6
        false_alarms["total"] += len(unmatched)
        false_alarms["near_a_pattern"] += sum(u >= 0.1 for u in unmatched)
    result = dict(
        checkpoint=str(args.checkpoint),
        images=len(doc["images"]),
        patterns=len(doc["annotations"]),
        score_threshold=args.score_threshold,
        missed=missed,
        false_alarms=false_alarms,
        map50=round(coco_map(dataset.annotation_file, detections)["map50"], 4),
    )
    if args.ignore_hidden:
        hidden = hidden_patterns(args.data, {im["id"]: gts[im["id"]] for im in doc["images"]})
        next_id = max((a["id"] for a in doc["annotations"]), default=0) + 1
        for k, h in enumerate(hidden):
            area = float(h["bbox"][2] * h["bbox"][3])
            doc["annotations"].append(dict(h, id=next_id + k, category_id=1, area=area, iscrowd=1))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "with_ignored.json"
            path.write_text(json.dumps(doc))
            result["hidden_patterns"] = len(hidden)
            result["map50_ignoring_hidden"] = round(coco_map(path, detections)["map50"], 4)
    print(json.dumps(result))
    if args.results:
        write_json_atomic(args.results, result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
