"""What every long job shares: its device, its seeds, and the rule for reusing a run folder."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch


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
