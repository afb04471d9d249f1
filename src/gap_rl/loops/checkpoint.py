"""Training checkpoints: everything needed to continue a run bit for bit.

Saved with ``torch.save`` (atomically) and read back with ``weights_only=True``:
model, EMA, optimiser and LR-scheduler state, the step, and the RNG states (torch's
global generator and the replay buffer's own).
"""

from __future__ import annotations

from pathlib import Path

import torch

from gap_rl.atomic import atomic_write

CHECKPOINT_FILE = "checkpoint.pt"


def save_checkpoint(folder: str | Path, state: dict) -> Path:
    path = Path(folder) / CHECKPOINT_FILE
    return atomic_write(path, lambda tmp: torch.save(state, tmp))


def load_checkpoint(folder: str | Path) -> dict | None:
    path = Path(folder) / CHECKPOINT_FILE
    if not path.is_file():
        return None
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"checkpoint {path} cannot be read with weights_only=True: {err}") from err
