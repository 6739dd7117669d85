"""Tasks per second of `python -m mani_dock.evaluate`, one process against several, side by side
in one run (the same tasks, each count into a fresh temporary folder).

    .venv/bin/python scripts/bench_evaluate.py [--checkpoint models/bc_sd.pt] [--episodes 20]

Last line: JSON with tasks/s per worker count (start-up included) and the speed-up over the
first count, written to results/bench_evaluate.json too.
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

from mani_dock.runs import write_json_atomic


@dataclass
class Args:
    checkpoint: Path = Path("models/bc_sd.pt")
    episodes: int = 20
    obstacles: int = 2
    seed: int = 100000
    workers: list[int] = field(default_factory=lambda: [1, 2])
    results: Path = Path("results/bench_evaluate.json")


def main(args: Args) -> dict:
    if not args.checkpoint.is_file():
        raise SystemExit(f"--checkpoint {args.checkpoint} does not exist")
    rates = {}
    for w in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                sys.executable,
                "-m",
                "mani_dock.evaluate",
                "--checkpoint",
                str(args.checkpoint),
                "--episodes",
                str(args.episodes),
                "--obstacles",
                str(args.obstacles),
                "--seed",
                str(args.seed),
                "--workers",
                str(w),
                "--out",
                str(Path(tmp) / "eval"),
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            rates[w] = args.episodes / (time.perf_counter() - t0)
        print(f"{w} worker(s): {rates[w]:.3f} tasks/s (start-up included)", flush=True)
    first = rates[args.workers[0]]
    result = dict(
        checkpoint=str(args.checkpoint),
        episodes=args.episodes,
        obstacles=args.obstacles,
        tasks_per_s={str(w): round(r, 3) for w, r in rates.items()},
        speedup={str(w): round(r / first, 3) for w, r in rates.items()},
    )
    write_json_atomic(args.results, result)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
