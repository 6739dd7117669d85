"""Where a policy docks and where it fails, by the start's geometry, from `evaluate` folders.

    .venv/bin/python scripts/success_by_start.py results/eval/ppo_paper_demote_model_obstacles0 \
        results/eval/bc_sd_oracle_obstacles0 [--episodes 200]

For each folder, the share of tasks docked (and crashed) by |bearing| off the station's normal,
by |heading offset| and by start distance, and the median speed of the docked tasks (start
distance over time to dock); with `--episodes N`, of its first N tasks (task index < N), so
folders of different lengths compare on the same tasks. Prints a line per folder and bin and,
last, JSON of the same.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from mani_dock.learning.evaluation import bin_index, read_episodes

BINS = {
    "initial_bearing_deg": (0.0, 15.0, 30.0, 45.0),  # |deg| off the docking line
    "initial_heading_offset_deg": (0.0, 20.0, 40.0, 60.0),  # |deg| from facing the station
    "initial_distance_m": (1.0, 2.0, 3.0, 4.0),
}


def rates_by_bin(rows: list[dict], key: str, edges: tuple[float, ...]) -> list[dict]:
    """Docked and crashed shares per bin of |row[key]|; values past the edges go to the end bins."""
    cells: list[list[dict]] = [[] for _ in edges[:-1]]
    for r in rows:
        cells[bin_index(edges, abs(r[key]))].append(r)
    return [
        dict(
            low=lo,
            high=hi,
            tasks=len(cell),
            docked=sum(bool(r["success"]) for r in cell) / len(cell) if cell else None,
            crashed=sum(bool(r["collision"]) for r in cell) / len(cell) if cell else None,
        )
        for lo, hi, cell in zip(edges[:-1], edges[1:], cells, strict=True)
    ]


def summary(rows: list[dict]) -> dict:
    docked = [r for r in rows if r["success"]]
    speeds = [r["initial_distance_m"] / r["time_s"] for r in docked if r["time_s"] > 0]
    return dict(
        tasks=len(rows),
        docked=len(docked) / len(rows),
        median_docked_speed_m_s=float(np.median(speeds)) if speeds else None,
        **{key: rates_by_bin(rows, key, edges) for key, edges in BINS.items()},
    )


@dataclass
class Args:
    folders: tyro.conf.Positional[tuple[Path, ...]]
    episodes: int | None = None
    """only the first this many tasks of each folder (all of them by default)"""


def main(args: Args) -> dict:
    if args.episodes is not None and args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    result = {}
    for folder in args.folders:
        rows = read_episodes(folder / "episodes.csv")
        if args.episodes is not None:
            rows = [r for r in rows if r["episode"] < args.episodes]
        if not rows:
            raise SystemExit(f"{folder} holds no episodes (a mani_dock.evaluate folder)")
        s = result[str(folder)] = summary(rows)
        speed = s["median_docked_speed_m_s"]
        print(
            f"{folder}: {s['tasks']} tasks, {s['docked']:.1%} docked, median docked speed "
            + (f"{speed:.2f} m/s" if speed is not None else "-")
        )
        for key in BINS:
            cells = ", ".join(
                f"{c['low']:g}-{c['high']:g}: {c['docked']:.0%} docked {c['crashed']:.0%} crashed"
                f" of {c['tasks']}"
                for c in s[key]
                if c["tasks"]
            )
            print(f"  |{key}| {cells}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
