"""MBPO backend (``algo=mbpo``): Model-Based Policy Optimization (Janner et al., NeurIPS 2019) with
DreamSmooth's reward smoothing, on the common training loop (:mod:`dreamsmooth.backends.common.loop`).

The loop's replay smooths rewards on its write path, so the dynamics model learns the *smoothed*
reward (DreamSmooth, Lee et al., ICLR 2024, Sec. 5 / App. E); model rollouts go into the agent's
separate model buffer and are never smoothed. Written from the paper and the behaviour of
jannerm/mbpo and facebookresearch/mbrl-lib (no code copied).

Modules: :mod:`.ensemble` (probabilistic ensemble: 7 Gaussian swish MLPs, learned log-variance
bounds, NLL + weight decay, held-out early stopping, 5 elites), :mod:`.buffers` (agent-side real
copy and model buffer, rollout-length schedule), :mod:`.agent` (the loop's agent protocol: SAC on
torchrl's ``SACLoss``, model training and rollouts on the agent's own clock inside ``update``,
reward predictions, checkpoints), :mod:`.presets` (``paper``: Table 3 + jannerm defaults, and
``tiny``).

State observations only (``"observation"``): a pixel env is refused at build time with an error
naming the observation keys it has. Continuous, bounded actions only.

Deviations from jannerm/mbpo (each stated where it is implemented):

* the model's real data is the agent's deduplicated copy of the transitions the loop samples for
  ``update`` (the protocol gives no handle on the loop's replay), not the whole replay;
* model training and rollouts run on the agent's clock (``learning_starts + updates /
  update_ratio`` agent steps), epochs of ``epoch_length`` agent steps (not frames) counted from the
  end of the random steps;
* model targets are standardised as well as inputs; model rollouts never terminate (no per-env
  termination functions); one SAC update per loop update, ``update_ratio`` (G) per agent step.

TODO (not implemented): demonstration pre-training (paper Table 3: 30000 pre-training steps on
Hand and RoboDesk from 100 / 68 episodes of trained DreamerV3 policies, which replace the 5000
random steps). It needs proprioceptive states logged from pixel DreamerV3 policies and a way to seed
the loop's replay; until then the ``paper`` preset runs 5000 random steps on every env.
"""

from dreamsmooth.backends.common.loop import train as _train

from .agent import Mbpo, build_agent

#: action kinds the agent handles (the parametrised backend tests read these)
ACTIONS = ("continuous",)
#: observation keys it can use (state vectors only)
OBSERVATIONS = ("observation",)


def train(cfg, run_dir) -> dict[str, float]:
    """Train (or resume) MBPO on the harness config ``cfg`` in ``run_dir``; final metrics."""
    return _train(cfg, run_dir, build_agent)


__all__ = ["ACTIONS", "OBSERVATIONS", "Mbpo", "build_agent", "train"]
