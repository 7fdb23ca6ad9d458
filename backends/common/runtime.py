"""The process settings of a run, set in one place: the device, torch's CPU threads and the seeds.

:func:`setup` is what the training loop calls first; the harness (benchmarks/run.py) leaves all
three to it.
"""

from __future__ import annotations

import random

import numpy as np
import torch

from .config import RunConfig
from .devices import resolve_device


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, NumPy's global generator and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def setup(run: RunConfig) -> torch.device:
    """Resolve ``run.device`` (``auto`` -> ``cuda`` when available, else ``cpu``), set torch's CPU
    threads to ``run.threads`` (0 leaves torch's default) and seed everything with ``run.seed``;
    returns the device."""
    device = resolve_device(run.device)
    if run.threads:
        torch.set_num_threads(int(run.threads))
    seed_everything(int(run.seed))
    return device
