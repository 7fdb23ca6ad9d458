"""``train(cfg, run_dir)``: DreamerV3 with reward smoothing (the backend contract of dreamsmooth.backends).

Loop: collect ``collect_chunk`` policy steps (a random policy during ``prefill``) -> ``rb.extend``
(smoothed on write) -> as many updates as the train ratio owes (``train_ratio / (B * L)`` per policy
step) -> episode logs -> evaluation every ``eval_every`` steps -> checkpoint every
``checkpoint_every`` steps.

Collection is a plain ``env.step`` loop over ``num_envs`` envs in lockstep with one batched policy
call per step (not a torchrl collector): the policy is recurrent and carries its RSSM state between
steps, and the loop's counters must be exact for resuming. ``steps`` and the train ratio count
policy steps of all envs together, as the reference does.

Checkpoints (dreamsmooth.backends.common.checkpoint, atomic): agent (world model, actor, critic,
slow critic, return-normalisation EMAs), optimisers, the replay buffer (incrementally: each
checkpoint appends the steps stored since the previous one to ``run_dir/replay_log``,
:class:`~dreamsmooth.backends.common.replay_log.ReplayLog`), the smoother's pending steps
(``RewardSmoothing.state_dict()``), the carried RSSM state, counters and RNG states. A resumed
run restores them, writes the pending steps of the episode that was cut (as truncated: the env cannot be
restored, so a new episode starts) and continues from the checkpoint's env step: steps collected
after the last checkpoint were never stored and are collected again, none twice.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import random
import shutil
import time
from collections import defaultdict

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import checkpoint, diagnostics
from dreamsmooth.backends.common.replay_log import load_run
from dreamsmooth.backends.common.config import cfg_get as _get
from dreamsmooth.backends.common.run_logger import RunLogger

from .agent import DreamerAgent
from .presets import make_config
from .replay import IS_INIT, STEP_KEY, STREAM_KEY, ActionCodec, make_replay, to_batch

_NOT_OBS = {"reward_source", "is_init", "done", "terminated", "truncated"}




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
        raise ValueError(f"no usable observation in {list(spec.keys())}")
    return shapes


def make_env(name: str, options=None, seed: int = 0):
    """``dreamsmooth.envs.make(name, seed=seed, **options)``; names it does not know are tried as a
    ``py:<module>:<factory>`` import path (``factory(seed=seed, **options)``, custom envs) and then as
    gymnasium ids through torchrl's GymEnv."""
    options = dict(options or {})
    if str(name).startswith("py:"):
        import importlib

        _, module, attr = str(name).split(":", 2)
        return getattr(importlib.import_module(module), attr)(seed=seed, **options)
    try:
        from dreamsmooth.envs import make
    except ImportError:  # pragma: no cover - envs is part of the package
        make = None
    if make is not None:
        try:
            return make(name, seed=seed, **options)
        except KeyError:
            pass
    from torchrl.envs import GymEnv  # plain gymnasium ids (e.g. Pendulum-v1) for quick checks

    env = GymEnv(name, **options)
    env.set_seed(seed)
    return env


def model_config(cfg):
    algo = cfg.algo
    skip = {"name", "entry", "preset", "size", "observations", "log_every", "sparse_threshold"}
    overrides = {k: v for k, v in dict(algo).items() if k not in skip and v is not None}
    env_name = _get(cfg.env, "name") if _get(cfg, "env") is not None else None
    return make_config(_get(algo, "preset", "tiny"), size=_get(algo, "size"), env_name=env_name, **overrides)


class Collector:
    """Steps ``len(envs)`` envs in lockstep, one batched policy call per step, keeping the batched
    RSSM state and per-env episode bookkeeping. Env i is replay stream i; ``stream_steps[i]`` is
    the index its next step gets (checkpointed, so resumed runs keep the step ids unique)."""

    KEEP_NEXT = ("reward", "done", "terminated", "truncated", "reward_source")

    def __init__(self, envs, agent: DreamerAgent, codec: ActionCodec, obs_keys: list[str], smoother: RewardSmoother, stream_steps=None):
        self.envs, self.agent, self.codec, self.obs_keys, self.smoother = list(envs), agent, codec, obs_keys, smoother
        n = len(self.envs)
        self.tds = [None] * n
        self.state = agent.initial_state(n)
        self.is_first = [True] * n
        self.ep_rewards: list[list[float]] = [[] for _ in range(n)]
        self.stream_steps = [int(x) for x in stream_steps] if stream_steps is not None else [0] * n
        self.keep = [*obs_keys, "action", IS_INIT, STREAM_KEY, STEP_KEY, *[("next", k) for k in obs_keys]]
        self.keep += [("next", k) for k in self.KEEP_NEXT]

    def collect(self, n: int, random_policy: bool) -> tuple[TensorDict, list[dict]]:
        """``n`` steps of every env: a ``[T]`` chunk for one env, ``[num_envs, T]`` for several."""
        steps: list[list[TensorDict]] = [[] for _ in self.envs]
        finished = []
        for _ in range(n):
            for i, env in enumerate(self.envs):
                if self.tds[i] is None:
                    self.tds[i] = env.reset()
                    self.is_first[i] = True
                    self.ep_rewards[i] = []
            first = torch.tensor(self.is_first)
            if random_policy:
                env_actions = [env.action_spec.rand() for env in self.envs]
            else:
                obs = {k: torch.stack([td.get(k) for td in self.tds]) for k in self.obs_keys}
                action, self.state, _ = self.agent.act(obs, first, self.state, explore=True)
                env_actions = [self.codec.to_env(a) for a in action]
            for i, env in enumerate(self.envs):
                td = self.tds[i]
                td.set("action", env_actions[i])
                td.set(IS_INIT, first[i].reshape(1))
                td.set(STREAM_KEY, torch.tensor(i, dtype=torch.long))
                td.set(STEP_KEY, torch.tensor(self.stream_steps[i], dtype=torch.long))
                self.stream_steps[i] += 1
                td = env.step(td)
                steps[i].append(td.select(*self.keep, strict=False).clone())
                self.ep_rewards[i].append(float(td.get(("next", "reward")).sum()))
                self.is_first[i] = False
                if bool(td.get(("next", "done")).any()):
                    raw = np.asarray(self.ep_rewards[i], dtype=np.float64)
                    finished.append(
                        {"return_raw": float(raw.sum()), "return_smoothed": float(np.sum(self.smoother(raw))), "length": len(raw)}
                    )
                    self.tds[i] = None
                else:
                    self.tds[i] = step_mdp(td, exclude_action=True)
        chunks = [torch.stack(s, 0) for s in steps]
        return (chunks[0] if len(chunks) == 1 else torch.stack(chunks, 0)), finished


@torch.no_grad()
def evaluate(env, agent: DreamerAgent, codec: ActionCodec, obs_keys: list[str], smoother: RewardSmoother, episodes: int, max_steps: int = 100_000):
    """Greedy episodes; per step the raw reward, the smoothed reward (smoother over the episode), the
    reward head's prediction from the posterior state after that step's observation, the source id."""
    out = []
    for _ in range(episodes):
        td = env.reset()
        state = agent.initial_state(1)
        first = True
        raw, pred, source = [], [], []
        obs = {k: td.get(k).unsqueeze(0) for k in obs_keys}
        action, state, _ = agent.act(obs, torch.tensor([True]), state, explore=False)
        for _t in range(max_steps):
            td.set("action", codec.to_env(action[0]))
            td = env.step(td)
            raw.append(float(td.get(("next", "reward")).sum()))
            src = td.get(("next", "reward_source"), None)
            source.append(int(src.reshape(-1)[0]) if src is not None else 0)
            nxt = {k: td.get(("next", k)).unsqueeze(0) for k in obs_keys}
            first = False
            action, state, p = agent.act(nxt, torch.tensor([first]), state, explore=False)
            pred.append(float(p[0]))
            if bool(td.get(("next", "done")).any()):
                break
            td = step_mdp(td, exclude_action=True)
        raw_a = np.asarray(raw)
        out.append({"raw": raw_a, "smoothed": np.asarray(smoother(raw_a)), "predicted": np.asarray(pred), "source": np.asarray(source)})
    return out


def _mean_metrics(rows: list[dict]) -> dict:
    acc = defaultdict(list)
    for r in rows:
        for k, v in r.items():
            if v is not None and math.isfinite(v):
                acc[k].append(v)
    return {k: float(np.mean(v)) for k, v in acc.items()}


def train(cfg, run_dir) -> dict[str, float]:
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    dcfg = model_config(cfg)
    threads = int(dcfg.threads or _get(cfg, "threads", 0) or 0)
    if threads:
        torch.set_num_threads(threads)
    seed = int(_get(cfg, "seed", 0))
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    total_steps = int(_get(cfg, "steps", 10_000))
    eval_every = int(_get(cfg, "eval_every", 0) or 0)
    eval_episodes = int(_get(cfg, "eval_episodes", 1))
    ckpt_every = int(_get(cfg, "checkpoint_every", 0) or 0)
    log_every = int(_get(cfg.algo, "log_every", 0) or 0) or max(dcfg.collect_chunk, 1000)

    env_cfg = cfg.env
    num_envs = int(dcfg.num_envs)
    if num_envs < 1:
        raise ValueError(f"algo.num_envs must be >= 1, got {num_envs}")
    envs = [make_env(_get(env_cfg, "name"), _get(env_cfg, "options", {}), seed + i) for i in range(num_envs)]
    env = envs[0]
    obs_shapes = obs_shapes_of(env)
    obs_keys = list(obs_shapes)
    codec = ActionCodec(env.action_spec)
    agent = DreamerAgent(obs_shapes, codec.dim, codec.discrete, dcfg)
    smooth_kwargs = dict(_get(cfg, "smooth", {}) or {"kernel": "none"})
    smoother = RewardSmoother(**smooth_kwargs)
    # The storage is allocated at full capacity on first write, so it is never made larger than
    # the run: min(replay_size, steps). A resume with more `steps` refills a larger buffer.
    # (the last collection may overshoot `steps` by up to num_envs - 1 steps)
    capacity = max(min(int(dcfg.replay_size), total_steps + num_envs - 1), dcfg.batch_length + 1)
    fragmented = num_envs > 1
    store = dict(storage=dcfg.replay_storage, scratch_dir=run_dir / "replay_memmap")
    # a memmap buffer's files are scratch: what a run keeps is in its checkpoint (restored below)
    shutil.rmtree(run_dir / "replay_memmap", ignore_errors=True)
    rb, transform = make_replay(capacity, smoother, dcfg.batch_size, dcfg.batch_length, fragmented, **store)
    smoothing_on = smoother.name != "none"

    counters = {"env_steps": 0, "updates": 0, "episodes": 0, "credit": 0.0, "next_eval": eval_every, "next_ckpt": ckpt_every, "next_log": log_every}
    # checkpoints write only the steps stored since the previous one (a run extended to more
    # steps gets its stored steps back in a larger buffer)
    state, replay_log = load_run(run_dir, rb)
    resumed = state is not None
    if resumed:
        agent.load_state_dict(state["agent"])
        agent.load_optim_state_dict(state["optim"])
        transform.load_state_dict(state["transform"])
        agent._carry = state.get("carry")
        counters = dict(state["counters"])
        checkpoint.restore_rng(state["rng"])
        transform.flush(rb)  # the cut episode: its pending steps are written (as truncated)
    logger = RunLogger(run_dir, _get(cfg, "logger", "csv"), resume=resumed, resume_step=counters["env_steps"] if resumed else None)

    # enough stored steps for one window in some stream (streams advance in lockstep; each holds
    # back at most future_radius steps)
    min_stored = dcfg.batch_length + 1 if num_envs == 1 else num_envs * (dcfg.batch_length + 1 + smoother.future_radius)
    # per-stream step ids continue across resumes (checkpoints before num_envs existed: one stream)
    stream_steps = counters.get("stream_steps", [counters["env_steps"]] * num_envs)
    if len(stream_steps) != num_envs:
        raise ValueError(f"the checkpoint in {run_dir} was written with num_envs={len(stream_steps)}, not {num_envs}")
    collector = Collector(envs, agent, codec, obs_keys, smoother, stream_steps)
    eval_env = None
    upd_rows: list[dict] = []
    t_start = time.time()
    t_smooth = 0.0
    steps_at_start = counters["env_steps"]
    last = {}

    def save():
        counters["stream_steps"] = list(collector.stream_steps)
        checkpoint.save(
            run_dir,
            {
                "step": counters["env_steps"],
                "capacity": capacity,
                "agent": agent.state_dict(),
                "optim": agent.optim_state_dict(),
                "transform": transform.state_dict(),
                "counters": dict(counters),
                "rng": checkpoint.rng_state(),
                "dreamer_config": dataclasses.asdict(dcfg),
                "carry": agent._carry,  # carry_state: the last batch's final posterior
            },
            buffers={"replay": replay_log},
        )
        replay_log.prune()

    def run_eval():
        nonlocal eval_env
        if eval_env is None:
            eval_env = make_env(_get(env_cfg, "name"), _get(env_cfg, "options", {}), seed + 10_000)
        agent.eval()
        eps = evaluate(eval_env, agent, codec, obs_keys, smoother, eval_episodes)
        agent.train()
        step = counters["env_steps"]
        metrics = {
            "eval/return": float(np.mean([e["raw"].sum() for e in eps])),
            "eval/return_smoothed": float(np.mean([e["smoothed"].sum() for e in eps])),
            "eval/length": float(np.mean([len(e["raw"]) for e in eps])),
        }
        for i, e in enumerate(eps):
            diagnostics.save_reward_curves(run_dir, step, i, e["raw"], e["smoothed"], e["predicted"], e["source"])
        target = np.concatenate([e["smoothed"] if smoothing_on else e["raw"] for e in eps])
        pred = np.concatenate([e["predicted"] for e in eps])
        src = np.concatenate([e["source"] for e in eps])
        raw = np.concatenate([e["raw"] for e in eps])
        # Fig. 6 rates: per labelled sparse source; for envs without labels only when the run sets
        # algo.sparse_threshold (|raw| above it = an event).
        rates = {}
        if src.any():
            rates = diagnostics.reward_prediction_rates(target, pred, src, raw=raw)
        elif _get(cfg.algo, "sparse_threshold") is not None:
            rates = diagnostics.reward_prediction_rates(target, pred, None, sparse_threshold=float(cfg.algo.sparse_threshold), raw=raw)
        metrics.update({f"eval/reward_{k}": float(v) for k, v in rates.items()})
        logger.log(step, metrics)
        last.update(metrics)

    while counters["env_steps"] < total_steps:
        # n steps of each env; env_steps counts policy steps of all envs (the train ratio's unit)
        n = min(dcfg.collect_chunk, -(-(total_steps - counters["env_steps"]) // num_envs))
        prefill = counters["env_steps"] < dcfg.prefill
        chunk, finished = collector.collect(n, random_policy=prefill)
        t0 = time.time()
        rb.extend(chunk)
        t_smooth += time.time() - t0
        counters["env_steps"] += n * num_envs
        if not prefill or counters["env_steps"] >= dcfg.prefill:
            counters["credit"] += n * num_envs * dcfg.updates_per_policy_step
        while counters["credit"] >= 1.0 and len(rb) >= min_stored:
            batch = to_batch(rb.sample(), obs_keys, codec, dcfg.batch_size, dcfg.batch_length)
            upd_rows.append(agent.train_step(batch))
            counters["updates"] += 1
            counters["credit"] -= 1.0
        for ep in finished:
            counters["episodes"] += 1
            row = {"train/return_raw": ep["return_raw"], "train/episode_length": float(ep["length"])}
            if smoothing_on:
                row["train/return_smoothed"] = ep["return_smoothed"]
            logger.log(counters["env_steps"], row)
            last.update(row)
        if counters["env_steps"] >= counters["next_log"] or counters["env_steps"] >= total_steps:
            elapsed = max(time.time() - t_start, 1e-9)
            row = _mean_metrics(upd_rows)
            upd_rows = []
            row.update(
                {
                    "updates": float(counters["updates"]),
                    "episodes": float(counters["episodes"]),
                    "fps": (counters["env_steps"] - steps_at_start) / elapsed,
                    "time/smoothing_share": t_smooth / elapsed,
                }
            )
            logger.log(counters["env_steps"], row)
            last.update(row)
            while counters["next_log"] <= counters["env_steps"]:
                counters["next_log"] += log_every
        if eval_every and counters["env_steps"] >= counters["next_eval"]:
            run_eval()
            counters["next_eval"] += eval_every
        if ckpt_every and counters["env_steps"] >= counters["next_ckpt"]:
            counters["next_ckpt"] += ckpt_every
            save()
    if eval_every == 0 or "eval/return" not in last:
        run_eval()
    save()
    logger.close()
    last.update({"env_steps": float(counters["env_steps"]), "updates": float(counters["updates"])})
    return last
