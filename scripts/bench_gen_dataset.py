"""Images per second of `python -m mani_dock.gen_dataset`, one process against several, side by
side in one run (each into a fresh temporary directory).

    .venv/bin/python scripts/bench_gen_dataset.py [--num-images 200] [--workers 1 2]

Last line: JSON with images/s per worker count and the speed-up over one worker.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import tyro


@dataclass
class Args:
    num_images: int = 200
    workers: list[int] = field(default_factory=lambda: [1, 2])
    seed: int = 0


def main(args: Args) -> dict:
    rates = {}
    for w in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "ds"
            cmd = [
                sys.executable,
                "-m",
                "mani_dock.gen_dataset",
                "--out",
                str(out),
                "--num-images",
                str(args.num_images),
                "--seed",
                str(args.seed),
                "--workers",
                str(w),
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            rates[w] = args.num_images / (time.perf_counter() - t0)
        print(f"{w} worker(s): {rates[w]:.2f} images/s (start-up included)", flush=True)
    first = rates[args.workers[0]]
    result = dict(
        num_images=args.num_images,
        images_per_s={str(w): round(r, 2) for w, r in rates.items()},
        speedup={str(w): round(r / first, 3) for w, r in rates.items()},
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
