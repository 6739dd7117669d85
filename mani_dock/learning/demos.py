"""Expert demonstrations for behaviour cloning: the observations PPO sees (flattened rgb and
state) and the expert's continuous actions, in one compressed .npz written atomically.

    python -m mani_dock.expert --episodes 20 --record data/demos/expert.npz
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

DEMO_FORMAT = "mani_dock.demos/1"


def save_demos(
    path: Path, rgb: np.ndarray, state: np.ndarray, actions: np.ndarray, meta: dict
) -> None:
    if not len(rgb) == len(state) == len(actions):
        raise ValueError("rgb, state and actions need one row per step")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    meta = dict(meta, format=DEMO_FORMAT, steps=len(actions))
    np.savez_compressed(
        tmp,
        rgb=rgb.astype(np.uint8),
        state=state.astype(np.float32),
        actions=actions.astype(np.float32),
        meta=np.array(json.dumps(meta)),
    )
    os.replace(tmp, path)


# what every file of one training set must agree on
SHARED_META = ("control_mode", "detection_memory", "lidar_pooling", "laser_memory", "obs_shapes")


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
    return dict(arrays, meta=meta)


def to_branches(actions: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """Continuous [v, omega, d_tilt] commands to the paper's discrete branches (0 no-op, 1 plus,
    2 minus; see `DiscreteDockActions`): a command under half a branch's step is a no-op."""
    plus, minus = actions >= steps / 2, actions <= -steps / 2
    return torch.where(plus, 1, torch.where(minus, 2, 0))
