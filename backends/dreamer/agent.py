"""The DreamerV3 agent: world model + actor-critic, their optimisers, one update, and acting."""

from __future__ import annotations

import functools
import warnings

import torch
from torch import nn

from .behavior import ActorCritic
from .presets import PRECISIONS, DreamerConfig, make_config
from .world_model import WorldModel


def native_bfloat16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 matmuls in hardware: a CUDA GPU that supports bfloat16,
    or a CPU with AVX512-BF16 or AMX. Elsewhere torch emulates bfloat16, far slower than float32
    (docs/backends.md)."""
    return _native_bfloat16(torch.device(device).type)


@functools.lru_cache(maxsize=None)
def _native_bfloat16(device_type: str) -> bool:
    if device_type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device_type == "cpu":
        checks = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
        if all(c is None for c in checks):  # private helpers gone in some torch version: ask oneDNN
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        return any(bool(c()) for c in checks if c is not None)
    return False


_WARNED: set[str] = set()


def _check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")


def resolve_precision(precision: str, device: torch.device) -> str:
    """The compute precision a run uses: ``'float32'`` or ``'bfloat16'``. ``'auto'`` is bfloat16
    where :func:`native_bfloat16` holds, float32 elsewhere; an explicit ``'bfloat16'`` is kept on a
    device without it, with a warning (once per device type)."""
    _check_precision(precision)
    if precision == "float32":
        return precision
    device = torch.device(device)
    native = native_bfloat16(device)
    if precision == "bfloat16" and not native and device.type not in _WARNED:
        _WARNED.add(device.type)
        warnings.warn(
            f"precision='bfloat16' on a {device.type} without native bfloat16 matmul: torch emulates it, "
            "which is many times slower than float32; use precision=float32 or precision=auto",
            stacklevel=2,
        )
    return "bfloat16" if precision == "bfloat16" or native else "float32"


def autocast(cfg: DreamerConfig, device: torch.device):
    """bfloat16 autocast of the forward passes when ``cfg.precision`` resolves to bfloat16 on
    ``device`` (:func:`resolve_precision`; float32 parameters and optimiser; norms, logits and
    losses stay float32, see layers.py/networks.py)."""
    enabled = resolve_precision(cfg.precision, device) == "bfloat16"
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled)


def _make_opt(params, lr, eps, kind):
    params = [p for p in params if p.requires_grad]
    if kind == "adam":
        return torch.optim.Adam(params, lr=lr, eps=eps)
    if kind == "dreamerv3":
        from torchrl.trainers.algorithms.dreamer_v3 import DreamerV3Optimizer

        return DreamerV3Optimizer(params, lr=lr)
    raise ValueError(f"optimizer must be 'adam' or 'dreamerv3', got {kind!r}")


class DreamerAgent(nn.Module):
    def __init__(self, obs_shapes: dict[str, tuple], action_dim: int, discrete: bool, cfg: DreamerConfig):
        super().__init__()
        self.cfg = cfg
        self.discrete = discrete
        self.action_dim = action_dim
        self.wm = WorldModel(obs_shapes, action_dim, cfg)
        self.ac = ActorCritic(self.wm.rssm.feat_dim, action_dim, discrete, cfg)
        self.model_opt = _make_opt(self.wm.parameters(), cfg.model_lr, cfg.model_eps, cfg.optimizer)
        self.actor_opt = _make_opt(self.ac.actor.parameters(), cfg.actor_lr, cfg.actor_eps, cfg.optimizer)
        self.critic_opt = _make_opt(self.ac.critic.parameters(), cfg.critic_lr, cfg.critic_eps, cfg.optimizer)
        self._actor_params = list(self.ac.actor.parameters())
        self._carry = None  # carry_state: last posterior of the previous batch (the loop checkpoints it)
        _check_precision(cfg.precision)
        if cfg.compile:
            self.wm.rssm.compile_step()
            self.ac.compile_imagination()

    # ------------------------------------------------------------------ training
    def _step(self, opt, params, loss, clip, grads=None):
        if grads is None:
            opt.zero_grad(set_to_none=True)
            loss.backward()
        else:
            for p, g in zip(params, grads):
                p.grad = g
        norm = torch.nn.utils.clip_grad_norm_(params, clip) if clip else torch.zeros((), device=params[0].device)
        opt.step()
        return float(norm)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def train_world_model(self, batch: dict) -> tuple[dict, dict]:
        """One world-model update on ``batch``. With ``carry_state`` (the 2023 reference's training
        loop) each batch row starts from the last posterior state of the same row of the previous
        batch (detached; an unrelated window of the replay), the first batch from the initial
        state; otherwise every window starts from the initial state."""
        start = self._carry if self.cfg.carry_state else None
        if start is not None and start[0].shape[0] != batch["action"].shape[0]:
            start = None  # a batch of another size (e.g. a diagnostic call)
        with autocast(self.cfg, self.device):
            loss, metrics, starts = self.wm.loss(batch, start)
        self._carry = starts.pop("last")
        metrics["wm/grad_norm"] = self._step(self.model_opt, list(self.wm.parameters()), loss, self.cfg.model_clip)
        return metrics, starts

    def train_behavior(self, starts: dict) -> dict:
        with autocast(self.cfg, self.device):
            actor_loss, metrics, traj = self.ac.actor_loss(self.wm, starts)
        # Only the actor is updated by the actor loss; autograd.grad keeps world-model/critic grads out
        # (with backprop gradients the loss depends on them).
        grads = torch.autograd.grad(actor_loss, self._actor_params, allow_unused=True)
        grads = [torch.zeros_like(p) if g is None else g for p, g in zip(self._actor_params, grads)]
        metrics["actor/grad_norm"] = self._step(self.actor_opt, self._actor_params, actor_loss, self.cfg.actor_clip, grads)
        with autocast(self.cfg, self.device):
            critic_loss, cmetrics = self.ac.critic_loss(traj)
        metrics.update(cmetrics)
        metrics["critic/grad_norm"] = self._step(
            self.critic_opt, list(self.ac.critic.parameters()), critic_loss, self.cfg.critic_clip
        )
        self.ac.update_slow()
        return metrics

    def train_step(self, batch: dict) -> dict:
        metrics, starts = self.train_world_model(batch)
        metrics.update(self.train_behavior(starts))
        return metrics

    def optim_state_dict(self) -> dict:
        return {
            "model": self.model_opt.state_dict(),
            "actor": self.actor_opt.state_dict(),
            "critic": self.critic_opt.state_dict(),
        }

    def load_optim_state_dict(self, state: dict) -> None:
        self.model_opt.load_state_dict(state["model"])
        self.actor_opt.load_state_dict(state["actor"])
        self.critic_opt.load_state_dict(state["critic"])

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def initial_state(self, batch: int) -> dict:
        stoch, deter = (x.clone() for x in self.wm.rssm.initial((batch,)))
        return {"stoch": stoch, "deter": deter, "action": torch.zeros(batch, self.action_dim, device=deter.device)}

    @torch.no_grad()
    def act(self, obs: dict, is_first: torch.Tensor, state: dict, explore: bool = True) -> tuple[torch.Tensor, dict, torch.Tensor]:
        """One policy step for a batch of envs. Returns (action in [-1, 1] or one-hot, new state,
        predicted reward of the state just observed, i.e. of the reward that led to ``obs``)."""
        with autocast(self.cfg, self.device):
            embed = self.wm.encoder(obs)
            stoch, deter, _ = self.wm.rssm.obs_step(state["stoch"], state["deter"], state["action"], embed, is_first)
            feat = self.wm.rssm.feat(stoch, deter)
            pred_reward = self.wm.reward(feat)
            dist = self.ac.policy(feat)
            action = dist.sample() if explore else dist.mode()
        if not self.discrete:
            action = action.clamp(-1.0, 1.0)
        return action, {"stoch": stoch, "deter": deter, "action": action}, pred_reward


# ---------------------------------------------------------------------- the loop's agent protocol
_NOT_OBS = {"reward_source", "is_init", "done", "terminated", "truncated",
            "state"}  # env.record_state: stored for the replay, never observed (common/record_state.py)
def _not_settings() -> set[str]:
    """algo keys that are the harness's or the loop's, not DreamerV3 settings."""
    from dreamsmooth.backends.registry import SHARED_ALGO_KEYS

    return set(SHARED_ALGO_KEYS) | {"size"}


def obs_shapes_of(env) -> dict[str, tuple]:
    """Observation keys the agent uses: float vectors [D] and uint8 images [C, H, W]."""
    shapes = {}
    spec = env.observation_spec
    for key in spec.keys():
        if key in _NOT_OBS or not isinstance(key, str):
            continue
        leaf = spec[key]
        if not hasattr(leaf, "dtype") or leaf.dtype is None:
            continue
        shape = tuple(leaf.shape)
        if leaf.dtype == torch.uint8 and len(shape) == 3:
            shapes[key] = shape
        elif leaf.dtype.is_floating_point and len(shape) == 1:
            shapes[key] = shape
    if not shapes:
        raise ValueError(f"DreamerV3 needs float vector or uint8 [C, H, W] observations; the env has {list(spec.keys())}")
    return shapes


def model_config(cfg) -> DreamerConfig:
    """The :class:`DreamerConfig` of a harness config: ``algo.preset`` with the non-null ``algo``
    keys as overrides, for ``env.name``'s family."""
    from dreamsmooth.backends.common.config import cfg_get

    algo = cfg.algo
    overrides = {k: v for k, v in dict(algo).items() if k not in _not_settings() and v is not None}
    env_name = cfg_get(cfg.env, "name") if cfg_get(cfg, "env") is not None else None
    return make_config(cfg_get(algo, "preset", "tiny"), size=cfg_get(algo, "size"), env_name=env_name, **overrides)


class Dreamer:
    """DreamerV3 behind the loop's agent protocol (:mod:`dreamsmooth.backends.common.agent`):
    :class:`DreamerAgent` (networks, losses, updates) plus the action mapping and the carried
    RSSM state of acting."""

    def __init__(self, obs_shapes: dict[str, tuple], action_spec, cfg: DreamerConfig, device):
        from .batch import ActionCodec

        from dreamsmooth.backends.common.agent import TrainSpec

        self.device = torch.device(device)
        precision = resolve_precision(cfg.precision, self.device)
        if cfg.precision == "auto":
            print(f"DreamerV3 precision auto -> {precision} on {self.device.type}", flush=True)
        self.cfg = cfg = cfg.replace(precision=precision)
        self.codec = ActionCodec(action_spec)
        self.obs_keys = list(obs_shapes)
        self.model = DreamerAgent(obs_shapes, self.codec.dim, self.codec.discrete, cfg).to(self.device)
        self.spec = TrainSpec(
            capacity=int(cfg.replay_size), batch_size=cfg.batch_size, length=cfg.batch_length,
            across_episodes=True, obs_keys=tuple(obs_shapes), learning_starts=int(cfg.prefill),
            update_ratio=cfg.updates_per_policy_step, collect_steps=int(cfg.collect_chunk),
            num_envs=int(cfg.num_envs), storage=cfg.replay_storage)

    def initial_state(self, batch: int) -> dict:
        return self.model.initial_state(batch)

    def act(self, obs, state, explore: bool):
        action, state, _ = self.model.act({k: obs.get(k) for k in self.obs_keys},
                                          obs.get("is_init").reshape(-1).bool(), state, explore=explore)
        return self.codec.to_env(action), state

    def update(self, batch) -> dict[str, float]:
        from .batch import to_batch

        return self.model.train_step(to_batch(batch, self.obs_keys, self.codec))

    def predict_rewards(self, episode) -> torch.Tensor:
        from .batch import to_batch

        was_training = self.model.training
        self.model.eval()
        try:
            with autocast(self.cfg, self.device):
                return self.model.wm.predicted_rewards(to_batch(episode.unsqueeze(0), self.obs_keys, self.codec))[0].float()
        finally:
            self.model.train(was_training)

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "optim": self.model.optim_state_dict(), "carry": self.model._carry}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.model.load_optim_state_dict(state["optim"])
        carry = state.get("carry")
        self.model._carry = None if carry is None else tuple(x.to(self.device) for x in carry)


def build_agent(cfg, env, device) -> Dreamer:
    """The DreamerV3 agent for the harness config ``cfg`` and an env like ``env``."""
    dcfg = model_config(cfg)
    return Dreamer(obs_shapes_of(env), env.action_spec, dcfg, device)
