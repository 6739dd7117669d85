"""How the outcome of each task changed between two `mani_dock.evaluate` folders of the same tasks.

    .venv/bin/python scripts/compare_evals.py results/eval/bc_sd_oracle_obstacles2 \
        results/eval/bc_sd_shield_oracle_obstacles2 [--episodes 1000]

Outcomes are docked, crash (collision) and time-out; only the tasks both folders hold (and,
with `--episodes`, the first that many) are compared, by task index and seed. Prints the
changed tasks (at most 50) and, last, JSON with the count of each "before -> after" pair, the
tasks only one of the two docked, and McNemar's exact p-value of that split (below 0.05: the
docking rates differ by more than the luck of these tasks); then, over the tasks both docked,
the median time of each, how many docked sooner after and later, and the sign test's p-value
of that split (the same binomial tail).
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import tyro

from mani_dock.learning.evaluation import mcnemar_p, read_episodes


def outcome(row: dict) -> str:
    return "docked" if row["success"] else ("crash" if row["collision"] else "time-out")


@dataclass
class Args:
    before: tyro.conf.Positional[Path]
    after: tyro.conf.Positional[Path]
    episodes: int | None = None
    """compare only the first this many tasks"""


def main(args: Args) -> dict:
    runs = []
    for folder in (args.before, args.after):
        if not (folder / "episodes.csv").is_file():
            raise SystemExit(f"{folder} holds no episodes.csv (a mani_dock.evaluate folder)")
        runs.append({r["episode"]: r for r in read_episodes(folder / "episodes.csv")})
    before, after = runs
    shared = sorted(set(before) & set(after))
    if args.episodes is not None:
        shared = [i for i in shared if i < args.episodes]
    if not shared:
        raise SystemExit("the two folders share no tasks")
    if any(before[i]["seed"] != after[i]["seed"] for i in shared):
        raise SystemExit("the two folders ran other seeds for the same tasks: not the same tasks")
    pairs = Counter(f"{outcome(before[i])} -> {outcome(after[i])}" for i in shared)
    changed = [i for i in shared if outcome(before[i]) != outcome(after[i])]
    for i in changed[:50]:
        print(f"task {i}: {outcome(before[i])} -> {outcome(after[i])}")
    only_before = sum(before[i]["success"] and not after[i]["success"] for i in shared)
    only_after = sum(after[i]["success"] and not before[i]["success"] for i in shared)
    result = dict(
        tasks=len(shared),
        changed=len(changed),
        pairs=dict(sorted(pairs.items())),
        docked_only_before=only_before,
        docked_only_after=only_after,
        mcnemar_p=round(mcnemar_p(only_before, only_after), 4),
    )
    both = [i for i in shared if before[i]["success"] and after[i]["success"]]
    if both:
        sooner = sum(after[i]["time_s"] < before[i]["time_s"] for i in both)
        later = sum(after[i]["time_s"] > before[i]["time_s"] for i in both)
        result |= dict(
            both_docked=len(both),
            median_time_s_before=statistics.median(before[i]["time_s"] for i in both),
            median_time_s_after=statistics.median(after[i]["time_s"] for i in both),
            docked_sooner_after=sooner,
            docked_later_after=later,
            time_sign_p=round(mcnemar_p(sooner, later), 4),
        )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
