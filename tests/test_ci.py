"""The test command: README's is the one .ci/run runs, and its parallel run (pytest-xdist, set up
in tests/conftest.py) builds each module-scoped fixture in one worker, once."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL_RENDER = "bash .ci/install_render_libs.sh && "


def readme_test_command() -> str:
    blocks = re.findall(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    (line,) = [ln for b in blocks for ln in b.splitlines() if "pytest" in ln]
    return line.strip()


def test_readme_test_command_is_what_ci_runs():
    command = readme_test_command()
    assert command.startswith(INSTALL_RENDER), command
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert command[len(INSTALL_RENDER):] in ci, "README's test command differs from the one .ci/run runs"
    assert "bash .ci/install_render_libs.sh" in ci


def test_the_dev_extra_holds_what_the_test_command_uses():
    text = (ROOT / "pyproject.toml").read_text()
    block = re.search(r"^dev = \[(.*?)^\]", text, flags=re.S | re.M).group(1)  # tomllib needs Python 3.11
    dev = [re.split(r"[<>=!~ ;]", req)[0] for req in re.findall(r'^\s*"([^"]+)"', block, flags=re.M)]
    assert "pytest" in dev
    if " -n " in readme_test_command():
        assert "pytest-xdist" in dev


FIXTURE_MODULE = '''
import json, os, pathlib
import pytest

LOG = pathlib.Path(os.environ["FIXTURE_LOG"])


@pytest.fixture(scope="module")
def built():
    with open(LOG, "a") as f:
        f.write(json.dumps({"built": os.environ.get("PYTEST_XDIST_WORKER")}) + "\\n")
    return 1


@pytest.mark.parametrize("i", range(6))
def test_uses_the_fixture(built, i):
    with open(LOG, "a") as f:
        f.write(json.dumps({"test": os.environ.get("PYTEST_XDIST_WORKER"), "threads": os.environ.get("OMP_NUM_THREADS")}) + "\\n")


@pytest.mark.parametrize("i", range(6))
def test_without_it(i):
    pass
'''


@pytest.mark.skipif(importlib.util.find_spec("xdist") is None, reason="needs pytest-xdist (the dev extra)")
def test_parallel_run_builds_a_module_fixture_once(tmp_path):
    tests = tmp_path / "tests"
    tests.mkdir()
    shutil.copy(ROOT / "tests" / "conftest.py", tests / "conftest.py")
    (tests / "test_fixture_module.py").write_text(FIXTURE_MODULE)
    log = tmp_path / "log.jsonl"
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "PYTEST_XDIST_WORKER")}
    env["FIXTURE_LOG"] = str(log)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-n", "2", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    entries = [json.loads(line) for line in log.read_text().splitlines()]
    built = [e["built"] for e in entries if "built" in e]
    ran = {e["test"] for e in entries if "test" in e}
    assert len(built) == 1 and ran == set(built), entries  # one build, and its tests in that worker
    assert {e["threads"] for e in entries if "test" in e} == {"1"}
