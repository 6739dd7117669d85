"""The paper's Fig. 5 from TensorBoard logs: average score and episode length of the training
episodes completed in each window of 10k environment steps, one line per run, and beside them
the share of those episodes that docked (a sparse and a shaped score are not on one scale) and
of the steps that saw the pattern. The JSON also bins the rest of the learning log: crash and
time-out rates, the extrinsic reward per step, the critic's explained variance, the entropy,
the start curriculum's level and the periodic evaluations' docking rate.

    python -m mani_dock.plot runs/ppo_sparse runs/ppo_bc runs/ppo_paper --out results/fig5.png

Prints the binned numbers as JSON (last line) so the figure can be checked without looking.
That JSON can be read back (`--curves-from`) to draw runs whose logs are no longer on this
machine beside new ones:

    python -m mani_dock.plot runs/ppo_bc --curves-from results/fig5_bc.json --out fig5.png

`--drop LABEL` leaves one of those curves out, e.g. to draw a run again under its label.
"""

from __future__ import annotations

import json
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tyro

from mani_dock.learning.evaluation import save_figure

SCORE_TAG, LENGTH_TAG, DOCKED_TAG = "train/return", "train/episode_len", "train/success_once"
# the learning log beside the paper's two curves, binned the same way: what went on before a
# policy docked (the pattern kept in sight, approached) and how PPO itself fared
LEARNING_TAGS = {
    "crashed": "train/fail_once",
    "timed_out": "train/timed_out",
    "detected": "train/detected",
    "extrinsic_reward": "train/extrinsic_reward",
    "explained_variance": "losses/explained_variance",
    "entropy": "losses/entropy",
    "curriculum_level": "charts/curriculum_level",  # training starts widen with it
    "eval_docked": "eval/success_once",  # the periodic evaluations, from the full start region
    # the episodes of the envs that placed obstacles (`ppo --obstacles`), apart
    "cluttered_docked": "train_obstacles/success_once",
    "cluttered_crashed": "train_obstacles/fail_once",
    # their obstacles move onto the line with it (`ppo --obstacle-curriculum`)
    "obstacle_curriculum_level": "charts/obstacle_curriculum_level",
}


def read_scalars(run: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one scalar over all the run's event files, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    if not list(Path(run).glob("events.out.tfevents.*")):
        raise SystemExit(f"{run} has no TensorBoard event files")
    # One accumulator over the folder: a resumed run's writer (purge_step) drops what the
    # killed one logged past its last checkpoint, so those episodes are not counted twice.
    # That drop is the intent, so TensorBoard's warning about it, once per tag read, is noise.
    logging.getLogger("tensorboard").setLevel(logging.ERROR)
    acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    if tag not in acc.Tags()["scalars"]:
        return np.zeros(0, int), np.zeros(0)
    events = acc.Scalars(tag)
    steps = np.asarray([e.step for e in events])
    order = np.argsort(steps, kind="stable")
    return steps[order], np.asarray([e.value for e in events], float)[order]


def window_means(
    steps: np.ndarray, values: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the values logged in each [k * window, (k + 1) * window) step window that has
    any; returns the windows' end steps and the means."""
    if window <= 0:
        raise ValueError(f"window must be positive, got {window}")
    if len(steps) == 0:
        return np.zeros(0), np.zeros(0)
    k = np.asarray(steps) // window
    ends, means = [], []
    for w in np.unique(k):
        ends.append((w + 1) * window)
        means.append(float(np.mean(np.asarray(values)[k == w])))
    return np.asarray(ends), np.asarray(means)


@dataclass
class Args:
    runs: tyro.conf.Positional[list[Path]]
    """PPO run folders (runs/NAME) to compare"""
    labels: list[str] = field(default_factory=list)
    """legend names, one per run (default: the folder names)"""
    curves_from: list[Path] = field(default_factory=list)
    """earlier outputs of this command (its printed JSON): their curves are drawn first"""
    drop: list[str] = field(default_factory=list)
    """labels of --curves-from curves to leave out (e.g. a run drawn again under its label)"""
    window: int = 10_000
    """environment steps per point (the paper's 10k)"""
    out: Path = Path("results/fig5.png")


def read_curves(path: Path, window: int) -> dict[str, dict]:
    """The curves of an earlier plot's JSON (the last line of its output), checked to be binned
    in the same window as this plot."""
    try:
        lines = Path(path).read_text().strip().splitlines()
        summary = json.loads(lines[-1])
        curves = summary["curves"]
    except (OSError, IndexError, ValueError, KeyError) as e:
        msg = f"--curves-from {path}: not the JSON output of mani_dock.plot ({e})"
        raise SystemExit(msg) from None
    if summary.get("window") != window:
        raise SystemExit(
            f"--curves-from {path} is binned per {summary.get('window')} steps, "
            f"this plot per {window}"
        )
    return curves


def main(args: Args) -> dict:
    if args.labels and len(args.labels) != len(args.runs):
        raise SystemExit(f"{len(args.labels)} --labels for {len(args.runs)} runs")
    labels = args.labels or [Path(r).name for r in args.runs]
    curves = {}
    earlier = [read_curves(path, args.window) for path in args.curves_from]
    unknown = set(args.drop) - {label for c in earlier for label in c}
    if unknown:
        raise SystemExit(f"--drop {sorted(unknown)}: no such curve in --curves-from")
    earlier = [{k: v for k, v in c.items() if k not in args.drop} for c in earlier]
    names = [label for c in earlier for label in c] + labels
    if len(set(names)) != len(names):
        raise SystemExit(f"two curves have one label: {sorted(names)}")
    for c in earlier:
        curves.update(c)
    for run, label in zip(args.runs, labels, strict=True):
        score = window_means(*read_scalars(run, SCORE_TAG), args.window)
        length = window_means(*read_scalars(run, LENGTH_TAG), args.window)
        docked = window_means(*read_scalars(run, DOCKED_TAG), args.window)
        curves[label] = dict(
            steps=score[0].tolist(),
            score=score[1].tolist(),
            episode_len=length[1].tolist(),
            docked_steps=docked[0].tolist(),
            docked=docked[1].tolist(),
        )
        for key, tag in LEARNING_TAGS.items():
            ends, means = window_means(*read_scalars(run, tag), args.window)
            curves[label] |= {f"{key}_steps": ends.tolist(), key: means.tolist()}

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # the fifth panel holds one legend for all four: a legend in each covered the curves
    fig, (left, middle, right, seen, key) = plt.subplots(
        1, 5, figsize=(24, 4), width_ratios=(1, 1, 1, 1, 0.7)
    )
    for label, c in curves.items():
        left.plot(np.asarray(c["steps"]) / 1000, c["score"], marker=".", label=label)
        (line,) = middle.plot(np.asarray(c["docked_steps"]) / 1000, c["docked"], ".-", label=label)
        if c.get("eval_docked"):  # the periodic evaluations, the task's full start region
            steps = np.asarray(c["eval_docked_steps"]) / 1000
            middle.plot(
                steps, c["eval_docked"], "x--", color=line.get_color(), label=f"{label}: evaluated"
            )
        right.plot(np.asarray(c["steps"]) / 1000, c["episode_len"], marker=".", label=label)
        if "detected" in c:  # curves of older plots lack the learning log
            steps = np.asarray(c["detected_steps"]) / 1000
            seen.plot(steps, c["detected"], marker=".", label=label)
    left.set(xlabel="environment steps (k)", ylabel="average episode score", title="Score")
    middle.set(xlabel="environment steps (k)", ylabel="episodes docked", title="Docked")
    middle.set_ylim(-0.02, 1.02)
    right.set(xlabel="environment steps (k)", ylabel="average episode length (steps)")
    right.set_title("Episode length")
    seen.set(xlabel="environment steps (k)", ylabel="steps with the pattern detected")
    seen.set_title("Pattern in sight")
    seen.set_ylim(-0.02, 1.02)
    for ax in (left, middle, right, seen):
        ax.grid(alpha=0.3)
    key.axis("off")
    key.legend(*middle.get_legend_handles_labels(), loc="center left", fontsize=10)
    save_figure(fig, args.out)
    summary = dict(out=str(args.out), window=args.window, curves=curves)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main(tyro.cli(Args))
    sys.exit(0)
