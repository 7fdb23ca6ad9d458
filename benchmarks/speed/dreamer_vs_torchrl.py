"""One full DreamerV3 update, timed side by side in one process: torchrl 0.15's own DreamerV3 stack
against this project's backend (``dreamsmooth.backends.dreamer``), on CPU.

    python benchmarks/speed/dreamer_vs_torchrl.py [--size S|XS] [--threads 1] [--reps 5] \\
        [--ours NAME:key=value,key=value ...] [--no-torchrl-wm] [--torchrl-reinforce] \\
        [--torchrl-breakdown N]

e.g. ``--ours fp32:precision=float32 --ours bf16:precision=bfloat16,arch=2023``: values take the
type of the config field's default (else int, float, str); an unknown key fails with
``make_config``'s own ValueError.

A "full update" is world model + imagination + actor + critic: forward, backward and optimizer step.
Everything is built first, then each contender gets 2 warm-up updates, then the reps are interleaved
(per rep: torchrl once, then each variant of ours once) so that load drifts on this shared machine
hit every contender alike. Reported: median and min seconds per update, the world-model part alone,
and ``torchrl_median / ours_median`` per variant (> 1: ours is faster).

Sizes (``--size``): ``S`` = the DreamerV3 paper's S (deter 512, MLP units 512, MLP depth 2,
32 x 32 categorical latents, batch 16 sequences x 64 steps); ``XS`` = a smoke size (deter 128,
units 128, depth 1, 16 x 16 latents, batch 8 x 16). Both: imagination horizon 15 from every
posterior state (B*T starts), a 24-d vector observation (DMC walker-walk's size), a 6-d continuous
action, 255-bin two-hot reward and critic heads.

Contender (a) ``torchrl``: built only from torchrl 0.15's public API, what a torchrl user gets.
  - world model (``TensorDictSequential``): symlog -> ``DreamerV3MLP`` encoder (depth, units; its
    last hidden layer is the embedding) -> ``RSSMRolloutV3`` over ``RSSMPriorV3``
    (``recurrent_model="block_gru"``, ``num_blocks=8``, ``num_layers=1``, ``prior_num_layers=2``:
    torchrl's defaults for its block GRU; unimix 0.01) and ``RSSMPosteriorV3``
    (``use_rms_norm=True``, 1 layer, unimix 0.01) -> ``DreamerV3MLP`` decoder + symexp,
    ``DreamerV3MLP`` reward logits (zero-init output) + ``SymExpTwoHot`` decode, ``DreamerV3MLP``
    continue logit. The rollout runs torchrl's tensor fast path (an eager Python loop over T).
  - imagination: a ``DreamerEnv`` whose ``WorldModelWrapper`` shares the prior and the reward head;
    ``DreamerV3ActorLoss`` rolls it out with ``env.rollout`` (TensorDict env machinery every
    imagined step: reset clone, step, step_mdp), with a continuation model (the world model's
    continue head + sigmoid) weighting the returns.
  - actor: ``DreamerV3MLP`` -> (loc, std in [0.1, 1]) -> ``TanhNormal``; ``use_reinforce=False``
    (torchrl's default: the reparameterisation/dynamics gradient, the same estimator as ours for
    continuous actions; ``--torchrl-reinforce`` switches to REINFORCE as torchrl's example script).
    Entropy bonus 3e-4 (TanhNormal has no analytic entropy, so torchrl estimates it by a sample).
    TD(lambda) value estimator, gamma 1 - 1/333, lambda 0.95; return normalisation on (default).
  - critic: ``DreamerV3MLP`` two-hot critic, ``DreamerV3ValueLoss(value_loss="two_hot",
    slow_critic_regularization=1.0)`` (torchrl's default is 0 and symlog-MSE; 1.0/two-hot is what
    its DreamerV3 example script and the paper use) + ``SoftUpdate(tau=0.02)`` slow critic.
  - ``DreamerV3ModelLoss(kl_mode="separate", free_bits=1, unimix=0.01, lambda_continue=1,
    continue_target_scale=1 - 1/333, detach_output=False)``, composed with the actor and value
    losses by ``DreamerV3Loss`` with its default ``replay_value_loss_weight=0.3``: a replay-value
    critic loss on the posterior states that also backpropagates into the world model. THIS TERM
    IS EXTRA WORK that the 2023 DreamerV3 (and ours) does not do; it is on because it is
    torchrl's default.
  - one ``DreamerV3Optimizer`` (LaProp-style RMS scaling + momentum + adaptive gradient clipping;
    lr 4e-5, ``warmup_steps=0`` as in torchrl's own docstring example; timing does not depend on
    the lr) over all parameters, driven by ``DreamerV3OptimizationStepper(compile_train_step=False,
    cudagraph=False)``: ONE forward of the summed losses, ONE backward, one optimizer step, then
    the slow-critic soft update. Eager, no compile.
  - its world-model part ("wm" column) is timed as a SEPARATE extra call per rep:
    ``DreamerV3ModelLoss`` forward + backward of its summed losses, no optimizer step (torchrl's
    stepper cannot split its single backward). ``--no-torchrl-wm`` skips it.

Contender (b) ``ours:NAME``: ``DreamerAgent({"observation": (24,)}, 6, False, cfg)`` with
``cfg = make_config("paper", size="S", **size_overrides, **variant_overrides)``; one update is
``agent.train_world_model(batch)`` then ``agent.train_behavior(starts)`` on a batch from
``benchmarks/dreamer_speed.fake_batch``. Structurally (see backends/dreamer/*.py docstrings): three
optimisers (by default Adam with global-norm clipping, as the 2023 reference), three separate
backward passes (world model; actor via ``autograd.grad``; critic), imagination as a plain tensor
loop over the RSSM's image step (no env machinery), continue-head mode instead of probability, a
bounded-normal actor with analytic entropy, symlog-space two-hot, no replay-value loss, and an inline
slow-critic update. Its network layers (``arch``), GRU core and compute precision follow the config
(the script prints the resolved ``arch`` / ``precision`` / ``gru_blocks`` / ``optimizer`` of every
variant; whatever the working tree's defaults are at run time). The "wm" column is
``train_world_model`` (includes its optimizer step).

Structural differences of torchrl's stack that cost time (``--torchrl-breakdown N`` times its pieces):
  - imagination goes through ``DreamerEnv.rollout``: per imagined step a TensorDict reset/clone,
    ``env.step`` (clone, world-model call, key select), ``step_mdp`` and the policy module call;
  - with an entropy bonus the actor loss re-runs the actor on all H x B*T imagined states to get the
    distribution (``actor_model.get_dist``) and, TanhNormal having no analytic entropy, estimates the
    entropy from a fresh sample; ours reuses the imagination's distributions;
  - the value network runs on the imagined next states inside the actor loss and again (online +
    slow target) inside the value loss, on [H, B*T, 255]-bin two-hot tensors;
  - the replay-value term (default weight 0.3) adds a critic pass on the posterior sequence;
  - everything is float32: the stepper's ``mixed_precision`` autocast is CUDA-only, so the
    ``precision=bfloat16`` variants of ours have no torchrl counterpart on CPU.

Both sides draw their batch once and reuse it every update (data loading is not timed).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import tensordict  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from tensordict.nn import (  # noqa: E402
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn  # noqa: E402
from torchrl.data import Bounded, Composite, Unbounded  # noqa: E402
from torchrl.envs.model_based import DreamerEnv  # noqa: E402
from torchrl.modules import (  # noqa: E402
    DreamerV3MLP,
    RSSMPosteriorV3,
    RSSMPriorV3,
    RSSMRolloutV3,
    SymExpTwoHot,
    TanhNormal,
    WorldModelWrapper,
)
from torchrl.objectives import (  # noqa: E402
    DreamerV3ActorLoss,
    DreamerV3Loss,
    DreamerV3ModelLoss,
    DreamerV3ValueLoss,
    SoftUpdate,
    symexp,
    symlog,
)
from torchrl.objectives.utils import ValueEstimators  # noqa: E402
from torchrl.trainers.algorithms import DreamerV3OptimizationStepper, DreamerV3Optimizer  # noqa: E402

from dreamer_speed import fake_batch  # noqa: E402
from dreamsmooth.backends.dreamer.agent import DreamerAgent  # noqa: E402
from dreamsmooth.backends.dreamer.presets import DreamerConfig, make_config  # noqa: E402

OBS_DIM = 24
ACTION_DIM = 6
HORIZON = 333.0  # discount 1 - 1/333
IMAG_HORIZON = 15
BINS = 255

SIZES = {
    "S": dict(deter=512, units=512, layers=2, stoch=32, classes=32, batch_size=16, batch_length=64),
    "XS": dict(deter=128, units=128, layers=1, stoch=16, classes=16, batch_size=8, batch_length=16),
}


# --------------------------------------------------------------------------- torchrl contender
class _TanhActorHead(nn.Module):
    """DreamerV3MLP -> (loc, std): std squashed into [min_std, max_std] by a shifted sigmoid."""

    def __init__(self, in_dim: int, action_dim: int, depth: int, units: int, min_std=0.1, max_std=1.0):
        super().__init__()
        self.net = DreamerV3MLP(in_dim, 2 * action_dim, depth=depth, num_cells=units, outscale=0.01)
        self.min_std, self.max_std = min_std, max_std

    def forward(self, state: torch.Tensor, belief: torch.Tensor):
        loc, raw_std = self.net(state, belief).chunk(2, dim=-1)
        std = self.min_std + (self.max_std - self.min_std) * torch.sigmoid(raw_std + 2.0)
        return loc, std


class TorchRLDreamer:
    """torchrl 0.15's DreamerV3 learner at a given size, from its public modules and losses."""

    def __init__(self, size: dict, reinforce: bool = False):
        d, u, depth = size["deter"], size["units"], size["layers"]
        stoch_dim = size["stoch"] * size["classes"]
        feat_dim = stoch_dim + d
        self.B, self.T = size["batch_size"], size["batch_length"]
        self.stoch_dim, self.deter = stoch_dim, d

        # ---- world model
        obs_encoder = DreamerV3MLP(OBS_DIM, None, depth=depth, num_cells=u)  # embedding = last hidden (u)
        prior_net = RSSMPriorV3(
            action_shape=(ACTION_DIM,),
            action_dim=ACTION_DIM,
            hidden_dim=u,
            rnn_hidden_dim=d,
            num_categoricals=size["stoch"],
            num_classes=size["classes"],
            recurrent_model="block_gru",
            num_blocks=8,
            num_layers=1,
            prior_num_layers=2,
            unimix=0.01,
        )
        posterior_net = RSSMPosteriorV3(
            hidden_dim=u,
            num_categoricals=size["stoch"],
            num_classes=size["classes"],
            rnn_hidden_dim=d,
            obs_embed_dim=u,
            use_rms_norm=True,
            num_layers=1,
            unimix=0.01,
        )
        rollout = RSSMRolloutV3(
            TensorDictModule(
                prior_net,
                in_keys=["state", "belief", "action"],
                out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")],
            ),
            TensorDictModule(
                posterior_net,
                in_keys=[("next", "belief"), ("next", "encoded_latents")],
                out_keys=[("next", "posterior_logits"), ("next", "state")],
            ),
            reset_key="is_init",
        )
        assert rollout._fast_path, "RSSMRolloutV3 did not take its tensor fast path"
        decoder_net = DreamerV3MLP(feat_dim, OBS_DIM, depth=depth, num_cells=u)
        reward_net = DreamerV3MLP(feat_dim, BINS, depth=depth, num_cells=u, outscale=0.0)
        reward_decode = SymExpTwoHot(BINS)
        cont_net = DreamerV3MLP(feat_dim, 1, depth=depth, num_cells=u)
        nxt = lambda k: ("next", k)  # noqa: E731
        world_model = TensorDictSequential(
            TensorDictModule(symlog, in_keys=[nxt("observation")], out_keys=[nxt("symlog_obs")]),
            TensorDictModule(obs_encoder, in_keys=[nxt("symlog_obs")], out_keys=[nxt("encoded_latents")]),
            rollout,
            TensorDictModule(decoder_net, in_keys=[nxt("state"), nxt("belief")], out_keys=[nxt("reco_symlog")]),
            TensorDictModule(symexp, in_keys=[nxt("reco_symlog")], out_keys=[nxt("reco_pixels")]),
            TensorDictModule(reward_net, in_keys=[nxt("state"), nxt("belief")], out_keys=[nxt("reward_logits")]),
            TensorDictModule(reward_decode, in_keys=[nxt("reward_logits")], out_keys=[nxt("reward")]),
            TensorDictModule(cont_net, in_keys=[nxt("state"), nxt("belief")], out_keys=[nxt("continue_pred")]),
        )

        # ---- imagination env sharing the prior and the reward head
        imagination = WorldModelWrapper(
            TensorDictModule(prior_net, in_keys=["state", "belief", "action"], out_keys=["_", "state", "belief"]),
            TensorDictSequential(
                TensorDictModule(reward_net, in_keys=["state", "belief"], out_keys=["reward_logits"]),
                TensorDictModule(reward_decode, in_keys=["reward_logits"], out_keys=["reward"]),
            ),
        )
        env = DreamerEnv(imagination, prior_shape=(stoch_dim,), belief_shape=(d,))
        env.observation_spec = Composite(state=Unbounded(stoch_dim), belief=Unbounded(d))
        env.state_spec = env.observation_spec.clone()
        env.action_spec = Bounded(-1.0, 1.0, (ACTION_DIM,))
        env.reward_spec = Unbounded((1,))
        continuation = TensorDictSequential(
            TensorDictModule(cont_net, in_keys=["state", "belief"], out_keys=["continue_logits"]),
            TensorDictModule(nn.Sigmoid(), in_keys=["continue_logits"], out_keys=["continuation"]),
        )

        # ---- actor and critic
        actor = ProbabilisticTensorDictSequential(
            TensorDictModule(
                _TanhActorHead(feat_dim, ACTION_DIM, depth, u), in_keys=["state", "belief"], out_keys=["loc", "scale"]
            ),
            ProbabilisticTensorDictModule(
                in_keys=["loc", "scale"],
                out_keys=["action"],
                distribution_class=TanhNormal,
                default_interaction_type=InteractionType.RANDOM,
                return_log_prob=True,
                log_prob_key="action_log_prob",
            ),
        )
        value = TensorDictSequential(
            TensorDictModule(
                DreamerV3MLP(feat_dim, BINS, depth=depth, num_cells=u, outscale=0.0),
                in_keys=["state", "belief"],
                out_keys=["state_value_logits"],
            ),
            TensorDictModule(SymExpTwoHot(BINS), in_keys=["state_value_logits"], out_keys=["state_value"]),
        )

        # ---- losses, optimizer, stepper
        self.model_loss = DreamerV3ModelLoss(
            world_model,
            kl_mode="separate",
            free_bits=1.0,
            unimix=0.01,
            lambda_continue=1.0,
            continue_target_scale=1.0 - 1.0 / HORIZON,
            num_reward_bins=BINS,
            detach_output=False,  # required by DreamerV3Loss's default replay-value term
        )
        self.model_loss.set_keys(pixels="observation")
        actor_loss = DreamerV3ActorLoss(
            actor, value, env, continuation_model=continuation, imagination_horizon=IMAG_HORIZON, use_reinforce=reinforce
        )
        actor_loss.make_value_estimator(ValueEstimators.TDLambda, gamma=1.0 - 1.0 / HORIZON, lmbda=0.95)
        value_loss = DreamerV3ValueLoss(
            value, value_loss="two_hot", num_value_bins=BINS, actor_loss=actor_loss, slow_critic_regularization=1.0
        )
        target_updater = SoftUpdate(value_loss, tau=0.02)
        self.loss = DreamerV3Loss(self.model_loss, actor_loss, value_loss)  # replay_value_loss_weight=0.3 (default)
        self.optimizer = DreamerV3Optimizer(self.loss.parameters(), warmup_steps=0)
        self.stepper = DreamerV3OptimizationStepper(
            self.loss, self.optimizer, target_updater, compile_train_step=False, cudagraph=False
        )
        self.groups = {
            "world_model": list(world_model.parameters()),
            "actor": list(actor.parameters()),
            "critic": list(value.parameters()),
        }
        self.sample = self._sample()

    def num_params(self) -> int:
        return sum(p.numel() for p in self.loss.parameters())

    def _sample(self) -> TensorDict:
        B, T = self.B, self.T
        is_init = torch.zeros(B, T, 1, dtype=torch.bool)
        is_init[:, 0] = True
        return TensorDict(
            {
                "state": torch.zeros(B, T, self.stoch_dim),
                "belief": torch.zeros(B, T, self.deter),
                "action": torch.rand(B, T, ACTION_DIM) * 2 - 1,
                "is_init": is_init,
                "next": {
                    "observation": torch.randn(B, T, OBS_DIM),
                    "reward": torch.randn(B, T, 1),
                    "done": torch.zeros(B, T, 1, dtype=torch.bool),
                    "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
                },
            },
            [B, T],
        )

    def update(self) -> TensorDict:
        return self.stepper.step(None, self.sample)

    def world_model_only(self) -> None:
        losses, _ = self.model_loss(self.sample)
        total = sum(v.sum() for k, v in losses.items() if k.startswith("loss_"))
        self.optimizer.zero_grad(set_to_none=False)
        total.backward()
        self.optimizer.zero_grad(set_to_none=False)


# --------------------------------------------------------------------------- our contender
def parse_value(text: str, like=None):
    """``text`` as the type of ``like`` (the config field's default) when that is a str/bool/int/float,
    else as int, then float, then str (so ``arch=2023`` stays the string '2023' for a str field)."""
    low = text.lower()
    if isinstance(like, str):
        return text
    if isinstance(like, bool) or low in ("true", "false"):
        if low in ("true", "1", "false", "0"):
            return low in ("true", "1")
    if isinstance(like, float):
        return float(text)
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


_FIELD_DEFAULTS = {f.name: getattr(DreamerConfig(), f.name) for f in dataclasses.fields(DreamerConfig)}


def parse_variant(spec: str) -> tuple[str, dict]:
    name, sep, rest = spec.partition(":")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--ours wants NAME:key=value,..., got {spec!r}")
    overrides = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq:
            raise argparse.ArgumentTypeError(f"--ours {name}: {item!r} is not key=value")
        key = key.strip()
        overrides[key] = parse_value(val.strip(), _FIELD_DEFAULTS.get(key))
    return name, overrides


class Ours:
    def __init__(self, size: dict, overrides: dict):
        self.cfg = make_config("paper", size="S", **{**size, **overrides})
        self.obs_shapes = {"observation": (OBS_DIM,)}
        self.agent = DreamerAgent(self.obs_shapes, ACTION_DIM, False, self.cfg)
        self.batch = fake_batch(self.cfg, self.obs_shapes, ACTION_DIM)

    def num_params(self) -> int:
        return sum(p.numel() for p in self.agent.parameters() if p.requires_grad)

    def update(self) -> tuple[float, float]:
        t0 = time.perf_counter()
        _, starts = self.agent.train_world_model(self.batch)
        t1 = time.perf_counter()
        self.agent.train_behavior(starts)
        t2 = time.perf_counter()
        return t1 - t0, t2 - t0


def torchrl_breakdown(trl: "TorchRLDreamer", updates: int) -> None:
    """Where torchrl's full update spends its time: wall time of its pieces inside ``updates`` extra
    full updates (wrapping the loss modules' forwards, ``env.rollout``, the actor's ``get_dist``
    re-evaluation, the one summed backward, the optimizer step). Runs after the timed reps."""
    times: dict[str, list[float]] = {}

    def wrap(obj, attr, label):
        times[label] = []
        fn = getattr(obj, attr)
        own = vars(obj).get(attr)  # an instance attribute to put back, or None (a class method)

        def timed(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            times[label].append(time.perf_counter() - t0)
            return out

        setattr(obj, attr, timed)
        return own

    loss = trl.loss
    restore = [
        (loss.model_loss, "forward", wrap(loss.model_loss, "forward", "DreamerV3ModelLoss forward")),
        (loss.actor_loss, "forward", wrap(loss.actor_loss, "forward", "DreamerV3ActorLoss forward (all)")),
        (
            loss.actor_loss.model_based_env,
            "rollout",
            wrap(loss.actor_loss.model_based_env, "rollout", "  of which DreamerEnv.rollout (15 steps)"),
        ),
        (
            loss.actor_loss.actor_model,
            "get_dist",
            wrap(loss.actor_loss.actor_model, "get_dist", "  of which actor re-evaluation for the entropy"),
        ),
        (loss.value_loss, "forward", wrap(loss.value_loss, "forward", "DreamerV3ValueLoss forward (imagined)")),
        (loss.value_loss, "replay_value_loss", wrap(loss.value_loss, "replay_value_loss", "replay-value loss forward")),
        (trl.optimizer, "step", wrap(trl.optimizer, "step", "DreamerV3Optimizer step")),
    ]
    tensor_backward = torch.Tensor.backward

    def backward(self, *a, **k):
        t0 = time.perf_counter()
        out = tensor_backward(self, *a, **k)
        times["backward of the summed losses"].append(time.perf_counter() - t0)
        return out

    times["backward of the summed losses"] = []
    torch.Tensor.backward = backward
    full = []
    try:
        for _ in range(updates):
            t0 = time.perf_counter()
            trl.update()
            full.append(time.perf_counter() - t0)
    finally:
        torch.Tensor.backward = tensor_backward
        for obj, attr, own in restore:
            if own is None:
                delattr(obj, attr)  # back to the class method
            else:
                setattr(obj, attr, own)
    print()
    print(f"torchrl breakdown over {updates} extra full updates (median s; full update median {statistics.median(full):.3f} s):")
    print()
    print("| piece | median s |")
    print("|---|---|")
    for label, xs in times.items():  # insertion order: parents before their "of which" rows
        print(f"| {label} | {statistics.median(xs):.3f} |" if xs else f"| {label} | not called |")


# --------------------------------------------------------------------------- main
def _snapshot(params):
    return [p.detach().clone() for p in params]


def _check_trains(trl: TorchRLDreamer, before: dict, metrics: TensorDict) -> str:
    bad = [k for k, v in metrics.items() if isinstance(k, str) and k.startswith("loss_") and not torch.isfinite(v).all()]
    assert not bad, f"torchrl losses not finite: {bad}"
    report = []
    for group, params in trl.groups.items():
        changed = sum(not torch.equal(p.detach(), q) for p, q in zip(params, before[group]))
        assert changed > 0, f"torchrl update did not change any {group} parameter"
        report.append(f"{group} {changed}/{len(params)}")
    return "parameter tensors changed by the 2 warm-up updates: " + ", ".join(report)


def _fmt(xs):
    return f"{statistics.median(xs):.3f}", f"{min(xs):.3f}"


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", choices=sorted(SIZES), default="S")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument(
        "--ours",
        action="append",
        type=parse_variant,
        metavar="NAME:key=value,...",
        help="a variant of our backend (make_config overrides; repeatable). Default: 'default:'",
    )
    parser.add_argument("--no-torchrl-wm", action="store_true", help="skip the separate torchrl world-model timing")
    parser.add_argument("--torchrl-reinforce", action="store_true", help="torchrl actor: REINFORCE instead of its default")
    parser.add_argument(
        "--torchrl-breakdown", type=int, default=0, metavar="N",
        help="after the table, N extra torchrl updates timed piece by piece (default 0: off)",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    variants = args.ours or [("default", {})]
    names = [n for n, _ in variants]
    if len(set(names)) != len(names):
        parser.error(f"--ours names must be unique, got {names}")

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    size = SIZES[args.size]
    print(
        f"torch {torch.__version__}, torchrl {torchrl.__version__}, tensordict {tensordict.__version__}, "
        f"threads {torch.get_num_threads()}, size {args.size} {size}, imagination horizon {IMAG_HORIZON}, "
        f"obs {OBS_DIM}-d, action {ACTION_DIM}-d continuous"
    )
    try:
        rev = subprocess.run(
            ["git", "-C", os.path.dirname(os.path.abspath(__file__)), "describe", "--always", "--dirty"],
            capture_output=True, text=True, timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = "?"
    print(f"git {rev or '?'} (dirty = the shared working tree had uncommitted edits; ours runs the working tree)")
    print(f"loadavg before: {os.getloadavg()}", flush=True)

    # ---- build everything
    trl = TorchRLDreamer(size, reinforce=args.torchrl_reinforce)
    ours = {}
    for name, overrides in variants:
        ours[name] = Ours(size, overrides)  # unknown keys: make_config's own ValueError
    print(f"torchrl: {trl.num_params() / 1e6:.2f} M parameters (actor {'REINFORCE' if args.torchrl_reinforce else 'reparameterised'})")
    for name, o in ours.items():
        resolved = {k: getattr(o.cfg, k) for k in ("arch", "precision", "gru_blocks", "optimizer") if hasattr(o.cfg, k)}
        print(f"ours:{name}: {o.num_params() / 1e6:.2f} M parameters, overrides {dict(variants)[name]}, resolved {resolved}")

    # ---- warm-up (+ the torchrl trains check)
    before = {g: _snapshot(ps) for g, ps in trl.groups.items()}
    for _ in range(max(args.warmup, 1)):
        metrics = trl.update()
    print(_check_trains(trl, before, metrics))
    print(
        "torchrl losses after warm-up: "
        + ", ".join(f"{k}={float(v):.3g}" for k, v in sorted(metrics.items()) if isinstance(k, str) and k.startswith("loss_"))
    )
    if not args.no_torchrl_wm:
        trl.world_model_only()
    for o in ours.values():
        for _ in range(args.warmup):
            o.update()
    print("warm-up done", flush=True)

    # ---- interleaved reps
    full = {"torchrl": []}
    wm = {"torchrl": []}
    for name in ours:
        full[f"ours:{name}"], wm[f"ours:{name}"] = [], []
    for rep in range(args.reps):
        t0 = time.perf_counter()
        metrics = trl.update()
        full["torchrl"].append(time.perf_counter() - t0)
        bad = [k for k, v in metrics.items() if isinstance(k, str) and k.startswith("loss_") and not torch.isfinite(v).all()]
        assert not bad, f"torchrl losses not finite at rep {rep}: {bad}"
        line = f"rep {rep}: torchrl full {full['torchrl'][-1]:.3f}s"
        if not args.no_torchrl_wm:
            t0 = time.perf_counter()
            trl.world_model_only()
            wm["torchrl"].append(time.perf_counter() - t0)
            line += f" (wm alone {wm['torchrl'][-1]:.3f}s)"
        for name, o in ours.items():
            w, f = o.update()
            full[f"ours:{name}"].append(f)
            wm[f"ours:{name}"].append(w)
            line += f" | ours:{name} full {f:.3f}s (wm {w:.3f}s)"
        print(line, flush=True)
    print(f"loadavg after: {os.getloadavg()}")

    # ---- table
    trl_med = statistics.median(full["torchrl"])
    print()
    print(f"size {args.size}, threads {args.threads}, reps {args.reps}, seconds per full update")
    print()
    print("| contender | full median s | full min s | world model median s | world model min s | torchrl / this (median) |")
    print("|---|---|---|---|---|---|")
    for key in full:
        fm, fmin = _fmt(full[key])
        wmed, wmin = _fmt(wm[key]) if wm[key] else ("-", "-")
        ratio = trl_med / statistics.median(full[key])
        label = key if key == "torchrl" else f"{key} {dict(variants)[key[5:]] or ''}".strip()
        print(f"| {label} | {fm} | {fmin} | {wmed} | {wmin} | {ratio:.2f} |")
    if not args.no_torchrl_wm:
        print()
        print("torchrl 'world model' = a separate DreamerV3ModelLoss fwd+bwd (no optimizer step); "
              "ours = train_world_model (incl. Adam step).")
    assert all(math.isfinite(x) for xs in full.values() for x in xs)
    if args.torchrl_breakdown:
        torchrl_breakdown(trl, args.torchrl_breakdown)


if __name__ == "__main__":
    main()
