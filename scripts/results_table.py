"""docs/results.md: one row per `mani_dock.evaluate` folder under results/eval, made from its
config.json and summary.json, with the command that printed it.

    .venv/bin/python scripts/results_table.py              # rewrite docs/results.md
    .venv/bin/python scripts/results_table.py --check      # exit 1 if it is out of date

A folder whose run has not finished (no summary.json, or one of fewer tasks than on file) is
listed as such, without figures.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import tyro

from mani_dock.evaluate import Args as EvalArgs
from mani_dock.evaluate import args_from_config, parse_shield_entry
from mani_dock.learning.evaluation import read_episodes, wilson_interval
from mani_dock.paths import SHIPPED_DETECTOR
from mani_dock.runs import file_digest

ROOT = Path(__file__).resolve().parent.parent
HEADER = """# Evaluations

Made by `.venv/bin/python scripts/results_table.py` from `results/eval/*/summary.json` (a test
checks it is current). Each row's command printed its folder; it resumes, and a larger
`--episodes` extends it. Docked and crashed are % of the tasks, docked with its 95 % Wilson
interval (two folders of the same tasks are compared, with McNemar's exact test, by
`scripts/compare_evals.py`); time is the mean of the docked ones. Task revision 2 unless said.

"""
COLUMNS = (
    "folder",
    "policy",
    "detector in the loop",
    "shield",
    "obstacles",
    "odometry noise",
    "tasks",
    "docked",
    "crashed",
    "time",
)
HEADER += "| " + " | ".join(COLUMNS) + " |\n|" + " --- |" * len(COLUMNS) + "\n"


@cache
def _digest_today(path: Path) -> str:
    return file_digest(path)  # once per file: many folders name the same shipped policy


def earlier_weights(config: dict) -> str | None:
    """The digest of the weights a folder evaluated when the `models/` file it names now holds
    others (a policy shipped before, in git history); None when they are today's file's."""
    path, digest = config.get("checkpoint", "None"), config.get("checkpoint_sha256")
    if not path.startswith("models/") or digest is None or not (ROOT / path).is_file():
        return None
    return None if _digest_today(ROOT / path) == digest else digest[:8]


def command(config: dict, episodes: int, folder: str) -> str:
    """The `mani_dock.evaluate` command line that a folder's config.json describes (options at
    their defaults left out)."""
    args, default = args_from_config(config), EvalArgs()
    parts = ["python -m mani_dock.evaluate"]
    if args.policy != default.policy:
        parts.append(f"--policy {args.policy}")
    if args.checkpoint is not None:
        earlier = earlier_weights(config)
        at = f"<{args.checkpoint} at {earlier}>" if earlier else args.checkpoint
        parts.append(f"--checkpoint {at}")
    parts += [f"--episodes {episodes}", f"--seed {args.seed}"]
    for name in ("obstacles", "detector", "furniture", "time_limit_s"):
        if getattr(args, name) != getattr(default, name) and not (
            name == "detector" and args.policy == "expert"
        ):
            parts.append(f"--{name.replace('_', '-')} {getattr(args, name)}")
    if "detector_sha256" in config and config["detector_sha256"] != file_digest(SHIPPED_DETECTOR):
        parts.append(f"--detector-checkpoint <detector {config['detector_sha256']}>")
    if args.detector == "model" and args.detector_threshold != default.detector_threshold:
        parts.append(f"--detector-threshold {args.detector_threshold}")
    if args.shield:
        parts.append("--shield")
        if args.shield_margin != default.shield_margin:
            parts.append(f"--shield-margin {args.shield_margin}")
    if args.sample_actions:
        parts.append("--sample-actions")
    if args.odometry_noise != default.odometry_noise:
        parts.append("--odometry-noise " + " ".join(str(v) for v in args.odometry_noise))
    parts.append(f"--workers 2 --out {folder}")
    return " ".join(parts)


def row(folder: Path) -> str:
    config = json.loads((folder / "config.json").read_text())
    name = folder.relative_to(ROOT).as_posix()
    on_file = len(read_episodes(folder / "episodes.csv"))
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    policy = f"`{config['checkpoint'] if config['checkpoint'] != 'None' else config['policy']}`"
    if earlier := earlier_weights(config):
        policy += f" at `{earlier}`"  # the file as it was then, not as shipped today
    shield = "yes" if parse_shield_entry(config.get("shield"))[0] else "no"
    noise = config.get("odometry_noise", "none")
    detector = config["detector"]
    if detector == "model":
        detector += f" (score >= {args_from_config(config).detector_threshold})"
    cells = [f"`{name}`", policy, detector, shield, config["obstacles"], noise]
    if summary is None or summary["episodes"] < on_file:
        cells += [f"{on_file} on file, unfinished", "", "", ""]
        episodes = on_file
    else:
        episodes = summary["episodes"]
        docked = round(summary["success_rate"] * episodes)
        low, high = wilson_interval(docked, episodes)
        cells += [
            str(episodes),
            f"{100 * summary['success_rate']:.1f} ({100 * low:.1f}-{100 * high:.1f})",
            f"{100 * summary['collision_rate']:.1f}",
            "none docked" if summary["mean_time_s"] is None else f"{summary['mean_time_s']:.1f} s",
        ]
    line = "| " + " | ".join(cells) + " |\n"
    return line + f"| ↳ `{command(config, episodes, name)}` |||||||||\n"


def table(results: Path = ROOT / "results" / "eval") -> str:
    folders = sorted(p.parent for p in results.glob("*/config.json"))
    return HEADER + "".join(row(f) for f in folders)


@dataclass
class Args:
    out: Path = ROOT / "docs" / "results.md"
    check: bool = False
    """compare with the file instead of writing it"""


def main(args: Args) -> int:
    text = table()
    if args.check:
        current = args.out.read_text() if args.out.is_file() else ""
        if current != text:
            print(f"{args.out} is out of date: run scripts/results_table.py", file=sys.stderr)
            return 1
        return 0
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(args.out)
    print(f"wrote {args.out} ({text.count(chr(10)) - HEADER.count(chr(10))} lines of rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
