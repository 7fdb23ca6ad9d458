"""The process settings of a run, set in one place: the device, torch's CPU threads and the seeds.

:func:`setup` is what the training loop calls first; the harness (benchmarks/run.py) leaves all
three to it. The offline reward-prediction study (benchmarks/reward_prediction.py), which has no
training loop, calls :func:`configure` and :func:`seed_everything` itself.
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


def configure(device="auto", threads: int = 0) -> torch.device:
    """Resolve ``device`` (``auto`` -> ``cuda`` when available, else ``cpu``; a bad value raises a
    ``ValueError`` naming ``device`` and the allowed values) and set torch's CPU threads to
    ``threads`` (0 leaves torch's default); returns the device."""
    resolved = resolve_device(device)
    if threads:
        torch.set_num_threads(int(threads))
    return resolved


def setup(run: RunConfig) -> torch.device:
    """The training loop's first step: :func:`configure` with ``run.device`` and ``run.threads``,
    then :func:`seed_everything` with ``run.seed``; returns the device."""
    device = configure(run.device, run.threads)
    seed_everything(int(run.seed))
    return device
