"""Expert demonstrations for behaviour cloning: the observations PPO sees (flattened rgb and
state) and the expert's continuous actions, in one compressed .npz written atomically.

    python -m mani_dock.expert --episodes 20 --record data/demos/expert.npz
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from mani_dock.learning.obs_spec import ObsSpec
from mani_dock.runs import atomic_write

DEMO_FORMAT = "mani_dock.demos/1"


def save_demos(
    path: Path, rgb: np.ndarray, state: np.ndarray, actions: np.ndarray, meta: dict
) -> None:
    if not len(rgb) == len(state) == len(actions):
        raise ValueError("rgb, state and actions need one row per step")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(meta, format=DEMO_FORMAT, steps=len(actions))
    with atomic_write(path) as tmp:
        np.savez_compressed(
            tmp,
            rgb=rgb.astype(np.uint8),
            state=state.astype(np.float32),
            actions=actions.astype(np.float32),
            meta=np.array(json.dumps(meta)),
        )


STEP_KEYS = ("rgb", "state", "actions")


class EpisodeParts:
    """A recording in progress, kept as a folder of parts beside its file (`NAME.parts/`) so a
    killed recording resumes: every `every` episodes the new steps and per-episode results go to
    one more part, written atomically; `finish` joins them into the demonstrations file and
    removes the folder. `options` (what defines the recording) must match to resume."""

    def __init__(self, path: Path, options: dict, every: int):
        if every <= 0:
            raise ValueError(f"a part every {every} episodes: it must be positive")
        self.path, self.options, self.every = Path(path), options, every
        self.dir = self.path.with_name(self.path.stem + ".parts")
        self.results: list[dict] = []
        self._saved: list[dict[str, np.ndarray]] = []
        self._new: list[dict[str, np.ndarray]] = []
        self._new_results: list[dict] = []

    def resume(self) -> list[dict]:
        """The results of the episodes already recorded (none for a new recording); a clear
        error when the folder was made with other options."""
        if self.path.exists():
            self._refuse_finished()
        manifest = self.dir / "options.json"
        if not manifest.is_file():
            if self.dir.exists() and any(self.dir.iterdir()):
                raise SystemExit(
                    f"{self.dir} is not a recording in progress (no options.json): move it away"
                    " before recording to this path"
                )
            return []
        made_with = json.loads(manifest.read_text())
        changed = sorted(
            k
            for k in made_with.keys() | self.options.keys()
            if made_with.get(k) != self.options.get(k)
        )
        if changed:
            diff = ", ".join(
                f"{k}={made_with.get(k)!r} there, {self.options.get(k)!r} now" for k in changed
            )
            raise SystemExit(
                f"{self.dir} holds a recording made with other options ({diff}): rerun it with"
                " those, or delete the folder to start afresh"
            )
        parts = [p for p in self.dir.glob("part_*.npz") if not p.name.endswith(".tmp.npz")]
        for part in sorted(parts):  # a part half-written when killed is only a .tmp file
            with np.load(part) as data:
                if "actions" in data:  # a part of failed episodes only keeps no step
                    self._saved.append({k: data[k] for k in STEP_KEYS})
                self.results += json.loads(str(data["results"]))
        return list(self.results)

    def _refuse_finished(self) -> None:
        """A demonstrations file already at the path is never overwritten: with these options
        it is done, with others (or none on file) it is another recording."""
        try:
            with np.load(self.path) as data:
                theirs = json.loads(str(data["meta"])).get("recording")
        except Exception:
            theirs = None
        if theirs == self.options:
            raise SystemExit(f"{self.path} is already recorded with these options")
        changed = sorted(k for k in self.options if (theirs or {}).get(k) != self.options[k])
        raise SystemExit(
            f"{self.path} holds another recording (differs in: {', '.join(changed)}): pick "
            "another --record path or delete it"
        )

    def add(self, result: dict, steps: dict[str, np.ndarray] | None = None) -> None:
        """One finished episode: its result and the steps to keep (rgb, state, actions), if any."""
        if steps is not None:
            self._new.append(steps)
        self._new_results.append(result)
        self.results.append(result)
        if len(self._new_results) >= self.every:
            self._write_part()

    def _write_part(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        manifest = self.dir / "options.json"
        if not manifest.is_file():
            manifest.write_text(json.dumps(self.options, indent=1))
        chunk = (
            {k: np.concatenate([e[k] for e in self._new]) for k in STEP_KEYS} if self._new else {}
        )
        first = len(self.results) - len(self._new_results)
        part = self.dir / f"part_{first:06d}.npz"
        with atomic_write(part) as tmp:
            np.savez_compressed(tmp, **chunk, results=np.array(json.dumps(self._new_results)))
        if chunk:
            self._saved.append(chunk)
        self._new, self._new_results = [], []

    def steps(self) -> dict[str, np.ndarray]:
        """All kept steps so far, in episode order."""
        chunks = self._saved + self._new
        if not chunks:
            return {}
        return {k: np.concatenate([c[k] for c in chunks]) for k in STEP_KEYS}

    def finish(self, meta: dict) -> int:
        """Write the demonstrations file (atomically) and remove the parts; the steps written."""
        steps = self.steps()
        if not steps:
            raise SystemExit("no docked episode to record")
        spec = ObsSpec(
            control_mode=meta["control_mode"],
            detection_memory=bool(meta.get("detection_memory", False)),
            laser_memory=bool(meta.get("laser_memory", False)),
            rgb=tuple(steps["rgb"].shape[1:]),
            state=tuple(steps["state"].shape[1:]),
        )
        save_demos(
            self.path, **steps, meta=dict(meta, obs_spec=spec.to_dict(), recording=self.options)
        )
        shutil.rmtree(self.dir, ignore_errors=True)
        return len(steps["actions"])


# what every file of one training set must agree on
SHARED_META = ("obs_spec",)


def load_demos(paths: Path | Sequence[Path], device: torch.device | str = "cpu") -> dict:
    """One or several demonstration files as one set: {"rgb", "state", "actions"} tensors and
    "meta" (the files' own metas under "files"); a clear error for anything else, or for files
    recorded with different controllers or observations."""
    paths = [Path(paths)] if isinstance(paths, (str, Path)) else [Path(p) for p in paths]
    if not paths:
        raise SystemExit("no demonstrations file given")
    sets = [_load_one(p, device) for p in paths]
    first = sets[0]["meta"]
    for path, demos in zip(paths[1:], sets[1:], strict=True):
        for key in SHARED_META:
            if demos["meta"].get(key) != first.get(key):
                raise SystemExit(
                    f"{path} has {key}={demos['meta'].get(key)}, {paths[0]} has {first.get(key)}:"
                    " demonstrations trained together must share it"
                )
    if len(sets) == 1:
        return dict(sets[0], meta=dict(first, files=[first]))
    meta = {k: first.get(k) for k in SHARED_META} | dict(
        format=DEMO_FORMAT,
        steps=sum(d["meta"]["steps"] for d in sets),
        episodes=sum(d["meta"].get("episodes", 0) for d in sets),
        files=[d["meta"] for d in sets],
    )
    arrays = {k: torch.cat([d[k] for d in sets]) for k in ("rgb", "state", "actions")}
    return dict(arrays, meta=meta)


def _load_one(path: Path, device: torch.device | str) -> dict:
    if not path.is_file():
        raise SystemExit(
            f"--bc-demos {path} does not exist (record: python -m mani_dock.expert --record PATH)"
        )
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: torch.as_tensor(data[k]).to(device) for k in ("rgb", "state", "actions")}
    except Exception as exc:
        raise SystemExit(f"{path} is not a demonstrations file: {exc}") from None
    if meta.get("format") != DEMO_FORMAT or len(arrays["actions"]) == 0:
        raise SystemExit(f"{path} is not a non-empty {DEMO_FORMAT} file")
    meta.setdefault("laser_memory", False)  # files from before the option had none
    meta["obs_spec"] = ObsSpec.of_saved(meta).to_dict()  # files from before the spec: their facts
    return dict(arrays, meta=meta)


def to_branches(actions: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """Continuous [v, omega, d_tilt] commands to the paper's discrete branches (0 no-op, 1 plus,
    2 minus; see `DiscreteDockActions`): a command under half a branch's step is a no-op."""
    plus, minus = actions >= steps / 2, actions <= -steps / 2
    return torch.where(plus, 1, torch.where(minus, 2, 0))
