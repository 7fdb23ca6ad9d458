"""Progress reporting from a backend's ``train()`` to whoever runs it (the harness's progress bar).

A backend never draws progress itself. It reports env steps (and, optionally, metrics)::

    from dreamsmooth.backends.common import progress
    progress.report(agent_steps, {"train/return": 12.0})

:meth:`dreamsmooth.backends.common.run_logger.RunLogger.log` calls :func:`report` for every row
it logs, so a backend that logs regularly needs no other call. ``benchmarks/run.py`` installs a
reporter (a tqdm bar: env steps, last return, fps, time left) with :func:`set_reporter`; with no
reporter installed, :func:`report` does nothing. The reporter is per process (sweep workers each
have their own).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

Reporter = Callable[[int, Mapping[str, float]], None]

_reporter: Reporter | None = None


def set_reporter(reporter: Reporter | None) -> Reporter | None:
    """Install ``reporter(step, metrics)`` (or ``None`` to remove it); returns the previous one."""
    global _reporter
    previous, _reporter = _reporter, reporter
    return previous


def report(step: int, metrics: Mapping[str, float] | None = None) -> None:
    """Tell the installed reporter that training has reached ``step`` env steps."""
    if _reporter is not None:
        _reporter(int(step), {} if metrics is None else metrics)
