"""DreamerV3 backend (torchrl 0.15 pieces + the 2023 reference's settings) with reward smoothing.

Entry point: :func:`train` (``dreamsmooth.backends.dreamer:train``): the common training loop
(:mod:`dreamsmooth.backends.common.loop`) with the :class:`~.agent.Dreamer` agent. Modules:
``presets`` (settings: ``paper`` and ``tiny``), ``dists`` (two-hot, one-hot, normal heads),
``layers`` and ``networks`` (encoder, decoder, RSSM), ``world_model``, ``behavior`` (imagination,
actor, critic), ``agent`` (updates, acting, the loop's agent protocol), ``batch`` (replay windows ->
the world model's batch, action mapping).
"""

from dreamsmooth.backends.common.loop import train as _train

from .agent import Dreamer, build_agent


#: action kinds the agent handles (the parametrised backend tests read these)
ACTIONS = ("continuous", "discrete")
#: observation keys it can use
OBSERVATIONS = ("observation", "pixels")


def train(cfg, run_dir) -> dict[str, float]:
    """Train (or resume) DreamerV3 on the harness config ``cfg`` in ``run_dir``; final metrics."""
    return _train(cfg, run_dir, build_agent)


__all__ = ["ACTIONS", "OBSERVATIONS", "Dreamer", "build_agent", "train"]
