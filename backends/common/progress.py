"""Progress reporting from a backend's ``train()`` to whoever runs it (the harness's progress display).

A backend never draws progress itself. It reports agent steps (and, optionally, metrics)::

    from dreamsmooth.backends.common import progress
    progress.report(agent_steps, {"train/return": 12.0})

:meth:`dreamsmooth.backends.common.run_logger.RunLogger.log` calls :func:`report` for every row
it logs, so a backend that logs regularly needs no other call.

Phases: the loop (and any long inner loop) says what it is doing with :func:`phase` (``"collect"``,
``"pre-training burst"`` / ``"updates"`` with ``done``/``total``, ``"eval"`` episode ``i/N``,
``"checkpoint"``) and counts its work with :func:`tick` (agent steps, updates, eval steps);
:func:`detail` adds a sub-phase (the MBPO ``model fit epoch e``). :func:`status` holds the current
phase and the rate of its work over the last :data:`RATE_WINDOW_S` seconds (not the run's average),
so a display shows what is happening now, even while the step counter stands still.

``benchmarks/run.py`` installs a :class:`Display` (a tqdm bar on a terminal; one plain line every
:data:`PLAIN_INTERVAL_S` seconds when not on a terminal or in a sweep, prefixed with the job's name)
with :func:`set_reporter`; with no reporter installed, :func:`report` does nothing. The reporter is
per process (sweep workers each have their own).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping

Reporter = Callable[[int, Mapping[str, float]], None]

#: seconds of recent work a rate is measured over
RATE_WINDOW_S = 10.0
#: seconds of recent agent steps the time left is estimated from (covers collect/update cycles)
ETA_WINDOW_S = 120.0
#: seconds between two plain progress lines (environment variable ``DREAMSMOOTH_PROGRESS_INTERVAL``)
PLAIN_INTERVAL_S = float(os.environ.get("DREAMSMOOTH_PROGRESS_INTERVAL", "30"))

_reporter: Reporter | None = None


class _Window:
    """Samples ``(time, count)`` of a growing counter over the last ``seconds``; :meth:`rate` in
    counts per second over them."""

    def __init__(self, seconds: float):
        self.seconds = float(seconds)
        self.samples: deque[tuple[float, float]] = deque()

    def reset(self, count: float = 0.0, now: float | None = None) -> None:
        self.samples.clear()
        self.add(count, now)

    def add(self, count: float, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        if self.samples and now - self.samples[-1][0] >= self.seconds:  # idle for a whole window: start again
            self.samples.clear()
        if self.samples and now - self.samples[-1][0] < 0.05:  # at most 20 samples a second
            self.samples[-1] = (self.samples[-1][0], float(count))
        else:
            self.samples.append((now, float(count)))
        while len(self.samples) > 2 and now - self.samples[1][0] >= self.seconds:
            self.samples.popleft()

    def rate(self, now: float | None = None) -> float | None:
        """Counts per second from the oldest kept sample to now; ``None`` before 0.5 s of samples."""
        if not self.samples:
            return None
        now = time.monotonic() if now is None else now
        t0, c0 = self.samples[0]
        if now - t0 < 0.5:
            return None
        return (self.samples[-1][1] - c0) / (now - t0)


class Status:
    """What the run is doing now: ``phase`` (with ``done``/``total`` when it counts something),
    an optional ``detail``, the agent ``step``, and the rate of the phase's work (``unit`` per
    second over the last :data:`RATE_WINDOW_S` s of wall time). Each phase keeps its own window, so
    phases that alternate (collect a chunk, then its few updates) show their rates over the
    recent cycles, and a long phase (a burst) its own current rate."""

    def __init__(self):
        self.phase: str = "starting"
        self.done: int | None = None
        self.total: int | None = None
        self.unit: str = "steps"
        self.detail: str | None = None
        self.step: int | None = None
        self._work: dict[tuple[str, str], list] = {}  # (phase, unit) -> [work so far, its window]
        self._steps = _Window(ETA_WINDOW_S)

    def _current(self) -> list:
        key = (self.phase, self.unit)
        if key not in self._work:
            window = _Window(RATE_WINDOW_S)
            window.reset()
            self._work[key] = [0.0, window]
        return self._work[key]

    def set_phase(self, name: str, done: int | None, total: int | None, unit: str) -> None:
        self.phase, self.done, self.total, self.unit, self.detail = str(name), done, total, str(unit), None
        work = self._current()
        work[1].add(work[0])  # a phase entered again after a pause starts its window again

    @property
    def work(self) -> float:
        """Units of work counted in the current phase so far (all its visits)."""
        return self._current()[0]

    def tick(self, n: float) -> None:
        work = self._current()
        work[0] += float(n)
        work[1].add(work[0])

    def set_step(self, step: int) -> None:
        if self.step is None or step < self.step:
            self._steps.reset(step)
        else:
            self._steps.add(step)
        self.step = int(step)

    def rate(self) -> float | None:
        """The phase's work per second over the last :data:`RATE_WINDOW_S` s (``None``: too early)."""
        return self._current()[1].rate()

    def step_rate(self) -> float | None:
        """Agent steps per second over the last :data:`ETA_WINDOW_S` s, bursts and evaluations included."""
        return self._steps.rate()

    def describe(self) -> str:
        """``"pre-training burst 120/1000, 3.1 updates/s"``: the phase, its progress and current rate."""
        text = self.phase
        if self.done is not None:
            text += f" {self.done}/{self.total}" if self.total is not None else f" {self.done}"
        if self.detail:
            text += f" ({self.detail})"
        rate = self.rate()
        if rate is not None:
            text += f", {_fmt_rate(rate)} {self.unit}/s"
        return text


def _fmt_rate(rate: float) -> str:
    return f"{rate:.3g}" if rate < 100 else f"{rate:.0f}"


def _fmt_time(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60:02d}:{rest % 60:02d}"


_status = Status()


def status() -> Status:
    """The current :class:`Status` of this process's run."""
    return _status


def reset() -> Status:
    """A fresh :class:`Status` (a new run starts)."""
    global _status
    _status = Status()
    return _status


def set_reporter(reporter: Reporter | None) -> Reporter | None:
    """Install ``reporter(step, metrics)`` (or ``None`` to remove it); returns the previous one."""
    global _reporter
    previous, _reporter = _reporter, reporter
    return previous


def _notify() -> None:
    if _reporter is not None and _status.step is not None:
        _reporter(_status.step, {})


def report(step: int, metrics: Mapping[str, float] | None = None) -> None:
    """Tell the installed reporter that training has reached ``step`` agent steps."""
    _status.set_step(int(step))
    if _reporter is not None:
        _reporter(int(step), {} if metrics is None else metrics)


def phase(name: str, done: int | None = None, total: int | None = None, unit: str = "steps") -> None:
    """The run is now in phase ``name`` (``done`` of ``total`` where it counts something); its
    work, counted with :func:`tick`, is in ``unit``. A new name or unit restarts the rate."""
    _status.set_phase(name, done, total, unit)
    _notify()


def tick(n: float = 1, done: int | None = None) -> None:
    """``n`` more units of the current phase's work (and, with ``done``, its new progress)."""
    _status.tick(n)
    if done is not None:
        _status.done = int(done)
    _notify()


def detail(text: str | None) -> None:
    """A sub-phase of the current phase (``"model fit epoch 3"``), or ``None`` to clear it."""
    _status.detail = text
    _notify()


class Display:
    """The harness's progress reporter: agent steps of ``total``, the phase and its current rate,
    the time left (from the last :data:`ETA_WINDOW_S` s) and the last return.

    On a terminal (``plain=None`` and stderr a TTY, no ``name``): a tqdm bar, refreshed at most
    twice a second. Otherwise (a log file, or a sweep job: ``name`` given) one plain line on stderr
    every ``interval`` seconds, ``[name] 1000/8000 steps (12%) | pre-training burst 120/1000, 3.1
    updates/s | 2.5 steps/s | 46:40 left | train_return 12``, and one when the phase changes to
    another name at most that often."""

    RETURN_KEYS = ("eval/return", "train/return")

    def __init__(self, total: int, initial: int = 0, enabled: bool = True, name: str | None = None,
                 plain: bool | None = None, interval: float | None = None, stream=None):
        self.total, self.enabled, self.name = int(total), bool(enabled), name
        self.stream = stream if stream is not None else sys.stderr
        if plain is None:
            plain = name is not None or not getattr(self.stream, "isatty", lambda: False)()
        self.plain, self.interval = bool(plain), float(PLAIN_INTERVAL_S if interval is None else interval)
        self.postfix: dict[str, str] = {}
        self.first_step: int | None = None
        self.last_step: int | None = None
        self._shown = 0.0
        self._phase_shown: str | None = None
        self.bar = None
        reset().set_step(int(initial))
        if self.enabled and not self.plain:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, initial=min(int(initial), self.total), unit="step",
                            dynamic_ncols=True, file=self.stream,
                            bar_format="{percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}] {desc}")

    def __call__(self, step: int, metrics) -> None:
        if self.first_step is None:
            self.first_step = step
        self.last_step = step
        for key in self.RETURN_KEYS:
            if key in metrics and math.isfinite(float(metrics[key])):
                self.postfix[key.split("/")[0] + "_return"] = f"{float(metrics[key]):.4g}"
                break
        if not self.enabled:
            return
        now = time.monotonic()
        changed = _status.phase != self._phase_shown
        if self.bar is not None:
            step = min(step, self.total)
            if step > self.bar.n:
                self.bar.n = step
            if changed or now - self._shown >= 0.5:
                self.bar.set_description_str(self.line(with_steps=False), refresh=False)
                self.bar.refresh()
                self._shown, self._phase_shown = now, _status.phase
        elif now - self._shown >= self.interval or (changed and now - self._shown >= min(self.interval, 5.0)):
            print(self.line(), file=self.stream, flush=True)
            self._shown, self._phase_shown = now, _status.phase

    def line(self, with_steps: bool = True) -> str:
        """One line: [name] steps | phase, rate | steps/s | time left | return."""
        st = _status
        parts = []
        step = st.step if st.step is not None else 0
        if with_steps:
            parts.append(f"{step}/{self.total} steps ({100.0 * step / max(self.total, 1):.0f}%)")
        parts.append(st.describe())
        rate = st.step_rate()
        if rate is not None and st.unit != "steps":
            parts.append(f"{_fmt_rate(rate)} steps/s")
        if rate is not None and rate > 0:
            parts.append(f"{_fmt_time(max(self.total - step, 0) / rate)} left")
        parts += [f"{k} {v}" for k, v in self.postfix.items()]
        text = " | ".join(parts)
        return f"[{self.name}] {text}" if self.name else text

    def close(self) -> None:
        if self.bar is not None:
            self.bar.set_description_str(self.line(with_steps=False), refresh=False)
            self.bar.close()
