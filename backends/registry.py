"""The one place that knows the backends: name -> module with ``build_agent`` and ``train``.

    from dreamsmooth.backends import registry
    registry.names()                       # ['dreamer', 'mbpo', 'tdmpc', 'tdmpc2']
    registry.train_fn("tdmpc2")(cfg, run_dir)

Adding a backend is one line here plus its package (an agent behind
:mod:`dreamsmooth.backends.common.agent`, checked when it is built, its networks and presets) and its Hydra group
``benchmarks/conf/algo/<name>.yaml``; ``tests/test_backends.py`` then runs the whole parametrised
suite for it.
"""

from __future__ import annotations

import importlib

#: name -> the backend's package (which defines ``build_agent(cfg, env, device)`` and ``train``)
BACKENDS: dict[str, str] = {
    "dreamer": "dreamsmooth.backends.dreamer",
    "tdmpc": "dreamsmooth.backends.tdmpc",
    "tdmpc2": "dreamsmooth.backends.tdmpc2",
    "mbpo": "dreamsmooth.backends.mbpo",
}

#: ``algo`` keys every backend accepts and ignores: the harness's and the loop's, not settings
#: of the algorithm (``name``/``entry`` select it, ``observations`` is the observation kinds it
#: accepts, ``label``/``smoothed_label`` name it in plots, ``sparse_threshold`` defines events for
#: the reward-prediction rates of envs without reward-source labels).
SHARED_ALGO_KEYS = frozenset({"name", "entry", "preset", "observations", "label", "smoothed_label",
                              "sparse_threshold"})


def names() -> list[str]:
    return sorted(BACKENDS)


def module(name: str):
    """The backend's package; an unknown name raises ``KeyError`` listing the known ones."""
    if name not in BACKENDS:
        raise KeyError(f"unknown backend {name!r}; known: {', '.join(names())}")
    return importlib.import_module(BACKENDS[name])


def train_fn(name: str):
    """``train(cfg, run_dir) -> final metrics`` of backend ``name``."""
    return module(name).train


def build_agent(name: str, cfg, env, device):
    """The agent of backend ``name`` for ``cfg`` and an env like ``env``, on ``device``; checked
    against the agent protocol (:func:`~dreamsmooth.backends.common.agent.check_agent`: a missing
    method raises ``TypeError`` naming it and the backend)."""
    from dreamsmooth.backends.common.agent import check_agent

    agent = module(name).build_agent(cfg, env, device)
    check_agent(agent, name)
    return agent
