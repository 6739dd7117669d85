"""Expert demonstrations for behaviour cloning: the observations PPO sees (flattened rgb and
state) and the expert's continuous actions, in one compressed .npz written atomically.

    python -m mani_dock.expert --episodes 20 --record data/demos/expert.npz
"""

from __future__ import annotations

import json
import os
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


def load_demos(path: Path, device: torch.device | str = "cpu") -> dict:
    """{"rgb", "state", "actions"} tensors and "meta"; a clear error for anything else."""
    path = Path(path)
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
    return dict(arrays, meta=meta)


def to_branches(actions: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """Continuous [v, omega, d_tilt] commands to the paper's discrete branches (0 no-op, 1 plus,
    2 minus; see `DiscreteDockActions`): a command under half a branch's step is a no-op."""
    plus, minus = actions >= steps / 2, actions <= -steps / 2
    return torch.where(plus, 1, torch.where(minus, 2, 0))
