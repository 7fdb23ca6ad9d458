"""dreamsmooth: reward smoothing (DreamSmooth, ICLR 2024) for model-based RL.

The user-facing core is two objects::

    from dreamsmooth import RewardSmoother, RewardSmoothing
    smoother = RewardSmoother("gaussian", sigma=3.0)      # smooth an episode: smoother(rewards)
    rb = ReplayBuffer(storage=LazyTensorStorage(100_000), transform=RewardSmoothing(smoother))
"""

import importlib

# name -> the module that defines it; imported on first use (PEP 562), so that a script reading only
# ``dreamsmooth.backends.common.metrics`` (plot.py) does not load torch and torchrl to answer --help
_EXPORTS = {"RewardSmoother": ".smoother", "BOUNDARIES": ".smoother", "RewardSmoothing": ".replay_transform",
            "Kernel": ".kernels", "make_kernel": ".kernels", "KERNEL_NAMES": ".kernels"}

__all__ = ["RewardSmoother", "RewardSmoothing", "Kernel", "make_kernel", "KERNEL_NAMES", "BOUNDARIES"]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
