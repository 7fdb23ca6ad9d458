#!/usr/bin/env python
"""Does smoothing make a backend's reward model see the sparse rewards?

    python benchmarks/reward_prediction.py algo=dreamer env=dmc-cartpole-balance_sparse smooth=none
    python benchmarks/reward_prediction.py -m algo=dreamer,tdmpc2,mbpo smooth=none,gaussian seed=0,1,2
    python benchmarks/reward_prediction.py data=runs/tdmpc2/hand/default env=hand algo=tdmpc2
    python benchmarks/reward_prediction.py summarize multirun/reward_prediction/<date>   # table + plot

No policy learning in the way: a fixed set of episodes, the backend's own model trained offline,
measured on held-out episodes. Steps of one run (``conf/reward_prediction.yaml``, the harness's
config groups ``algo=``, ``env=``, ``smooth=``, ``seed=``):

1. The agent: ``registry.build_agent(algo.name, cfg, env, device)`` on the env (and its
   ``wrap_env``), as the training loop builds it.
2. Episodes (``episodes`` whole episodes): ``data=random`` steps the env with uniform random
   actions through the loop's :class:`~dreamsmooth.backends.common.collect.EnvStepper`
   (env seed ``data_seed``, so every seed and kernel sees the same episodes); ``data=scripted``
   steps it with the env's scripted controller instead (:func:`dreamsmooth.envs.scripted_policy`:
   RoboDesk's hand-written one, Hand's predictive sampling on its own simulator, with exploration
   noise ``script_noise``);
   ``data=<run dir>`` takes the newest complete episodes of that run's checkpointed replay
   (:func:`~dreamsmooth.backends.common.replay_log.load_run`, read-only), with their raw rewards;
   the run must have been trained on the study's ``env`` with the same ``env.options`` (its
   checkpoint's identity or its ``config.yaml``), else the study stops before anything is trained
   (:func:`check_source_env`).
   The last ``heldout`` episodes are held out. ``data_cache=<dir>`` keeps the random or scripted
   episodes there (:func:`cached_episodes`: one file per env and options, data source, ``data_seed``
   and ``episodes``), so that the runs of a sweep, and later runs, collect them once: a run that
   finds them being collected by another waits for it (``waiting for <file> being collected by pid
   N``) and reads them; a damaged file is collected again. They are read back with
   ``torch.load(weights_only=True)``: a cache file holding anything but the episodes' TensorDicts
   is refused, nothing in it runs. Collection prints its progress (``collecting <env>: 12/60
   episodes, 0.21 ep/s (last 10 s), ETA 3:48``), and so does training (``fitting <run>: ...
   updates``), one whole line at a time, so the lines of parallel runs stay readable.
   ``export_demos=<file.pt>`` also writes all ``episodes`` (raw rewards) as a demonstration file
   for the training loop (``algo.demos=<file.pt>``, :mod:`dreamsmooth.backends.common.demos`),
   e.g. Hand's planner episodes for MBPO's demonstration pre-training.
3. Training: the training episodes go into the loop's replay
   (:func:`~dreamsmooth.backends.common.replay.make_replay`, the ``smooth`` kernel on its write
   path), then ``updates`` updates through the loop's own update step
   (:func:`~dreamsmooth.backends.common.replay.replay_update`: its window sampling, prioritized where
   the agent asks, the :class:`~dreamsmooth.backends.common.guards.UpdateGuard`, priorities written back).
4. Measurement, on each held-out episode ``[T]`` (root observations rebuilt by ``transitions``):
   ``predicted = agent.predict_rewards(episode)``, ``target`` = the smoothed reward (the raw
   reward for ``smooth=none``), per reward source of the env (``envs.reward_sources``; an env
   with one sparse source gives the row ``all`` only):

   - ``events``: event steps (``("next", "reward_source") > 0``);
   - ``rate``: the paper's prediction rate, ``predicted[t] * sign(target[t]) > 0.5 |target[t]|`` at
     the event step (:func:`~dreamsmooth.backends.common.diagnostics.reward_prediction_rates`,
     the rule the evaluations log);
   - ``rate_within_k``: the same test passed at some step ``t'`` with ``|t' - t| <= within_k`` in
     the same episode (against the event's own target ``target[t]``);
   - ``false_positive_rate``: over the non-event steps (``source == 0``), the fraction with
     ``|predicted - target| >`` half the median ``|target|`` of the event steps (the same in every
     row of a run: non-event steps belong to no source);
   - ``reward_mse`` (all steps) and ``event_mse`` (event steps) of ``predicted - target``, plus the
     agent's own training loss of the reward model (``train_reward_loss`` in ``summary.json``:
     ``{"reward_loss": mean}``, the update metric every backend logs it under, :func:`is_reward_loss`,
     averaged over the last 10% of the updates that logged it).

Written into the run dir: ``rates.csv`` (columns algo, env, smooth, seed, source, events, rate,
rate_within_k, false_positive_rate, then reward_mse, event_mse, data, updates), ``results.md``,
``summary.json`` (with ``episodes_from``: ``collected`` by this run or ``read``, and the wall
``seconds`` and this process's ``cpu_seconds`` of the data, updates and total), ``config.yaml`` and
``plots/reward_prediction_rates.png``. With ``measure_at=[n1,n2,...]``
the same measurement is also taken after those update counts and written, with the final one, to
``rates_by_updates.csv`` and the held-out predictions to ``heldout_rewards_updates<n>.npz`` (the
random states are restored after each, so the run's final rows are those of a run without it). ``summarize <dir>``
gathers every run under ``<dir>`` into one ``rates.csv``, a table (median and min-max over seeds
per backend x env x data x updates x kernel x source) in ``results.md`` and the bar plot (the paper's Fig. 7: per
source, one bar per method = median over seeds, seeds as points).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import run as harness  # noqa: E402  (registers env=<name> groups and the ds_run_name resolver)

COLUMNS = ("algo", "env", "smooth", "seed", "source", "events", "rate", "rate_within_k", "false_positive_rate")
EXTRA_COLUMNS = ("reward_mse", "event_mse", "data", "updates", "settings")
ALL = "all"


# ---------------------------------------------------------------------------- rates

def _flat(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64).reshape(-1)


def _hits(target: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """``[T]`` bool: the prediction has half the target's magnitude in its direction (the rule
    of :mod:`dreamsmooth.backends.common.diagnostics`)."""
    return predicted * np.sign(target) > 0.5 * np.abs(target)


def hits_within_k(target, predicted, k: int) -> np.ndarray:
    """``[T]`` bool: for each step ``t``, some ``t'`` in ``[t - k, t + k]`` (inside the episode)
    has ``predicted[t'] * sign(target[t]) > 0.5 |target[t]|``. ``k = 0`` is the exact-step test.
    Raises ``ValueError`` for ``k < 0`` or arrays of different length."""
    target, predicted = _flat(target), _flat(predicted)
    if target.shape != predicted.shape:
        raise ValueError(f"target and predicted differ in length: {target.size} vs {predicted.size}")
    if int(k) != k or k < 0:
        raise ValueError(f"within_k must be an integer >= 0, got {k!r}")
    k, n = int(k), target.size
    out = np.zeros(n, dtype=bool)
    for shift in range(-k, k + 1):  # compare target[t] with predicted[t + shift]
        lo, hi = max(0, -shift), min(n, n - shift)
        if lo < hi:
            out[lo:hi] |= _hits(target[lo:hi], predicted[lo + shift:hi + shift])
    return out


def episode_rates(episodes: list[dict], k: int, source_names: list[str] | None = None) -> list[dict]:
    """Rows ``{source, events, rate, rate_within_k, false_positive_rate, reward_mse, event_mse}``
    over held-out ``episodes`` (each ``{"target", "predicted", "source"}``, arrays ``[T]``; source
    ids ``0`` = no event, ``i`` = ``source_names[i]``).

    One row per source that is named in ``source_names`` and occurs, then the row ``all`` (all
    sources pooled); an env with a single sparse source (``len(source_names) <= 2``) gives only
    ``all``. ``rate`` and the false positives are those of
    :func:`~dreamsmooth.backends.common.diagnostics.reward_prediction_rates` on the pooled steps;
    ``rate_within_k`` looks for a hit within ``+-k`` steps of each event inside its episode.
    Rates over zero events are ``nan``."""
    from dreamsmooth.backends.common.diagnostics import reward_prediction_rates

    if not episodes:
        raise ValueError("episode_rates needs at least one episode")
    target = np.concatenate([_flat(e["target"]) for e in episodes])
    predicted = np.concatenate([_flat(e["predicted"]) for e in episodes])
    source = np.concatenate([_flat(e["source"]).astype(np.int64) for e in episodes])
    near = np.concatenate([hits_within_k(e["target"], e["predicted"], k) for e in episodes])
    rates = reward_prediction_rates(target, predicted, source)
    err2 = (predicted - target) ** 2
    event = source > 0
    common = {"false_positive_rate": rates["false_positive_rate"],
              "reward_mse": float(err2.mean()),
              "event_mse": float(err2[event].mean()) if event.any() else float("nan")}
    rows = []
    names = list(source_names or [])
    if len(names) > 2:
        for sid in sorted(int(s) for s in np.unique(source[event])):
            mask = source == sid
            name = names[sid] if sid < len(names) else f"source_{sid}"
            rows.append({"source": name, "events": int(mask.sum()), "rate": rates[f"rate/{sid}"],
                         "rate_within_k": float(near[mask].mean()), **common})
    rows.append({"source": ALL, "events": int(event.sum()), "rate": rates["rate/all"],
                 "rate_within_k": float(near[event].mean()) if event.any() else float("nan"), **common})
    return rows


# ---------------------------------------------------------------------------- episodes

def split_episodes(entries) -> list:
    """Stored entries (replay layout, :mod:`dreamsmooth.backends.common.replay`) of one stream in
    write order -> the complete episodes, each ``[T + 1]``: its reset entry, then its ``T`` steps,
    the last one ``done``. Incomplete episodes (no reset entry or no end) are dropped."""
    import torch

    from dreamsmooth.backends.common.replay import EPISODE_KEY, RESET_KEY

    ids = entries.get(EPISODE_KEY).reshape(-1)
    out = []
    for eid in torch.unique(ids).tolist():  # sorted: episode ids grow over the run
        ep = entries[ids == eid]
        reset = ep.get(RESET_KEY).reshape(-1)
        done = ep.get(("next", "done")).reshape(len(ep), -1).any(-1)
        if len(ep) >= 2 and bool(reset[0]) and not bool(reset[1:].any()) and bool(done[-1]):
            out.append(ep)
    return out


def _clock_time(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class ProgressLines:
    """Plain progress lines of one phase, one whole line each (the lines of parallel jobs interleave
    but never break): ``<label>: <done>/<total> <unit>, <rate> <short>/s (last <s> s), ETA <m:ss>``.

    :meth:`update` prints when ``done`` has grown and ``every_s`` seconds have passed since the
    last line, and always when ``done`` reaches ``total``. The rate is that of the last
    ``window_s`` seconds, not the average since the start; when nothing finished in them (work
    slower than the window) it reaches back to the last step before the latest growth of
    ``done``. ``clock``: seconds (``time.monotonic``); ``out``: where the lines go (``print``)."""

    def __init__(self, label: str, total: int, unit: str, short: str, every_s: float = 10.0,
                 window_s: float = 10.0, clock=time.monotonic, out=None):
        self.label, self.total, self.unit, self.short = label, int(total), unit, short
        self.every_s, self.window_s, self.clock = float(every_s), float(window_s), clock
        self.out = out or (lambda line: print(line, flush=True))
        now = self.clock()
        self.samples: list[tuple[float, int]] = [(now, 0)]  # (time, done), oldest first
        self.last_line, self.last_done = now, 0

    def rate(self, now: float, done: int) -> tuple[float, float]:
        """``(units per second, seconds it is measured over)``, ending at ``(now, done)``."""
        ref = self.samples[0]
        for t, d in self.samples:
            if t <= now - self.window_s:
                ref = (t, d)
        if ref[1] >= done:
            ref = next(((t, d) for t, d in reversed(self.samples) if d < done), ref)
        span = now - ref[0]
        return ((done - ref[1]) / span if span > 0 else 0.0), span

    def update(self, done: int) -> None:
        now, done = self.clock(), int(done)
        if done > self.last_done and (now - self.last_line >= self.every_s or done >= self.total):
            rate, span = self.rate(now, done)
            eta = _clock_time((self.total - done) / rate) if rate > 0 else "?"
            last = f"{span:.0f}" if span >= 10 else f"{span:.1f}"
            self.out(f"{self.label}: {done}/{self.total} {self.unit}, {rate:.3g} {self.short}/s (last {last} s), "
                     f"ETA {eta}")
            self.last_line, self.last_done = now, done
        self.samples.append((now, done))
        # the oldest sample is no reference any more once a later one is older than the window and
        # below the latest count
        while len(self.samples) > 2 and self.samples[1][0] <= now - self.window_s and self.samples[1][1] < done:
            del self.samples[0]


def collected_episodes(env, agent, obs_keys, smoother, n: int, policy=None, chunk: int = 200,
                       max_steps: int = 10_000_000, progress=None) -> list:
    """``n`` complete episodes on ``env`` through the loop's stepper, in the replay layout: uniform
    random actions (``policy=None``, the stepper's ``random_policy`` path) or the actions of
    ``policy`` (an object with the agents' ``act`` / ``initial_state``, e.g. a scripted controller).
    ``progress``: called with the count of finished episodes after each ``chunk`` steps."""
    import torch

    from dreamsmooth.backends.common.collect import EnvStepper

    bind = getattr(policy, "bind", None)
    if bind is not None:  # a controller that plans on the env's own simulator (envs.hand_scripted)
        bind([env])
    stepper = EnvStepper([env], agent if policy is None else policy, obs_keys, smoother)
    entries, finished, steps = [], 0, 0
    while finished < n:
        if steps >= max_steps:
            raise RuntimeError(f"the behaviour policy finished only {finished} of episodes={n} episodes in {steps} steps")
        chunks, done = stepper.collect(chunk, random_policy=policy is None)
        entries.extend(chunks)
        finished += len(done)
        steps += chunk
        if progress is not None:
            progress(min(finished, n))
    return split_episodes(torch.cat(entries))[:n]


def behaviour_policy(cfg):
    """``None`` for ``data=random``; the env's scripted controller for ``data=scripted``
    (:func:`dreamsmooth.envs.scripted_policy`, exploration noise ``script_noise``, seeded by
    ``data_seed``; ``script_version`` when set, else the controller's newest)."""
    if str(cfg.data) == "random":
        return None
    from dreamsmooth.envs import scripted_policy

    options = dict(noise=float(cfg.script_noise), seed=int(cfg.data_seed))
    if cfg.get("script_version") is not None:
        options["version"] = int(cfg.script_version)
    return scripted_policy(str(cfg.env.name), **options)


def cache_entry(cache_dir, env, obs_keys, cfg, policy) -> pathlib.Path:
    """The cache file of these episodes in ``cache_dir``: ``<env name>_<16 hex digits>.pt``, a hash of
    the data source (and ``script_noise``, the controller's version), env name and options,
    ``data_seed``, ``episodes``, observation keys and action spec."""
    import hashlib

    ident = repr((str(cfg.env.name), sorted(dict(cfg.env.get("options") or {}).items()), int(cfg.data_seed),
                  int(cfg.episodes), list(obs_keys), repr(env.full_action_spec[env.action_key])))
    if policy is not None:  # random-data keys (and version-1 scripted ones) stay as they were
        version = int(getattr(policy, "version", 1))
        source = ("scripted", float(cfg.script_noise)) + (() if version == 1 else ("version", version))
        ident = repr((source, ident))
    return pathlib.Path(cache_dir) / f"{cfg.env.name}_{hashlib.sha256(ident.encode()).hexdigest()[:16]}.pt"


class DamagedCacheEntry(ValueError):
    """A cache file that cannot be read as the episodes it should hold (truncated, corrupted, other content)."""


def load_cache_entry(path, n: int) -> list:
    """The ``n`` episodes of the cache file ``path``, read with ``torch.load(weights_only=True)``
    (:mod:`~dreamsmooth.backends.common.safe_load`: a file holding other types is refused with its
    ``UnsafeFileError``, nothing in it runs). Raises :class:`DamagedCacheEntry` when the file cannot
    be read or holds anything but a list of ``n`` TensorDicts."""
    from tensordict import TensorDictBase

    from dreamsmooth.backends.common import safe_load

    try:
        episodes = safe_load.load(path, what="study cache")
    except safe_load.UnsafeFileError:
        raise
    except Exception as e:  # noqa: BLE001 - torch's errors for a truncated or corrupted file vary
        raise DamagedCacheEntry(f"unreadable ({type(e).__name__}: {str(e).splitlines()[0][:200]})") from None
    if not isinstance(episodes, list) or len(episodes) != n or not all(isinstance(e, TensorDictBase) for e in episodes):
        what = f"a list of {len(episodes)}" if isinstance(episodes, list) else f"a {type(episodes).__name__}"
        raise DamagedCacheEntry(f"holds {what}, not a list of episodes={n} TensorDicts")
    return episodes


class CacheLock:
    """An exclusive ``fcntl.flock`` on ``<entry>.lock`` beside a cache entry: one process collects
    the entry, the others wait (one line: ``waiting for <entry> being collected by pid N``) and
    then read it. The holder writes its pid into the lock file and removes the file on release;
    the kernel releases the lock when the holder dies (SIGKILL, a crash), so a killed collector
    never blocks the next one. ``poll_s``: seconds between tries while waiting."""

    def __init__(self, entry, log=None, poll_s: float = 0.5):
        self.entry = pathlib.Path(entry)
        self.path = self.entry.with_name(self.entry.name + ".lock")
        self.log = log or (lambda line: print(line, flush=True))
        self.poll_s = float(poll_s)
        self._fd: int | None = None
        self.waited_for: list[str] = []  # the holders waited for, by pid

    def holder(self) -> str:
        try:
            return self.path.read_text().strip() or "?"
        except OSError:
            return "?"

    def acquire(self) -> "CacheLock":
        import fcntl
        import os

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                pid = self.holder()
                if pid != "?" and pid not in self.waited_for:
                    self.waited_for.append(pid)
                    self.log(f"waiting for {self.entry} being collected by pid {pid}")
                time.sleep(self.poll_s)
                continue
            except BaseException:
                os.close(fd)
                raise
            try:  # a holder removes the file on release: a lock on the removed file guards nothing
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        import os

        if self._fd is None:
            return
        try:
            self.path.unlink()  # while still held: a waiter then retries on a new file
        except FileNotFoundError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> "CacheLock":
        return self.acquire()

    def __exit__(self, *exc) -> bool:
        self.release()
        return False


def _data_label(cfg) -> str:
    return f"{cfg.env.name} (data={cfg.data}, data_seed={cfg.data_seed})"


def cached_episodes(cache_dir, env, agent, obs_keys, smoother, cfg, log=None, info: dict | None = None) -> list:
    """:func:`collected_episodes` of ``data=random`` or ``data=scripted``, kept in ``cache_dir``
    (``None``: no cache) as one file per data source, env, ``data_seed`` and ``episodes``
    (:func:`cache_entry`), so that the runs of a sweep collect the same episodes once. The episodes
    do not depend on the kernel (the stepper stores raw rewards), the seed or the backend beyond its
    ``wrap_env`` (the action spec is in the key).

    One process collects an entry at a time (:class:`CacheLock`); one that finds it being collected
    waits and then reads it. An entry that cannot be read (:class:`DamagedCacheEntry`) is collected
    again, with a line saying so; one holding other types is refused (``UnsafeFileError``). The
    file is written atomically (a temporary file renamed), so a reader never sees half of it.
    ``log``: where the lines go (``print``); collection prints its progress
    (:class:`ProgressLines`). ``info``: a dict, given ``"episodes"``: ``"collected"`` or ``"read"``
    (from the cache) and ``"waited_s"``: the seconds spent waiting for another process's collection."""
    import torch

    log = log or (lambda line: print(line, flush=True))
    info = {} if info is None else info
    info.update(episodes="read", waited_s=0.0)
    n, policy = int(cfg.episodes), behaviour_policy(cfg)

    def collect(where: str):
        info["episodes"] = "collected"
        log(f"collecting {_data_label(cfg)}: {n} episodes{where}")
        lines = ProgressLines(f"collecting {cfg.env.name}", n, "episodes", "ep", out=log)
        return collected_episodes(env, agent, obs_keys, smoother, n, policy, progress=lines.update)

    if cache_dir is None:
        return collect("")
    path = cache_entry(cache_dir, env, obs_keys, cfg, policy)

    damaged = []  # the (inode, size, mtime) of an entry found damaged: said once

    def read():  # None: not there, or damaged (said so) -> collect it
        try:
            stat = path.stat()
        except FileNotFoundError:
            return None
        try:
            return load_cache_entry(path, n)
        except DamagedCacheEntry as e:
            if (stat.st_ino, stat.st_size, stat.st_mtime_ns) not in damaged:
                damaged.append((stat.st_ino, stat.st_size, stat.st_mtime_ns))
                log(f"cache entry {path} is damaged: {e}; collecting it again")
            return None

    episodes = read()  # a complete entry needs no lock: it only ever appears by a rename
    if episodes is not None:
        return episodes
    t0 = time.perf_counter()
    with CacheLock(path, log) as lock:
        info["waited_s"] = time.perf_counter() - t0 if lock.waited_for else 0.0
        episodes = read()  # written by another process meanwhile?
        if episodes is not None:
            by = f" (collected by pid {lock.waited_for[-1]})" if lock.waited_for else ""
            log(f"loaded {len(episodes)} episodes from {path}{by}")
            return episodes
        episodes = collect(f" into {path}")
        tmp = path.with_name(path.name + ".tmp")
        torch.save(episodes, tmp)
        tmp.replace(path)  # atomic: a reader sees the whole file or none
    return episodes


def source_env(source_dir) -> tuple[str, dict, str]:
    """``(env name, env options, where they were read)`` of the run in ``source_dir``: from the
    identity its newest intact checkpoint records (``state["identity"]``), else from its
    ``config.yaml`` (benchmarks/run.py writes it). Raises ``ConfigError`` when the run dir holds
    no checkpoint or records neither."""
    from omegaconf import OmegaConf

    from dreamsmooth.backends.common import checkpoint

    source_dir = pathlib.Path(source_dir)
    if not checkpoint.exists(source_dir):
        raise harness.ConfigError(f"data={source_dir}: no checkpoint there; data must be 'random', 'scripted' or a "
                                  "run dir of benchmarks/run.py holding a checkpoint")
    state = checkpoint.load(source_dir)
    identity = state.get("identity") if isinstance(state, dict) else None
    if isinstance(identity, dict) and identity.get("env.name") is not None:
        return str(identity["env.name"]), dict(identity.get("env.options") or {}), "its checkpoint"
    path = source_dir / "config.yaml"
    if path.is_file():
        saved = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        env = saved.get("env") if isinstance(saved, dict) else None
        if isinstance(env, dict) and env.get("name") is not None:
            return str(env["name"]), dict(env.get("options") or {}), str(path)
    raise harness.ConfigError(f"data={source_dir}: neither its checkpoint nor a config.yaml there records the env "
                              "the run was trained on, so its episodes cannot be checked against env=; use a run "
                              "dir of benchmarks/run.py")


def check_source_env(cfg, source_dir) -> None:
    """``data=<run dir>``: the run must have been trained on this study's env with the same env
    options (:func:`source_env`), otherwise ``ConfigError`` naming both: its episodes would be
    measured, and labelled, as another env's."""
    from omegaconf import OmegaConf

    name = str(cfg.env.name)
    options = OmegaConf.to_container(cfg.env.options, resolve=True) if cfg.env.get("options") else {}
    src_name, src_options, where = source_env(source_dir)
    if (src_name, src_options) != (name, dict(options or {})):
        raise harness.ConfigError(
            f"data={source_dir}: that run was trained on env {src_name} with env.options {src_options} ({where}), "
            f"this study runs env {name} with env.options {dict(options or {})}; pass the run's env and options "
            "(env=... +env.options....), or another data=")


def run_episodes(source_dir, n: int) -> list:
    """The newest ``n`` complete episodes of an earlier run's checkpointed replay, raw rewards
    restored into ``("next", "reward")`` (the study smooths them with its own kernel)."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from dreamsmooth.backends.common import checkpoint
    from dreamsmooth.backends.common.replay import STEP_KEY, STREAM_KEY
    from dreamsmooth.backends.common.replay_log import load_run

    source_dir = pathlib.Path(source_dir)
    if not checkpoint.exists(source_dir):
        raise harness.ConfigError(f"data={source_dir}: no checkpoint there; data must be 'random', 'scripted' or a "
                                  "run dir of benchmarks/run.py holding a checkpoint")
    capacity = int(checkpoint.load(source_dir)["capacity"])
    rb = ReplayBuffer(storage=LazyTensorStorage(capacity))
    load_run(source_dir, rb)
    data = rb[: len(rb)]
    episodes = []
    streams = data.get(STREAM_KEY).reshape(-1)
    for s in sorted(set(streams.tolist())):
        part = data[streams == s]
        order = part.get(STEP_KEY).reshape(-1).argsort()
        episodes.extend(split_episodes(part[order]))
    if len(episodes) < n:
        raise ValueError(f"data={source_dir}: its replay holds {len(episodes)} complete episodes, episodes={n} asked")
    from dreamsmooth.backends.common.replay import EPISODE_KEY

    episodes.sort(key=lambda ep: int(ep.get(EPISODE_KEY)[0]))
    out = []
    for ep in episodes[-n:]:
        ep = ep.clone()
        ep.set(("next", "reward"), ep.get(("next", "reward_raw")))
        out.append(ep.exclude(("next", "reward_raw")))
    return out


def one_stream(episodes: list):
    """Concatenate episodes into one replay stream (stream 0, entry counter 0, 1, ...), as one
    env would have written them."""
    import torch

    from dreamsmooth.backends.common.replay import STEP_KEY, STREAM_KEY

    data = torch.cat([ep.clone() for ep in episodes])
    n = len(data)
    data.set(STREAM_KEY, torch.zeros(n, dtype=torch.long))
    data.set(STEP_KEY, torch.arange(n, dtype=torch.long))
    return data


def check_actions(env, episodes: list) -> None:
    """The stored actions must lie in the (agent-wrapped) env's action spec: a replay of another
    backend with another action scaling would train the model on the wrong actions."""
    spec = env.full_action_spec[env.action_key]
    for ep in episodes:
        if not bool(spec.is_in(ep.get("action")[1:])):
            raise ValueError(f"data: the episodes' actions are outside the action spec of {type(env).__name__} "
                             "for this algo (a replay recorded with another action scaling); use data=random "
                             "or a run of the same algo")


# ---------------------------------------------------------------------------- the study

def is_reward_loss(key: str) -> bool:
    """An update metric that is the reward model's training loss: the one name every backend logs
    it under (``reward_loss``, :data:`dreamsmooth.backends.common.metrics.REWARD_LOSS`; ``train/reward_loss``
    in a run's metrics.csv)."""
    from dreamsmooth.backends.common import metrics

    return key in (metrics.REWARD_LOSS, metrics.TRAIN_REWARD_LOSS)



def measure_points(values, updates: int) -> set[int]:
    """``measure_at``: the update counts (integers in [1, updates)) after which the held-out rates
    are also measured, besides the final one; ``None`` or ``[]`` for none."""
    if values is None:
        return set()
    if isinstance(values, (int, str)) or not hasattr(values, "__iter__"):
        raise harness.ConfigError(f"measure_at: must be a list of update counts, got {values!r}")
    out = set()
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v < updates:
            raise harness.ConfigError(f"measure_at: each entry must be an integer in [1, updates={updates}), "
                                      f"got {v!r}")
        out.add(v)
    return out


class _rng_kept:
    """Restores the torch, numpy and Python random states on exit, so that a measurement in the
    middle of training leaves the rest of the run's sampling unchanged."""

    def __enter__(self):
        import random

        import torch

        self._states = (torch.random.get_rng_state(), np.random.get_state(), random.getstate())
        return self

    def __exit__(self, *exc):
        import random

        import torch

        torch.random.set_rng_state(self._states[0])
        np.random.set_state(self._states[1])
        random.setstate(self._states[2])
        return False


def heldout_predictions(agent, test_eps: list, obs_keys, smoother, device, cfg) -> list[dict]:
    """Per held-out episode: raw reward, target (the smoothed reward; raw for ``smooth=none``), the
    agent's predicted reward and the reward-source labels, each ``[T]`` numpy."""
    import torch

    from dreamsmooth.backends.common.replay import transitions

    held = []
    with torch.no_grad():
        for ep in test_eps:
            steps = transitions(ep[None], obs_keys)[0]
            raw = steps.get(("next", "reward")).reshape(-1).double().numpy()
            target = raw if smoother.name == "none" else np.asarray(smoother(raw), dtype=np.float64)
            pred = agent.predict_rewards(steps.to(device)).detach().cpu().reshape(-1).double().numpy()
            src = steps.get(("next", "reward_source"), None)
            if src is None:
                threshold = cfg.algo.get("sparse_threshold")
                if threshold is None:
                    raise harness.ConfigError(f"algo.sparse_threshold: env {cfg.env.name} has no reward-source "
                                              "labels; set the threshold above which |raw reward| is an event")
                src = (np.abs(raw) > float(threshold)).astype(np.int64)
            held.append({"raw": raw, "target": target, "predicted": pred, "source": _flat(src).astype(np.int64)})
    return held


def save_heldout(path, held: list[dict]) -> None:
    """The held-out arrays of :func:`heldout_predictions` as ``<key>_<episode>`` entries of one npz."""
    np.savez(path, **{f"{k}_{i}": h[k] for i, h in enumerate(held) for k in h})


def study(cfg, run_dir) -> list[dict]:
    """One run of the study (module docstring); writes its files into ``run_dir`` and returns the
    rows of ``rates.csv``."""
    import torch
    from omegaconf import OmegaConf

    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common.guards import UpdateGuard
    from dreamsmooth.backends.common.loop import make_env
    from dreamsmooth.backends.common.runtime import configure, seed_everything
    from dreamsmooth.backends.common.agent import LoopClock
    from dreamsmooth.backends.common.replay import TransitionTracker, make_replay, replay_update, stored_entries
    from dreamsmooth.envs import reward_sources

    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    for key in ("episodes", "heldout", "updates"):
        v = cfg.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise harness.ConfigError(f"{key}: must be an integer >= 1, got {v!r}")
    measure_at = measure_points(cfg.get("measure_at"), int(cfg.updates))
    if cfg.heldout >= cfg.episodes:
        raise harness.ConfigError(f"heldout: must be smaller than episodes={cfg.episodes}, got {cfg.heldout}")
    if cfg.algo.name not in registry.names():
        raise harness.ConfigError(f"algo.name: unknown backend {cfg.algo.name!r}; allowed values: "
                                  f"{', '.join(registry.names())}")
    if str(cfg.data) not in ("random", "scripted"):
        check_source_env(cfg, cfg.data)  # before anything is built or trained
    harness.apply_paper_smoothing(cfg)  # smooth=ema's alpha: auto -> the paper's value for this env
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    t0, cpu0 = time.perf_counter(), time.process_time()
    device = configure(str(cfg.get("device", "cpu")), int(cfg.get("threads") or 0))
    seed, data = int(cfg.seed), str(cfg.data)
    name, options = str(cfg.env.name), dict(cfg.env.get("options") or {})
    smoother = RewardSmoother(**OmegaConf.to_container(cfg.smooth, resolve=True))

    seed_everything(seed)
    env = make_env(name, options, int(cfg.data_seed))
    agent = registry.build_agent(cfg.algo.name, cfg, env, device)
    env = getattr(agent, "wrap_env", lambda e: e)(env)
    spec = agent.spec
    seed_everything(int(cfg.data_seed))  # random actions: the same episodes for every seed
    got = {"episodes": "read"}
    if data in ("random", "scripted"):
        episodes = cached_episodes(cfg.get("data_cache"), env, agent, spec.obs_keys, smoother, cfg, info=got)
    else:
        episodes = run_episodes(data, int(cfg.episodes))
    if data != "random":  # actions not drawn from this env's own spec
        check_actions(env, episodes)
    if cfg.get("export_demos"):
        from dreamsmooth.backends.common import demos

        path = demos.save(cfg.export_demos, [demos.episode_from_entries(ep, spec.obs_keys) for ep in episodes])
        print(f"reward_prediction: {len(episodes)} episodes written to {path} (for algo.demos=)")
    train_eps, test_eps = episodes[: -int(cfg.heldout)], episodes[-int(cfg.heldout):]
    t_data, cpu_data = time.perf_counter() - t0, time.process_time() - cpu0

    seed_everything(seed)
    train_data = one_stream(train_eps)
    rb, transform = make_replay(spec, len(train_data) + 2 * spec.length + 2, smoother, 1, run_dir / "replay_memmap")
    rb.extend(train_data)
    transform.flush(rb)  # nothing is pending: every episode is complete
    if len(rb) < spec.length + 2:
        raise ValueError(f"episodes: the training episodes hold {len(rb)} entries, fewer than one window "
                         f"of {spec.length + 1}: raise episodes")
    # the loop's agent hooks: a clock (no agent steps here, only updates) and every stored
    # transition once (MBPO fits its model on them)
    clock = LoopClock()
    if getattr(agent, "bind_clock", None) is not None:
        agent.bind_clock(clock)
    observe = getattr(agent, "observe", None)
    if observe is not None:
        observe(TransitionTracker(spec.obs_keys)(stored_entries(rb)).to(device))
    guard = UpdateGuard(agent, run_dir)
    names = reward_sources(name) if not name.startswith(("py:", "gym:")) else None
    ident = {"algo": str(cfg.algo.name), "env": name, "smooth": smoother.name, "seed": seed}

    def measure(n_updates: int):
        held = heldout_predictions(agent, test_eps, spec.obs_keys, smoother, device, cfg)
        rows = episode_rates(held, int(cfg.within_k), names)
        return held, [{**ident, **r, "data": data, "updates": n_updates} for r in rows]

    logs, curve = [], []
    job = f"{ident['algo']} {name} smooth={ident['smooth']} seed={seed}"
    fitting = ProgressLines(f"fitting {job}", int(cfg.updates), "updates", "upd", every_s=30.0, window_s=30.0)
    t1 = time.perf_counter()
    for i in range(int(cfg.updates)):  # the loop's update (TD-MPC: prioritized windows, priorities written back)
        clock.set(0, i)
        logs.append(replay_update(rb, spec, guard, agent, device, i))
        fitting.update(i + 1)
        if i + 1 in measure_at:
            with _rng_kept():  # the training run continues as if nothing had been measured
                held_i, rows_i = measure(i + 1)
            curve += rows_i
            save_heldout(run_dir / f"heldout_rewards_updates{i + 1}.npz", held_i)
            print(f"{job} after {i + 1} updates ({time.perf_counter() - t1:.0f} s): "
                  + ", ".join(f"{r['source']} rate {_fmt(r['rate'])}" for r in rows_i), flush=True)
    t_train, cpu_train = time.perf_counter() - t1, time.process_time() - cpu0 - cpu_data

    held, rows = measure(int(cfg.updates))
    write_csv(run_dir / "rates.csv", rows)
    if measure_at:
        write_csv(run_dir / "rates_by_updates.csv", curve + rows)
    loss = {}
    for k in sorted({k for r in logs for k in r if is_reward_loss(k)}):
        vals = [float(r[k]) for r in logs if k in r]
        loss[k] = float(np.mean(vals[-max(1, len(vals) // 10):]))
    summary = {
        **ident, "data": data, "updates": int(cfg.updates), "train_episodes": len(train_eps),
        "heldout_episodes": len(test_eps), "train_entries": len(rb),
        "heldout_steps": int(sum(len(h["raw"]) for h in held)),
        "heldout_raw_return_mean": float(np.mean([h["raw"].sum() for h in held])),
        "train_reward_loss": loss,
        "episodes_from": got["episodes"],  # "collected" here, or "read" (from the cache or a run's replay)
        "seconds": {"data": t_data, "waiting_for_data": got.get("waited_s", 0.0), "updates": t_train,
                    "total": time.perf_counter() - t0},
        # this process's CPU time: on a loaded machine, what the phases would take on an idle one
        "cpu_seconds": {"data": cpu_data, "updates": cpu_train, "total": time.process_time() - cpu0},
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (run_dir / "results.md").write_text(run_results_md(rows, summary, cfg))
    save_heldout(run_dir / "heldout_rewards.npz", held)
    if cfg.get("plot", True):
        plot_rates(rows_by_run([run_dir]), run_dir / "plots")
    return rows


# ---------------------------------------------------------------------------- files, summary, plot

def write_csv(path, rows: list[dict]) -> None:
    cols = [*COLUMNS, *[c for c in EXTRA_COLUMNS if any(c in r for r in rows)]]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: _cell(r.get(c, "")) for c in cols})


def _cell(v):
    return f"{v:.6g}" if isinstance(v, float) else v


def _fmt(v, digits: int = 2) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{float(v):.{digits}f}"


def run_results_md(rows: list[dict], summary: dict, cfg) -> str:
    lines = [f"# Reward prediction: {summary['algo']} on {summary['env']}, smooth={summary['smooth']}, "
             f"seed {summary['seed']}", "",
             f"data={summary['data']}: {summary['train_episodes']} training episodes "
             f"({summary['train_entries']} replay entries), {summary['heldout_episodes']} held-out episodes "
             f"({summary['heldout_steps']} steps, mean raw return {summary['heldout_raw_return_mean']:.1f}); "
             f"{summary['updates']} updates in "
             f"{summary['seconds']['updates']:.0f} s. Target: "
             + ("the raw reward." if summary["smooth"] == "none" else "the smoothed reward."), "",
             f"| source | events | rate | rate within +-{cfg.within_k} | false-positive rate | reward MSE "
             "| event MSE |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['source']} | {r['events']} | {_fmt(r['rate'])} | {_fmt(r['rate_within_k'])} | "
                     f"{_fmt(r['false_positive_rate'])} | {_fmt(r['reward_mse'], 4)} | {_fmt(r['event_mse'], 4)} |")
    loss = summary["train_reward_loss"]
    if loss:
        lines += ["", "Agent's reward-model training loss (last 10% of the updates that logged it): "
                  + ", ".join(f"{k} {v:.4g}" for k, v in loss.items())]
    return "\n".join(lines) + "\n"


#: config keys that do not change what a study run measures, besides plot.NOT_SETTINGS
NOT_STUDY_SETTINGS = ("data_cache", "measure_at", "export_demos")
#: keys that matter for data=scripted only (a random-data run of a config that predates them pools with later ones)
SCRIPT_SETTINGS = ("script_noise", "script_version")


def _group_key(r: dict) -> tuple:
    return (r["algo"], r["env"], r.get("data", ""), int(r.get("updates", 0) or 0), r["smooth"])


def rows_by_run(run_dirs, filename: str = "rates.csv") -> list[dict]:
    """Rows of the ``filename`` files (``rates.csv`` or ``rates_by_updates.csv``) of ``run_dirs``, each with its method label (the paper's
    names, :func:`plot.method_label` of the run's config) and ``settings``: the config keys whose
    values differ among the runs of the same algo, env, data, updates and kernel (e.g.
    ``algo.model_nll_beta=0.5``), so that two configurations are never pooled as seeds. In
    ``rates_by_updates.csv`` each row's ``updates`` is the point's own count, so there a run's
    final ``updates`` is not a setting: a 2000-update point of an 8000-update run pools with the
    same point of a 4000-update run (the measurement restores the random states, so the two are
    what a 2000-update run measures). Runs of one configuration whose held-out episodes differ
    (:func:`heldout_fingerprint`) get ``held-out data <hash>`` in ``settings``."""
    from omegaconf import OmegaConf

    plot = harness._plot_module()
    ignored = NOT_STUDY_SETTINGS + (() if filename == "rates.csv" else ("updates",))
    out, flats, prints = [], [], []
    for d in run_dirs:
        d = pathlib.Path(d)
        if not (d / filename).exists():
            continue
        fingerprint = heldout_fingerprint(d)
        cfg = OmegaConf.load(d / "config.yaml")
        label = plot.method_label(cfg)
        skip = ignored + (() if str(cfg.get("data")) == "scripted" else SCRIPT_SETTINGS)
        flat = {k: v for k, v in plot._flat_config(cfg).items() if k.split(".")[0] not in skip}
        with open(d / filename, newline="") as f:
            for r in csv.DictReader(f):
                for c in ("rate", "rate_within_k", "false_positive_rate", "reward_mse", "event_mse"):
                    if c in r:
                        r[c] = float(r[c]) if r[c] not in ("", "nan") else float("nan")
                r["events"], r["seed"], r["method"] = int(r["events"]), int(r["seed"]), label
                out.append(r)
                flats.append(flat)
                prints.append(fingerprint)
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(out):
        groups.setdefault(_group_key(r), []).append(i)
    for idx in groups.values():
        for i, extra in zip(idx, plot.differing_settings([flats[i] for i in idx])):
            out[i]["settings"] = extra
        # the same config on other episodes (an env whose data changed, e.g. Crafter before and after
        # its determinism fix) is another row too: told apart by the held-out data itself
        same: dict[str, list[int]] = {}
        for i in idx:
            same.setdefault(out[i]["settings"], []).append(i)
        for members in same.values():
            if len({prints[i] for i in members}) > 1:
                for i in members:
                    tag = f"held-out data {prints[i] or 'unknown'}"
                    out[i]["settings"] = f"{out[i]['settings']}, {tag}" if out[i]["settings"] else tag
        for i in idx:
            if out[i]["settings"]:
                out[i]["method"] = f"{out[i]['method']} [{out[i]['settings']}]"
    return out


def heldout_fingerprint(run_dir) -> str:
    """8 hex digits of a hash of the held-out episodes' raw rewards and reward sources
    (``heldout_rewards.npz``); "" when the run has no such file."""
    import hashlib

    path = pathlib.Path(run_dir) / "heldout_rewards.npz"
    if not path.exists():
        return ""
    h = hashlib.sha256()
    with np.load(path) as saved:
        for key in sorted(k for k in saved.files if k.startswith(("raw_", "source_"))):
            h.update(key.encode())
            h.update(np.ascontiguousarray(saved[key]).tobytes())
    return h.hexdigest()[:8]


def find_run_dirs(root) -> list[pathlib.Path]:
    return sorted(p.parent for p in pathlib.Path(root).rglob("rates.csv")
                  if (p.parent / "config.yaml").exists() and (p.parent / "summary.json").exists())


def _stat(values) -> str:
    v = np.array([x for x in values if not math.isnan(x)], dtype=np.float64)
    if v.size == 0:
        return "nan"
    return f"{np.median(v):.2f} [{v.min():.2f}, {v.max():.2f}]"


def summary_table(rows: list[dict]) -> str:
    """Markdown: per algo x env x data x updates x smooth x settings x source (settings: see
    :func:`rows_by_run`), median [min, max] over the runs (seeds; repeated sweeps of one config add runs)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (*_group_key(r), r.get("settings", ""), r["source"])
        groups.setdefault(key, []).append(r)
    lines = ["| algo | env | data | updates | smooth | settings | source | runs | events (median) | rate "
             "| rate within k | false-positive rate | event MSE |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted(groups):
        g = groups[key]
        lines.append(f"| {' | '.join(map(str, key))} | {len(g)} | {int(np.median([r['events'] for r in g]))} | "
                     f"{_stat(r['rate'] for r in g)} | {_stat(r['rate_within_k'] for r in g)} | "
                     f"{_stat(r['false_positive_rate'] for r in g)} | "
                     f"{_stat(r.get('event_mse', float('nan')) for r in g)} |")
    return "\n".join(lines) + "\n"


def plot_rates(rows: list[dict], out_dir) -> list[pathlib.Path]:
    """The paper's Fig. 7: per env (and algo) a panel, per source a group of bars, one bar per
    method (median over seeds), each seed a point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = pathlib.Path(out_dir)
    panels: dict[tuple, list[dict]] = {}
    for r in rows:
        panels.setdefault((r["env"], r["algo"], int(r.get("updates", 0) or 0)), []).append(r)
    if not panels:
        return []
    n = len(panels)
    cols = min(n, 3)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(5.0 * cols, 3.6 * ((n + cols - 1) // cols)),
                             squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, ((env, algo, updates), prs) in zip(axes.ravel(), sorted(panels.items())):
        sources = list(dict.fromkeys(r["source"] for r in prs))
        methods = list(dict.fromkeys(r["method"] for r in sorted(prs, key=lambda r: r["smooth"] != "none")))
        width = 0.8 / len(methods)
        x = np.arange(len(sources))
        for i, m in enumerate(methods):
            pos = x + (i - (len(methods) - 1) / 2) * width
            meds = []
            for j, s in enumerate(sources):
                vals = [r["rate"] for r in prs if r["method"] == m and r["source"] == s and not math.isnan(r["rate"])]
                meds.append(np.median(vals) if vals else np.nan)
                ax.scatter(np.full(len(vals), pos[j]), vals, s=10, color="k", zorder=3)
            ax.bar(pos, meds, width, label=m, alpha=0.8)
        ax.set_xticks(x, sources, rotation=30 if len(sources) > 1 else 0, ha="right" if len(sources) > 1 else "center",
                      fontsize="small")
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("prediction rate (held-out)")
        ax.set_title(f"{env}, {algo}, {updates} updates", fontsize="small")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the bars
    fig.suptitle("Sparse rewards predicted at the event step (predicted > 0.5 x target);\nbars: median, points: seeds",
                 fontsize="small")
    # Leave the top 0.45 inch to the suptitle: tight_layout alone lets it overlap the first row's titles.
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.45 / fig.get_figheight()))
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [out_dir / "reward_prediction_rates.png", out_dir / "reward_prediction_rates.pdf"]
    for f in files:
        fig.savefig(f, dpi=120, bbox_inches="tight")  # the title and the legend beside the panels stay in
    plt.close(fig)
    return files


def rate_by_updates_figure(rows: list[dict]):
    """Rows of ``rates_by_updates.csv`` files: the prediction rate against the number of updates, a
    panel per env x backend x reward source, a line per method (median over seeds, seeds as points),
    each panel's legend beside it; the matplotlib figure, or None without rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels: dict[tuple, list[dict]] = {}
    for r in rows:
        panels.setdefault((r["env"], r["algo"], r["source"]), []).append(r)
    if not panels:
        return None
    n = len(panels)
    cols = min(n, 4)
    nrows = (n + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(6.4 * cols, 3.3 * nrows), squeeze=False)  # room for the legends
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, ((env, algo, source), prs) in zip(axes.ravel(), sorted(panels.items())):
        for m in dict.fromkeys(r["method"] for r in sorted(prs, key=lambda r: r["smooth"] != "none")):
            mine = [r for r in prs if r["method"] == m and not math.isnan(r["rate"])]
            xs = sorted({int(r["updates"]) for r in mine})
            meds = [np.median([r["rate"] for r in mine if int(r["updates"]) == x]) for x in xs]
            line, = ax.plot(xs, meds, marker="o", label=m)
            ax.scatter([int(r["updates"]) for r in mine], [r["rate"] for r in mine], s=8, color=line.get_color(),
                       alpha=0.5)
        ax.set_ylim(-0.03, 1.05)
        ax.set_xlabel("updates")
        ax.set_ylabel("prediction rate (held-out)")
        ax.set_title(f"{env}, {algo}, {source}", fontsize="small")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the data
    fig.tight_layout()
    return fig


def plot_rate_by_updates(rows: list[dict], out_dir) -> list[pathlib.Path]:
    """:func:`rate_by_updates_figure` saved as ``rate_by_updates.png`` in ``out_dir``; the files written."""
    import matplotlib.pyplot as plt

    fig = rate_by_updates_figure(rows)
    if fig is None:
        return []
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [out_dir / "rate_by_updates.png"]
    fig.savefig(files[0], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return files


def curve_table(rows: list[dict]) -> str:
    """Markdown: per env x backend x method x source, the median [min, max] rate at each update count."""
    counts = sorted({int(r["updates"]) for r in rows})
    groups: dict[tuple, dict[int, list[float]]] = {}
    for r in rows:
        groups.setdefault((r["env"], r["algo"], r["method"], r["source"]), {}).setdefault(int(r["updates"]), []).append(
            r["rate"])
    lines = ["| env | algo | method | source | " + " | ".join(f"{c} updates" for c in counts) + " |",
             "|---|---|---|---|" + "---|" * len(counts)]
    for (env, algo, method, source), by in sorted(groups.items()):
        cells = [_stat(by[c]) if c in by else "" for c in counts]
        lines.append(f"| {env} | {algo} | {method} | {source} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summarize(root, out_dir=None) -> pathlib.Path:
    """Gather every run under ``root``: ``rates.csv``, ``results.md`` (the table) and the plot in
    ``out_dir`` (default ``root``)."""
    dirs = find_run_dirs(root)
    if not dirs:
        raise SystemExit(f"summarize: no run of reward_prediction.py under {root}")
    out = pathlib.Path(out_dir or root)
    out.mkdir(parents=True, exist_ok=True)
    rows = rows_by_run(dirs)
    write_csv(out / "rates.csv", rows)
    secs = [json.loads((d / "summary.json").read_text())["seconds"]["total"] for d in dirs]
    text = ["# Reward prediction on held-out episodes", "",
            f"{len(dirs)} runs under {root} ({min(secs):.0f}-{max(secs):.0f} s each). Rate: median [min, max] over "
            "seeds of the fraction of sparse-reward events the reward model predicts at the event step "
            "(predicted > 0.5 x target); rows by `benchmarks/reward_prediction.py` (see its docstring).", "",
            summary_table(rows), f"Plot: {out / 'plots' / 'reward_prediction_rates.png'}"]
    curves = rows_by_run(dirs, "rates_by_updates.csv")
    if curves:
        write_csv(out / "rates_by_updates.csv", curves)
        plot_rate_by_updates(curves, out / "plots")
        text += ["", "## Rate against updates (runs with `measure_at`)", "", curve_table(curves), "",
                 f"Plot: {out / 'plots' / 'rate_by_updates.png'}"]
    (out / "results.md").write_text("\n".join(text) + "\n")
    plot_rates(rows, out / "plots")
    return out / "results.md"


# ---------------------------------------------------------------------------- entry points

def _hydra_main():
    import hydra
    from hydra.core.hydra_config import HydraConfig

    @hydra.main(config_path="conf", config_name="reward_prediction", version_base="1.3")
    def main(cfg):
        # imported here: ``--help`` and Hydra's config errors answer before torch is loaded
        from dreamsmooth.backends.common import safe_load
        from dreamsmooth.backends.common.checkpoint import CheckpointError

        try:
            rows = study(cfg, HydraConfig.get().runtime.output_dir)
        except harness.ConfigError as e:
            print(f"config error: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        except (safe_load.UnsafeFileError, CheckpointError) as e:  # a refused or damaged input file
            print(f"error: {e}", file=sys.stderr)
            raise SystemExit(1) from None
        for r in rows:
            print(f"{r['algo']} {r['env']} smooth={r['smooth']} seed={r['seed']} {r['source']}: events {r['events']} "
                  f"rate {_fmt(r['rate'])} within-k {_fmt(r['rate_within_k'])} fp {_fmt(r['false_positive_rate'])}")
        return rows

    main()


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "summarize":
        parser = argparse.ArgumentParser(prog="reward_prediction.py summarize")
        parser.add_argument("root")
        parser.add_argument("--out", default=None)
        args = parser.parse_args(sys.argv[2:])
        print(summarize(args.root, args.out).read_text())
    else:
        _hydra_main()
