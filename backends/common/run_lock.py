"""One process per run dir: an exclusive lock on ``run_dir/.lock`` for the run's lifetime.

Two processes training into one run dir would interleave their checkpoints, replay segments and
metric rows. :class:`RunLock` takes ``fcntl.flock(LOCK_EX | LOCK_NB)`` on ``run_dir/.lock`` and
writes the holder into it (pid, host, start time, command line); a second process fails at once
with :class:`RunDirLocked` naming that holder. The lock is released on any exit: by
:meth:`RunLock.release` (``with`` / :func:`locked_run_dir`), and by the kernel when the process
dies (SIGKILL, a crash, OOM), so a stale ``.lock`` file left behind never blocks the next run
(its content is then only the previous holder's, overwritten by the next one).

Limits: ``flock`` locks the open file, so a child forked (without exec) while the lock is held
keeps it until the child exits too; on network file systems without ``flock`` support the lock
may not exclude a process on another host. Readers (``checkpoint.load``, ``load_run``) take no lock.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import pathlib
import socket
import sys
import time

LOCK_FILE = ".lock"


class RunDirLocked(RuntimeError):
    """Another live process holds the run dir's lock."""


def _describe(info: dict) -> str:
    if not info:
        return "another process (it has not written its pid yet)"
    since = info.get("since")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since)) if isinstance(since, (int, float)) else "?"
    cmd = info.get("argv")
    return (f"pid {info.get('pid', '?')} on host {info.get('host', '?')} since {when}"
            + (f" ({' '.join(map(str, cmd))[:200]})" if cmd else ""))


def holder(run_dir) -> dict:
    """What ``run_dir/.lock`` says about its (last) holder; ``{}`` if nothing readable."""
    try:
        return json.loads((pathlib.Path(run_dir) / LOCK_FILE).read_text() or "{}")
    except (OSError, ValueError):
        return {}


class RunLock:
    """``with RunLock(run_dir):`` holds the run dir's exclusive lock (see the module docstring)."""

    def __init__(self, run_dir):
        self.run_dir = pathlib.Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> "RunLock":
        if self._fd is not None:
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)  # not inherited across exec
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunDirLocked(
                f"{self.run_dir} is in use by {_describe(holder(self.run_dir))} (lock {self.path}): two runs "
                "in one run dir would overwrite each other's checkpoints; wait for that run to end or stop "
                "it, or use another run dir") from None
        except BaseException:
            os.close(fd)
            raise
        info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time(), "argv": sys.argv}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            os.ftruncate(fd, 0)  # nobody holds it now
        except OSError:
            pass
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):  # a lock object dropped without release (the kernel would release it anyway)
        try:
            self.release()
        except Exception:  # noqa: BLE001
            pass


def locked_run_dir(fn):
    """Decorator for ``fn(cfg, run_dir, ...)``: holds ``run_dir``'s lock for the whole call."""

    @functools.wraps(fn)
    def wrapper(cfg, run_dir, *args, **kwargs):
        with RunLock(run_dir):
            return fn(cfg, run_dir, *args, **kwargs)

    return wrapper
