"""Cost of each detector arch on this machine, side by side in one run: seconds per training
iteration (batch of real dataset images, forward + backward + step) and milliseconds per frame
at inference on one CPU thread, batch 1. Untrained weights: the cost does not depend on them.

    .venv/bin/python scripts/bench_detectors.py --data data/patterns [--batch-size 8]

Last line: JSON.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

from mani_dock.perception.data import PatternDataset, collate, train_transforms
from mani_dock.perception.model import build_model

CONFIGS = {
    "ssdlite320_mobilenet_v3_large": {},
    "fasterrcnn_mobilenet_v3_large_320_fpn": dict(min_size=320, max_size=640),
    "fasterrcnn_mobilenet_v3_large_fpn": dict(min_size=320, max_size=640),
}


@dataclass
class Args:
    data: Path
    batch_size: int = 8
    iterations: int = 3
    frames: int = 10


def main(args: Args) -> dict:
    dataset = PatternDataset(args.data, "train", train_transforms())
    images, targets = collate([dataset[i] for i in range(args.batch_size)])
    targets = [{"boxes": t["boxes"], "labels": t["labels"]} for t in targets]
    result = {}
    threads = torch.get_num_threads()
    for arch, kwargs in CONFIGS.items():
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
            model([images[0]])
            t0 = time.perf_counter()
            for k in range(args.frames):
                model([images[k % len(images)]])
            ms = 1000 * (time.perf_counter() - t0) / args.frames
        result[arch] = dict(
            train_s_per_iter=round(min(times), 2), infer_ms_per_frame_1_thread=round(ms, 1)
        )
        print(arch, result[arch], flush=True)
    torch.set_num_threads(threads)
    print(
        json.dumps(
            dict(batch_size=args.batch_size, image_size=list(images[0].shape[-2:]), archs=result)
        )
    )
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
