"""The benchmark scripts as modules, for the tests that call them.

A script is ``benchmarks/<name>.py`` (the harness: ``run``, ``plot``, ...), or one of the
side-by-side speed scripts in ``benchmarks/speed/``, the investigations in
``benchmarks/investigations/`` or the comparison with the reference DreamerV3 in
``benchmarks/reference_dreamerv3/``. The scripts are not part of the installed package; each is
imported once per test session under its own name, so every test file sees the same module object.
"""

import importlib.util
import pathlib
import sys

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"
#: where scripts are looked up, in this order
FOLDERS = (BENCH, BENCH / "speed", BENCH / "investigations", BENCH / "reference_dreamerv3")


def load(name: str):
    """The module of the script ``<name>.py`` in :data:`FOLDERS` (imported on the first call, then reused)."""
    path = next((folder / f"{name}.py" for folder in FOLDERS if (folder / f"{name}.py").is_file()), None)
    if path is None:
        raise FileNotFoundError(f"name={name!r}: no benchmark script {name}.py in "
                                + ", ".join(str(f.relative_to(BENCH.parent)) for f in FOLDERS))
    cached = sys.modules.get(name)
    if cached is not None and getattr(cached, "__file__", None) == str(path):
        return cached
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
