"""``device=auto|cpu|cuda|cuda:N``: one resolution for every backend and the harness."""

from __future__ import annotations

import torch

ALLOWED = "auto, cpu, cuda, cuda:<index>"


def resolve_device(value) -> torch.device:
    """``auto`` -> ``cuda`` when available, else ``cpu``; ``cuda``/``cuda:N`` without CUDA (or with
    too few GPUs) and anything else raise a ``ValueError`` naming ``device`` and the allowed values."""
    value = "auto" if value is None else str(value)
    if value == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(value)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"device: {value!r} is not a device; allowed values: {ALLOWED}") from e
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"device: {value!r}; allowed values: {ALLOWED}")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device: {value!r} requested but CUDA is not available here; allowed values: auto, cpu")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"device: {value!r} but only {torch.cuda.device_count()} CUDA device(s) are visible")
    return device
