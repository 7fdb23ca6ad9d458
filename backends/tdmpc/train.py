"""``train(cfg, run_dir)``: the TD-MPC2 training loop with reward smoothing and resume.

Loop: torchrl ``Collector`` with the batched planner as policy (``init_random_frames`` for the
seed steps) -> flat steps into the replay buffer through ``RewardSmoothing`` -> after the seed
steps one burst of ``pretrain_updates`` updates, then ``update_ratio`` updates per env step
(accumulated, run after each collector batch of ``collect_steps`` env steps; the reference
updates after every single step, ``collect_steps=1`` here) -> periodic evaluation and
checkpoints.

Checkpoints (``dreamsmooth.backends.common.checkpoint``, atomic) hold the networks, both
optimizers and the stepper's update count, the policy's running value scale, the replay buffer
(incrementally: the steps stored since the previous checkpoint, ``run_dir/replay_log``, see
:mod:`dreamsmooth.backends.common.replay_log`), the RewardSmoothing transform's pending steps,
counters (env steps, updates, fractional update debt, next eval/checkpoint, trajectory-id
offset) and the RNG states. They are taken at collector-batch boundaries, so every env step
counted is in the buffer or pending in the transform. After a kill the run restarts from the last checkpoint: the env starts a new
episode (the interrupted one is flushed to the buffer as truncated), metrics rows after the
checkpoint are dropped, and the run ends at exactly ``cfg.steps`` env steps.
"""

from __future__ import annotations

import pathlib
import random
import time
import warnings
from typing import Any, Callable

import numpy as np
import torch
from torchrl.collectors import Collector

from dreamsmooth import RewardSmoother, RewardSmoothing
from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.replay_log import load_run
from dreamsmooth.backends.common.episode_stats import EpisodeStats, summarize
from dreamsmooth.backends.common.config import cfg_get as _get
from dreamsmooth.backends.common.run_logger import RunLogger

from . import presets
from .environment import episode_length, make_env, observation_info
from .evaluate import evaluate
from .learner import TdMpc2Learner
from .model import build_networks
from .planner import BatchedTdMpc2Planner
from .replay import (TRAJ_KEY, make_replay, offset_traj_ids, prepare_sample,
                     select_for_storage)




def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class Agent:
    """Everything ``train`` builds from the config (also used by the speed benchmark)."""

    def __init__(self, cfg, make_env_fn: Callable | None = None, build_eval_env: bool = True):
        env_cfg = cfg.env
        self.env_name = str(env_cfg.name)
        self.env_options = dict(_get(env_cfg, "options", {}) or {})
        self.seed = int(_get(cfg, "seed", 0))
        self.factory = make_env_fn
        num_envs = int(_get(_get(cfg, "algo", {}), "num_envs", 1) or 1)
        if num_envs > 1:
            # several envs stepped in this process and planned as one batch
            # (BatchedTdMpc2Planner); steps are stored env-major, told apart by traj_ids
            from torchrl.envs import SerialEnv, TransformedEnv

            def one_env():
                return make_env(self.env_name, self.env_options, None, make_env_fn)

            self.env = TransformedEnv(SerialEnv(num_envs, one_env))
            self.env.set_seed(self.seed)
        else:
            self.env = make_env(self.env_name, self.env_options, self.seed, make_env_fn)
        self.pixels, obs_dim = observation_info(self.env)
        self.obs_key = "pixels" if self.pixels else "observation"
        self.p = p = presets.resolve(_get(cfg, "algo"), self.pixels,
                                     episode_length(self.env, self.env_name, self.env_options))
        action_dim = int(self.env.action_spec.shape[-1])
        self.nets = build_networks(
            pixels=self.pixels, obs_dim=obs_dim, action_dim=action_dim,
            latent_dim=p["latent_dim"], mlp_dim=p["mlp_dim"], enc_dim=p["enc_dim"],
            num_enc_layers=p["num_enc_layers"], num_channels=p["num_channels"], num_q=p["num_q"],
            num_bins=p["num_bins"], vmin=p["vmin"], vmax=p["vmax"], dropout=p["dropout"],
            simnorm_dim=p["simnorm_dim"], log_std_min=p["log_std_min"],
            log_std_max=p["log_std_max"], episodic=bool(p["episodic"]))
        self.planner = BatchedTdMpc2Planner(
            self.nets.world_model, self.nets.policy_prior, self.nets.q_ensemble,
            termination=self.nets.termination, horizon=p["horizon"], discount=p["discount"],
            num_samples=p["num_samples"], num_elites=p["num_elites"],
            num_pi_trajs=p["num_pi_trajs"],
            iterations=presets.planner_iterations_arg(p, action_dim), min_std=p["min_std"],
            max_std=p["max_std"], temperature=p["temperature"], action_dim=action_dim)
        self.env.append_transform(self.planner.make_tensordict_primer())
        self.eval_env = None
        if build_eval_env:
            self.eval_env = make_env(self.env_name, self.env_options, self.seed + 10_000, make_env_fn)
            self.eval_env.append_transform(self.planner.make_tensordict_primer())
        self.learner = TdMpc2Learner(
            self.nets, horizon=p["horizon"], discount=p["discount"], rho=p["rho"],
            consistency_coef=p["consistency_coef"], reward_coef=p["reward_coef"],
            value_coef=p["value_coef"], entropy_coef=p["entropy_coef"],
            termination_coef=p["termination_coef"], lr=p["lr"], enc_lr_scale=p["enc_lr_scale"],
            grad_clip_norm=p["grad_clip_norm"], tau=p["tau"])
        smooth_kwargs = dict(_get(cfg, "smooth", {}) or {})
        self.smoother = RewardSmoother(**smooth_kwargs) if smooth_kwargs else RewardSmoother("none")
        steps = int(_get(cfg, "steps", p["buffer_size"]))
        self.capacity = min(int(p["buffer_size"]), max(steps, 1))
        self.smoothing = RewardSmoothing(self.smoother)
        self.rb = make_replay(self.capacity, p["horizon"], p["batch_size"], self.smoothing)

    def load_checkpoint(self, run_dir) -> dict | None:
        """Load ``run_dir``'s checkpoint into this agent (``None`` if there is none) and attach
        the replay's incremental checkpoint log (``run_dir/replay_log``, :class:`ReplayLog`). A
        buffer saved with a smaller capacity (the run's ``steps`` were raised) refills this
        larger one in write order."""
        state, self.replay_log = load_run(run_dir, self.rb)
        if state is None:
            return None
        self.load_state_dict(state["agent"])
        return state

    # -------------------------------------------------------------- checkpoint state
    def state_dict(self) -> dict[str, Any]:
        return {
            "nets": {k: m.state_dict() for k, m in self.nets.modules().items()},
            "learner": self.learner.state_dict(),
            "smoothing": self.smoothing.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k, m in self.nets.modules().items():
            m.load_state_dict(state["nets"][k])
        self.learner.load_state_dict(state["learner"])
        self.smoothing.load_state_dict(state["smoothing"])

    def update(self) -> dict[str, float]:
        return self.learner.update(prepare_sample(self.rb.sample(), self.pixels))


def _new_counters(cfg, p) -> dict[str, Any]:
    eval_every = int(_get(cfg, "eval_every", 10_000))
    ckpt_every = int(_get(cfg, "checkpoint_every", 50_000))
    return {"env_steps": 0, "updates": 0, "update_debt": 0.0, "pretrained": False,
            "traj_offset": 0, "max_traj_id": -1, "next_eval": eval_every if eval_every > 0 else None,
            "next_ckpt": ckpt_every if ckpt_every > 0 else None, "episodes": 0,
            "wall_time": 0.0}


def train(cfg, run_dir, make_env_fn: Callable | None = None) -> dict[str, float]:
    """Train TD-MPC2 (resuming from ``run_dir``'s checkpoint if any); returns final metrics.

    ``make_env_fn`` (tests, benchmarks): build the env with ``make_env_fn(**cfg.env.options)``
    instead of the registry.
    """
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    device = str(_get(cfg, "device", "cpu"))
    if device not in ("cpu", "auto"):
        # Not implemented: everything (networks, planner, replay) stays on the CPU.
        warnings.warn(f"tdmpc backend runs on the CPU only; device={device!r} is ignored")
    seed = int(_get(cfg, "seed", 0))
    _seed_all(seed)
    agent = Agent(cfg, make_env_fn)
    p = agent.p
    total_steps = int(_get(cfg, "steps", 100_000))
    eval_every = int(_get(cfg, "eval_every", 10_000))
    ckpt_every = int(_get(cfg, "checkpoint_every", 50_000))
    eval_episodes = int(_get(cfg, "eval_episodes", 1))
    log_every = int(_get(p, "log_every", 0) or max(p["collect_steps"], min(1000, eval_every or 1000)))

    state = agent.load_checkpoint(run_dir)
    if state is not None:
        counters = state["counters"]
        # The interrupted episode ends here: write its pending steps as truncated, and give
        # the new episodes trajectory ids that cannot collide with stored ones.
        agent.smoothing.flush(agent.rb)
        counters["traj_offset"] = counters["max_traj_id"] + 1
        checkpoint.restore_rng(state["rng"])
        agent.env.set_seed(seed + 1 + counters["env_steps"])
    else:
        counters = _new_counters(cfg, p)
    t_run0, wall0 = time.perf_counter(), float(counters.get("wall_time", 0.0))

    def wall() -> float:  # training wall time, summed over resumed runs
        return wall0 + time.perf_counter() - t_run0

    logger = RunLogger(run_dir, backends=_get(cfg, "logger", "csv"), resume=state is not None,
                       resume_step=counters["env_steps"] if state is not None else None)

    def save_checkpoint():
        counters["wall_time"] = wall()
        checkpoint.save(run_dir, {"step": counters["env_steps"], "agent": agent.state_dict(),
                                  "counters": dict(counters), "rng": checkpoint.rng_state(),
                                  "params": p, "capacity": agent.rb.storage.max_size},
                        buffers={"replay": agent.replay_log})
        agent.replay_log.prune()

    remaining = total_steps - counters["env_steps"]
    final: dict[str, float] = {}
    if remaining > 0:
        frames = p["collect_steps"] * int(p["num_envs"])
        collector = Collector(
            agent.env, agent.planner, frames_per_batch=frames, total_frames=-1,
            init_random_frames=max(0, int(p["seed_steps"]) - counters["env_steps"]),
            trust_policy=True)
        ep_stats = EpisodeStats()
        window: dict[str, list[float]] = {}
        t_last, steps_last, upd_last = time.perf_counter(), counters["env_steps"], counters["updates"]
        next_log = counters["env_steps"] + log_every
        try:
            for batch in collector:
                n_left = total_steps - counters["env_steps"]
                batch = batch.reshape(-1)
                if batch.numel() > n_left:
                    batch = batch[:n_left]
                offset_traj_ids(batch, counters["traj_offset"])
                counters["max_traj_id"] = max(counters["max_traj_id"], int(batch.get(TRAJ_KEY).max()))
                idx = agent.rb.extend(select_for_storage(batch, agent.obs_key))
                # episode returns from what was stored (raw and smoothed; delayed by the
                # smoothing transform until a step's smoothed reward is final)
                finished = []
                if idx is not None and torch.as_tensor(idx).numel():
                    finished = ep_stats.update(agent.rb.storage[idx])
                counters["episodes"] += len(finished)
                counters["env_steps"] += batch.numel()
                for k, v in agent.planner.pop_stats().items():
                    window.setdefault("plan/" + k, []).append(v)
                for k, v in summarize(finished).items():
                    window.setdefault(k, []).append(v)
                # ---- updates
                if counters["env_steps"] >= p["seed_steps"] and len(agent.rb) > p["horizon"]:
                    if not counters["pretrained"]:
                        n_upd = int(p["pretrain_updates"])
                        counters["pretrained"] = True
                    else:
                        counters["update_debt"] += p["update_ratio"] * batch.numel()
                        n_upd = int(counters["update_debt"])
                        counters["update_debt"] -= n_upd
                    for _ in range(n_upd):
                        for k, v in agent.update().items():
                            window.setdefault("train/" + k, []).append(v)
                    counters["updates"] += n_upd
                step = counters["env_steps"]
                # ---- logging
                if step >= next_log or step >= total_steps:
                    now = time.perf_counter()
                    dt = max(now - t_last, 1e-9)
                    row = {k: float(np.mean(v)) for k, v in window.items()}
                    row.update({"fps": (step - steps_last) / dt,
                                "updates_per_s": (counters["updates"] - upd_last) / dt,
                                "updates": float(counters["updates"]),
                                "episodes": float(counters["episodes"]),
                                "replay_size": float(len(agent.rb)),
                                "wall_time_s": wall()})
                    logger.log(step, row)
                    window.clear()
                    t_last, steps_last, upd_last = now, step, counters["updates"]
                    next_log = step + log_every
                # ---- evaluation
                if counters["next_eval"] is not None and (step >= counters["next_eval"] or step >= total_steps):
                    ev = evaluate(agent.planner, agent.nets, agent.eval_env, agent.smoother,
                                  episodes=eval_episodes, max_steps=int(p["eval_max_steps"]),
                                  run_dir=run_dir, step=step, pixels=agent.pixels)
                    logger.log(step, ev)
                    final.update(ev)
                    while counters["next_eval"] <= step:
                        counters["next_eval"] += eval_every
                    t_last = time.perf_counter()
                # ---- checkpoint
                if step >= total_steps or (counters["next_ckpt"] is not None and step >= counters["next_ckpt"]):
                    if counters["next_ckpt"] is not None:
                        while counters["next_ckpt"] <= step:
                            counters["next_ckpt"] += ckpt_every
                    save_checkpoint()
                if step >= total_steps:
                    break
        finally:
            collector.shutdown()
            logger.close()
    else:
        logger.close()
    final.update({"env_steps": float(counters["env_steps"]), "updates": float(counters["updates"])})
    return final
