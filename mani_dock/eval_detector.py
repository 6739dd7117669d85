"""Measure a pattern detector checkpoint: COCO mAP, mAP under the darkest and brightest
lighting, CPU speed, and (optionally) an ONNX export checked against onnxruntime.

    python -m mani_dock.eval_detector --checkpoint models/detector.pt --data data/patterns_val \
        --split train --onnx-check

Last line: JSON with map50, map, images, ms_per_image (CPU, one thread, batch 1, the dataset's
resolution), map50_by_area (mAP@0.5 and box count per area band) and, with --onnx-check,
onnx_max_abs_diff and onnx_ms_per_image (onnxruntime, one thread, the same images).
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro

from mani_dock.perception.coco import load_coco
from mani_dock.perception.data import PatternDataset
from mani_dock.perception.metrics import area_bands, coco_map, map50_by_area, predict
from mani_dock.perception.model import load_checkpoint
from mani_dock.perception.onnx_export import export_onnx, onnx_max_abs_diff, onnx_ms_per_image
from mani_dock.runs import write_json_atomic


@dataclass
class Args:
    checkpoint: Path
    data: Path
    """dataset folder made by gen_dataset"""
    split: str = "val"
    """split name (train / val) or a COCO JSON path"""
    light_quantile: float = 0.1
    """the darkest and brightest this share of images form the lighting subsets"""
    area_edges: tuple[float, ...] = (150.0, 600.0)
    """px² edges of the box-area bands mAP@0.5 is also given for (far patterns are small)"""
    timing_images: int = 50
    onnx_check: bool = False
    export_onnx: Path | None = None
    """write the model as ONNX here (a temporary file is used for --onnx-check alone)"""
    results: Path | None = None
    """also write the JSON result to this file"""
    device: str = "cpu"


def main(args: Args) -> dict:
    try:
        bands = area_bands(list(args.area_edges))
    except ValueError as exc:
        raise SystemExit(f"--area-edges: {exc}") from None
    model, info = load_checkpoint(args.checkpoint)
    dataset = PatternDataset(args.data, args.split)
    doc = load_coco(dataset.annotation_file)
    print(
        f"{args.checkpoint}: {info['arch']}, {len(dataset)} images in {dataset.annotation_file}",
        flush=True,
    )
    detections, _ = predict(model, dataset, torch.device(args.device))
    result = dict(checkpoint=str(args.checkpoint), arch=info["arch"], images=len(dataset))
    result.update(coco_map(dataset.annotation_file, detections))
    result["map50_by_area"] = map50_by_area(dataset.annotation_file, detections, bands)
    levels = {im["id"]: im.get("light_level") for im in doc["images"]}
    if all(v is not None for v in levels.values()) and len(levels) >= 10:
        values = np.array(list(levels.values()))
        lo, hi = np.quantile(values, [args.light_quantile, 1 - args.light_quantile])
        dark = [i for i, v in levels.items() if v <= lo]
        bright = [i for i, v in levels.items() if v >= hi]
        result["map50_darkest"] = coco_map(dataset.annotation_file, detections, dark)["map50"]
        result["map50_brightest"] = coco_map(dataset.annotation_file, detections, bright)["map50"]
    # speed: one CPU thread, one image at a time, as inside one env process
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    model.cpu().eval()
    images = [dataset[i][0] for i in range(min(args.timing_images, len(dataset)))]
    with torch.inference_mode():
        model([images[0]])
        t0 = time.perf_counter()
        for image in images:
            model([image])
        result["ms_per_image"] = round(1000 * (time.perf_counter() - t0) / len(images), 2)
    torch.set_num_threads(threads)
    result["image_size"] = list(images[0].shape[-2:][::-1])
    if args.export_onnx or args.onnx_check:
        with tempfile.TemporaryDirectory() as scratch:
            # --onnx-check alone exports to a scratch file, not beside the checkpoint
            path = args.export_onnx or Path(scratch) / "detector.onnx"
            h, w = images[0].shape[-2:]
            export_onnx(model, path, h, w)
            if args.export_onnx:
                result["onnx"] = str(path)
            if args.onnx_check:
                result["onnx_max_abs_diff"] = onnx_max_abs_diff(model, path, images[:10])
                result["onnx_ms_per_image"] = onnx_ms_per_image(path, images)
    print(json.dumps(result))
    if args.results:
        write_json_atomic(args.results, result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
