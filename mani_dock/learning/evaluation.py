"""The paper's evaluation protocol, as pure functions: where each task starts relative to the
station, the summary of a set of tasks, how sure a docking rate is, and the success heatmap of its
Fig. 6."""

from __future__ import annotations

import csv
import math
import textwrap
from pathlib import Path

import numpy as np

from mani_dock.runs import atomic_write
from mani_dock.task.geometry import wrap_angle

EPISODE_FIELDS = (
    "episode",
    "seed",
    "initial_distance_m",
    "initial_bearing_deg",
    "initial_heading_offset_deg",
    "obstacles_placed",
    "success",
    "collision",
    "steps",
    "time_s",
    "return",
)
DISTANCE_EDGES = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)  # m, the start distances the env draws
HEADING_EDGES = (-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0)  # deg, its heading offsets


def start_geometry(
    start_xy: np.ndarray, start_yaw: float, docked_xy: np.ndarray
) -> tuple[float, float, float]:
    """Distance (m) from the start to the docked pose, bearing (deg) of the start off the
    station's normal (-x), and heading offset (deg): how far the robot's heading is from
    pointing at the docked pose (positive: the station lies to its left)."""
    d = np.asarray(docked_xy, float) - np.asarray(start_xy, float)
    distance = float(np.hypot(*d))
    bearing = math.degrees(math.atan2(-d[1], d[0]))
    offset = math.atan2(d[1], d[0]) - start_yaw
    offset = wrap_angle(offset)
    return distance, bearing, math.degrees(offset)


def _docked_of(rows: list[dict]) -> list[int]:
    """[docked, tasks] of some rows."""
    return [sum(bool(r["success"]) for r in rows), len(rows)]


def summarize(rows: list[dict]) -> dict:
    """Success and collision rates over all tasks; times over the docked ones, as the paper."""
    if not rows:
        raise ValueError("no episodes to summarize")
    wins = [r for r in rows if r["success"]]
    crash_times = [r["time_s"] for r in rows if r["collision"]]
    with_obstacles = [r for r in rows if r["obstacles_placed"] > 0]
    from_left = [r for r in with_obstacles if r["initial_bearing_deg"] > 0]
    from_right = [r for r in with_obstacles if r["initial_bearing_deg"] <= 0]
    return dict(
        episodes=len(rows),
        success_rate=len(wins) / len(rows),
        collision_rate=sum(bool(r["collision"]) for r in rows) / len(rows),
        mean_time_s=float(np.mean([r["time_s"] for r in wins])) if wins else None,
        mean_return=float(np.mean([r["return"] for r in rows])),
        mean_obstacles_placed=float(np.mean([r["obstacles_placed"] for r in rows])),
        # when the crashes come: at the start (an obstacle close ahead) or late (at the station)
        median_collision_time_s=float(np.median(crash_times)) if crash_times else None,
        # short starts leave room for fewer obstacles: "k placed": [docked, tasks]
        docked_by_obstacles_placed={
            str(k): _docked_of([r for r in rows if r["obstacles_placed"] == k])
            for k in sorted({int(r["obstacles_placed"]) for r in rows})
        },
        # tasks with an obstacle, by the side of the station's normal line the robot starts on,
        # seen from the start facing the station (left: bearing > 0): [docked, tasks]
        docked_with_obstacles_by_start_side=dict(
            left=_docked_of(from_left), right=_docked_of(from_right)
        ),
    )


def wilson_interval(docked: int, tasks: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval (95 % at z = 1.96) of a docking rate of `docked` of `tasks`:
    unlike the normal one it stays inside [0, 1] and is not empty at 0 % or 100 %."""
    if tasks <= 0 or not 0 <= docked <= tasks:
        raise ValueError(f"need 0 <= docked <= tasks and tasks > 0, got {docked} of {tasks}")
    p, z2 = docked / tasks, z * z
    centre = (p + z2 / (2 * tasks)) / (1 + z2 / tasks)
    half = z / (1 + z2 / tasks) * math.sqrt(p * (1 - p) / tasks + z2 / (4 * tasks * tasks))
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_p(only_before: int, only_after: int) -> float:
    """Two-sided exact McNemar p-value of two evaluations of the same tasks: under "no
    difference", each task that docked in one and not the other is a fair coin's toss, so the
    smaller count is binomial(only_before + only_after, 1/2)."""
    if only_before < 0 or only_after < 0:
        raise ValueError(f"counts must be >= 0, got {only_before} and {only_after}")
    n = only_before + only_after
    tail = sum(math.comb(n, i) for i in range(min(only_before, only_after) + 1)) / 2**n
    return min(1.0, 2 * tail)


def bin_index(edges: tuple[float, ...], value: float) -> int:
    """The bin of `value` between `edges`; values past the outer edges go to the end bins."""
    return int(np.clip(np.searchsorted(edges, value, "right") - 1, 0, len(edges) - 2))


def success_grid(
    rows: list[dict],
    distance_edges: tuple[float, ...] = DISTANCE_EDGES,
    heading_edges: tuple[float, ...] = HEADING_EDGES,
) -> tuple[np.ndarray, np.ndarray]:
    """(success rate, count) per initial distance bin (rows) x heading offset bin (columns);
    the rate is NaN where a cell has no task. Values on the outer edges go to the end bins."""
    nd, nh = len(distance_edges) - 1, len(heading_edges) - 1
    hits, count = np.zeros((nd, nh)), np.zeros((nd, nh), int)
    for r in rows:
        i = bin_index(distance_edges, r["initial_distance_m"])
        j = bin_index(heading_edges, r["initial_heading_offset_deg"])
        count[i, j] += 1
        hits[i, j] += bool(r["success"])
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(count > 0, hits / np.maximum(count, 1), np.nan)
    return rate, count


def plot_heatmap(rows: list[dict], path: Path, title: str) -> None:
    """The paper's Fig. 6: success (%) by initial distance x orientation, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rate, count = success_grid(rows)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    image = ax.imshow(100 * rate, origin="lower", cmap="RdYlGn", vmin=0, vmax=100, aspect="auto")
    for i in range(rate.shape[0]):
        for j in range(rate.shape[1]):
            text = "-" if count[i, j] == 0 else f"{100 * rate[i, j]:.0f}\n(n={count[i, j]})"
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
    ax.set_xticks(np.arange(len(HEADING_EDGES)) - 0.5, [f"{e:.0f}" for e in HEADING_EDGES])
    ax.set_yticks(np.arange(len(DISTANCE_EDGES)) - 0.5, [f"{e:.1f}" for e in DISTANCE_EDGES])
    ax.set_xlabel("initial heading offset to the station (deg)")
    ax.set_ylabel("initial distance to the station (m)")
    ax.set_title(textwrap.fill(title, 80), fontsize=9)  # a long title wraps, never clips
    fig.colorbar(image, ax=ax, label="docking success (%)")
    save_figure(fig, path)


def save_figure(fig, path: Path) -> None:
    """Write a matplotlib figure to a temporary name, then rename; close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def read_episodes(path: Path) -> list[dict]:
    """The complete rows of an episodes CSV, one per task (a row cut short by a kill is
    dropped; a task on file twice counts once, its first row)."""
    if not path.exists():
        return []
    rows, seen = [], set()
    with path.open(newline="") as f:
        for raw in csv.DictReader(f):
            if None in raw.values() or set(raw) != set(EPISODE_FIELDS):
                continue
            try:
                row = _parse(raw)
            except ValueError:
                continue
            if row["episode"] not in seen:
                seen.add(row["episode"])
                rows.append(row)
    return rows


def _parse(raw: dict) -> dict:
    ints = ("episode", "seed", "obstacles_placed", "steps")
    bools = ("success", "collision")
    row = {}
    for key in EPISODE_FIELDS:
        if key in ints:
            row[key] = int(raw[key])
        elif key in bools:
            if raw[key] not in ("True", "False"):
                raise ValueError(raw[key])
            row[key] = raw[key] == "True"
        else:
            row[key] = float(raw[key])
    return row


def write_episodes(path: Path, rows: list[dict]) -> None:
    """Rewrite the CSV with `rows` (atomically), ready to be appended to."""
    with atomic_write(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, EPISODE_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def append_episode(path: Path, row: dict) -> None:
    with path.open("a", newline="") as f:
        csv.DictWriter(f, EPISODE_FIELDS).writerow(row)
