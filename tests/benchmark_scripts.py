"""The benchmark scripts (``benchmarks/<name>.py``) as modules, for the tests that call them.

The scripts are not part of the installed package; each is imported once per test session under
its own name (``run``, ``plot``, ...), so every test file sees the same module object.
"""

import importlib.util
import pathlib
import sys

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def load(name: str):
    """The module of ``benchmarks/<name>.py`` (imported on the first call, then reused)."""
    path = BENCH / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"name={name!r}: no benchmark script {path}")
    cached = sys.modules.get(name)
    if cached is not None and getattr(cached, "__file__", None) == str(path):
        return cached
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
