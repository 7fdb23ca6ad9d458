"""MBPO (Janner et al. 2019) behind the loop's agent protocol (:mod:`dreamsmooth.backends.common.agent`).

Data flow inside :meth:`Mbpo.update` (the loop calls it ``update_ratio`` times per agent step with
``[batch_size, 1]`` real transitions whose ``("next", "reward")`` the loop's replay has smoothed):

1. The model's training set is the agent's *real* buffer (:mod:`.buffers`): every transition the
   loop's replay writes, once each, handed over by the loop's ``observe`` hook right after the
   write (demonstrations included; on resume the restored replay again, so it is not
   checkpointed), as jannerm/mbpo's env pool holds every real transition. It holds the smoothed
   reward, never ``reward_raw``.
2. The loop's clock (``bind_clock``: agent steps and updates) decides when the model is retrained:
   at the first update, then every ``model_train_every`` agent steps (in the pre-training burst,
   where agent steps stand still, every ``model_train_every * update_ratio`` updates). Then
   ``rollout_batch_size`` start states from the real buffer are rolled out ``k`` steps
   (:func:`.buffers.rollout_length` of the epoch ``(agent_steps - learning_starts) // epoch_length``)
   with the current SAC policy through a randomly chosen elite per sample, sampling the member's
   Gaussian (its mean with ``deterministic_rollouts``); the predicted rewards and next states go
   into the *model* buffer (never smoothed), sized to hold ``model_retain_epochs`` epochs.
   Model rollouts never terminate (MBPO uses hand-written per-env termination functions; the
   project's envs have none that the agent could know, and Hand/DMC/RoboDesk do not terminate).
3. One SAC step (:mod:`.sac`: torchrl ``SACLoss``'s math on plain tensors; 2 Qs with soft-updated
   target networks, automatic entropy with target -dim(A)) on ``real_ratio * batch_size`` of the
   real batch and the rest sampled from the model buffer.

Acting: the SAC actor (tanh Gaussian in [-1, 1], the env's actions scaled by ``ActionScaling``
where its bounds differ), its mode in evaluations. Reward diagnostics: the elites' mean reward
prediction for each ``(obs_t, a_t)`` of the episode.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from dreamsmooth.backends.common.actions import needs_unit_scaling, unit_action_env
from dreamsmooth.backends.common.agent import Clock, TrainSpec
from dreamsmooth.backends.common.config import cfg_get
from dreamsmooth.backends.common.metrics import ACTOR_LOSS, CRITIC_LOSS
from dreamsmooth.backends.common.demos import DemoSource

from . import presets
from .buffers import TransitionBuffer, model_buffer_capacity, rollout_length
from .ensemble import GaussianEnsemble
from .sac import Sac

OBS_KEY = "observation"


def check_env(env) -> tuple[int, int, bool]:
    """``(obs_dim, action_dim, scale_actions)`` of a state env with bounded continuous actions;
    a clear error for anything else (pixel-only envs, discrete actions)."""
    keys = [k if isinstance(k, str) else "/".join(k) for k in env.observation_spec.keys(True, True)]
    if OBS_KEY not in env.observation_spec.keys():
        raise ValueError(
            f"MBPO needs state observations: a flat float vector under the observation key {OBS_KEY!r}; "
            f"this env provides {sorted(keys)} (pixel observations are not supported: use the env's state "
            "variant, e.g. 'spike' not 'spike-pixel', 'hand' not 'hand-pixel')")
    shape = tuple(env.observation_spec[OBS_KEY].shape)
    if len(shape) != 1:
        raise ValueError(f"MBPO needs a flat {OBS_KEY!r} vector, got shape {shape}")
    spec = env.full_action_spec[env.action_key]
    return int(shape[0]), int(spec.shape[-1]), needs_unit_scaling(spec, "MBPO")


class Mbpo:
    """MBPO with the settings ``p`` of :func:`.presets.resolve` (see the module docstring)."""

    def __init__(self, p: presets.MbpoConfig, *, obs_dim: int, action_dim: int, scale_actions: bool, device):
        self.p, self.device = p, torch.device(device)
        self.obs_dim, self.action_dim, self.scale_actions = obs_dim, action_dim, scale_actions
        self.model = GaussianEnsemble(
            obs_dim + action_dim, 1 + obs_dim, ensemble_size=int(p.ensemble_size),
            num_elites=int(p.num_elites), hidden=int(p.model_hidden), layers=int(p.model_layers),
            weight_decay=p.model_weight_decay, lr=float(p.model_lr),
            nll_beta=float(p.model_nll_beta)).to(self.device)
        width, depth = int(p.sac_hidden), int(p.sac_layers)
        actor_net = nn.Sequential(MLP(in_features=obs_dim, out_features=2 * action_dim, num_cells=[width] * depth,
                                      activation_class=nn.ReLU, activation_kwargs={"inplace": True}),
                                  NormalParamExtractor())  # in place: a linear layer's backward needs its input only
        self.actor = ProbabilisticActor(
            TensorDictModule(actor_net, in_keys=[OBS_KEY], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"], distribution_class=TanhNormal,
            distribution_kwargs={"low": -torch.ones(action_dim, device=self.device),
                                 "high": torch.ones(action_dim, device=self.device)},
            return_log_prob=False).to(self.device)
        self.sac = Sac(actor_net, obs_dim=obs_dim, action_dim=action_dim, hidden=width, depth=depth,
                       gamma=float(p.gamma), tau=float(p.tau), lr=float(p.lr), alpha_init=float(p.alpha_init),
                       target_entropy=p.target_entropy, device=self.device)
        self.real = TransitionBuffer(int(p.buffer_size), obs_dim, action_dim, self.device)
        self.rollout_len = rollout_length(p.rollout_schedule, 0)
        self.model_data = TransitionBuffer(self._model_capacity(self.rollout_len), obs_dim, action_dim, self.device)
        # demonstrations (paper Table 3): they replace the random steps; pretrain_steps SAC updates
        # (with model refits every model_train_every * update_ratio of them) are the loop's one-off
        # burst before the updates per step
        self.demo_source = DemoSource(str(p.demos), int(p.num_demos)) if p.demos else None
        self.learning_starts = 0 if self.demo_source else int(p.learning_starts)
        self.pretrain_updates = int(p.pretrain_steps) if self.demo_source else 0
        self.clock: Clock = Clock()  # the loop's (bind_clock); this one stands still outside a loop
        # the last model fit, on the loop's clock (None: no fit yet)
        self.counters = {"model_trainings": 0, "fit_step": None, "fit_update": None}
        self.spec = TrainSpec(
            capacity=int(p.buffer_size), batch_size=int(p.batch_size), length=1, across_episodes=False,
            obs_keys=(OBS_KEY,), learning_starts=self.learning_starts, pretrain_updates=self.pretrain_updates,
            update_ratio=float(p.update_ratio), collect_steps=int(p.collect_steps),
            num_envs=int(p.num_envs))

    def _model_capacity(self, length: int) -> int:
        p = self.p
        return model_buffer_capacity(int(p.rollout_batch_size), length, int(p.epoch_length),
                                     int(p.model_train_every), int(p.model_retain_epochs))

    # ------------------------------------------------------------------ acting
    def wrap_env(self, env):
        """Actions scaled to the actor's [-1, 1] where the env's bounds differ; float32 observations."""
        return unit_action_env(env, self.scale_actions)

    def initial_state(self, batch: int):
        return None  # SAC is not recurrent

    @torch.no_grad()
    def act(self, obs: TensorDictBase, state, explore: bool):
        td = TensorDict({OBS_KEY: obs.get(OBS_KEY).float()}, batch_size=obs.batch_size, device=self.device)
        with set_exploration_type(ExplorationType.RANDOM if explore else ExplorationType.DETERMINISTIC):
            self.actor(td)
        return td.get("action"), None

    def _policy(self, obs: torch.Tensor) -> torch.Tensor:
        td = TensorDict({OBS_KEY: obs}, batch_size=[obs.shape[0]], device=self.device)
        with set_exploration_type(ExplorationType.RANDOM):
            self.actor(td)
        return td.get("action")

    # ------------------------------------------------------------------ learning
    def bind_clock(self, clock: Clock) -> None:
        """The loop's read-only clock (agent steps, updates): the model-fit schedule and epochs."""
        self.clock = clock

    @property
    def epoch(self) -> int:
        """Epochs of ``epoch_length`` agent steps counted from the end of the random steps."""
        return int(max(self.clock.agent_steps - self.learning_starts, 0) // int(self.p.epoch_length))

    def model_fit_due(self) -> bool:
        """Refit the model at the first update and then once ``model_train_every`` agent steps, or
        ``model_train_every * update_ratio`` updates (the pre-training burst, where agent steps
        stand still), have passed since the last fit."""
        if self.counters["fit_step"] is None:
            return True
        every = int(self.p.model_train_every)
        return (self.clock.agent_steps >= self.counters["fit_step"] + every
                or self.clock.updates >= self.counters["fit_update"] + every * float(self.p.update_ratio))

    def observe(self, steps: TensorDictBase) -> None:
        """The loop's hook: every transition the replay writes ``[N]`` (smoothed rewards, each
        once), demonstrations included, goes into the real buffer, the model's training set
        (jannerm/mbpo's env pool); on resume the loop hands it the restored replay again."""
        self.real.add(**_fields(steps.reshape(-1)))

    def model_dataset(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The model's training inputs ``[s, a]`` and targets ``[r, s' - s]`` from the real buffer."""
        d = self.real.all()
        x = torch.cat([d["observation"], d["action"]], -1)
        y = torch.cat([d["reward"], d["next_observation"] - d["observation"]], -1)
        return x, y

    def train_model(self) -> dict[str, float]:
        x, y = self.model_dataset()
        p = self.p
        self.model.train()
        out = self.model.fit(x, y, batch_size=int(p.model_batch_size), holdout_ratio=float(p.holdout_ratio),
                             max_holdout=int(p.max_holdout), patience=int(p.model_patience),
                             max_epochs=None if p.max_model_epochs is None else int(p.max_model_epochs))
        self.counters["model_trainings"] += 1
        return out

    @torch.no_grad()
    def model_step(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One model step for each row: a random elite's Gaussian (its mean if deterministic);
        returns the reward ``[N, 1]`` and next observation ``[N, obs_dim]``."""
        mean, var = self.model.predict(torch.cat([obs, action], -1))
        n = obs.shape[0]
        member = self.model.elites[torch.randint(self.model.num_elites, (n,), device=self.device)]
        rows = torch.arange(n, device=self.device)
        mu, v = mean[member, rows], var[member, rows]
        out = mu if self.p.deterministic_rollouts else mu + v.sqrt() * torch.randn_like(mu)
        return out[:, :1], obs + out[:, 1:]

    @torch.no_grad()
    def rollout(self) -> int:
        """Roll the model out from real start states into the model buffer; transitions added."""
        length = rollout_length(self.p.rollout_schedule, self.epoch)
        if length != self.rollout_len:
            self.rollout_len = length
            self.model_data.resize(self._model_capacity(length))
        obs = self.real.sample(int(self.p.rollout_batch_size))["observation"]
        added = 0
        for _ in range(length):
            action = self._policy(obs)
            reward, nxt = self.model_step(obs, action)
            self.model_data.add(observation=obs, action=action, reward=reward, next_observation=nxt,
                                terminated=torch.zeros_like(reward, dtype=torch.bool))
            added += obs.shape[0]
            obs = nxt
        return added

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        out: dict[str, float] = {}
        if self.model_fit_due() and len(self.real) >= 2:
            out.update(self.train_model())
            self.rollout()
            self.counters["fit_step"], self.counters["fit_update"] = self.clock.agent_steps, self.clock.updates
        out["rollout_length"] = float(self.rollout_len)
        out["model_buffer_size"] = float(len(self.model_data))
        out["real_buffer_size"] = float(len(self.real))
        if len(self.model_data) == 0:
            return out
        out.update(self.sac_step(batch))
        return out

    def sac_batch(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """``real_ratio * batch_size`` real transitions of the loop's batch and the rest from the
        model buffer: the buffer fields (``observation``, ``action``, ``reward [N, 1]``,
        ``next_observation``, ``terminated [N, 1]``)."""
        b = int(self.p.batch_size)
        n_real = min(int(round(float(self.p.real_ratio) * b)), batch.numel())
        if len(self.model_data) == 0:
            n_real = batch.numel()
        real = {k: v[:n_real] for k, v in _fields(batch).items()}  # tensors sliced, not the TensorDict
        model = self.model_data.sample(b - n_real) if b > n_real else None
        return {k: torch.cat([real[k], model[k]]) if model is not None else real[k] for k in real}

    def sac_step(self, batch: TensorDictBase) -> dict[str, float]:
        d = self.sac_batch(batch)
        losses = self.sac.step(d["observation"], d["action"], d["reward"], d["next_observation"], d["terminated"])
        out = {ACTOR_LOSS: float(losses["loss_actor"]), CRITIC_LOSS: float(losses["loss_qvalue"])}
        out.update({f"sac/{k}": float(losses[k]) for k in ("loss_alpha", "alpha", "entropy")})
        return out

    @torch.no_grad()
    def predict_rewards(self, episode: TensorDictBase) -> torch.Tensor:
        x = torch.cat([episode.get(OBS_KEY).float(), episode.get("action").float()], -1)
        mean, _ = self.model.predict(x.reshape(-1, x.shape[-1]))
        return mean[self.model.elites, :, 0].mean(0).reshape(episode.shape)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {"model": self.model.full_state_dict(), "sac": self.sac.full_state_dict(),
                "model_data": self.model_data.state_dict(), "rollout_len": self.rollout_len,
                "counters": dict(self.counters), "params": _plain(self.p.as_dict())}

    def load_state_dict(self, state: dict) -> None:
        if "sac" not in state:
            raise ValueError("MBPO checkpoint: no 'sac' entry (it holds 'loss', the layout of torchrl's SACLoss "
                             "written by an earlier version of this backend, which cannot be resumed by this one); "
                             "start a new run")
        self.model.load_full_state_dict(state["model"])
        self.sac.load_full_state_dict(state["sac"])
        self.model_data.load_state_dict(state["model_data"])
        self.rollout_len = int(state["rollout_len"])
        self.counters = {k: state["counters"].get(k) for k in self.counters}
        self.counters["model_trainings"] = int(self.counters["model_trainings"] or 0)


def _fields(td: TensorDictBase) -> dict[str, torch.Tensor]:
    """The buffer fields of loop transitions of any batch shape, flattened to ``[N, ...]`` (the
    smoothed ``("next", "reward")``)."""
    r = td.get(("next", "reward"))
    term = td.get(("next", "terminated"), None)
    if term is None:
        term = torch.zeros(r.shape, dtype=torch.bool, device=r.device)
    vec = lambda x: x.reshape(-1, x.shape[-1]).float()  # noqa: E731
    return {"observation": vec(td.get(OBS_KEY)), "action": vec(td.get("action")), "reward": r.float().reshape(-1, 1),
            "next_observation": vec(td.get(("next", OBS_KEY))), "terminated": term.reshape(-1, 1)}


def _plain(p: dict) -> dict:
    return {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in p.items()}


def build_agent(cfg, env, device) -> Mbpo:
    """The MBPO agent for the harness config ``cfg`` and an env like ``env`` (state observations only)."""
    obs_dim, action_dim, scale = check_env(env)
    env_name = str(cfg_get(cfg_get(cfg, "env", {}), "name", ""))
    p = presets.resolve(cfg_get(cfg, "algo"), env_name)
    if not math.isfinite(float(p.update_ratio)) or float(p.update_ratio) <= 0:
        raise ValueError(f"mbpo update_ratio must be > 0, got {p.update_ratio}")
    return Mbpo(p, obs_dim=obs_dim, action_dim=action_dim, scale_actions=scale, device=device)
