"""The private torchrl symbols behind dreamsmooth.backends.common.torchrl_private still exist and
behave as we use them; and no other module reaches into torchrl's private API.

A torchrl release that removes, renames or changes one of them fails here, with the symbol in the
test id and the message, instead of somewhere inside a training run.
"""

from __future__ import annotations

import ast
import functools
import importlib
import inspect
import math
import os
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SliceSampler
from torchrl.data.replay_buffers.samplers import Sampler

from dreamsmooth import RewardSmoother, RewardSmoothing
from dreamsmooth.backends.common import torchrl_private as tp

ROOT = Path(__file__).resolve().parents[1]


def _resolve(path: str):
    """``"module:Class.attr"`` -> the object."""
    module, _, attr = path.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


#: every private callable we use, with the parameters we pass (names, in order; self excluded)
CALLABLES = {
    "torchrl.data:ReplayBuffer._extend": ["data"],
    "torchrl.data.replay_buffers.samplers._trajectory:_FragmentedTrajectoryIndex": ["trajectory_key", "step_key"],
    "torchrl.data.replay_buffers:SliceSampler._adjusted_batch_size": ["batch_size"],
    "torchrl.data.replay_buffers:SliceSampler._finalize_index":
        ["index", "num_slices", "seq_length", "target_seq_length", "mask_flat", "storage"],
    "torchrl.data.replay_buffers:SliceSampler._sample_slices":
        ["lengths", "start_idx", "stop_idx", "seq_length", "num_slices", "storage_length", "traj_idx", "storage"],
    "torchrl.data.replay_buffers:SliceSampler._sample_fragmented": ["storage", "batch_size"],
    "torchrl.modules.models.model_based:_default_bins": ["num_bins", "device", "dtype"],
    "torchrl.modules.models.model_based:_unimix_probs": ["logits", "unimix"],
    "torchrl.modules.models.model_based:_straight_through_categorical": ["logits", "unimix"],
    "torchrl.modules.models.model_based:RSSMPriorV3._update_belief": ["state", "belief", "action"],
    "torchrl.modules.models.model_based:RSSMPosteriorV3._logits": ["belief", "obs_embedding"],
    "torchrl.trainers.algorithms.configs.modules:_make_tdmpc2_mlp": ["in_features", "out_features", "depth", "num_cells"],
    "torchrl.trainers.algorithms.configs.modules:_make_tdmpc2_policy_prior": ["latent_dim", "action_dim", "mlp_dim"],
    "torchrl.trainers.algorithms.configs.modules:_make_tdmpc2_q_ensemble": ["latent_dim", "action_dim", "mlp_dim"],
    "torchrl.trainers.algorithms.configs.modules:_make_tdmpc2_world_model": ["observation_dim", "action_dim", "latent_dim"],
    "torchrl.modules:TdMpc2Planner._step": ["latent", "action"],
    "torchrl.modules:TdMpc2Planner._policy_action": ["latent"],
    "torchrl.modules:TdMpc2Planner._next_latent": ["latent", "action"],
    "torchrl.modules:TdMpc2Planner._q_value": ["latent", "action"],
    "torchrl.objectives:TdMpc2Loss._sequence_tensors": ["sample"],
    "torchrl.objectives:TdMpc2Loss._rollout": ["observation", "action"],
}


@pytest.mark.parametrize("symbol", sorted(CALLABLES))
def test_private_callable_exists_and_takes_our_arguments(symbol):
    try:
        obj = _resolve(symbol)
    except (ImportError, AttributeError) as e:
        pytest.fail(f"torchrl no longer has {symbol} ({e}); update backends/common/torchrl_private.py")
    params = [p for p in inspect.signature(obj).parameters if p != "self"]
    missing = [p for p in CALLABLES[symbol] if p not in params]
    assert not missing, f"{symbol} no longer takes {missing} (its parameters: {params})"
    positional = [p for p in CALLABLES[symbol] if p in params[: len(CALLABLES[symbol])]]
    if symbol.endswith(("_update_belief", "_logits", "._step", "_next_latent", "_q_value", "_unimix_probs")):
        assert params[: len(positional)] == positional, f"{symbol}: we pass {positional} by position, it takes {params}"


# ---------------------------------------------------------------------- replay buffer
def _steps(n: int, start: int = 0) -> TensorDict:
    return TensorDict({"i": torch.arange(start, start + n),
                       "next": {"reward": torch.ones(n, 1), "done": torch.zeros(n, 1, dtype=torch.bool)}}, [n])


def test_extend_untransformed_skips_the_write_transforms():
    """ReplayBuffer._extend: smoothed steps (holding reward_raw) are refused by extend, which would
    smooth them again; extend_untransformed stores them as they are."""
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=RewardSmoothing(RewardSmoother("gaussian", sigma=1.0)))
    data = _steps(4)
    data["next", "reward_raw"] = torch.full((4, 1), 7.0)
    with pytest.raises(ValueError, match="already holds"):
        rb.extend(data)
    index = tp.extend_untransformed(rb, data)
    assert index.tolist() == [0, 1, 2, 3], "ReplayBuffer._extend no longer returns the slots written"
    assert rb[:]["i"].tolist() == [0, 1, 2, 3] and bool((rb[:]["next", "reward_raw"] == 7).all())


def test_write_cursor_and_set_write_position():
    """RoundRobinWriter._cursor / _write_count: after 7 writes into 5 slots the next write goes to
    slot 2; moving the position makes the next write land where we say and count from there."""
    rb = ReplayBuffer(storage=LazyTensorStorage(5))
    rb.extend(_steps(7))
    assert tp.write_cursor(rb) == 2, "RoundRobinWriter._cursor is not the next slot to overwrite"
    assert rb.write_count == 7
    tp.set_write_position(rb, 4, 20)
    assert tp.write_cursor(rb) == 4 and rb.write_count == 20, "RoundRobinWriter._cursor/_write_count cannot be set"
    rb.extend(_steps(2, start=100))
    assert rb.storage.get(torch.tensor([4, 0]))["i"].tolist() == [100, 101]
    assert rb.write_count == 22 and tp.write_cursor(rb) == 1


# ---------------------------------------------------------------------- samplers
def _interleaved_buffer(sampler) -> ReplayBuffer:
    """Two trajectories interleaved in storage: 0 at slots 0, 2, 4 and 1 at slots 1, 3."""
    rb = ReplayBuffer(storage=LazyTensorStorage(10), sampler=sampler, batch_size=4)
    rb.extend(TensorDict({"tid": torch.tensor([0, 1, 0, 1, 0]), "st": torch.tensor([0, 0, 1, 1, 2])}, [5]))
    return rb


def test_fragmented_runs_are_each_trajectory_s_slots_in_step_order():
    """_FragmentedTrajectoryIndex (cached as SliceSampler._fragmented_index)."""
    s = SliceSampler(slice_len=2, traj_key="tid", fragmented=True, step_key="st", strict_length=True)
    rb = _interleaved_buffer(s)
    slots, offsets, lengths = tp.fragmented_runs(s, rb.storage)
    assert (slots.tolist(), offsets.tolist(), lengths.tolist()) == ([0, 2, 4, 1, 3], [0, 3], [3, 2])
    index = s._fragmented_index
    tp.fragmented_runs(s, rb.storage)
    assert s._fragmented_index is index, "SliceSampler._fragmented_index is no longer the cache we refresh"


def test_slice_batch_shape_and_finalize_slice_index():
    """SliceSampler._adjusted_batch_size and _finalize_index: 4 steps of slices of 2 are 2 slices;
    each slice's last step is marked truncated (and done), none terminated."""
    s = SliceSampler(slice_len=2, traj_key="tid", fragmented=True, step_key="st", strict_length=True)
    rb = _interleaved_buffer(s)
    assert tuple(tp.slice_batch_shape(s, 4)) == (2, 2)
    (index,), info = tp.finalize_slice_index(s, index=torch.tensor([[0], [2], [1], [3]]), num_slices=2, seq_length=2,
                                             target_seq_length=None, mask_flat=None, storage=rb.storage)
    assert index.tolist() == [0, 2, 1, 3]
    assert info[("next", "truncated")].reshape(-1).tolist() == [False, True, False, True]
    assert not info[("next", "terminated")].any()


def test_sampler_generator_is_the_one_the_buffer_installs():
    """Sampler._rng: what ReplayBuffer.set_rng gives the sampler."""
    rb = ReplayBuffer(storage=LazyTensorStorage(10), sampler=SliceSampler(slice_len=2, traj_key="tid"))
    g = torch.Generator().manual_seed(0)
    rb.set_rng(g)
    assert tp.sampler_generator(rb.sampler) is g
    assert tp.sampler_generator(Sampler.__new__(SliceSampler)) is None


@pytest.mark.parametrize("hook", tp.SLICE_SAMPLER_HOOKS)
def test_slice_sampler_sample_dispatches_to_the_hook_we_override(hook):
    """SliceSampler.sample calls _sample_fragmented (interleaved storage) or _sample_slices
    (contiguous trajectories): SparseOversamplingSampler's windows come from its overrides of
    these; if torchrl stopped calling them it would silently sample uniformly."""
    calls = []

    class Recording(SliceSampler):
        pass

    def record(self, *args, **kwargs):
        calls.append(hook)
        return getattr(SliceSampler, hook)(self, *args, **kwargs)

    setattr(Recording, hook, record)
    if hook == "_sample_fragmented":
        rb = _interleaved_buffer(Recording(slice_len=2, traj_key="tid", fragmented=True, step_key="st", strict_length=True))
    else:
        rb = ReplayBuffer(storage=LazyTensorStorage(10), sampler=Recording(slice_len=2, traj_key="tid", strict_length=True),
                          batch_size=4)
        rb.extend(TensorDict({"tid": torch.tensor([0, 0, 0, 1, 1])}, [5]))
    rb.sample()
    assert calls == [hook], f"SliceSampler.sample no longer calls SliceSampler.{hook}"


# ---------------------------------------------------------------------- DreamerV3
def test_default_bins_are_symexp_of_a_linspace():
    """_default_bins(5): symexp of linspace(-20, 20, 5), i.e. sign(x) (e^|x| - 1)."""
    want = [-(math.exp(20) - 1), -(math.exp(10) - 1), 0.0, math.exp(10) - 1, math.exp(20) - 1]
    got = tp.default_bins(5, dtype=torch.float64)
    assert got.dtype == torch.float64
    torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64), rtol=1e-12, atol=0)


def test_unimix_probs_is_the_uniform_mix_of_the_softmax():
    logits = torch.tensor([[0.0, math.log(3.0)]])  # softmax [1/4, 3/4]
    torch.testing.assert_close(tp.unimix_probs(logits, 0.2), torch.tensor([[0.8 * 0.25 + 0.1, 0.8 * 0.75 + 0.1]]))


def test_straight_through_categorical_is_one_hot_forward_and_softmax_backward():
    torch.manual_seed(0)
    logits = torch.randn(64, 4, requires_grad=True)
    out = tp.straight_through_categorical(logits, 0.0)
    assert bool(((out == 0) | (out == 1)).all()) and torch.equal(out.sum(-1), torch.ones(64))
    w = torch.randn(64, 4)
    (g_st,) = torch.autograd.grad((out * w).sum(), logits)
    (g_soft,) = torch.autograd.grad((logits.softmax(-1) * w).sum(), logits)
    torch.testing.assert_close(g_st, g_soft)


def test_rssm_step_helpers_match_the_public_forward():
    """RSSMPriorV3._update_belief / RSSMPosteriorV3._logits: what their public forward computes."""
    from torchrl.modules.models.model_based import RSSMPosteriorV3, RSSMPriorV3

    torch.manual_seed(0)
    prior = RSSMPriorV3(hidden_dim=8, rnn_hidden_dim=6, num_categoricals=2, num_classes=3, action_dim=2)
    post = RSSMPosteriorV3(hidden_dim=8, num_categoricals=2, num_classes=3, rnn_hidden_dim=6, obs_embed_dim=5)
    state, belief, action, embed = torch.randn(4, 6), torch.randn(4, 6), torch.randn(4, 2), torch.randn(4, 5)
    _, _, belief_fwd = prior(state, belief, action)
    torch.testing.assert_close(tp.rssm_update_belief(prior, state, belief, action), belief_fwd)
    logits_fwd, _ = post(belief, embed)
    got = tp.rssm_posterior_logits(post, belief, embed)
    assert got.shape == (4, 2, 3)
    torch.testing.assert_close(got, logits_fwd)


# ---------------------------------------------------------------------- TD-MPC2
def _tdmpc2_parts(latent=8, obs=3, act=2):
    torch.manual_seed(0)
    wm = tp.make_tdmpc2_world_model(observation_dim=obs, action_dim=act, latent_dim=latent, encoder_dim=8, mlp_dim=8,
                                    simnorm_dim=4, num_bins=11)
    prior = tp.make_tdmpc2_policy_prior(latent_dim=latent, action_dim=act, mlp_dim=8)
    q = tp.make_tdmpc2_q_ensemble(latent_dim=latent, action_dim=act, mlp_dim=8, num_q=2, num_bins=11, dropout=0.01)
    return wm, prior, q


def test_tdmpc2_builders_make_the_networks_we_use():
    from torchrl.modules import WorldModel

    wm, prior, q = _tdmpc2_parts()
    assert isinstance(wm, WorldModel)
    mlp = tp.make_tdmpc2_mlp(in_features=8, out_features=1, depth=2, num_cells=8)
    assert mlp(torch.zeros(5, 8)).shape == (5, 1)
    template = tp.q_ensemble_template(q)
    assert isinstance(template, torch.nn.Module), "TdMpc2QEnsemble._q_template is gone: its dropout stays in train mode"
    assert any(isinstance(m, torch.nn.Dropout) for m in template.modules())


def test_planner_step_helpers_are_one_latent_step():
    """TdMpc2Planner._step / _next_latent / _policy_action / _q_value on a batch of 5 latents."""
    from torchrl.modules import TdMpc2Planner

    wm, prior, q = _tdmpc2_parts()
    planner = TdMpc2Planner(wm, prior, q, horizon=2, action_dim=2, num_samples=4, num_elites=2, num_pi_trajs=0)
    z = torch.softmax(torch.randn(5, 2, 4), -1).reshape(5, 8)
    a = torch.rand(5, 2) * 2 - 1
    with torch.no_grad():
        nxt, reward_logits = tp.planner_step(planner, z, a)
        assert nxt.shape == (5, 8) and reward_logits.shape == (5, 11)
        torch.testing.assert_close(tp.planner_next_latent(planner, z, a), nxt)
        pa = tp.planner_policy_action(planner, z)
        assert pa.shape == (5, 2) and bool((pa.abs() <= 1).all())
        assert tp.planner_q_value(planner, z, a).shape == (5, 1)


def test_loss_reads_sequences_and_rolls_latents_through_its_hook():
    """TdMpc2Loss._sequence_tensors, and model_loss going through TdMpc2Loss._rollout (the episodic
    loss overrides it to keep the latents for its termination head)."""
    from torchrl.objectives import TdMpc2Loss

    calls = []

    class Recording(TdMpc2Loss):
        pass

    def rollout(self, observation, action):
        calls.append(tuple(observation.shape))
        return getattr(TdMpc2Loss, tp.LOSS_ROLLOUT_HOOK)(self, observation, action)

    setattr(Recording, tp.LOSS_ROLLOUT_HOOK, rollout)
    wm, prior, q = _tdmpc2_parts()
    loss = Recording(wm, prior, q, horizon=3)
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(4, 4, 3, generator=g)
    sample = TensorDict({"observation": obs[:, :-1], "action": torch.rand(4, 3, 2, generator=g) * 2 - 1,
                         "next": {"observation": obs[:, 1:], "reward": torch.randn(4, 3, 1, generator=g),
                                  "terminated": torch.zeros(4, 3, 1, dtype=torch.bool)}}, [4, 3])
    parts = tp.loss_sequence_tensors(loss, sample)
    assert len(parts) == 5 and torch.equal(parts[0], sample["observation"]) and torch.equal(parts[1], sample["action"])
    assert torch.equal(parts[3], sample["next", "reward"])
    loss.model_loss(sample)
    assert calls, f"TdMpc2Loss.model_loss no longer calls TdMpc2Loss.{tp.LOSS_ROLLOUT_HOOK}"


# ---------------------------------------------------------------------- envs, C++ extension
def test_wrapped_env_is_the_library_env_of_a_gym_wrapper():
    """GymWrapper._env: the gymnasium env (whose spec holds the episode limit)."""
    gym = pytest.importorskip("gymnasium")
    from torchrl.envs import GymWrapper

    inner = gym.make("CartPole-v1")
    env = GymWrapper(inner)
    assert tp.wrapped_env(env) is inner, "GymWrapper._env is no longer the env it wraps"
    assert tp.wrapped_env(object()) is None


def test_batched_env_workers_are_the_parallel_env_s_live_processes():
    """ParallelEnv._workers: one multiprocessing.Process per worker, alive once started."""
    from torchrl.envs import ParallelEnv

    from dreamsmooth.envs import make

    env = ParallelEnv(1, functools.partial(make, "spike"), mp_start_method="fork", use_buffers=False)
    assert tp.batched_env_workers(env) == []  # not started
    env.reset()
    try:
        procs = tp.batched_env_workers(env)
        assert len(procs) == 1 and procs[0].is_alive() and procs[0].pid != os.getpid(), \
            "ParallelEnv._workers is no longer its list of worker processes"
    finally:
        env.close()


def test_before_batched_wait_runs_after_the_step_is_sent_and_before_its_answer_is_read():
    """ParallelEnv._wait_for_workers: called once per step, after the actions were sent (the
    worker's answer arrives on its pipe while the hook runs) and before the answer is read."""
    from torchrl.envs import ParallelEnv

    from dreamsmooth.envs import make

    env = ParallelEnv(1, functools.partial(make, "spike"), mp_start_method="fork", use_buffers=False)
    seen = []
    tp.before_batched_wait(env, lambda: seen.append(env.parent_channels[0].poll(10)))
    try:
        td = env.reset()
        seen.clear()
        env.step(env.rand_action(td))
        assert seen == [True], "ParallelEnv no longer waits for its workers in _wait_for_workers after sending"
    finally:
        env.close()


def test_priority_tree_types_are_what_a_prioritized_sampler_holds():
    """torchrl._torchrl's segment trees: a PER checkpoint's sampler state holds them."""
    from torchrl.data.replay_buffers import PrioritizedSampler

    types = tp.priority_tree_types()
    assert types, "torchrl._torchrl has no SumSegmentTreeFp32 / MinSegmentTreeFp32"
    s = PrioritizedSampler(10, alpha=0.6, beta=0.4)
    held = {type(v) for v in vars(s).values()}
    assert set(types) <= held, f"a PrioritizedSampler holds {sorted(t.__name__ for t in held)}, not {types}"


# ---------------------------------------------------------------------- the one-module rule
def _private_torchrl_imports(tree: ast.AST) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            root = node.module.split(".")[0]
            if root in ("torchrl", "tensordict"):
                if any(p.startswith("_") for p in node.module.split(".")):
                    out.append((node.lineno, node.module))
                out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if a.name.startswith("_")]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names
                    if a.name.split(".")[0] in ("torchrl", "tensordict") and any(p.startswith("_") for p in a.name.split("."))]
    return out


#: private attribute names that the functions of torchrl_private wrap
WRAPPED = {"_extend", "_writer", "_cursor", "_write_count", "_fragmented_index", "_adjusted_batch_size",
           "_finalize_index", "_rng", "_update_belief", "_logits", "_policy_action", "_next_latent", "_q_value",
           "_q_template", "_sequence_tensors", "_torchrl", "_step"}


def _torchrl_subclasses(tree: ast.AST) -> list[ast.ClassDef]:
    """Classes whose base is a name imported from torchrl / tensordict (or ``torchrl.x.Y``)."""
    names = {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module
             and node.module.split(".")[0] in ("torchrl", "tensordict") for a in node.names}
    def is_torchrl(base):
        return (isinstance(base, ast.Name) and base.id in names) or (
            isinstance(base, ast.Attribute) and ast.unparse(base).split(".")[0] in ("torchrl", "tensordict"))
    return [c for c in ast.walk(tree) if isinstance(c, ast.ClassDef) and any(is_torchrl(b) for b in c.bases)]


def private_torchrl_uses(py: Path) -> list[str]:
    """``file:line`` and what, for each private torchrl use in ``py``: an import of a private
    torchrl/tensordict name; a read of a wrapped private attribute on another object; or on
    ``self`` in a subclass of a torchrl class (where it is torchrl's attribute, not ours)."""
    tree = ast.parse(py.read_text(), str(py))
    rel = py.relative_to(ROOT) if py.is_relative_to(ROOT) else py
    found = [f"{rel}:{line} imports {name}" for line, name in _private_torchrl_imports(tree)]

    def reads(scope, on_self: bool):
        for node in ast.walk(scope):
            attr = None
            if isinstance(node, ast.Attribute) and node.attr in WRAPPED:
                attr, obj = node.attr, node.value
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr"
                  and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant) and node.args[1].value in WRAPPED):
                attr, obj = node.args[1].value, node.args[0]
            if attr is None:
                continue
            is_self = isinstance(obj, ast.Name) and obj.id in ("self", "cls")
            if is_self == on_self:
                yield f"{rel}:{node.lineno} reads .{attr}"

    found += sorted(set(reads(tree, on_self=False)))
    for cls in _torchrl_subclasses(tree):
        found += sorted(set(reads(cls, on_self=True)))
    return found


def _project_files() -> list[Path]:
    return [p for d in ("smoothing", "backends", "envs") for p in (ROOT / d).rglob("*.py")] + [ROOT / "benchmarks" / "run.py"]


def test_no_other_module_uses_private_torchrl_api():
    """Private torchrl/tensordict symbols are imported and read only in torchrl_private."""
    found = [f for py in _project_files() if py.name != "torchrl_private.py" for f in private_torchrl_uses(py)]
    assert not found, "use backends/common/torchrl_private.py:\n" + "\n".join(found)


def test_the_private_use_check_sees_each_form(tmp_path):
    """The check itself, on a file with each kind of use, and with our own names that are not torchrl's."""
    py = tmp_path / "m.py"
    py.write_text(
        "from torchrl.data.replay_buffers.samplers._trajectory import X\n"
        "from torchrl.modules.models.model_based import _default_bins\n"
        "from torchrl.data.replay_buffers import SliceSampler\n"
        "rb._extend(data)\n"
        "n = rb._writer._write_count\n"
        "t = getattr(q, '_q_template', None)\n"
        "class S(SliceSampler):\n"
        "    def f(self):\n"
        "        return self._rng\n"
        "class Ours:\n"
        "    def _logits(self):\n"
        "        return self._logits\n")
    found = [f.split(" ", 1)[1] for f in private_torchrl_uses(py)]
    assert found == ["imports torchrl.data.replay_buffers.samplers._trajectory",
                     "imports torchrl.modules.models.model_based._default_bins",
                     "reads ._extend", "reads ._write_count", "reads ._writer", "reads ._q_template",
                     "reads ._rng"], found
