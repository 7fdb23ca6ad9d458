"""The agent protocol: what an algorithm gives :func:`dreamsmooth.backends.common.loop.train`.

The loop owns everything that is the same for every algorithm (envs, smoother, replay buffer with
:class:`dreamsmooth.RewardSmoothing` on its write path, collection, the update schedule,
evaluation and reward diagnostics, logging, checkpoints, resume, progress). An algorithm is an
object with the methods below, built by its ``build_agent(cfg, env, device)`` (see
:mod:`dreamsmooth.backends.registry`); the loop checks it with :func:`check_agent` right after
building it, so an agent without a required method fails at once, naming the method and the
backend. Shapes: ``B`` envs, ``T`` steps.

Required (:data:`REQUIRED_METHODS`, plus the attributes ``device`` and ``spec``), all data on the
agent's ``device``:

- ``spec``: a :class:`TrainSpec`; ``device``: a ``torch.device``.
- ``initial_state(batch) -> state``: the recurrent state of ``batch`` envs before their first step.
- ``act(obs, state, explore)``: ``obs`` a TensorDict ``[B]`` with the observation keys of
  :attr:`TrainSpec.obs_keys` and ``"is_init"`` (bool ``[B, 1]``, True at an episode's first
  observation); ``state`` the agent's recurrent state for those envs (what
  :meth:`Agent.initial_state` or the previous ``act`` returned). Returns the env actions
  ``[B, *action_spec.shape]`` (in the env's spec: bounds, one-hot) and the new state.
  ``explore=False`` is the greedy policy of evaluations.
- ``update(batch)``: a TensorDict ``[batch_size, length]`` of consecutive replay steps, in
  torchrl's layout: root observations and ``is_init``, ``action`` (as stored, the env's), and under
  ``"next"`` the next observations, ``reward`` (the smoothed reward: the only one an agent may
  train on), ``reward_raw``, ``done``/``terminated``/``truncated``. Returns ``{name: float}``
  (logged as ``train/<name>``).
- ``predict_rewards(episode)``: an evaluation episode ``[T]`` in the same layout (without
  ``reward_raw``); returns the reward model's prediction ``[T]`` for each transition, for the
  diagnostics (the paper's Figs. 2, 6).
- ``state_dict()`` / ``load_state_dict(state)``: networks, optimisers and any training state
  (a recurrent carry, normalisation statistics) for checkpoints; tensors may be on any device.
  Neither the loop's counters (the :class:`Clock`) nor what ``observe`` received belong here: the
  loop restores both on resume.

Optional hooks (:data:`OPTIONAL_HOOKS`; an agent without one gets the default):

- ``bind_clock(clock)``: called once, right after the agent is built (before any ``act``,
  ``update`` or ``load_state_dict``), with the loop's read-only :class:`Clock`: agent steps, env
  steps (frames) and updates so far, always current (inside a collection chunk too) and right
  after a resume. Schedules that depend on training progress read it instead of keeping counters
  of their own. Default: the agent is given no clock.
- ``observe(steps)``: every step the replay writes, once each, in write order: a TensorDict
  ``[N]`` of transitions in ``update``'s layout (root observations rebuilt; reset entries
  dropped; ``("next", "reward")`` smoothed, i.e. as stored; ``stream_id``/``stream_step`` ids),
  called right after each write (collection chunks, demonstrations, the pending steps a resume
  flushes). On resume it is first called with every transition the restored replay holds, oldest
  first, so an agent's copy of the data never needs a checkpoint. Default: not called.
- ``wrap_env(env) -> env``: transforms the algorithm needs on each env (train and eval), e.g.
  action scaling. Default: the env as it is.
- ``stats() -> dict``: statistics of acting since the last call (planner values), logged as
  ``train/<name>``. Default: none.
- ``priorities() -> Tensor [batch_size]``: with a prioritized replay
  (:attr:`TrainSpec.prioritized`), the new priority of each window of the last ``update`` (in
  its batch order); the loop writes them back to the sampler. The batch then also carries
  ``"priority_weight"`` ``[batch_size]``, the importance-sampling weights of its windows.
  Required when ``spec.prioritized`` is set. Default: none (uniform windows).
- ``demo_source``: an attribute, a :class:`~.demos.DemoSource` (or ``None``): the demonstration
  episodes a new run writes into the replay before collecting (:mod:`.demos`). Default ``None``:
  no demonstrations.
- ``observe_demonstrations(batch)``: after those demonstrations are written (new runs only), all
  of their transitions ``[N, 1]`` (``update``'s layout, smoothed rewards) at once. They also reach
  ``observe``; this hook is for an agent that treats demonstrations apart. Default: not called.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase

IS_INIT = "is_init"
PRIORITY_WEIGHT = "priority_weight"

#: the methods every agent must have (see the module docstring)
REQUIRED_METHODS = ("initial_state", "act", "update", "predict_rewards", "state_dict", "load_state_dict")
#: the hooks the loop calls where an agent has them, with what it does otherwise
OPTIONAL_HOOKS = {
    "bind_clock": "the agent is given no clock",
    "observe": "not called",
    "wrap_env": "the env as it is",
    "stats": "no acting statistics",
    "priorities": "none (required with spec.prioritized)",
    "demo_source": "None: no demonstrations",
    "observe_demonstrations": "not called",
}


@dataclass(frozen=True)
class PrioritizedReplay:
    """Prioritised experience replay (Schaul et al. 2016) over window starts: a window starting at
    entry ``i`` is sampled with probability ``p_i^alpha / sum_j p_j^alpha`` (``p_i`` the priority
    the agent last gave it, ``eps`` added; new entries get the largest priority so far) and carries
    the importance weight ``(N P_i)^-beta``, divided by the largest weight of its batch."""

    alpha: float
    beta: float
    eps: float = 1e-6

    def __post_init__(self):
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"prioritized replay alpha must be in [0, 1], got {self.alpha}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"prioritized replay beta must be in [0, 1], got {self.beta}")
        if self.eps <= 0:
            raise ValueError(f"prioritized replay eps must be > 0, got {self.eps}")


@dataclass(frozen=True)
class TrainSpec:
    """How an agent collects, what it samples, and when it starts learning.

    - ``capacity``: replay size in agent steps (the loop makes it no larger than the run).
    - ``batch_size`` windows of ``length`` consecutive steps per sample.
    - ``across_episodes``: windows run over episode ends within one env's stream (DreamerV3: the
      RSSM resets at ``is_init``), otherwise a window lies inside one episode (TD-MPC).
    - ``obs_keys``: the observation keys to store (and give to ``act``).
    - ``learning_starts``: random-policy agent steps before the first update (prefill / seed steps).
    - ``update_ratio``: updates per agent step after that; ``pretrain_updates``: one burst of
      updates instead, at the first step updates are possible (TD-MPC's pre-training).
      The first update also waits until the replay can give a window (not a field: the loop
      computes it): ``length + 2`` stored entries with one env, ``num_envs * (length + 2 +
      future_radius)`` with several (the smoothing transform holds back each stream's newest
      ``future_radius`` steps).
    - ``collect_steps``: agent steps of each env per collection chunk (updates follow each chunk; with ``env.overlap`` they run during the next chunk's steps).
    - ``num_envs``: envs stepped in lockstep (each its own replay stream).
    - ``storage``: ``"memory"`` (torchrl ``LazyTensorStorage``) or ``"memmap"``
      (``LazyMemmapStorage`` under the run dir, for replays larger than RAM).
    - ``prioritized``: ``None`` (uniform windows) or a :class:`PrioritizedReplay` (TD-MPC's PER;
      single env only, and the agent must have ``priorities()``).
    """

    capacity: int
    batch_size: int
    length: int
    across_episodes: bool
    obs_keys: tuple[str, ...]
    learning_starts: int
    update_ratio: float
    pretrain_updates: int = 0
    collect_steps: int = 1
    num_envs: int = 1
    storage: str = "memory"
    prioritized: PrioritizedReplay | None = None


@runtime_checkable
class Agent(Protocol):
    device: torch.device
    spec: TrainSpec

    def initial_state(self, batch: int) -> Any: ...

    def act(self, obs: TensorDictBase, state: Any, explore: bool) -> tuple[torch.Tensor, Any]: ...

    def update(self, batch: TensorDictBase) -> dict[str, float]: ...

    def predict_rewards(self, episode: TensorDictBase) -> torch.Tensor: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class Clock:
    """The loop's counters as an agent reads them (see ``bind_clock``); read-only.

    - ``agent_steps``: env steps taken by the agent, all envs together (the run's budget unit);
      during a collection chunk it counts the lockstep steps done so far, so ``act`` sees the
      agent steps taken before its own step.
    - ``env_steps``: frames, ``agent_steps * action_repeat``.
    - ``updates``: ``update`` calls completed (an ``update`` sees the number before itself).
    """

    __slots__ = ("_agent_steps", "_updates", "_action_repeat")

    def __init__(self, agent_steps: int = 0, updates: int = 0, action_repeat: int = 1):
        if int(action_repeat) < 1:
            raise ValueError(f"action_repeat must be >= 1, got {action_repeat}")
        self._agent_steps, self._updates, self._action_repeat = int(agent_steps), int(updates), int(action_repeat)

    @property
    def agent_steps(self) -> int:
        return self._agent_steps

    @property
    def env_steps(self) -> int:
        return self._agent_steps * self._action_repeat

    @property
    def updates(self) -> int:
        return self._updates

    def __repr__(self) -> str:
        return f"Clock(agent_steps={self.agent_steps}, env_steps={self.env_steps}, updates={self.updates})"


class LoopClock(Clock):
    """The loop's side of the :class:`Clock` it hands to the agent: the only writer."""

    __slots__ = ()

    def set(self, agent_steps: int, updates: int) -> None:
        self._agent_steps, self._updates = int(agent_steps), int(updates)

    def tick(self, agent_steps: int) -> None:
        """``agent_steps`` more steps taken (one lockstep step of ``B`` envs: ``B``)."""
        self._agent_steps += int(agent_steps)


def check_agent(agent, backend: str) -> None:
    """Raise ``TypeError`` naming ``backend`` and what is missing when ``agent`` does not have the
    protocol's required methods and attributes (or has a hook that is not callable); the
    prioritized replay of ``agent.spec`` also needs ``priorities()``."""
    where = f"backend {backend!r}: its agent {type(agent).__name__}"
    missing = [m for m in REQUIRED_METHODS if not callable(getattr(agent, m, None))]
    if missing:
        raise TypeError(f"{where} lacks the required method(s) {', '.join(missing)} of the agent protocol "
                        f"(dreamsmooth.backends.common.agent; required: {', '.join(REQUIRED_METHODS)})")
    spec = getattr(agent, "spec", None)
    if not isinstance(spec, TrainSpec):
        raise TypeError(f"{where} needs a 'spec' attribute that is a TrainSpec, got {type(spec).__name__}")
    if not isinstance(getattr(agent, "device", None), torch.device):
        raise TypeError(f"{where} needs a 'device' attribute that is a torch.device, "
                        f"got {type(getattr(agent, 'device', None)).__name__}")
    for hook in OPTIONAL_HOOKS:
        if hook != "demo_source" and getattr(agent, hook, None) is not None and not callable(getattr(agent, hook)):
            raise TypeError(f"{where} has a hook {hook!r} that is not callable")
    if spec.prioritized is not None and not callable(getattr(agent, "priorities", None)):
        raise TypeError(f"{where} lacks the method priorities, which its prioritized replay "
                        "(spec.prioritized) requires")
