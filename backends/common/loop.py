"""The one training loop of every backend: ``train(cfg, run_dir, build_agent)``.

    RunConfig -> device, threads, seed -> envs (dreamsmooth.envs) -> agent = build_agent(run, env, device) -> replay with
    RewardSmoothing on write -> [resume from run_dir/checkpoint, or insert the demonstrations the
    agent asks for (demos.py)] -> repeat:
        collect chunk (random actions before ``learning_starts``) -> rb.extend (smoothed on write)
        -> updates (Ratio schedule, or the pre-training burst) -> logs -> evaluation (Every)
        -> checkpoint (Every, a wall-clock period, on SIGINT/SIGTERM and at the end)

``env.overlap`` (off by default): the updates the Ratio owes after chunk ``k`` run during chunk
``k + 1``'s lockstep steps, while its envs step (in worker processes, ``env.workers``; in-process
envs step after them, with the same result): at each lockstep step the actions are computed and
sent, ``ceil(owed / steps left)`` of the owed updates run, then the step is received. So the
updates sample the replay up to chunk ``k`` (one chunk of data lag: chunk ``k + 1`` is stored after
them) and the policy acting in chunk ``k + 1`` gets them progressively; when chunk ``k + 1`` is
stored, the updates run are exactly the ratio's for the steps up to chunk ``k``, and the ratio then
counts chunk ``k + 1``. The pre-training burst, the last chunk's updates and those due before an
evaluation run at once, as without overlap (an evaluation sees the update count it would see
without overlap; a checkpoint keeps the owed updates, ``Ratio.owed``); a run stopped inside a chunk
resumes with the same owed updates over the chunk's remaining steps (after a stop, the ones still
owed may also sample the steps of the cut chunk already stored).

An algorithm is an agent behind the protocol of :mod:`.agent` (checked right after
``build_agent``: :func:`~.agent.check_agent`); everything else is here. The loop gives the agent
its read-only :class:`~.agent.Clock` (``bind_clock``) and every transition the replay writes
(``observe``: after each ``rb.extend`` and ``flush``, read back from what was stored; on resume
the restored replay first).
``cfg`` (the harness's config, a dict or an object) is read once into a
:class:`~.config.RunConfig` (every key, its default and its allowed values are there:
``algo``, ``env``, ``smooth``, ``replay``, ``seed``, ``steps``, ``eval_every``, ...);
:func:`.runtime.setup` then sets the device, torch's threads and the seeds, and ``build_agent``
receives the RunConfig (its ``algo`` and ``env``).

Checkpoints (:mod:`.checkpoint`, atomic) hold the agent's state, the smoothing transform's pending
steps, the stepper's stream counters and episode ids, the schedules, counters, RNG states and the
smoother's settings; the replay goes in incrementally (:class:`~.replay_log.ReplayLog`). A resumed
run writes the pending steps of the episode the kill cut (as truncated: the envs cannot be restored,
so new episodes start, from reseeded envs) and goes on from the checkpoint's step: steps collected
after it were never stored and are collected again, none twice.
"""

from __future__ import annotations

import math
import pathlib
import time
import warnings

from dreamsmooth import RewardSmoother

from . import env_pool
from . import checkpoint, demos, guards, interrupt, metrics, progress, record_state, sparse_sampler
from .agent import LoopClock, check_agent
from .collect import EnvStepper
from .config import RunConfig
from .evaluate import env_task_metrics, evaluate
from .replay import (RESET_KEY, TransitionTracker, load_sampler_state, make_replay, replay_update, sampler_state,
                     stored_entries, written_entries)
from .replay_log import load_run
from .run_identity import check_resume, run_identity
from .run_lock import locked_run_dir
from .run_logger import RunLogger
from .runtime import seed_everything, setup as setup_runtime  # noqa: F401 - seed_everything: part of this module's API
from .video import RENDERED as VIDEO_RENDERED, VIDEO_KEY, resolve as resolve_video
from .schedules import Every, Ratio


def make_env(name: str, options=None, seed: int | None = None):
    """:func:`dreamsmooth.envs.make` ``(name, **options)``, then ``env.set_seed(seed)`` (torchrl's
    seeding, which also resets the env once). Two escapes for custom envs:
    ``py:<module>:<factory>`` (``factory(seed=seed, **options)``) and ``gym:<id>`` (a gymnasium id
    through torchrl's ``GymEnv``). ``options["record_state"]`` (``env.record_state``) is taken here:
    :mod:`.record_state`."""
    options, record = record_state.split_options(options)
    if record:  # the state vector under a key no agent reads (record_state.py)
        return record_state.recording(make_env(name, options, seed), str(name))
    name = str(name)
    if name.startswith("py:"):
        import importlib

        _, module, attr = name.split(":", 2)
        return getattr(importlib.import_module(module), attr)(seed=seed, **options)
    if name.startswith("gym:"):
        from torchrl.envs import GymEnv

        env = GymEnv(name[4:], **options)
        if seed is not None:
            env.set_seed(seed)
        return env
    from dreamsmooth.envs import make

    env = make(name, **options)
    if seed is not None:
        env.set_seed(seed)
    return env


def smoother_settings(smoother: RewardSmoother) -> dict:
    """What identifies a smoothing (kernel, its taps or EMA alpha, gamma, boundary), for the check
    that a resumed run smooths as its stored steps were smoothed."""
    taps = smoother.kernel
    out = {"name": smoother.name, "gamma": float(smoother.gamma), "boundary": str(smoother.boundary)}
    if taps.is_recursive:
        out["alpha"] = float(taps.alpha)
    else:
        out["offsets"] = [int(x) for x in taps.offsets]
        out["weights"] = [round(float(x), 12) for x in taps.weights]
    return out


Interrupted = interrupt.Interrupted  # raised by train() after a SIGINT/SIGTERM, once the checkpoint is written


def _sums(rows: list[dict], carried: dict | None = None) -> dict[str, list]:
    """Per metric ``[sum, count]`` of the finite values in ``rows`` (update metrics, tensors or
    numbers), added to ``carried`` (an earlier result: the checkpointed updates since the last log row)."""
    acc = {k: [float(total), int(count)] for k, (total, count) in (carried or {}).items()}
    for r in rows:
        for k, v in r.items():
            if v is not None and math.isfinite(v := float(v)):
                a = acc.setdefault(k, [0.0, 0])
                a[0] += v
                a[1] += 1
    return acc


def _mean(rows: list[dict], carried: dict | None = None) -> dict[str, float]:
    """Each metric's mean over ``rows`` and the ``carried`` sums (:func:`_sums`)."""
    return {k: total / count for k, (total, count) in _sums(rows, carried).items() if count}


@locked_run_dir  # run safety: one process per run dir (run_lock.py)
def train(cfg, run_dir, build_agent) -> dict[str, float]:
    """Train (or resume, if ``run_dir`` holds a checkpoint) the agent ``build_agent(run, env,
    device)`` makes (``run``: ``cfg`` read into a :class:`~.config.RunConfig`, which refuses a bad
    value before anything is built); returns the final metrics (the last evaluation's and the counters)."""
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    run = RunConfig.from_config(cfg)  # every top-level setting, checked once; the loop reads only this
    device = setup_runtime(run)  # device, torch threads, seeds
    seed, total, eval_episodes = run.seed, run.steps, run.eval_episodes
    eval_every, ckpt_every, log_every = run.eval_every, run.checkpoint_every, run.log_every
    ckpt_seconds = 60.0 * run.checkpoint_minutes
    env_name, env_options = run.env.name, run.env.make_options()  # with env.record_state
    first_env = make_env(env_name, env_options, seed)
    agent = build_agent(run, first_env, device)
    # the agent protocol (agent.py): a missing method fails here, naming it and the backend
    check_agent(agent, str(run.algo.get("name") or getattr(build_agent, "__module__", repr(build_agent))))
    spec = agent.spec
    num_envs = int(spec.num_envs)
    if num_envs < 1:
        raise ValueError(f"algo.num_envs must be >= 1, got {num_envs}")
    wrap = getattr(agent, "wrap_env", lambda e: e)
    # the training envs, here or in env.workers worker processes (env_pool.py): the same steps either way
    envs = env_pool.make_pool(env_name, env_options, seed, num_envs, run.env.workers, wrap, first_env=first_env)
    repeat = int(getattr(first_env, "action_repeat", 1) or 1)
    clock = LoopClock(action_repeat=repeat)  # the agent's read-only view of the counters (agent.py)
    if getattr(agent, "bind_clock", None) is not None:
        agent.bind_clock(clock)
    video_keys = resolve_video(run.video, first_env, spec.obs_keys)
    smoother = RewardSmoother(**run.smooth)
    # demonstrations (demos.py): only agents that ask for them (agent.demo_source); loaded on resume
    # too, to size the replay as before (the source must still exist)
    demo_source = getattr(agent, "demo_source", None)
    demo_episodes = demos.load(demo_source, spec.obs_keys) if demo_source is not None else []
    # entries: steps plus one reset entry per episode (at most 2 per step), and the demonstrations';
    # the storage is allocated at full capacity on first write, so it is never made larger than the run can fill
    capacity = max(min(int(spec.capacity), 2 * (total + num_envs) + demos.entries_needed(demo_episodes)),
                   spec.length + 2)
    oversample = sparse_sampler.from_config(run.replay.as_dict())  # replay.oversample_sparse (Fig. 10); None: uniform
    rb, transform = make_replay(spec, capacity, smoother, num_envs, run_dir / "replay_memmap", oversample=oversample)
    # the env's task metric over the training episodes (Crafter: train/score), or None
    train_score = getattr(env_task_metrics(first_env), "running", lambda: None)()
    stepper = EnvStepper(envs, agent, spec.obs_keys, smoother, clock=clock,
                         episode_keys=train_score.keys if train_score is not None else ())
    observe, tracker = getattr(agent, "observe", None), TransitionTracker(spec.obs_keys)

    def observed(entries) -> None:  # the agent's observe hook: what the replay wrote, as transitions
        steps = tracker(entries) if observe is not None else None
        if steps is not None:
            observe(steps.to(device))
    evals, ckpts, logs = Every(eval_every), Every(ckpt_every), Every(log_every)
    ratio = Ratio(spec.update_ratio, burst=spec.pretrain_updates)
    counters = {"agent_steps": 0, "updates": 0, "episodes": 0, "wall_time": 0.0}
    # where the loop is inside one chunk's work (collect -> updates -> logs -> eval -> checkpoint),
    # checkpointed so that a run stopped in the middle of it goes on from there: ``size``/``left``
    # agent steps per env of the chunk (``random``: random actions), ``episodes`` it finished,
    # ``updates`` it owes (``burst``: the pre-training burst), ``count``: its updates not yet
    # counted by the ratio, ``tail``/``eval``/``save`` still due
    cursor = {"size": 0, "left": 0, "random": False, "episodes": [], "updates": 0, "burst": False,
              "count": False, "tail": False, "eval": False, "save": False}
    final: dict[str, float] = {}  # the latest evaluation's and episode's metrics, checkpointed
    # the update metrics' [sum, count] since the last log row that a checkpoint carried over (a stop
    # inside the burst or a chunk's updates): the next row's means include them
    carried: dict[str, list] = {}

    state, replay_log = load_run(run_dir, rb)
    resumed = state is not None
    if resumed:
        check_resume(state, run, run_dir)  # the checkpoint is this run's (algo, env, smoothing, seed, replay)
        saved = state.get("smoother")
        if saved is not None and saved != smoother_settings(smoother):
            raise ValueError(f"{run_dir} was trained with smoothing {saved}, not {smoother_settings(smoother)}; "
                             "resuming would mix two smoothings in one replay buffer: use another run dir")
        agent.load_state_dict(state["agent"])
        transform.load_state_dict(state["transform"])
        stepper.load_state_dict(state["stepper"])
        if train_score is not None and state.get("train_score") is not None:
            train_score.load_state_dict(state["train_score"])
        for obj, key in ((evals, "eval"), (ckpts, "checkpoint"), (logs, "log"), (ratio, "ratio")):
            obj.load_state_dict(state["schedules"][key])
        counters = dict(state["counters"])
        cursor.update(state.get("cursor", {}))  # checkpoints before the cursor existed: at a chunk's end
        clock.set(counters["agent_steps"], counters["updates"])
        final.update(state.get("final", {}))  # the last evaluation: a finished run started again is not re-evaluated
        carried.update(state.get("update_metrics") or {})  # updates made since the last log row
        checkpoint.restore_rng(state["rng"])
        load_sampler_state(rb, state.get("sampler"))  # PER priorities (checkpoints before they were saved: none)
        if observe is not None:  # the restored replay first: the agent's copy is never checkpointed
            observed(stored_entries(rb))
        observed(transform.flush(rb))  # the cut episode: its pending steps are written (as truncated)
        for i in range(num_envs):  # new episodes, not the first ones again
            envs.set_seed(i, seed + i + 1 + counters["agent_steps"])
        print(f"resuming {run_dir} from agent step {counters['agent_steps']} of {total}", flush=True)
    elif demo_episodes:  # a new run: the demonstrations go in first, smoothed like any episode
        demo_batch = demos.insert(rb, envs.spec_env, demo_episodes, spec.obs_keys, stream=num_envs)
        if observe is not None:
            observed(stored_entries(rb))
        observe_demos = getattr(agent, "observe_demonstrations", None)
        if observe_demos is not None:
            observe_demos(demo_batch.to(device))
        print(f"{len(demo_episodes)} demonstration episodes ({len(demo_batch)} steps, raw returns "
              f"{min(map(demos.raw_return, demo_episodes)):.1f}..{max(map(demos.raw_return, demo_episodes)):.1f}) "
              f"from {demo_source.path}", flush=True)
    logger = RunLogger(run_dir, run.logger, resume=resumed,
                       resume_step=counters["agent_steps"] if resumed else None)
    # enough stored steps for one window in some stream (streams advance in lockstep; each holds
    # back at most future_radius steps)
    min_stored = spec.length + 2 if num_envs == 1 else num_envs * (spec.length + 2 + smoother.future_radius)
    t_run, wall0 = time.perf_counter(), float(counters["wall_time"])
    eval_env, upd_rows = None, []
    overlap = bool(run.env.overlap)
    last_save = time.perf_counter()
    t_log, steps_log = time.perf_counter(), counters["agent_steps"]

    def wall() -> float:
        return wall0 + time.perf_counter() - t_run

    def step_metrics() -> dict[str, float]:
        return {metrics.AGENT_STEPS: float(counters["agent_steps"]),
                metrics.ENV_STEPS: float(counters["agent_steps"] * repeat),
                metrics.UPDATES: float(counters["updates"]), metrics.EPISODES: float(counters["episodes"])}

    def save() -> None:
        nonlocal last_save
        progress.phase("checkpoint", unit="saves")
        counters["wall_time"] = wall()
        agent_state = agent.state_dict()
        guards.check_state(agent_state, run_dir=run_dir)  # run safety: no checkpoint holds a NaN/inf
        checkpoint.save(run_dir, {
            "step": counters["agent_steps"], "capacity": capacity, "agent": agent_state,
            "transform": transform.state_dict(), "stepper": stepper.state_dict(),
            "schedules": {"eval": evals.state_dict(), "checkpoint": ckpts.state_dict(),
                          "log": logs.state_dict(), "ratio": ratio.state_dict()},
            "counters": dict(counters), "cursor": dict(cursor), "rng": checkpoint.rng_state(), "sampler": sampler_state(rb),
            "smoother": smoother_settings(smoother), "final": dict(final), "identity": run_identity(run),
            "train_score": train_score.state_dict() if train_score is not None else None,
            "update_metrics": _sums(upd_rows, carried)}, buffers={"replay": replay_log})
        replay_log.prune()
        last_save = time.perf_counter()

    def run_eval() -> bool:
        """Evaluate at the current step and log it; ``False`` if a stop request abandoned it
        (nothing logged: the resumed run evaluates at this step again)."""
        nonlocal eval_env, t_log
        if eval_env is None:  # in a worker process of its own with env.eval_worker (env_pool.py)
            eval_env = env_pool.make_eval_env(
                env_name, env_options, seed + env_pool.EVAL_SEED_OFFSET, run.env.eval_workers, num_envs,
                wrap, spec_env=envs.spec_env, rendered=list(video_keys) == [VIDEO_RENDERED])
        step = counters["agent_steps"]
        progress.phase("eval", done=0, total=eval_episodes, unit="eval steps")
        try:
            out = evaluate(eval_env, agent, smoother, episodes=eval_episodes, obs_keys=spec.obs_keys,
                           run_dir=run_dir, step=step,
                           sparse_threshold=run.sparse_threshold, video_keys=video_keys,
                           on_video=lambda frames: logger.log_video(step, VIDEO_KEY, frames))
        except interrupt.Stopped:
            return False
        out.update(step_metrics())
        logger.log(step, out)
        final.update(out)
        t_log = time.perf_counter()  # evaluation time is not training fps
        return True

    guard = guards.UpdateGuard(agent, run_dir)  # run safety: stop at the first non-finite update
    unsaved = False  # anything happened since the last checkpoint

    chunk_steps = [0]  # agent steps of the collect call in progress

    def pay_now() -> bool:
        """Whether the owed updates run now, before anything else. Without env.overlap: always.
        With it, they run during the next chunk's steps instead, unless they are the pre-training
        burst, the run's last chunk's, or an evaluation is due (it sees the agent as without overlap)."""
        return ratio.owed > 0 and (not overlap or bool(cursor["burst"] or cursor["count"] or cursor["eval"])
                                   or counters["agent_steps"] >= total)

    overlapped = [0]  # env.overlap: the owed updates at the start of the collect call in progress (0: none)

    def run_updates(limit: int, planned: int) -> None:
        """Up to ``limit`` of the owed updates, one by one, each a stop point."""
        nonlocal unsaved
        for _ in range(limit):
            if ratio.owed <= 0 or interrupt.requested():
                return
            upd_rows.append(replay_update(rb, spec, guard, agent, device, clock.agent_steps))
            ratio.paid()
            counters["updates"] += 1
            clock.set(clock.agent_steps, counters["updates"])  # inside a chunk the clock counts its steps
            unsaved = True
            if overlapped[0]:
                progress.detail(f"updates {planned - ratio.owed}/{planned}")
            else:
                progress.tick(1, done=planned - ratio.owed)

    def updates_during_step(steps_left: int) -> None:
        """env.overlap: this lockstep step's share of the owed updates, run while the envs step
        (the same share wherever the envs are: a function of the owed updates and the steps left)."""
        run_updates(-(-ratio.owed // steps_left), overlapped[0])

    def collect_step_done() -> bool:  # after each lockstep step of a chunk: progress, and stop?
        chunk_steps[0] += num_envs
        progress.tick(num_envs)
        progress.report(counters["agent_steps"] + chunk_steps[0])
        return interrupt.requested()

    try:
        with interrupt.StopRequest():
            while not interrupt.requested():
                if cursor["left"] == 0 and not pay_now() and not any(cursor[k] for k in ("count", "tail", "eval", "save")):
                    if counters["agent_steps"] >= total:
                        break
                    n = min(int(spec.collect_steps), -(-(total - counters["agent_steps"]) // num_envs))
                    cursor.update(size=n, left=n, random=counters["agent_steps"] < spec.learning_starts, episodes=[],
                                  updates=0, burst=False)
                if cursor["left"] > 0:  # collect (the rest of) the chunk; a stop ends it at a step boundary
                    # env.overlap: the updates owed for the chunks before run during this one's steps
                    overlapped[0] = ratio.owed if overlap else 0
                    label = "collect (random actions)" if cursor["random"] else "collect"
                    progress.phase(label + (" + updates" if overlapped[0] else ""), unit="steps")
                    chunk_steps[0] = 0
                    chunks, finished = stepper.collect(cursor["left"], random_policy=cursor["random"],
                                                       should_stop=collect_step_done,
                                                       between=updates_during_step if overlapped[0] else None)
                    overlapped[0] = 0
                    progress.detail(None)
                    done = 0
                    for chunk in chunks:  # one env's entries each (reset entries make their lengths differ)
                        done += int((~chunk.get(RESET_KEY).reshape(-1)).sum())
                        written = rb.extend(chunk)
                        if observe is not None:  # read back only for an agent that observes
                            observed(written_entries(rb, written))
                    done //= num_envs  # lockstep: every env stepped as often
                    counters["agent_steps"] += done * num_envs
                    cursor["left"] -= done
                    cursor["episodes"] = list(cursor["episodes"]) + list(finished)
                    clock.set(counters["agent_steps"], counters["updates"])
                    unsaved = True
                    if cursor["left"] > 0:
                        continue  # stopped inside the chunk: the rest is collected on resume
                    cursor["count"] = True  # the chunk is complete: the ratio counts it below
                step = counters["agent_steps"]
                if pay_now():  # the owed updates (or the pre-training burst), each a stop point
                    planned = max(int(cursor["updates"]), ratio.owed)
                    label = "pre-training burst" if cursor["burst"] else "updates"
                    progress.phase(label, done=planned - ratio.owed, total=planned, unit="updates")
                    run_updates(ratio.owed, planned)
                    if ratio.owed > 0:
                        continue  # stopped inside the burst: the owed updates are in the checkpoint
                if cursor["count"]:  # the chunk's updates, as one chunk of its size (all earlier ones ran)
                    if counters["agent_steps"] >= spec.learning_starts and len(rb) >= min_stored:
                        burst = not ratio.started and ratio.burst > 0
                        cursor["updates"], cursor["burst"] = ratio(cursor["size"] * num_envs), burst
                    cursor["count"], cursor["tail"] = False, True
                    unsaved = True
                    if pay_now():
                        continue
                if cursor["tail"]:  # episodes, logs, and what is due at this step
                    for ep in cursor["episodes"]:
                        counters["episodes"] += 1
                        row = {metrics.TRAIN_RETURN: ep["return"], metrics.TRAIN_LENGTH: float(ep["length"])}
                        if smoother.name != "none":
                            row[metrics.TRAIN_RETURN_SMOOTHED] = ep["return_smoothed"]
                        if train_score is not None:  # train/score, train/achievement/<name>
                            row.update({metrics.TRAIN_PREFIX + k: v for k, v in train_score.update(ep["last_step"]).items()})
                        row[metrics.ENV_STEPS] = float(step * repeat)  # the x-axis of per-episode curves
                        logger.log(step, row)
                        final.update(row)
                    cursor["episodes"] = []
                    if logs(step) or step >= total:
                        now = time.perf_counter()
                        row = {metrics.TRAIN_PREFIX + k: v for k, v in _mean(upd_rows, carried).items()}
                        row.update({metrics.TRAIN_PREFIX + k: v for k, v in getattr(agent, "stats", dict)().items()})
                        if oversample is not None:  # the last batch's share of windows holding a sparse reward
                            row[metrics.TRAIN_PREFIX + "replay_sparse_fraction"] = rb.sampler.last_sparse_fraction
                        upd_rows = []
                        carried.clear()
                        row.update(step_metrics())
                        row.update({metrics.FPS: (step - steps_log) / max(now - t_log, 1e-9),
                                    metrics.WALL_TIME: wall(), metrics.REPLAY_SIZE: float(len(rb))})
                        logger.log(step, row)
                        t_log, steps_log = now, step
                    else:
                        progress.report(step, {})
                    cursor["eval"] = bool(evals(step) or (step >= total and final.get(metrics.AGENT_STEPS) != float(step)))
                    cursor["save"] = bool(ckpts(step) or step >= total or time.perf_counter() - last_save > ckpt_seconds)
                    cursor["tail"] = False
                    unsaved = True
                    if pay_now():
                        continue  # env.overlap and an evaluation is due: the chunk's updates first
                if cursor["eval"]:
                    if not run_eval():
                        continue  # abandoned: the resumed run evaluates at this step
                    cursor["eval"] = False
                if cursor["save"]:
                    cursor["save"] = False
                    save()
                    unsaved = False
            if not interrupt.requested() and counters["agent_steps"] >= total and metrics.EVAL_RETURN not in final:
                run_eval()  # a resumed run that had already finished
            if interrupt.requested():
                if unsaved or not checkpoint.exists(run_dir):  # a stop before the first step: a checkpoint too
                    save()
                name = interrupt.signal_name()
                raise Interrupted(f"{name}: stopped at agent step {counters['agent_steps']}, checkpoint saved in "
                                  f"{run_dir}; run the same command again to resume", signal_name=name)
        if counters["updates"] == 0:
            warnings.warn(f"the run ended after {counters['agent_steps']} agent steps without a single update "
                          f"(learning starts at {spec.learning_starts} agent steps and needs {min_stored} stored "
                          "steps): it trained nothing; raise steps=", stacklevel=3)
    finally:
        logger.close()
        for env in [envs, *([eval_env] if eval_env is not None else [])]:
            try:
                env.close()
            except Exception:  # noqa: BLE001 - closing must not hide the run's own error
                pass
    final.update(step_metrics())
    final[metrics.WALL_TIME] = wall()
    return final
