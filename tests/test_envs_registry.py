"""dreamsmooth.envs registry: names, errors, MUJOCO_GL choice."""

import os
import subprocess
import sys

import pytest

from dreamsmooth import envs
from dreamsmooth.envs import MissingDependencyError, UnknownEnvironmentError, make, names

import benchmark_scripts


def test_unknown_name_errors_name_the_extra():
    with pytest.raises(UnknownEnvironmentError) as err:
        make("no-such-env")
    assert "dreamsmooth[envs]" in str(err.value)
    with pytest.raises(UnknownEnvironmentError):
        make("dmc-cartpole-no_such_task")


def test_names_are_unique_and_dispatch():
    ns = names()
    assert len(ns) == len(set(ns))
    for required in ("hand", "hand-pixel", "dmc-cartpole-swingup_sparse", "dmc-walker-walk-pixel",
                     "spike", "spike-pixel"):
        assert required in ns
    for n in ns:
        assert envs.family(n)  # every listed name has a family
        assert envs.reward_sources(n)[0] == "none"


def test_missing_dependency_message(monkeypatch):
    from dreamsmooth.envs.common import require

    with pytest.raises(MissingDependencyError) as err:
        require("surely_not_an_installed_module_xyz", "hand")
    assert "pip install 'dreamsmooth[envs]'" in str(err.value)
    assert isinstance(err.value, ImportError)


def test_mujoco_gl_chosen_when_unset():
    code = (
        "import os, dreamsmooth.envs as e; "
        "print(os.environ.get('MUJOCO_GL'))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] in ("egl", "osmesa")
    # a user's choice is kept
    env["MUJOCO_GL"] = "osmesa"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.stdout.strip().splitlines()[-1] == "osmesa"


def test_earthmoving_raises_an_explanation():
    from dreamsmooth.envs.earthmoving import EarthmovingUnavailable

    assert "earthmoving" in names()
    with pytest.raises(EarthmovingUnavailable) as err:
        make("earthmoving")
    msg = str(err.value)
    assert "AGX Dynamics" in msg and "proprietary" in msg
    assert isinstance(err.value, ImportError)


def test_every_family_in_names():
    fams = {envs.family(n) for n in names()}
    assert fams == {"hand", "robodesk", "crafter", "dmc", "atari", "metaworld", "earthmoving", "spike"}


def test_env_speed_benchmark_runs(tmp_path, capsys):
    import json

    pytest.importorskip("dm_control")
    mod = benchmark_scripts.load("env_speed")
    out = tmp_path / "speeds.json"
    assert mod.main(["--envs", "dmc-cartpole-swingup", "--modes", "state", "pixels-fast",
                     "--seconds", "0.2", "--json", str(out)]) == 0
    res = json.loads(out.read_text())["results"]
    assert [r["mode"] for r in res] == ["state", "pixels-fast"]
    assert all(r["steps_per_s"] > 0 and r["frames_per_s"] == 2 * r["steps_per_s"] for r in res)
    assert "dmc-cartpole-swingup-pixel" in capsys.readouterr().out
