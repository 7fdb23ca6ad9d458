"""What every backend shares: the one training loop and its parts.

- :mod:`.loop`: ``train(cfg, run_dir, build_agent)``, the training loop of every backend;
- :mod:`.agent`: the agent protocol (``act``, ``update``, ``predict_rewards``, ``state_dict``) and
  :class:`~.agent.TrainSpec` (what an agent samples and when it learns);
- :mod:`.collect`: lockstep collection from several envs with the agent's recurrent state;
- :mod:`.replay`: the replay buffer with :class:`dreamsmooth.RewardSmoothing` on its write path;
- :mod:`.evaluate`: evaluation episodes and the reward diagnostics;
- :mod:`.schedules`: ``Every`` / ``Ratio``, checkpointable;
- :mod:`.metrics`: the names of every logged metric;
- :mod:`.devices`: ``device=auto|cpu|cuda|cuda:N``;
- :mod:`.run_logger`: :class:`~.run_logger.RunLogger` (``metrics.csv`` + TensorBoard/W&B, resumable);
- :mod:`.diagnostics`: reward-prediction rates (the paper's Fig. 6) and per-episode reward curves;
- :mod:`.checkpoint`: atomic checkpoints, RNG state; :mod:`.replay_log`: incremental replay checkpoints;
- :mod:`.progress`: progress reporting to the harness's progress bar.
"""

import importlib

__all__ = ["RunLogger", "checkpoint", "diagnostics", "metrics", "progress", "run_logger"]
_SUBMODULES = {"checkpoint", "diagnostics", "metrics", "progress", "run_logger"}


def __getattr__(name: str):
    # imported on first use (PEP 562): reading the metric names (metrics.py) loads no torch
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name == "RunLogger":
        return importlib.import_module(".run_logger", __name__).RunLogger
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
