"""A trained run's agent outside training: built like the run built it, its newest intact
checkpoint loaded read-only, then greedy episodes (``benchmarks/evaluate.py``,
``benchmarks/export_demos.py source=greedy``).

    trained = load_trained(run_dir)                  # run_dir/config.yaml + newest intact checkpoint
    metrics = evaluate_trained(trained, episodes=10, out_dir=None)   # the training eval's eval/* names
    episodes = greedy_episodes(trained, 5)           # [T] TensorDicts in the replay's layout

Read-only: :func:`load_trained` reads ``config.yaml`` and the checkpoint's state (verified by
:func:`.checkpoint.load`, loaded with ``torch.load(weights_only=True)``), never the replay, and
writes nothing into the run dir; the reward curves and the video of an evaluation go to
``out_dir`` (a temporary folder, removed, when none is given). It takes no run lock: a run that is
training can be evaluated beside it (the newest generation that is intact when it is read).

The env is the loop's evaluation env (:func:`.loop.make_env` of the run's ``env``, seed ``seed +
10000``, wrapped by the agent's ``wrap_env``), built where the loop builds it
(:func:`.env_pool.make_eval_env`): in a worker process of its own for a run with ``env.workers``
>= 1 and ``env.eval_worker`` (the same episodes), else in this process, and in this process too for
a video of the env's ``render_rgb()``. The smoother is the run's, and the checkpoint must be this
run's (:func:`.run_identity.check_resume`).
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import tempfile

import torch
from tensordict import TensorDictBase

from dreamsmooth import RewardSmoother

from . import checkpoint, metrics
from .agent import LoopClock
from .config import RunConfig
from .env_pool import EVAL_SEED_OFFSET
from .evaluate import evaluate, run_episode
from .run_identity import check_resume
from .runtime import setup as setup_runtime

@dataclasses.dataclass
class TrainedRun:
    """A run's agent with its checkpoint's weights, its eval env and its smoother."""

    run_dir: pathlib.Path
    run: RunConfig
    env: object  # the eval env: in this process, or an env_pool.WorkerEnv
    agent: object
    smoother: RewardSmoother
    counters: dict  # the checkpoint's agent_steps, updates, episodes
    spec_env: object = None  # the env in this process the agent was built from (the eval env, or its specs)

    @property
    def step(self) -> int:
        return int(self.counters.get("agent_steps", 0))

    def close(self) -> None:
        for env in dict.fromkeys(e for e in (self.env, self.spec_env) if e is not None):
            try:
                env.close()
            except Exception:  # noqa: BLE001 - closing must not hide an error
                pass


def run_config(run_dir) -> tuple[dict, RunConfig]:
    """``(config, RunConfig)`` of ``run_dir/config.yaml`` (what benchmarks/run.py wrote);
    ``FileNotFoundError`` naming the file when there is none."""
    from omegaconf import OmegaConf

    path = pathlib.Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: {run_dir} is not a run dir of benchmarks/run.py "
                                "(its config.yaml records how the run was built)")
    cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: expected a mapping, got {type(cfg).__name__}")
    cfg.pop("hydra", None)
    return cfg, RunConfig.from_config(cfg)


def load_trained(run_dir, device: str | None = None, video="false") -> TrainedRun:
    """The agent of ``run_dir`` with its newest intact checkpoint's weights (read-only), and its
    eval env (module docstring).

    ``device``: where the agent runs (default: the run's ``device`` setting). ``video``: the video
    :func:`evaluate_trained` will record (``true`` / ``auto`` / ``false``, :func:`.video.resolve`):
    a video of the env's ``render_rgb()`` keeps the eval env in this process. Raises
    ``FileNotFoundError`` without ``config.yaml``, ``ValueError`` without a checkpoint, and the
    checkpoint's own errors (:mod:`.checkpoint`) for a damaged or unsafe one."""
    from dreamsmooth.backends import registry

    from .env_pool import WorkerEnv, eval_in_worker
    from .loop import make_env
    from .video import RENDERED
    from .video import resolve as resolve_video

    run_dir = pathlib.Path(run_dir)
    _, run = run_config(run_dir)
    if device is not None:
        run = dataclasses.replace(run, device=str(device))
    state = checkpoint.load(run_dir)
    if state is None:
        raise ValueError(f"{run_dir} holds no checkpoint (checkpoint/ is missing): nothing to evaluate")
    check_resume(state, run, run_dir)
    dev = setup_runtime(run)
    env = make_env(run.env.name, run.env.make_options(), run.seed + EVAL_SEED_OFFSET)
    name = str(run.algo.get("name"))
    agent = registry.build_agent(name, run, env, dev)
    agent.load_state_dict(state["agent"])
    counters = dict(state.get("counters", {}))
    if getattr(agent, "bind_clock", None) is not None:
        clock = LoopClock(action_repeat=int(getattr(env, "action_repeat", 1) or 1))
        clock.set(int(counters.get("agent_steps", 0)), int(counters.get("updates", 0)))
        agent.bind_clock(clock)
    wrap = getattr(agent, "wrap_env", lambda e: e)
    env = wrap(env)
    rendered = resolve_video(video, env, agent.spec.obs_keys) == [RENDERED]
    eval_env = env
    if eval_in_worker(run.env.eval_workers, int(agent.spec.num_envs), rendered):  # the same seed: the same episodes
        eval_env = WorkerEnv(run.env.name, run.env.make_options(), run.seed + EVAL_SEED_OFFSET, wrap, env)
    return TrainedRun(run_dir, run, eval_env, agent, RewardSmoother(**run.smooth), counters, spec_env=env)


def evaluate_trained(trained: TrainedRun, episodes: int, out_dir=None, on_video=None,
                     video: str = "true") -> dict[str, float]:
    """``episodes`` greedy episodes of ``trained`` through :func:`.evaluate.evaluate`: the
    ``eval/*`` metrics the run logs at its evaluations, plus the checkpoint's
    :data:`~.metrics.AGENT_STEPS`, :data:`~.metrics.ENV_STEPS` and :data:`~.metrics.UPDATES`.
    Reward curves go to ``out_dir/curves`` (a removed temporary folder when ``out_dir`` is None);
    ``on_video(frames)`` receives the first episode's video (uint8 ``[T + 1, H, W, 3]``; ``video``:
    ``true`` / ``auto`` as the run's ``video`` setting, :func:`.video.resolve`; a video of the
    env's ``render_rgb()`` needs ``trained`` loaded with the same ``video``)."""
    from .video import resolve as resolve_video

    if int(episodes) < 1:
        raise ValueError(f"episodes: must be an integer >= 1, got {episodes!r}")
    video_keys = resolve_video(video, trained.env, trained.agent.spec.obs_keys) if on_video else []
    tmp = None
    if out_dir is None:
        tmp = out_dir = tempfile.mkdtemp(prefix="dreamsmooth-eval-")
    try:
        out = evaluate(trained.env, trained.agent, trained.smoother, episodes=int(episodes),
                       obs_keys=trained.agent.spec.obs_keys, run_dir=pathlib.Path(out_dir), step=trained.step,
                       sparse_threshold=trained.run.sparse_threshold, video_keys=video_keys, on_video=on_video)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    repeat = int(getattr(trained.env, "action_repeat", 1) or 1)
    out.update({metrics.AGENT_STEPS: float(trained.step), metrics.ENV_STEPS: float(trained.step * repeat),
                metrics.UPDATES: float(trained.counters.get("updates", 0))})
    return out


def greedy_episodes(trained: TrainedRun, episodes: int, max_steps: int = 100_000) -> list[TensorDictBase]:
    """``episodes`` greedy episodes, each ``[T]`` in the replay's layout (:func:`.evaluate.run_episode`;
    a recorded state as ``state`` / ``("next", "state")``)."""
    if int(episodes) < 1:
        raise ValueError(f"episodes: must be an integer >= 1, got {episodes!r}")
    with torch.no_grad():
        return [run_episode(trained.env, trained.agent, trained.agent.spec.obs_keys, max_steps)
                for _ in range(int(episodes))]
