"""MBPO backend (``algo=mbpo``): Model-Based Policy Optimization (Janner et al., NeurIPS 2019) with
DreamSmooth's reward smoothing, on the common training loop (:mod:`dreamsmooth.backends.common.loop`).

The loop's replay smooths rewards on its write path, so the dynamics model learns the *smoothed*
reward (DreamSmooth, Lee et al., ICLR 2024, Sec. 5 / App. E); model rollouts go into the agent's
separate model buffer and are never smoothed. Written from the paper and the behaviour of
jannerm/mbpo and facebookresearch/mbrl-lib (no code copied).

Modules: :mod:`.ensemble` (probabilistic ensemble: 7 Gaussian swish MLPs, learned log-variance
bounds, NLL + weight decay, held-out early stopping, 5 elites), :mod:`.buffers` (agent-side real
copy and model buffer, rollout-length schedule), :mod:`.sac` (SAC: torchrl ``SACLoss``'s math on
plain tensors, a batched Q ensemble), :mod:`.agent` (the loop's agent protocol: SAC updates,
model training and rollouts on the loop's clock inside ``update``,
reward predictions, checkpoints), :mod:`.presets` (``paper``: Table 3 + jannerm defaults, and
``tiny``).

State observations only (``"observation"``): a pixel env is refused at build time with an error
naming the observation keys it has. Continuous, bounded actions only.

Deviations from jannerm/mbpo (each stated where it is implemented):

* model training and rollouts run on the loop's clock in agent steps (not frames), epochs of
  ``epoch_length`` agent steps counted from the end of the random steps;
* model targets are standardised as well as inputs; model rollouts never terminate (no per-env
  termination functions); one SAC update per loop update, ``update_ratio`` (G) per agent step.

Demonstration pre-training (paper Table 3, Sec. 5): ``algo.demos=<run dir or .pt file>`` puts the
``algo.num_demos`` best episodes (by raw return) of an earlier run of any backend, or of a file,
into the loop's replay before collection (:mod:`dreamsmooth.backends.common.demos`; rewards
smoothed on insertion like any episode), hands them to the agent's real copy, and runs
``algo.pretrain_steps`` SAC updates with model refits on them (the loop's pre-training burst)
before the updates per agent step. The burst comes after the first collection chunk
(``collect_steps`` agent steps of the untrained policy; one step in the ``paper`` preset), where the
paper pre-trains before any online step. The paper's demonstrations were 100 (Hand) / 68
(RoboDesk) episodes of fully trained pixel DreamerV3 policies with their proprioceptive states
logged; a run here needs a run dir whose replay holds the ``observation`` vector.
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
