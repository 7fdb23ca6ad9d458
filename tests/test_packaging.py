"""Packaging: the built wheel installs one import package, dreamsmooth, and nothing else at top level;
no backend imports another backend (what they share is in backends/common/)."""

from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q", "-w", str(out)],
                   check=True, cwd=out)
    (whl,) = out.glob("dreamsmooth-*.whl")
    return whl


def test_wheel_has_only_dreamsmooth_at_top_level(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    dist_info = {t for t in top if t.endswith(".dist-info")}
    assert top - dist_info == {"dreamsmooth"}, f"unexpected top-level entries: {sorted(top - dist_info)}"


def test_wheel_holds_the_three_parts(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for part in ("dreamsmooth/__init__.py", "dreamsmooth/smoother.py", "dreamsmooth/replay_transform.py",
                 "dreamsmooth/backends/__init__.py", "dreamsmooth/envs/__init__.py"):
        assert part in names, f"{part} missing from the wheel"
    assert not any(n.startswith(("tests/", "benchmarks/")) for n in names)


def test_user_facing_core_imports():
    import dreamsmooth
    from dreamsmooth import RewardSmoother, RewardSmoothing  # noqa: F401

    assert Path(dreamsmooth.__file__).parent.name in ("smoothing", "dreamsmooth")


def test_every_source_module_is_in_the_wheel(wheel):
    """A sub-package missing from pyproject's package list would silently be left out."""
    names = set(zipfile.ZipFile(wheel).namelist())
    mapping = {"smoothing": "dreamsmooth", "backends": "dreamsmooth/backends", "envs": "dreamsmooth/envs"}
    for folder, target in mapping.items():
        for py in (ROOT / folder).rglob("*.py"):
            rel = py.relative_to(ROOT / folder)
            if folder == "smoothing" or rel.parts[0] != "__pycache__":
                assert f"{target}/{rel.as_posix()}" in names, f"{folder}/{rel} is not packaged"


def _backend_packages() -> list[str]:
    return sorted(p.name for p in (ROOT / "backends").iterdir()
                  if (p / "__init__.py").exists() and p.name != "common")


def sibling_imports(backend: str) -> list[str]:
    """``file:line imports <module>`` for each import in ``backends/<backend>/`` of another backend
    (absolute ``dreamsmooth.backends.<other>`` or relative ``..<other>``); ``common`` is shared."""
    others = set(_backend_packages()) - {backend}
    found = []
    for py in sorted((ROOT / "backends" / backend).rglob("*.py")):
        rel = py.relative_to(ROOT)
        depth = len(py.relative_to(ROOT / "backends").parts) - 1  # 1 for backends/<b>/x.py
        for node in ast.walk(ast.parse(py.read_text(), str(rel))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level == 0:
                    targets = [node.module or ""]
                elif node.level > depth:  # relative to backends/: "from ..x import y" or "from .. import x"
                    base = (node.module or "").split(".")[0]
                    targets = [f"dreamsmooth.backends.{n}" for n in ([base] if base else [a.name for a in node.names])]
                else:
                    continue
                if node.level == 0 and node.module in ("dreamsmooth.backends", "backends"):
                    targets = [f"dreamsmooth.backends.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                parts = t.split(".")
                if parts[:2] == ["dreamsmooth", "backends"] and len(parts) > 2:
                    other = parts[2]
                elif parts[0] == "backends" and len(parts) > 1:
                    other = parts[1]
                else:
                    continue
                if other in others:
                    found.append(f"{rel}:{node.lineno} imports {t} (backend {other!r})")
    return found


@pytest.mark.parametrize("backend", _backend_packages())
def test_no_backend_imports_a_sibling(backend):
    """What two backends share lives in backends/common/, so each backend can change (or go) alone."""
    found = sibling_imports(backend)
    assert not found, "a backend imports another backend; move what they share to backends/common/:\n" + "\n".join(found)


def test_the_sibling_import_check_sees_each_import_form(tmp_path, monkeypatch):
    """The check itself: absolute, relative and package-level imports of a sibling are all found."""
    fake = tmp_path / "backends"
    for b in ("alpha", "beta", "common"):
        (fake / b).mkdir(parents=True)
        (fake / b / "__init__.py").write_text("")
    (fake / "alpha" / "a.py").write_text(
        "from dreamsmooth.backends.beta.model import X\nimport dreamsmooth.backends.beta\n"
        "from ..beta import y\nfrom .. import beta\nfrom dreamsmooth.backends import beta\n"
        "from dreamsmooth.backends.common import mppi\nfrom ..common.loop import train\nfrom . import local\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    found = sibling_imports("alpha")
    assert [f.split(" ")[0] for f in found] == [f"backends/alpha/a.py:{i}" for i in range(1, 6)], found
