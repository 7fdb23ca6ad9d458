"""A quiet start: importing dreamsmooth.envs and running a DMC env prints no third-party banner
(gym's "unmaintained" notice) and no INFO line (absl, PyOpenGL, torchrl), also with INFO logging
on, as under Hydra; ``DREAMSMOOTH_VERBOSE=1`` brings them back."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

pytest.importorskip("dm_control")

#: a short DMC run as the harness does it: the imports, then INFO logging to the console (Hydra
#: configures it when the job starts), the env, a replay storage, and gym's import
SCRIPT = """
import importlib.util, logging
import dreamsmooth.envs as envs
from torchrl.data import LazyTensorStorage, ReplayBuffer
logging.basicConfig(level=logging.INFO, format="[%(name)s][%(levelname)s] %(message)s")
env = envs.make("dmc-cartpole-balance", seed=0)
rb = ReplayBuffer(storage=LazyTensorStorage(10))
rb.extend(env.rollout(5))
if importlib.util.find_spec("gym") is not None:
    import gym  # noqa: F401  (robodesk's dependency; crafter imports it when present)
print("done")
"""


def _run(**env_vars) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("DREAMSMOOTH_VERBOSE", "RL_LOGGING_LEVEL")}
    env.update(env_vars)
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("done")
    return proc.stdout + proc.stderr


def test_a_dmc_run_prints_no_banner_and_no_info_line():
    out = _run()
    assert "unmaintained" not in out
    assert "INFO" not in out, out


@pytest.mark.slow
def test_verbose_brings_the_third_party_lines_back():
    out = _run(DREAMSMOOTH_VERBOSE="1")
    assert "[absl][INFO]" in out and "[torchrl][INFO]" in out, out
    if importlib.util.find_spec("gym") is not None and importlib.util.find_spec("gym_notices") is not None:
        assert "unmaintained" in out
