"""Training curricula: a start curriculum (episodes begin close to the station and facing it,
and the start region widens to the task's full one as the policy docks) and an obstacle
curriculum (the cluttered tasks' obstacles stand off the straight line and move onto it as the
policy docks past them).

Docking rewards a 5 cm, 10 degree arrival, which random exploration from 4 m and 60 degrees off
never finds: the untrained policy's actions dock from about 1 in 10 starts 0.3-0.5 m straight
ahead, and from none of 20 starts 0.5-0.7 m out (`results/random_docking.jsonl`, printed by
`python scripts/random_docking.py --ranges 0.3 0.5 0.5 0.7 0.7 1.0`), so the first level
starts where it does, and what is learned there carries outwards. The evaluation always uses the
full region.

From random weights, obstacles placed on the line at once left the cluttered tasks sparse again:
in 75k steps with them in, no cluttered episode docked (`results/fig5_obstacle_attempts.json`).
The obstacle curriculum's first level stands them 1.0-1.2 m off the line, out of the way of the
obstacle-free policy's paths: `models/ppo_paper.pt` docked 15 of 20 such tasks and hit no
obstacle, where at 0.6-0.8 m it hit one in 13 of 20, and on the line in 17 (its paths curve in
from a start's heading offset; `results/obstacle_offsets_ppo_paper.jsonl`, printed by
`python scripts/obstacle_offsets.py --checkpoint models/ppo_paper.pt --offsets 0 0.2 0.6 0.8 1
1.2`). So the policy first docks beside them, then round them as they move in.
"""

from __future__ import annotations

import inspect
from collections import deque
from dataclasses import dataclass, field

from mani_dock.task.dock_env import MobileDockEnv

# MobileDock-v1's default (full) start region, in metres and degrees, read from the env
_DEFAULTS = inspect.signature(MobileDockEnv.__init__).parameters
FULL_DISTANCE = tuple(_DEFAULTS["start_distance"].default)
FULL_BEARING_DEG = float(_DEFAULTS["start_bearing_deg"].default[1])
FULL_HEADING_DEG = float(_DEFAULTS["start_heading_deg"].default[1])
# level 0: close, on the station's normal, facing it
EASY_DISTANCE = (0.3, 0.5)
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


def start_ranges(fraction: float) -> dict[str, tuple[float, float]]:
    """The start region a `fraction` (0: easiest, 1: full) of the way to the task's own, as
    MobileDock-v1.set_start_ranges' arguments."""
    _check_fraction(fraction)
    bearing = _lerp(EASY_BEARING_DEG, FULL_BEARING_DEG, fraction)
    heading = _lerp(EASY_HEADING_DEG, FULL_HEADING_DEG, fraction)
    return dict(
        distance=tuple(
            _lerp(e, f, fraction) for e, f in zip(EASY_DISTANCE, FULL_DISTANCE, strict=True)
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
    docked; the window restarts at each level, so a level is judged on its own episodes."""

    levels: int = 10
    promote_at: float = 0.6
    window: int = 20
    level: int = 0
    recent: deque = field(default_factory=deque)

    def __post_init__(self):
        if self.levels < 1 or self.window < 1 or not 0.0 < self.promote_at <= 1.0:
            raise ValueError(
                f"curriculum needs levels >= 1, window >= 1 and promote_at in (0, 1], got "
                f"{self.levels}, {self.window}, {self.promote_at}"
            )
        if not 0 <= self.level <= self.levels:
            raise ValueError(f"curriculum level {self.level} is outside [0, {self.levels}]")
        self.recent = deque(self.recent, maxlen=self.window)

    @property
    def fraction(self) -> float:
        return self.level / self.levels

    def record(self, docked: bool) -> bool:
        """Count one finished training episode; True when this moved the curriculum up."""
        self.recent.append(bool(docked))
        full = len(self.recent) == self.window
        if self.level < self.levels and full and sum(self.recent) >= self.promote_at * self.window:
            self.level += 1
            self.recent.clear()
            return True
        return False

    def state_dict(self) -> dict:
        return dict(level=self.level, recent=[int(r) for r in self.recent])

    def load_state_dict(self, state: dict) -> None:
        if not 0 <= int(state["level"]) <= self.levels:
            raise ValueError(f"curriculum level {state['level']} is outside [0, {self.levels}]")
        self.level = int(state["level"])
        self.recent = deque((bool(r) for r in state["recent"]), maxlen=self.window)


@dataclass
class StartCurriculum(Curriculum):
    """The start region, widened level by level (`start_ranges`)."""

    def ranges(self) -> dict[str, tuple[float, float]]:
        return start_ranges(self.fraction)


@dataclass
class ObstacleCurriculum(Curriculum):
    """The obstacles' offset from the line, narrowed level by level (`obstacle_offset`); it
    counts the cluttered tasks' episodes only."""

    levels: int = 5

    def offset(self) -> tuple[float, float]:
        return obstacle_offset(self.fraction)
