"""benchmarks/run.py answers ``--help``, ``--list`` and a config error before it imports torch.

What makes these fast is that nothing heavy is imported before the config is checked: the
test runs each command in a fresh interpreter and reads ``sys.modules`` when it exits.
"""

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUN = ROOT / "benchmarks" / "run.py"
#: packages that a start-up answer must not import (dreamsmooth's own __init__ imports torch)
HEAVY = ("torch", "torchrl", "tensordict", "scipy", "mujoco", "dm_control", "gymnasium", "dreamsmooth", "tqdm")

# runs run.py's command line, then prints the top-level modules loaded when the interpreter exits
WRAPPER = """
import atexit, json, runpy, sys
atexit.register(lambda: print("MODULES=" + json.dumps(sorted({m.split('.')[0] for m in sys.modules})), file=sys.stderr))
sys.argv = [sys.argv[1], *sys.argv[2:]]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def run_cli(*args, cwd):
    proc = subprocess.run([sys.executable, "-c", WRAPPER, str(RUN), *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)
    marker = [ln for ln in proc.stderr.splitlines() if ln.startswith("MODULES=")]
    assert marker, proc.stderr[-3000:]
    modules = set(json.loads(marker[-1][len("MODULES="):]))
    stderr = "\n".join(ln for ln in proc.stderr.splitlines() if not ln.startswith("MODULES="))
    return proc.returncode, proc.stdout, stderr, modules


CASES = [
    (["--help"], 0, "== Config ==", "stdout"),
    (["--list"], 0, "experiment (+experiment=<name>", "stdout"),
    (["--list", "env"], 0, "dmc-walker-walk", "stdout"),
    (["env=nonexistent"], 2, "env=nonexistent is not an option (closest: ", "stderr"),
    (["env=dmc-cartpol-swingup"], 2, "closest dmc-* tasks: dmc-cartpole-swingup", "stderr"),
    (["smooth.sigma=-1"], 2, "config error: smooth: sigma for kernel 'gaussian' must be", "stderr"),
    (["smooth=uniform", "smooth.delta=0"], 2, "config error: smooth: delta", "stderr"),
    (["steps=0"], 2, "config error: steps: must be an integer >= 1", "stderr"),
    (["logger=foo"], 2, "config error: logger: unknown backend(s) ['foo']", "stderr"),
    (["env.name=no-such-env"], 2, "config error: env.name: unknown environment 'no-such-env'", "stderr"),
]


@pytest.mark.parametrize("args,code,expected,stream", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_start_up_answers_without_torch(tmp_path, args, code, expected, stream):
    run_dir = tmp_path / "run"
    extra = [f"hydra.run.dir={run_dir}"] if not args[0].startswith("--list") else []
    rc, out, err, modules = run_cli(*args, *extra, cwd=tmp_path)
    assert rc == code, err[-3000:]
    assert expected in (out if stream == "stdout" else err), (out + err)[-3000:]
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))
    assert not run_dir.exists()  # a config error leaves no run dir behind



SCRIPTS = [  # (script, args, expected exit code, text expected in stdout, packages it may import)
    ("reward_prediction.py", ["--help"], 0, "== Config ==", ()),
    ("main_job.py", ["--help"], 0, "usage", ()),
    # plot.py reads the metric names from dreamsmooth.backends.common.metrics: the package itself
    # may load, torch and torchrl may not (the package __init__s import them on first use)
    ("plot.py", ["--help"], 0, "usage", ("dreamsmooth",)),
]


@pytest.mark.parametrize("script,args,code,expected,allowed", SCRIPTS, ids=[s[0] for s in SCRIPTS])
def test_other_entry_points_answer_help_without_torch(tmp_path, script, args, code, expected, allowed):
    proc = subprocess.run([sys.executable, "-c", WRAPPER, str(ROOT / "benchmarks" / script), *args],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    marker = [ln for ln in proc.stderr.splitlines() if ln.startswith("MODULES=")]
    assert proc.returncode == code and marker, proc.stderr[-3000:]
    assert expected in proc.stdout, proc.stdout[-2000:]
    modules = set(json.loads(marker[-1][len("MODULES="):]))
    assert not modules & (set(HEAVY) - set(allowed)), sorted(modules & (set(HEAVY) - set(allowed)))
