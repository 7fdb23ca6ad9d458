"""A deliberate stop (Ctrl-C's SIGINT, SIGTERM) as a process-wide request that long loops poll.

:func:`~.loop.train` installs :class:`StopRequest` for the whole run: the first SIGINT/SIGTERM only
sets the request. Every loop that can run for more than a moment checks :func:`requested` between
its units of work and ends early at a consistent point: collection between lockstep steps, the
update burst between updates, the MBPO model fit between minibatches, evaluation between env steps
(:func:`raise_if_requested`: an evaluation is abandoned whole). The loop then writes its checkpoint
and raises :class:`Interrupted`::

    from dreamsmooth.backends.common import interrupt
    for batch in batches:
        if interrupt.requested():
            break
        ...

A second signal at least :data:`ESCALATE_AFTER_S` after the first raises ``KeyboardInterrupt`` at
once (no checkpoint); a repeat within that time is the same request delivered twice (a sweep's
parent forwards the signal its terminal already sent to every job).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import signal
import time

#: seconds after the first signal from which another one stops at once
ESCALATE_AFTER_S = 1.0

_signal: int | None = None
_since: float = 0.0


class Stopped(Exception):
    """Raised inside work that is abandoned whole on a stop request (an evaluation)."""


class Interrupted(KeyboardInterrupt):
    """Raised by :func:`~.loop.train` after a SIGINT/SIGTERM, once the checkpoint is written;
    ``signal_name`` is ``"SIGINT"`` or ``"SIGTERM"``."""

    def __init__(self, message: str, signal_name: str = "SIGINT"):
        super().__init__(message)
        self.signal_name = signal_name


def requested() -> bool:
    """Whether a stop was requested (a signal arrived while a :class:`StopRequest` was installed)."""
    return _signal is not None


def signal_name() -> str | None:
    """``"SIGINT"``/``"SIGTERM"`` of the pending request, or ``None``."""
    return None if _signal is None else signal.Signals(_signal).name


def raise_if_requested() -> None:
    """Raise :class:`Stopped` if a stop was requested."""
    if _signal is not None:
        raise Stopped(signal_name())


def request(signum: int = signal.SIGINT) -> None:
    """Request a stop as the signal ``signum`` does (the signal handler calls this)."""
    global _signal, _since
    if _signal is None:
        _signal, _since = int(signum), time.monotonic()
    elif time.monotonic() - _since >= ESCALATE_AFTER_S:  # a second Ctrl-C: stop now
        raise KeyboardInterrupt
    # else: the same stop delivered twice (terminal and sweep parent)


def clear() -> None:
    """Forget a pending request (a new run starts without one)."""
    global _signal
    _signal = None


class StopRequest:
    """Context manager: SIGINT/SIGTERM call :func:`request` instead of stopping the process;
    the previous handlers come back on exit. In a thread other than the main one (a threaded
    launcher's worker) no handler can be installed and signals keep their handlers."""

    _depth = 0  # nested StopRequests (a sweep job around train()): the outermost one clears

    def __init__(self):
        self._previous = {}

    def __enter__(self) -> "StopRequest":
        if StopRequest._depth == 0:
            clear()
        StopRequest._depth += 1
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    @staticmethod
    def _handle(signum, frame) -> None:
        request(signum)

    @property
    def signal(self) -> int | None:
        return _signal

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
        StopRequest._depth -= 1
        if StopRequest._depth == 0:
            clear()  # code run after the run (an evaluation script) is not stopped by it


# ---------------------------------------------------------------------------- sweeps
# A sweep's jobs run in launcher worker processes (joblib/loky). Each job registers its pid in the
# sweep's jobs folder while it runs; the sweep's parent process, on SIGINT/SIGTERM, forwards the
# signal to every registered job (a SIGTERM sent to the parent alone reaches them too), marks the
# sweep stopped so that jobs not yet started do not start, and keeps waiting for the jobs instead
# of raising KeyboardInterrupt (which would make the launcher kill its workers mid-checkpoint).

STOP_MARKER = "stop"


class SweepJob:
    """Context manager around one sweep job in its worker process: registers the pid in
    ``jobs_dir`` and installs a :class:`StopRequest` for the whole job (a signal that arrives
    before training starts is a request too). :meth:`sweep_stopped`: the sweep was stopped
    before this job began."""

    def __init__(self, jobs_dir):
        self.dir = pathlib.Path(jobs_dir)
        self._stop = StopRequest()
        self._pid_file = self.dir / str(os.getpid())

    def sweep_stopped(self) -> bool:
        return (self.dir / STOP_MARKER).exists()

    def __enter__(self) -> "SweepJob":
        self._stop.__enter__()
        self.dir.mkdir(parents=True, exist_ok=True)
        self._pid_file.write_text("")
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._pid_file.unlink()
        except OSError:
            pass
        self._stop.__exit__(*exc)


class SweepParent:
    """Context manager in the sweep's parent process (around the launcher): SIGINT/SIGTERM are
    forwarded to the jobs registered in ``jobs_dir`` and recorded (:attr:`signal_name`) instead of
    raising; a repeat is forwarded again (a job then stops at once, :func:`request`)."""

    def __init__(self, jobs_dir):
        self.dir = pathlib.Path(jobs_dir)
        self.signal_name: str | None = None
        self._previous = {}

    def _handle(self, signum, frame) -> None:
        if self.signal_name is None:
            self.signal_name = signal.Signals(signum).name
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / STOP_MARKER).write_text(self.signal_name)
        for p in self.dir.iterdir():
            if p.name.isdigit():
                try:
                    os.kill(int(p.name), signum)
                except (ProcessLookupError, PermissionError):
                    pass

    def __enter__(self) -> "SweepParent":
        self.dir.mkdir(parents=True, exist_ok=True)
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:
                pass
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        shutil.rmtree(self.dir, ignore_errors=True)
