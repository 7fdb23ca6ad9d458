"""Test-session setup.

``dreamsmooth.envs`` is imported first so that it chooses the headless GL backend
(``MUJOCO_GL``: EGL, else OSMesa) before any test imports dm_control or robodesk, which
would otherwise pick GLFW and fail without a display (see envs/README.md).

In parallel (``python -m pytest -n 2``, pytest-xdist): each worker computes on one thread
(``OMP_NUM_THREADS=1``, set before torch is imported, and inherited by the subprocesses a test
starts), so that two workers share two cores instead of oversubscribing them; and the tests of a
module that has a module-scoped fixture (a trained run, a built wheel) run in one worker, so that
the fixture is built once and never by two workers at the same time.
"""

import os

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import dreamsmooth.envs  # noqa: E402,F401


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config):
    # ``-n N`` alone distributes test by test (xdist's "load"); "loadgroup" does the same except for
    # the xdist_group marks added below. An explicit other --dist is kept.
    if getattr(config.option, "numprocesses", None) and getattr(config.option, "dist", None) == "load":
        config.option.dist = "loadgroup"
    # a worker reads the mode from its own command line (where it may be missing): the controller's
    # choice comes with the worker's input (pytest_configure_node)
    if getattr(config, "workerinput", {}).get("dreamsmooth_loadgroup"):
        config.option.loadgroup = True


@pytest.hookimpl(optionalhook=True)  # a hook of pytest-xdist's: unknown without it
def pytest_configure_node(node):
    """(pytest-xdist) Tell each worker that the controller distributes with ``loadgroup``."""
    node.workerinput["dreamsmooth_loadgroup"] = node.config.getvalue("dist") == "loadgroup"


def _has_module_fixture(item) -> bool:
    """Whether ``item`` uses a module-scoped fixture of the project's (pytest's own fixtures have
    no ``baseid``)."""
    info = getattr(item, "_fixtureinfo", None)
    defs = getattr(info, "name2fixturedefs", {}) if info is not None else {}
    return any(d.scope == "module" and d.baseid for ds in defs.values() for d in ds)


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin("xdist"):  # the mark is xdist's (--strict-markers)
        return
    for item in items:
        if _has_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
