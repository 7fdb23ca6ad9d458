"""Training runs in a child process, for the tests that signal, kill and resume them.

Each test module has its own runner script (what it prints differs); this module starts it
and watches the run dir's checkpoints.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

from omegaconf import OmegaConf

from dreamsmooth.backends.common import checkpoint


def start_run(tmp_path, cfg, runner: str, stdout: bool = False):
    """Write ``cfg`` and the ``runner`` script into ``tmp_path`` and start
    ``python runner.py cfg.yaml <tmp_path>/run`` on one torch thread, stderr (and, with
    ``stdout``, stdout) piped as text; returns ``(command, environment, Popen)``."""
    cfg_path, script = tmp_path / "cfg.yaml", tmp_path / "runner.py"
    OmegaConf.save(cfg, cfg_path)
    script.write_text(runner)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(script), str(cfg_path), str(tmp_path / "run")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE if stdout else None,
                            stderr=subprocess.PIPE, text=True)
    return cmd, env, proc


def wait_for_checkpoint(proc, run_dir, at_least: int, timeout: float = 240) -> int | None:
    """The step of ``run_dir``'s checkpoint once it is >= ``at_least`` (polled every 0.1 s while
    ``proc`` runs); None if ``proc`` ended or ``timeout`` seconds passed first."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        step = checkpoint.saved_step(run_dir)
        if step is not None and step >= at_least:
            return step
        time.sleep(0.1)
    return None
