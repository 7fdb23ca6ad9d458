"""Evaluation episodes and the reward diagnostics every backend logs.

Per episode the agent acts greedily (``explore=False``) until the episode ends. Then, for each
step: the raw reward, the smoothed reward (the run's smoother over the episode: what the reward
model was trained on), the reward model's prediction (``agent.predict_rewards`` on the executed
episode) and the env's reward-source id. Written as ``curves/*.npz``
(:func:`~.diagnostics.save_reward_curves`) and summarised with the names of :mod:`.metrics`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import step_mdp

from dreamsmooth import RewardSmoother

from . import diagnostics, metrics
from .agent import IS_INIT
from .collect import NEXT_KEYS, observation_batch


@torch.no_grad()
def run_episode(env, agent, obs_keys, max_steps: int) -> TensorDictBase:
    """One greedy episode ``[T]`` in the replay's layout (observations, ``is_init``, ``action``,
    ``next``)."""
    keep = [*obs_keys, "action", IS_INIT, *[("next", k) for k in obs_keys], *[("next", k) for k in NEXT_KEYS]]
    td = env.reset()
    state = agent.initial_state(1)
    steps = []
    for t in range(max_steps):
        is_init = torch.tensor([t == 0])
        action, state = agent.act(observation_batch([td], obs_keys, is_init, agent.device), state, explore=False)
        td.set("action", action[0].to("cpu"))
        td.set(IS_INIT, is_init.clone())
        td = env.step(td)
        steps.append(td.select(*keep, strict=False).clone())
        if bool(td.get(("next", "done")).any()):
            break
        td = step_mdp(td, exclude_action=True)
    return torch.stack(steps, 0)


def evaluate(env, agent, smoother: RewardSmoother, *, episodes: int, obs_keys, run_dir, step: int,
             max_steps: int = 100_000, score_fn=None, sparse_threshold: float | None = None) -> dict[str, float]:
    """``episodes`` greedy episodes; returns the ``eval/*`` metrics of :mod:`.metrics` and writes
    each episode's reward curves. ``score_fn(episode) -> float``: the env's task metric (default:
    the raw return). ``sparse_threshold``: Fig. 6 rates for envs without reward-source labels
    (``|raw| >`` it is an event)."""
    smoothing_on = smoother.name != "none"
    rows = {k: [] for k in ("ret", "smooth", "pred", "score", "len")}
    all_raw, all_target, all_pred, all_src = [], [], [], []
    has_source = False
    for i in range(episodes):
        ep = run_episode(env, agent, obs_keys, max_steps)
        raw = ep.get(("next", "reward")).reshape(-1).double().numpy()
        smooth = np.asarray(smoother(raw), dtype=np.float64)
        pred = agent.predict_rewards(ep.to(agent.device)).detach().to("cpu").reshape(-1).double().numpy()
        src_t = ep.get(("next", "reward_source"), None)
        if src_t is not None:
            has_source = True
            src = src_t.reshape(-1).numpy()
        else:
            src = np.zeros(raw.shape, dtype=np.int64)
        diagnostics.save_reward_curves(run_dir, step, i, raw, smooth, pred, src)
        rows["ret"].append(raw.sum()), rows["smooth"].append(smooth.sum()), rows["pred"].append(pred.sum())
        rows["len"].append(len(raw))
        rows["score"].append(float(score_fn(ep)) if score_fn is not None else float(raw.sum()))
        all_raw.append(raw), all_pred.append(pred), all_src.append(src)
        all_target.append(smooth if smoothing_on else raw)
    target, pred = np.concatenate(all_target), np.concatenate(all_pred)
    out = {
        metrics.EVAL_RETURN: float(np.mean(rows["ret"])),
        metrics.EVAL_RETURN_SMOOTHED: float(np.mean(rows["smooth"])),
        metrics.EVAL_RETURN_PREDICTED: float(np.mean(rows["pred"])),
        metrics.EVAL_SCORE: float(np.mean(rows["score"])),
        metrics.EVAL_LENGTH: float(np.mean(rows["len"])),
        metrics.EVAL_REWARD_MAE: float(np.mean(np.abs(pred - target))),
    }
    rates = {}
    if has_source:
        rates = diagnostics.reward_prediction_rates(target, pred, np.concatenate(all_src), raw=np.concatenate(all_raw))
    elif sparse_threshold is not None:
        rates = diagnostics.reward_prediction_rates(target, pred, None, sparse_threshold=float(sparse_threshold),
                                                    raw=np.concatenate(all_raw))
    out.update({k: v for k, v in metrics.eval_metrics_from_rates(rates).items() if not math.isnan(v)})
    return out
