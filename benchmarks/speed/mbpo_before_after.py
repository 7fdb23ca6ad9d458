"""MBPO's model step and SAC update before and after a change, beside mbrl-lib 0.2.0's, at 1 thread.

``--before`` is a folder holding an earlier version's ``ensemble.py`` and ``sac.py`` of
``backends/mbpo``, with the modules they import relatively (``backprop.py``, ``adam.py``) where
that version has them (imported as a package of their own, so that both versions run in one process);
"after" is the installed tree. Per configuration (the sizes of ``mbpo_vs_mbrl.py``) it times
``GaussianEnsemble.train_step`` on one ``[E=7, B=256]`` batch and ``Sac.step`` on one batch of 256
(both versions with the same seed and sizes; "after" with the agent's in-place actor ReLUs), and
mbrl-lib's model ``update`` and SAC ``update_parameters``, the calls alternating one by one (the
order flipping every round); it prints and writes the min and median over rounds of the process
CPU time per call (ms)::

    mkdir -p <dir> && for f in ensemble sac backprop adam; do git show <commit>:backends/mbpo/$f.py > <dir>/$f.py; done
    PYTHONPATH=<mbrl dir> python benchmarks/speed/mbpo_before_after.py --before <dir> --json out.json
"""

from __future__ import annotations

import argparse
import importlib
import importlib.machinery
import importlib.util
import json
import statistics
import sys
from pathlib import Path

import torch
from tensordict.nn import NormalParamExtractor
from torchrl.modules import MLP

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mbpo_vs_mbrl as side_by_side  # noqa: E402

from dreamsmooth.backends.mbpo import sac as sac_after  # noqa: E402
from dreamsmooth.backends.mbpo.ensemble import GaussianEnsemble  # noqa: E402


def load_before(folder: str):
    """The earlier ``ensemble`` and ``sac`` modules from ``folder``, as the package ``mbpo_before``."""
    spec = importlib.machinery.ModuleSpec("mbpo_before", None, is_package=True)
    package = importlib.util.module_from_spec(spec)
    package.__path__ = [str(Path(folder).resolve())]
    sys.modules["mbpo_before"] = package
    return importlib.import_module("mbpo_before.ensemble"), importlib.import_module("mbpo_before.sac")


def interleaved(fns: dict, rounds: int, calls: int, warmup: int = 3) -> dict[str, dict[str, float]]:
    """Min and median over ``rounds`` of each function's mean CPU ms per call, alternating call by
    call (:func:`mbpo_vs_mbrl.rounds`)."""
    _, cpu = side_by_side.rounds(fns, calls, warmup, rounds)
    return {k: {"min_ms": 1e3 * min(v), "median_ms": 1e3 * statistics.median(v)} for k, v in cpu.items()}


def sac_step(module, obs: int, act: int, width: int, inplace_relu: bool):
    torch.manual_seed(0)
    net = nn_actor(obs, act, width, inplace_relu)
    sac = module.Sac(net, obs_dim=obs, action_dim=act, hidden=width, depth=2, gamma=0.99, tau=5e-3, lr=3e-4,
                     alpha_init=1.0, target_entropy="auto")
    batch = [torch.randn(256, obs), torch.rand(256, act) * 2 - 1, torch.randn(256, 1), torch.randn(256, obs),
             torch.zeros(256, 1, dtype=torch.bool)]
    return lambda: sac.step(*batch)


def nn_actor(obs: int, act: int, width: int, inplace_relu: bool) -> torch.nn.Module:
    return torch.nn.Sequential(MLP(in_features=obs, out_features=2 * act, num_cells=[width] * 2,
                                   activation_class=torch.nn.ReLU,
                                   activation_kwargs={"inplace": True} if inplace_relu else {}),
                               NormalParamExtractor())


def model_step(cls, obs: int, act: int, width: int):
    torch.manual_seed(0)
    return side_by_side.ours_model_step(obs, act, width, ensemble_class=cls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", required=True, help="folder with the earlier ensemble.py and sac.py")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    ensemble_before, sac_before = load_before(a.before)
    torch.set_num_threads(1)
    rows = []
    for name, (obs, act, sac_w, model_w) in side_by_side.CONFIGS.items():
        for what, fns in (
                ("model train_step", {"before": model_step(ensemble_before.GaussianEnsemble, obs, act, model_w),
                                      "after": model_step(GaussianEnsemble, obs, act, model_w),
                                      "mbrl-lib": side_by_side.mbrl_model_step(obs, act, model_w)}),
                ("Sac.step", {"before": sac_step(sac_before, obs, act, sac_w, inplace_relu=False),
                              "after": sac_step(sac_after, obs, act, sac_w, inplace_relu=True),
                              "mbrl-lib": side_by_side.mbrl_sac_step(obs, act, sac_w)})):
            out = interleaved(fns, a.rounds, a.calls)
            rows.append({"config": name, "what": what, **out})
            print(name, what, " ".join(f"{k} {v['min_ms']:.2f}/{v['median_ms']:.2f}" for k, v in out.items()),
                  "| mbrl-lib/after", f"{out['mbrl-lib']['min_ms'] / out['after']['min_ms']:.3f}",
                  "| before/after", f"{out['before']['min_ms'] / out['after']['min_ms']:.3f}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "rounds": a.rounds, "calls": a.calls, "torch": torch.__version__}, f, indent=1)


if __name__ == "__main__":
    main()
