"""Cost of each detector arch on this machine, side by side in one run: seconds per training
iteration (batch of real dataset images, forward + backward + step) and milliseconds per frame
at inference on one CPU thread, batch 1, in torch and in onnxruntime (the env's detector="model"
on CPU frames). SSDlite twice: at torchvision's 320 x 320 input and at the frames' own 96 x 128
(`train_detector --input-hw 96 128`). Untrained weights: the cost does not depend on them.

    .venv/bin/python scripts/bench_detectors.py --data data/patterns [--batch-size 8] [--archs A B]

Last line: JSON.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

from mani_dock.perception.data import PatternDataset, collate, eval_transforms, train_transforms
from mani_dock.perception.model import SHIPPED_ANCHOR_SCALES, build_model
from mani_dock.perception.onnx_export import export_onnx, onnx_ms_per_image

SMALL_BOXES = list(SHIPPED_ANCHOR_SCALES)  # the shipped models' --anchor-scales
CONFIGS = {  # label: (arch, model kwargs)
    "ssdlite320_mobilenet_v3_large": ("ssdlite320_mobilenet_v3_large", {}),
    "ssdlite320_mobilenet_v3_large@96x128": (
        "ssdlite320_mobilenet_v3_large",
        dict(input_hw=[96, 128]),
    ),
    "ssdlite320_mobilenet_v3_large@240x320": (  # models/detector_240.pt
        "ssdlite320_mobilenet_v3_large",
        dict(input_hw=[240, 320], anchor_scales=SMALL_BOXES),
    ),
    "ssdlite320_mobilenet_v3_large@288x384": (  # runs/detector_288
        "ssdlite320_mobilenet_v3_large",
        dict(input_hw=[288, 384], anchor_scales=SMALL_BOXES),
    ),
    "ssdlite320_mobilenet_v3_large@384x512": (  # the shipped models/detector.pt
        "ssdlite320_mobilenet_v3_large",
        dict(input_hw=[384, 512], anchor_scales=SMALL_BOXES),
    ),
    "fasterrcnn_mobilenet_v3_large_320_fpn": (
        "fasterrcnn_mobilenet_v3_large_320_fpn",
        dict(min_size=320, max_size=640),
    ),
    "fasterrcnn_mobilenet_v3_large_fpn": (
        "fasterrcnn_mobilenet_v3_large_fpn",
        dict(min_size=320, max_size=640),
    ),
}


@dataclass
class Args:
    data: Path
    batch_size: int = 8
    iterations: int = 3
    frames: int = 10
    archs: tuple[str, ...] = ()
    """only these labels (default: all)"""


def main(args: Args) -> dict:
    unknown = sorted(set(args.archs) - set(CONFIGS))
    if unknown:
        raise SystemExit(f"--archs: unknown {unknown}; known: {sorted(CONFIGS)}")
    dataset = PatternDataset(args.data, "train", train_transforms())
    images, targets = collate([dataset[i] for i in range(args.batch_size)])
    targets = [{"boxes": t["boxes"], "labels": t["labels"]} for t in targets]
    # inference on frames as the env gives them: train_transforms' zoom-out changes the size
    plain = PatternDataset(args.data, "train", eval_transforms())
    frames = [plain[k % len(plain)][0] for k in range(args.frames)]
    result = {}
    threads = torch.get_num_threads()
    for label, (arch, kwargs) in CONFIGS.items():
        if args.archs and label not in args.archs:
            continue
        torch.set_num_threads(threads)
        model = build_model(arch, kwargs).train()
        optimizer = torch.optim.AdamW(model.parameters(), 1e-3)
        times = []
        for _ in range(args.iterations):
            t0 = time.perf_counter()
            loss = sum(model(list(images), targets).values())
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            times.append(time.perf_counter() - t0)
        model.eval()
        torch.set_num_threads(1)
        with torch.inference_mode():
            model([frames[0]])
            t0 = time.perf_counter()
            for frame in frames:
                model([frame])
            ms = 1000 * (time.perf_counter() - t0) / args.frames
        with tempfile.TemporaryDirectory() as tmp:
            path = export_onnx(model, Path(tmp) / "model.onnx", *frames[0].shape[-2:])
            onnx_ms = onnx_ms_per_image(path, frames)
        result[label] = dict(
            train_s_per_iter=round(min(times), 2),
            infer_ms_per_frame_1_thread=round(ms, 1),
            onnxruntime_ms_per_frame_1_thread=onnx_ms,
        )
        print(label, result[label], flush=True)
    torch.set_num_threads(threads)
    print(
        json.dumps(
            dict(batch_size=args.batch_size, image_size=list(frames[0].shape[-2:]), archs=result)
        )
    )
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
