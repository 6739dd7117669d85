"""What every long job shares: its device, its seeds, its run folder and how it saves."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import random
from collections.abc import Collection, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch


def file_digest(path: Path) -> str:
    """The first 16 hex digits of a file's SHA-256: the weights, whatever the file is called."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def pick_device(spec: str) -> torch.device:
    """'auto': the GPU when there is one, else the CPU; anything else as torch reads it."""
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(spec)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def check_run_folder(checkpoint: Path, resume: bool, other: str) -> None:
    """Refuse to overwrite a run, or to resume one that is not there, before any work starts."""
    if checkpoint.exists() and not resume:
        raise SystemExit(
            f"{checkpoint.parent} already has a run: pass --resume to continue it, or {other}"
        )
    if resume and not checkpoint.exists():
        raise SystemExit(f"--resume: {checkpoint} does not exist")


def arg_strings(args: Any) -> dict[str, str]:
    """A dataclass of options as the strings saved beside a run (and compared on --resume);
    a tuple of paths is space-separated, so one path reads as it did when options took one."""

    def as_string(value: Any) -> str:
        if isinstance(value, (tuple, list)) and all(isinstance(v, Path) for v in value):
            return " ".join(str(v) for v in value)
        return str(value)

    return {k: as_string(v) for k, v in asdict(args).items()}


def check_resumed_options(
    saved: dict[str, str], now: dict[str, str], resumable: Collection[str], older: dict[str, str]
) -> None:
    """Refuse to resume a run with other run-defining options (every option not in
    `resumable`), naming the first that differs, before any work starts; `older[key]` is what a
    run saved before option `key` existed had."""
    for key, value in now.items():
        if key in resumable:
            continue
        was = saved.get(key, older.get(key))
        if was != value:
            raise SystemExit(f"--resume: this run was made with {key}={was}, not {value}")


def start_run_folder(run: Path, options: dict[str, str]) -> None:
    """Make a new run's folder and write its options (`arg_strings`) to args.json."""
    run.mkdir(parents=True, exist_ok=True)
    (run / "args.json").write_text(json.dumps(options, indent=1))


@contextlib.contextmanager
def folder_lock(folder: Path):
    """Hold `folder` for this process: a second job into it is refused by name (the lock goes
    with the process, so a killed job leaves none behind)."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SystemExit(
                f"{folder} is in use by another job: wait for it or pick another"
            ) from None
        yield


@contextlib.contextmanager
def atomic_write(path: Path) -> Iterator[Path]:
    """The one way files are written: yields a hidden temporary name beside `path`, with the
    same suffix (writers that pick a format by it still do), renamed to `path` when the block
    ends and removed if it fails: a kill never leaves half a file under the real name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def compact_optimizer_state(state: dict) -> dict:
    """An optimizer's `state_dict()` with its per-weight moments in bfloat16 and its step counts
    exact: the paper's network's resume checkpoint then stays under git's 20 MB file limit, so a
    run can go on on the next machine. `load_state_dict` casts them back to the weights' dtype."""

    def compact(key: str, value: Any) -> Any:
        if key != "step" and torch.is_tensor(value) and value.is_floating_point():
            return value.to(torch.bfloat16)
        return value

    per_weight = {
        index: {key: compact(key, value) for key, value in moments.items()}
        for index, moments in state["state"].items()
    }
    return {**state, "state": per_weight}


def save_atomic(path: Path, payload: dict) -> None:
    """torch.save, atomically."""
    with atomic_write(path) as tmp:
        torch.save(payload, tmp)


def write_json_atomic(path: Path, data: Any) -> None:
    """Compact, key-sorted JSON, atomically."""
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, sort_keys=True, separators=(",", ":")) + "\n")
