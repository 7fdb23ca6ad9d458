"""Evaluation episodes and the reward diagnostics every backend logs.

Per episode the agent acts greedily (``explore=False``) until the episode ends. Then, for each
step: the raw reward, the smoothed reward (the run's smoother over the episode: what the reward
model was trained on), the reward model's prediction (``agent.predict_rewards`` on the executed
episode) and the env's reward-source id. Written as ``curves/*.npz``
(:func:`~.diagnostics.save_reward_curves`) and summarised with the names of :mod:`.metrics`.

Task metrics (``eval/score``, ``eval/<subtask>``) come from the env's
:func:`dreamsmooth.envs.task_metrics` (found through the env's registry name), computed over all
the evaluation's episodes at once (the Crafter score is a function of success rates across
episodes, not a mean of per-episode scores).

Videos: with ``video_keys`` (pixel observation keys, :func:`.video.resolve`) the first episode's
frames (:func:`.video.episode_frames`, uint8 ``[T + 1, H, W, 3]``; with ``[video.RENDERED]`` the
env's ``render_rgb()`` after the reset and each step) go to ``on_video(frames)``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import step_mdp

from dreamsmooth import RewardSmoother

from . import diagnostics, interrupt, metrics, progress, video
from .agent import IS_INIT
from .collect import NEXT_KEYS, observation_batch
from .record_state import STATE_KEY


@torch.no_grad()
def run_episode(env, agent, obs_keys, max_steps: int, extra_keys=(), on_frame=None) -> TensorDictBase:
    """One greedy episode ``[T]`` in the replay's layout (observations, ``is_init``, ``action``,
    ``next``); ``extra_keys``: further ``("next", key)`` entries to keep (a task metric's);
    ``on_frame()``, if given, is called after the reset and after each step (video frames). A
    recorded state (``env.record_state``, :mod:`.record_state`) is kept as ``state`` and
    ``("next", "state")``."""
    next_keys = [*NEXT_KEYS, *[k for k in extra_keys if k not in NEXT_KEYS]]
    keep = [*obs_keys, STATE_KEY, "action", IS_INIT, *[("next", k) for k in obs_keys],
            *[("next", k) for k in next_keys]]
    td = env.reset()
    if on_frame is not None:
        on_frame()
    state = agent.initial_state(1)
    steps = []
    for t in range(max_steps):
        interrupt.raise_if_requested()  # a stop abandons the evaluation (interrupt.py)
        progress.tick(1)
        is_init = torch.tensor([t == 0])
        action, state = agent.act(observation_batch([td], obs_keys, is_init, agent.device), state, explore=False)
        td.set("action", action[0].to("cpu"))
        td.set(IS_INIT, is_init.clone())
        td = env.step(td)
        if on_frame is not None:
            on_frame()
        steps.append(td.select(*keep, strict=False).clone())
        if bool(td.get(("next", "done")).any()):
            break
        td = step_mdp(td, exclude_action=True)
    return torch.stack(steps, 0)


def env_task_metrics(env):
    """The task metrics of ``env`` (:func:`dreamsmooth.envs.task_metrics` of its registry name,
    ``env.dreamsmooth_name``), or ``None`` for envs built outside the registry."""
    name = getattr(env, "dreamsmooth_name", None)
    if not isinstance(name, str):
        return None
    from dreamsmooth import envs

    try:
        return envs.task_metrics(name)
    except KeyError:  # a custom env (py:/gym:) that happens to carry a name
        return None


def episode_arrays(ep: TensorDictBase, keys) -> dict[str, np.ndarray]:
    """``{"reward": [T], key: [T, ...]}`` numpy arrays of an episode's ``("next", key)`` entries."""
    out = {"reward": ep.get(("next", "reward")).reshape(-1).double().numpy()}
    for k in keys:
        value = ep.get(("next", k), None)
        if value is None:
            raise KeyError(f"the evaluation episode has no ('next', {k!r}) entry, which the env's task "
                           "metric needs")
        out[k] = value.numpy()
    return out


def evaluate(env, agent, smoother: RewardSmoother, *, episodes: int, obs_keys, run_dir, step: int,
             max_steps: int = 100_000, sparse_threshold: float | None = None,
             task_metrics="env", video_keys=(), on_video=None) -> dict[str, float]:
    """``episodes`` greedy episodes; returns the ``eval/*`` metrics of :mod:`.metrics` and writes
    each episode's reward curves.

    ``task_metrics``: a :class:`dreamsmooth.envs.scoring.TaskMetrics` giving ``eval/score``
    and ``eval/<subtask>``; ``"env"`` (default) looks it up from ``env`` (:func:`env_task_metrics`),
    ``None`` means none, and then ``eval/score`` is the raw return.
    ``sparse_threshold``: Fig. 6 rates for envs without reward-source labels (``|raw| >`` it is an
    event). ``video_keys``/``on_video``: the first episode's video (module docstring)."""
    if video_keys and on_video is None:
        raise ValueError("evaluate: video_keys given without on_video")
    if isinstance(task_metrics, str):
        if task_metrics != "env":
            raise ValueError(f"task_metrics: expected a TaskMetrics, None or 'env', got {task_metrics!r}")
        task_metrics = env_task_metrics(env)
    task_keys = tuple(task_metrics.keys) if task_metrics is not None else ()
    task_episodes = []
    smoothing_on = smoother.name != "none"
    rows = {k: [] for k in ("ret", "smooth", "pred", "len")}
    all_raw, all_target, all_pred, all_src = [], [], [], []
    has_source = False
    for i in range(episodes):
        rendered, on_frame = [], None
        if i == 0 and list(video_keys) == [video.RENDERED]:
            render = video.find_renderer(env)
            if render is None:
                raise ValueError("evaluate: video_keys=[video.RENDERED] but the env has no render_rgb()")
            on_frame = lambda: rendered.append(video.to_hwc(np.asarray(render())[None])[0])  # noqa: E731
        progress.phase("eval", done=i, total=episodes, unit="eval steps")
        ep = run_episode(env, agent, obs_keys, max_steps, extra_keys=task_keys, on_frame=on_frame)
        if i == 0 and video_keys:
            on_video(np.stack(rendered[:video.MAX_FRAMES]) if on_frame is not None
                     else video.episode_frames(ep, video_keys))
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
        if task_metrics is not None:
            task_episodes.append(episode_arrays(ep, task_keys))
        all_raw.append(raw), all_pred.append(pred), all_src.append(src)
        all_target.append(smooth if smoothing_on else raw)
    target, pred = np.concatenate(all_target), np.concatenate(all_pred)
    out = {
        metrics.EVAL_RETURN: float(np.mean(rows["ret"])),
        metrics.EVAL_RETURN_SMOOTHED: float(np.mean(rows["smooth"])),
        metrics.EVAL_RETURN_PREDICTED: float(np.mean(rows["pred"])),
        metrics.EVAL_SCORE: float(np.mean(rows["ret"])),
        metrics.EVAL_LENGTH: float(np.mean(rows["len"])),
        metrics.EVAL_REWARD_MAE: float(np.mean(np.abs(pred - target))),
    }
    if task_metrics is not None:
        summary = dict(task_metrics.summarise(task_episodes))
        out[metrics.EVAL_SCORE] = float(summary.pop("score"))
        for name, value in summary.items():
            key = metrics.subtask_key(name)
            if key in out:
                raise ValueError(f"task metric {name!r} would overwrite {key}")
            out[key] = float(value)
    rates = {}
    if has_source:
        rates = diagnostics.reward_prediction_rates(target, pred, np.concatenate(all_src), raw=np.concatenate(all_raw))
    elif sparse_threshold is not None:
        rates = diagnostics.reward_prediction_rates(target, pred, None, sparse_threshold=float(sparse_threshold),
                                                    raw=np.concatenate(all_raw))
    out.update({k: v for k, v in metrics.eval_metrics_from_rates(rates).items() if not math.isnan(v)})
    return out
