"""Training curricula: a start curriculum (episodes begin close to the station and facing it,
and the start region widens to the task's full one as the policy docks), failure-weighted
starts (then, the starts it fails from come more often) and an obstacle curriculum (the
cluttered tasks' obstacles stand off the straight line and move onto it as the policy docks
past them).

Docking rewards a 5 cm, 10 degree arrival, which random exploration from 4 m and 60 degrees off
never finds. In 300-step episodes straight ahead of the station the untrained policy's actions
dock from 48 % of starts 0.1-0.2 m out, 20 % at 0.2-0.3 m, 2.5 % at 0.3-0.5 m and none of 40 at
0.5-0.7 m or at 0.7-1.0 m (`results/random_docking.jsonl`, printed by the command in
`scripts/random_docking.py`), so the first level starts close and what is learned there carries
outwards: 0.1-0.2 m by default, where the first docking is sure (from 0.3-0.5 m it came at one
seed of three; docs/experiments.md). The evaluation always uses the full region.

From random weights, obstacles placed on the line at once left the cluttered tasks sparse again:
in 75k steps with them in, no cluttered episode docked (`results/fig5_obstacle_attempts.json`).
The obstacle curriculum's first level stands them 1.0-1.2 m off the line, out of the way of the
obstacle-free policy's paths: `models/ppo_paper.pt` as at 7d35188 docked 15 of 20 such tasks and
hit no obstacle, where at 0.6-0.8 m it hit one in 13 of 20, and on the line in 17 (its paths
curve in from a start's heading offset; `results/obstacle_offsets_ppo_paper.jsonl`, printed by
`python scripts/obstacle_offsets.py --checkpoint models/ppo_paper.pt --offsets 0 0.2 0.6 0.8 1
1.2` on that file). So the policy first docks beside them, then round them as they move in.
"""

from __future__ import annotations

import inspect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mani_dock.task.dock_env import MobileDockEnv

# MobileDock-v1's default (full) start region, in metres and degrees, read from the env
_DEFAULTS = inspect.signature(MobileDockEnv.__init__).parameters
FULL_DISTANCE = tuple(_DEFAULTS["start_distance"].default)
FULL_BEARING_DEG = float(_DEFAULTS["start_bearing_deg"].default[1])
FULL_HEADING_DEG = float(_DEFAULTS["start_heading_deg"].default[1])
# the env's nearest start: twice its default docking radius
MIN_START_DISTANCE = 2 * float(_DEFAULTS["success_distance"].default)
# level 0: close, on the station's normal, facing it (the distance: first_distance's default)
EASY_DISTANCE = (0.1, 0.2)
EASY_BEARING_DEG = 5.0
EASY_HEADING_DEG = 5.0
# the task's obstacle offset from the start-to-station line, and the obstacle curriculum's first
FULL_OBSTACLE_OFFSET = tuple(MobileDockEnv.obstacle_offset)
EASY_OBSTACLE_OFFSET = (1.0, 1.2)


def _check_fraction(fraction: float) -> None:
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"curriculum fraction must lie in [0, 1], got {fraction}")


def _lerp(easy: float, full: float, fraction: float) -> float:
    return (1.0 - fraction) * easy + fraction * full  # exact at both ends


def start_ranges(
    fraction: float, first_distance: tuple[float, float] = EASY_DISTANCE
) -> dict[str, tuple[float, float]]:
    """The start region a `fraction` (0: easiest, `first_distance` m out, 1: full) of the way to
    the task's own, as MobileDock-v1.set_start_ranges' arguments."""
    _check_fraction(fraction)
    bearing = _lerp(EASY_BEARING_DEG, FULL_BEARING_DEG, fraction)
    heading = _lerp(EASY_HEADING_DEG, FULL_HEADING_DEG, fraction)
    return dict(
        distance=tuple(
            _lerp(e, f, fraction) for e, f in zip(first_distance, FULL_DISTANCE, strict=True)
        ),
        bearing_deg=(-bearing, bearing),
        heading_deg=(-heading, heading),
    )


def obstacle_offset(fraction: float) -> tuple[float, float]:
    """The obstacles' offset from the straight line a `fraction` (0: easiest, 1: the task's) of
    the way to the task's own, as MobileDock-v1.set_obstacle_offset's argument."""
    _check_fraction(fraction)
    return tuple(
        _lerp(e, f, fraction)
        for e, f in zip(EASY_OBSTACLE_OFFSET, FULL_OBSTACLE_OFFSET, strict=True)
    )


@dataclass
class Curriculum:
    """Moves up one of `levels` steps when `promote_at` of the last `window` training episodes
    docked, and, with `demote_at` > 0, down one when at most `demote_at` of them did (as
    automatic domain randomization shrinks its bounds: a policy that stops docking gets back
    the starts it docks from); the window restarts at each move, so a level is judged on its
    own episodes."""

    levels: int = 10
    promote_at: float = 0.6
    window: int = 20
    demote_at: float = 0.0
    level: int = 0
    recent: deque = field(default_factory=deque)

    def __post_init__(self):
        if self.levels < 1 or self.window < 1 or not 0.0 < self.promote_at <= 1.0:
            raise ValueError(
                f"curriculum needs levels >= 1, window >= 1 and promote_at in (0, 1], got "
                f"{self.levels}, {self.window}, {self.promote_at}"
            )
        if not 0.0 <= self.demote_at < self.promote_at:
            raise ValueError(
                f"curriculum demote_at must lie in [0, promote_at={self.promote_at}), got "
                f"{self.demote_at}"
            )
        if not 0 <= self.level <= self.levels:
            raise ValueError(f"curriculum level {self.level} is outside [0, {self.levels}]")
        self.recent = deque(self.recent, maxlen=self.window)

    @property
    def fraction(self) -> float:
        return self.level / self.levels

    def record(self, docked: bool) -> bool:
        """Count one finished training episode; True when this moved the curriculum."""
        self.recent.append(bool(docked))
        if len(self.recent) < self.window:
            return False
        n_docked = sum(self.recent)
        if self.level < self.levels and n_docked >= self.promote_at * self.window:
            self.level += 1
        elif self.level > 0 and self.demote_at > 0 and n_docked <= self.demote_at * self.window:
            self.level -= 1
        else:
            return False
        self.recent.clear()
        return True

    def state_dict(self) -> dict:
        return dict(level=self.level, recent=[int(r) for r in self.recent])

    def load_state_dict(self, state: dict) -> None:
        if not 0 <= int(state["level"]) <= self.levels:
            raise ValueError(f"curriculum level {state['level']} is outside [0, {self.levels}]")
        self.level = int(state["level"])
        self.recent = deque((bool(r) for r in state["recent"]), maxlen=self.window)


@dataclass
class StartCurriculum(Curriculum):
    """The start region, widened level by level (`start_ranges`) from `first_distance` m out."""

    first_distance: tuple[float, float] = EASY_DISTANCE

    def __post_init__(self):
        super().__post_init__()
        lo, hi = self.first_distance
        if not MIN_START_DISTANCE <= lo <= hi <= FULL_DISTANCE[1]:
            raise ValueError(
                f"curriculum first_distance must lie within [{MIN_START_DISTANCE}, "
                f"{FULL_DISTANCE[1]}] m with lo <= hi, got {self.first_distance}"
            )
        self.first_distance = (float(lo), float(hi))

    def ranges(self) -> dict[str, tuple[float, float]]:
        return start_ranges(self.fraction, self.first_distance)


@dataclass
class ObstacleCurriculum(Curriculum):
    """The obstacles' offset from the line, narrowed level by level (`obstacle_offset`); it
    counts the cluttered tasks' episodes only."""

    levels: int = 5

    def offset(self) -> tuple[float, float]:
        return obstacle_offset(self.fraction)


@dataclass
class FailureWeightedStarts:
    """Once the start curriculum reaches the full region, where each training episode starts:
    one cell of a grid over the region (start distance x |bearing| off the station's normal,
    either side; the heading offset over its full range), drawn with probability
    `uniform_share` / cells plus the rest shared in proportion to each cell's failure rate (its
    last `window` episodes, Laplace-smoothed). The starts a policy fails from come more often,
    as in prioritized level replay (Jiang et al., 2021); the evaluation keeps the uniform region.
    An addition to the paper, like the start curriculum."""

    distance_cells: int = 3
    bearing_cells: int = 3
    uniform_share: float = 0.5
    window: int = 20
    seed: int = 0
    draws: int = 0
    outcomes: list = field(default_factory=list)

    def __post_init__(self):
        if self.distance_cells < 1 or self.bearing_cells < 1 or self.window < 1:
            raise ValueError(
                f"failure-weighted starts need >= 1 cell each way and window >= 1, got "
                f"{self.distance_cells}, {self.bearing_cells}, {self.window}"
            )
        if not 0.0 <= self.uniform_share <= 1.0:
            raise ValueError(f"uniform_share must lie in [0, 1], got {self.uniform_share}")
        self.outcomes = self._windows(list(self.outcomes) or [[] for _ in range(self.cells)])

    def _windows(self, outcomes: list) -> list[deque]:
        if len(outcomes) != self.cells:
            raise ValueError(f"{len(outcomes)} cells of outcomes for a grid of {self.cells}")
        return [deque((bool(o) for o in c), maxlen=self.window) for c in outcomes]

    @property
    def cells(self) -> int:
        return self.distance_cells * self.bearing_cells

    def failure_rates(self) -> list[float]:
        """Each cell's (failures + 1) / (episodes + 2) over its window: 0.5 before any episode."""
        return [(len(c) - sum(c) + 1) / (len(c) + 2) for c in self.outcomes]

    def weights(self) -> list[float]:
        """The probability of each cell (row-major: distance cells outer, bearing inner)."""
        rates = self.failure_rates()
        total = sum(rates)
        return [
            self.uniform_share / self.cells + (1.0 - self.uniform_share) * r / total for r in rates
        ]

    def ranges(self, cell: int, side: int) -> dict[str, tuple[float, float]]:
        """The start region of `cell` on `side` (+1 or -1) of the normal, as
        MobileDock-v1.set_start_ranges' arguments."""
        if not 0 <= cell < self.cells or side not in (-1, 1):
            raise ValueError(f"no start cell {cell} on side {side} of a grid of {self.cells}")
        i, j = divmod(cell, self.bearing_cells)
        lo, hi = FULL_DISTANCE
        step = (hi - lo) / self.distance_cells
        width = FULL_BEARING_DEG / self.bearing_cells
        bearing = (j * width, (j + 1) * width)
        return dict(
            distance=(lo + i * step, hi if i == self.distance_cells - 1 else lo + (i + 1) * step),
            bearing_deg=bearing if side > 0 else (-bearing[1], -bearing[0]),
            heading_deg=(-FULL_HEADING_DEG, FULL_HEADING_DEG),
        )

    def draw(self) -> tuple[int, int]:
        """The next (cell, side): the `draws`-th of this seed's stream, so a resumed run draws
        what an unbroken one would."""
        rng = np.random.default_rng([self.seed, self.draws])
        self.draws += 1
        cell = int(rng.choice(self.cells, p=np.asarray(self.weights())))
        return cell, 1 if rng.random() < 0.5 else -1

    def record(self, cell: int, docked: bool) -> None:
        """Count one finished training episode that started in `cell`."""
        self.outcomes[cell].append(bool(docked))

    def state_dict(self) -> dict:
        return dict(draws=self.draws, outcomes=[[int(o) for o in c] for c in self.outcomes])

    def load_state_dict(self, state: dict) -> None:
        self.outcomes = self._windows(state["outcomes"])
        self.draws = int(state["draws"])
