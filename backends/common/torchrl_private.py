"""Every private torchrl symbol the project uses, in one place, behind small functions.

torchrl may change anything whose name starts with ``_`` in any release. Nothing else in
``dreamsmooth`` imports or reads such a symbol: it calls the functions here, and
``tests/test_torchrl_private.py`` checks each symbol on a tiny case, so a torchrl release that
removes or changes one fails that test with the symbol's name (pyproject.toml bounds torchrl to
the minor version the suite passes on). tensordict's private API is not used.

Symbols, what they are used for, and why no public API does it (torchrl 0.15):

Replay buffer (``torchrl.data.ReplayBuffer`` and its ``RoundRobinWriter``)
    ``ReplayBuffer._extend(data)``: :func:`extend_untransformed`, writing steps that are already
        transformed (the incremental replay log reloads smoothed steps); ``extend`` would run the
        write transforms (reward smoothing) a second time, and no public method skips them.
    ``RoundRobinWriter._cursor`` / ``_write_count``: :func:`write_cursor` (the storage slot the
        next write overwrites, where a full circular buffer's oldest entry is) and
        :func:`set_write_position` (a reloaded replay continues at its saved slot and count).
        torchrl exposes ``ReplayBuffer.write_count`` read-only and no cursor at all.

Samplers (``torchrl.data.replay_buffers.samplers.SliceSampler``)
    ``_trajectory._FragmentedTrajectoryIndex`` and ``SliceSampler._fragmented_index``:
        :func:`fragmented_runs`, the storage slots of each trajectory of an interleaved
        (fragmented) storage, as torchrl's own fragmented sampling finds them.
    ``SliceSampler._adjusted_batch_size``: :func:`slice_batch_shape`, (slice length, number of
        slices) for a batch size, as torchrl's ``sample`` computes them.
    ``SliceSampler._finalize_index``: :func:`finalize_slice_index`, the index and info torchrl's
        ``sample`` returns for chosen windows (truncation marks, ``strict_length`` handling).
    ``Sampler._rng``: :func:`sampler_generator`, the generator ``ReplayBuffer.set_rng`` installs
        (sampling must follow the buffer's seed); there is no getter.
    ``SliceSampler._sample_slices`` / ``_sample_fragmented``: the hooks ``SliceSampler.sample``
        dispatches to once it has found the trajectories; ``SparseOversamplingSampler`` overrides
        both to choose its own windows (:data:`SLICE_SAMPLER_HOOKS`). ``sample`` itself cannot be
        overridden for fragmented storages (torchrl refuses it).

DreamerV3 (``torchrl.modules.models.model_based``)
    ``_default_bins``: :func:`default_bins`, the two-hot support torchrl's DreamerV3 heads use.
    ``_unimix_probs``: :func:`unimix_probs`, the uniform-mix of categorical probabilities.
    ``_straight_through_categorical``: :func:`straight_through_categorical`, the straight-through
        one-hot sample of the RSSM latents.
    ``RSSMPriorV3._update_belief`` and ``RSSMPosteriorV3._logits``: :func:`rssm_update_belief` and
        :func:`rssm_posterior_logits`, one step of torchrl's RSSM as its own
        ``RSSMStateEstimatorV3`` / ``RSSMRolloutV3`` run it; their public ``forward`` works on
        TensorDicts with fixed keys, too slow for the per-step loop.

TD-MPC2 (``torchrl.trainers.algorithms.configs.modules``, ``torchrl.modules.planners``,
``torchrl.objectives``, ``torchrl.modules.models.tdmpc2``)
    ``_make_tdmpc2_mlp`` / ``_policy_prior`` / ``_q_ensemble`` / ``_world_model``:
        :func:`make_tdmpc2_mlp` and friends, the reference-exact TD-MPC2 networks; torchrl's public
        route to them is its Hydra config classes, which build a whole trainer.
    ``TdMpc2Planner._step`` / ``_policy_action`` / ``_next_latent`` / ``_q_value``:
        :func:`planner_step` and friends, one latent step of torchrl's planner, reused by the
        batched planner (torchrl plans one env at a time).
    ``TdMpc2QEnsemble._q_template``: :func:`q_ensemble_template`, the functional template that
        holds the Q ensemble's dropout outside the module tree (to switch it to eval mode).
    ``TdMpc2Loss._sequence_tensors``: :func:`loss_sequence_tensors`, the loss's own reading of a
        sampled sequence (observations, actions, rewards, ..., terminations).
    ``TdMpc2Loss._rollout``: the hook ``model_loss`` rolls the latents through; the episodic loss
        overrides it to keep the latents for its termination head (:data:`LOSS_ROLLOUT_HOOK`).

Envs (``torchrl.envs.GymWrapper``, ``DMControlWrapper``)
    ``_env``: :func:`wrapped_env`, the library env a torchrl wrapper holds (for its episode
        limit); the wrappers keep it only under this name.
    ``ParallelEnv._workers``: :func:`batched_env_workers`, the worker processes (to name the one
        that died, :mod:`.env_pool`); torchrl keeps them only under this name.
    ``ParallelEnv._wait_for_workers``: :func:`before_batched_wait`, work of the learner's process
        run after a step is sent and before its answers are awaited (:mod:`.env_pool`); torchrl's
        step sends and waits in one call and has no hook between the two.

C++ extension
    ``torchrl._torchrl`` ``SumSegmentTreeFp32`` / ``MinSegmentTreeFp32``:
        :func:`priority_tree_types`, the types a prioritized sampler's state holds, which a
        checkpoint loaded with ``weights_only=True`` must allow.

``BatchedTdMpc2Planner`` also defines ``_estimate_value`` and ``_inference_components``, names
torchrl's planner uses too; it overrides ``forward``, so torchrl never calls them and nothing
depends on torchrl's versions.

Not listed, because torchrl documents them as the way to extend it: a ``Transform``'s
``_call`` / ``_step`` / ``_reset`` / ``_inv_call`` and an ``EnvBase``'s ``_step`` / ``_reset`` /
``_set_seed``.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data.replay_buffers.samplers._trajectory import _FragmentedTrajectoryIndex
from torchrl.modules.models.model_based import _default_bins, _straight_through_categorical, _unimix_probs
from torchrl.trainers.algorithms.configs.modules import (
    _make_tdmpc2_mlp,
    _make_tdmpc2_policy_prior,
    _make_tdmpc2_q_ensemble,
    _make_tdmpc2_world_model,
)

#: SliceSampler hooks that SparseOversamplingSampler overrides (torchrl's ``sample`` calls them).
SLICE_SAMPLER_HOOKS = ("_sample_slices", "_sample_fragmented")
#: the TdMpc2Loss hook that ``model_loss`` rolls latents through (the episodic loss overrides it).
LOSS_ROLLOUT_HOOK = "_rollout"


# ---------------------------------------------------------------------- replay buffer
def extend_untransformed(rb, data) -> torch.Tensor:
    """``rb.extend(data)`` without the write transforms (``data`` is already transformed);
    returns the storage indices written."""
    return rb._extend(data)


def write_cursor(rb) -> int:
    """The storage slot ``rb``'s round-robin writer overwrites next."""
    return int(rb.writer._cursor)


def set_write_position(rb, cursor: int, count: int) -> None:
    """Make ``rb``'s next write go to storage slot ``cursor`` with ``count`` steps written so far."""
    writer = rb.writer
    writer._cursor = int(cursor)
    writer._write_count = int(count)


# ---------------------------------------------------------------------- samplers
def fragmented_runs(sampler, storage) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Trajectories of a fragmented storage as packed runs ``(slots [N], offsets [R], lengths [R])``
    (int64): run ``r`` is ``slots[offsets[r] : offsets[r] + lengths[r]]``, in step order. The index
    is cached on ``sampler`` (where torchrl's SliceSampler keeps it) and refreshed incrementally."""
    indexer = sampler._fragmented_index
    if indexer is None or indexer.trajectory_key != sampler.traj_key or indexer.step_key != sampler.step_key:
        indexer = sampler._fragmented_index = _FragmentedTrajectoryIndex(sampler.traj_key, sampler.step_key)
    indexer.refresh(storage)
    slots, offsets, lengths = indexer.runs()
    return slots.long(), offsets.long(), lengths.long()


def slice_batch_shape(sampler, batch_size: int) -> tuple[int, int]:
    """``(slice length, number of slices)`` a SliceSampler draws for ``batch_size``."""
    return sampler._adjusted_batch_size(batch_size)


def finalize_slice_index(sampler, **kwargs) -> tuple[tuple[torch.Tensor, ...], dict[str, Any]]:
    """What a SliceSampler's ``sample`` returns for the chosen windows (``index``, ``num_slices``,
    ``seq_length``, ``target_seq_length``, ``mask_flat``, ``storage``)."""
    return sampler._finalize_index(**kwargs)


def sampler_generator(sampler) -> torch.Generator | None:
    """The generator the replay buffer gave ``sampler`` (``None``: torch's global one)."""
    return sampler._rng


# ---------------------------------------------------------------------- DreamerV3
def default_bins(num_bins: int, *, device=None, dtype=None) -> torch.Tensor:
    """torchrl's DreamerV3 two-hot support of ``num_bins`` values."""
    return _default_bins(num_bins, device=device, dtype=dtype)


def unimix_probs(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """``(1 - unimix) * softmax(logits) + unimix / K`` over the last dimension."""
    return _unimix_probs(logits, unimix)


def straight_through_categorical(logits: torch.Tensor, unimix: float = 0.0) -> torch.Tensor:
    """A one-hot sample of ``logits`` (uniform-mixed by ``unimix``) with straight-through gradients."""
    return _straight_through_categorical(logits, unimix)


def rssm_update_belief(prior, stoch: torch.Tensor, deter: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """The next deterministic state of an ``RSSMPriorV3`` from the stochastic state, the state and the action."""
    return prior._update_belief(stoch, deter, action)


def rssm_posterior_logits(posterior, deter: torch.Tensor, embed: torch.Tensor) -> torch.Tensor:
    """An ``RSSMPosteriorV3``'s latent logits ``[..., stoch, classes]`` from the state and the observation embedding."""
    return posterior._logits(deter, embed)


# ---------------------------------------------------------------------- TD-MPC2
def make_tdmpc2_mlp(**kwargs):
    """torchrl's TD-MPC2 MLP (Linear -> LayerNorm -> Mish blocks)."""
    return _make_tdmpc2_mlp(**kwargs)


def make_tdmpc2_policy_prior(**kwargs):
    """torchrl's TD-MPC2 policy prior (a TensorDictModule)."""
    return _make_tdmpc2_policy_prior(**kwargs)


def make_tdmpc2_q_ensemble(**kwargs):
    """torchrl's TD-MPC2 Q ensemble (``TdMpc2QEnsemble``)."""
    return _make_tdmpc2_q_ensemble(**kwargs)


def make_tdmpc2_world_model(**kwargs):
    """torchrl's TD-MPC2 world model (encoder, dynamics, reward head)."""
    return _make_tdmpc2_world_model(**kwargs)


def planner_step(planner, latent: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(next latent, reward logits)`` of one step of a ``TdMpc2Planner``'s world model."""
    return planner._step(latent, action)


def planner_policy_action(planner, latent: torch.Tensor) -> torch.Tensor:
    """The policy prior's action for ``latent``, as a ``TdMpc2Planner`` samples it."""
    return planner._policy_action(latent)


def planner_next_latent(planner, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """The next latent only (no reward) of a ``TdMpc2Planner``'s world model."""
    return planner._next_latent(latent, action)


def planner_q_value(planner, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """A ``TdMpc2Planner``'s Q estimate ``[..., 1]`` (mean of two random ensemble members)."""
    return planner._q_value(latent, action)


def q_ensemble_template(q_ensemble) -> torch.nn.Module | None:
    """The functional template a ``TdMpc2QEnsemble`` keeps outside its module tree, if any."""
    return getattr(q_ensemble, "_q_template", None)


def loss_sequence_tensors(loss, sample) -> tuple[torch.Tensor, ...]:
    """A ``TdMpc2Loss``'s reading of a sampled sequence ``[..., H]``: ``(observation, action,
    next_observation, reward, terminated)`` as its ``model_loss`` uses them."""
    return loss._sequence_tensors(sample)


# ---------------------------------------------------------------------- envs, C++ extension
def wrapped_env(env) -> Any | None:
    """The library env (gymnasium, dm_control) a torchrl ``GymWrapper`` / ``DMControlWrapper``
    holds, or ``None`` if ``env`` is not such a wrapper."""
    return getattr(env, "_env", None)


def batched_env_workers(env) -> list:
    """The worker processes (``multiprocessing.Process``) of a torchrl ``ParallelEnv`` (none before it starts)."""
    return list(vars(env).get("_workers") or [])  # (getattr on a ParallelEnv not started raises)


def before_batched_wait(env, hook) -> None:
    """Make the torchrl ``ParallelEnv`` ``env`` call ``hook()`` each time it has sent its workers a
    command (a step, a reset) and is about to wait for their answers."""
    wait = env._wait_for_workers

    def hooked_wait(*args, **kwargs):
        hook()
        return wait(*args, **kwargs)

    env._wait_for_workers = hooked_wait


def priority_tree_types() -> list:
    """torchrl's prioritized-sampler segment-tree types (empty for a build without its C++ extension)."""
    try:
        from torchrl import _torchrl
    except ImportError:
        return []
    return [getattr(_torchrl, n) for n in ("SumSegmentTreeFp32", "MinSegmentTreeFp32") if hasattr(_torchrl, n)]
