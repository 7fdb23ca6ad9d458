"""Update speed of the MBPO backend against facebookresearch/mbrl-lib 0.2.0, side by side, same sizes.

Two costs per configuration and thread count, each the median over ``--repeats`` rounds of
``--iters`` calls (after ``--warmup`` calls); within a round the two sides alternate call by call
(the order flipping between rounds), in one process, so that load on the machine hits both alike.

* **model step**: one minibatch step of the probabilistic ensemble (E=7 members, 4 hidden SiLU
  layers, Gaussian NLL with learned log-variance bounds on ``[E, B=256, in]`` bootstrapped batches,
  Adam lr 1e-3 with L2 weight decay). Ours: :meth:`GaussianEnsemble.train_step`, the call
  :meth:`~GaussianEnsemble.fit` makes per minibatch (loss and its gradient by the written-out
  passes of :mod:`dreamsmooth.backends.mbpo.backprop`, torch's fused Adam kernel with the per-layer
  decays in its parameter groups, stepped by :class:`~dreamsmooth.backends.mbpo.adam.GroupedFusedAdam`,
  ``float(loss)``). mbrl-lib: ``GaussianMLP.update(x, optimizer,
  target)`` (what its ``ModelTrainer`` calls per batch: loss, backward, the gradient norm, Adam step,
  ``loss.item()``), ``torch.optim.Adam(weight_decay=5e-5)`` as its MBPO configs.
* **SAC update**: one SAC gradient step on a batch of 256 (2 Qs with target networks, tanh Gaussian
  actor, automatic entropy, target update every step). Ours: :meth:`Mbpo.sac_step` on a loop batch,
  as training calls it: ``real_ratio`` of the batch real and the rest sampled from the model buffer,
  :class:`~dreamsmooth.backends.mbpo.sac.Sac`'s one backward and one fused Adam step over the
  actor, Q and alpha parameters, then the soft target update. mbrl-lib: the
  bundled ``pytorch_sac_pranz24.SAC.update_parameters`` sampling its own ``ReplayBuffer`` (as its
  MBPO does), ``target_update_interval=1``: critic backward and step, actor backward and step, alpha
  backward and step, soft update.

Configurations: the paper's Hand sizes (obs 68, action 20; SAC width 512, model width 400, Table 3)
and its DMC sizes (cheetah-run: obs 17, action 6; 256 / 200). mbrl-lib must be importable; it
imports beside this project's torch without changing it when installed into a folder of its own::

    pip install --target <dir> --no-deps mbrl==0.2.0 termcolor
    PYTHONPATH=<dir> python benchmarks/speed/mbpo_vs_mbrl.py --iters 10 --warmup 3 --repeats 5 --json out.json

Without it only our numbers are printed, with the reason. ``--threads`` (default ``1 2``): the torch
thread counts measured, each with both sides. Besides the wall clock (``*_ms``) each row has the
process CPU time per call (``*_cpu_ms``): on a machine shared with other jobs the wall clock also
counts the time the process waits for a core, the same absolute time on both sides, which pulls the
ratio towards 1; at 1 thread the CPU time leaves that wait out (at 2 threads it sums both threads,
their spin-waits included).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import types

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from dreamsmooth.backends.mbpo import presets
from dreamsmooth.backends.mbpo.agent import Mbpo
from dreamsmooth.backends.mbpo.ensemble import GaussianEnsemble

CONFIGS = {  # name -> (obs_dim, action_dim, sac_width, model_width)
    "hand (Table 3: 512 / 400)": (68, 20, 512, 400),
    "dmc cheetah-run (256 / 200)": (17, 6, 256, 200),
}
ENSEMBLE, LAYERS, MODEL_BATCH, SAC_BATCH = 7, 4, 256, 256


def timed(fn, iters: int) -> float:
    t = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - t) / iters


# ---------------------------------------------------------------------------- ours
def ours_model_step(obs_dim, act_dim, width, ensemble_class=GaussianEnsemble):
    model = ensemble_class(obs_dim + act_dim, 1 + obs_dim, ensemble_size=ENSEMBLE, num_elites=5, hidden=width,
                             layers=LAYERS)
    x = torch.randn(ENSEMBLE, MODEL_BATCH, obs_dim + act_dim)
    y = torch.randn(ENSEMBLE, MODEL_BATCH, 1 + obs_dim)
    return lambda: model.train_step(x, y)


def ours_sac_step(obs_dim, act_dim, width):
    p = presets.resolve(OmegaConf.create({"preset": "paper", "sac_hidden": width, "model_hidden": 8,
                                          "ensemble_size": 2, "num_elites": 1}), "dmc")
    agent = Mbpo(p, obs_dim=obs_dim, action_dim=act_dim, scale_actions=False, device="cpu")
    n = 50_000
    agent.model_data.add(observation=torch.randn(n, obs_dim), action=torch.rand(n, act_dim) * 2 - 1,
                         reward=torch.randn(n, 1), next_observation=torch.randn(n, obs_dim),
                         terminated=torch.zeros(n, 1, dtype=torch.bool))
    b = SAC_BATCH
    batch = TensorDict({"observation": torch.randn(b, 1, obs_dim), "action": torch.rand(b, 1, act_dim) * 2 - 1,
                        "next": {"observation": torch.randn(b, 1, obs_dim), "reward": torch.randn(b, 1, 1),
                                 "terminated": torch.zeros(b, 1, 1, dtype=torch.bool)}}, [b, 1])
    return lambda: agent.sac_step(batch)


# ---------------------------------------------------------------------------- mbrl-lib
def mbrl_model_step(obs_dim, act_dim, width):
    from mbrl.models import GaussianMLP

    model = GaussianMLP(obs_dim + act_dim, 1 + obs_dim, "cpu", num_layers=LAYERS, ensemble_size=ENSEMBLE,
                        hid_size=width, deterministic=False, propagation_method="random_model",
                        activation_fn_cfg={"_target_": "torch.nn.SiLU"})
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=5e-5)
    x = torch.randn(ENSEMBLE, MODEL_BATCH, obs_dim + act_dim)
    y = torch.randn(ENSEMBLE, MODEL_BATCH, 1 + obs_dim)
    return lambda: model.update(x, opt, target=y)


def mbrl_sac_step(obs_dim, act_dim, width):
    import gymnasium as gym
    import numpy as np
    from mbrl.third_party.pytorch_sac_pranz24 import SAC
    from mbrl.util.replay_buffer import ReplayBuffer

    args = types.SimpleNamespace(gamma=0.99, tau=5e-3, alpha=0.2, policy="Gaussian", target_update_interval=1,
                                 automatic_entropy_tuning=True, target_entropy=None, hidden_size=width, lr=3e-4,
                                 device="cpu")
    space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    sac = SAC(obs_dim, space, args)
    n = 50_000
    buf = ReplayBuffer(n, (obs_dim,), (act_dim,))
    rng = np.random.default_rng(0)
    buf.add_batch(rng.standard_normal((n, obs_dim), dtype=np.float32), rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
                  rng.standard_normal((n, obs_dim), dtype=np.float32), rng.standard_normal(n, dtype=np.float32),
                  np.zeros(n, bool), np.zeros(n, bool))
    count = iter(range(10**9))
    return lambda: sac.update_parameters(buf, SAC_BATCH, next(count))


def rounds(fns: dict, iters: int, warmup: int, repeats: int) -> tuple[dict[str, list], dict[str, list]]:
    """Each of ``fns``' mean seconds per call in each of ``repeats`` rounds, wall clock and process
    CPU time; within a round the sides alternate call by call (the order flipping every round), so
    that drift in the machine's load hits both alike."""
    for fn in fns.values():
        timed(fn, warmup)
    names = list(fns)
    wall, cpu = {k: [] for k in names}, {k: [] for k in names}
    for r in range(repeats):
        w, c = dict.fromkeys(names, 0.0), dict.fromkeys(names, 0.0)
        for _ in range(iters):
            for k in (names if r % 2 == 0 else names[::-1]):
                t, tc = time.perf_counter(), time.process_time()
                fns[k]()
                w[k] += time.perf_counter() - t
                c[k] += time.process_time() - tc
        for k in names:
            wall[k].append(w[k] / iters)
            cpu[k].append(c[k] / iters)
    return wall, cpu


def measure(fns: dict, iters: int, warmup: int, repeats: int) -> tuple[dict[str, float], dict[str, float]]:
    """Median over the :func:`rounds` of each of ``fns``' mean ms per call, wall clock and process CPU time."""
    wall, cpu = rounds(fns, iters, warmup, repeats)
    med = lambda d: {k: 1e3 * statistics.median(v) for k, v in d.items()}  # noqa: E731
    return med(wall), med(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None, help="also write the table as JSON here")
    a = ap.parse_args()
    try:
        import mbrl  # noqa: F401
        have_mbrl, why = True, f"mbrl {mbrl.__version__}"
    except ImportError as e:
        have_mbrl, why = False, f"mbrl-lib not importable ({e})"
    rows = []
    print("| config | what | threads | ours ms | mbrl-lib ms | mbrl-lib / ours | ratio, CPU time |\n"
          "|---|---|---|---|---|---|---|")
    for threads in a.threads:
        torch.set_num_threads(threads)
        for name, (obs, act, sac_w, model_w) in CONFIGS.items():
            for what, ours, theirs, width in (("model step (E=7, B=256)", ours_model_step, mbrl_model_step, model_w),
                                              ("SAC update (B=256)", ours_sac_step, mbrl_sac_step, sac_w)):
                torch.manual_seed(0)
                fns = {"ours": ours(obs, act, width)}
                if have_mbrl:
                    fns["mbrl-lib"] = theirs(obs, act, width)
                wall, cpu = measure(fns, a.iters, a.warmup, a.repeats)
                rows.append({"config": name, "what": what, "threads": threads,
                             **{f"{k}_ms": v for k, v in wall.items()}, **{f"{k}_cpu_ms": v for k, v in cpu.items()}})
                ratio = f"{wall['mbrl-lib'] / wall['ours']:.2f}" if have_mbrl else "-"
                cpu_ratio = f"{cpu['mbrl-lib'] / cpu['ours']:.2f}" if have_mbrl else "-"
                print(f"| {name} | {what} | {threads} | {wall['ours']:.2f} | {wall.get('mbrl-lib', float('nan')):.2f} "
                      f"| {ratio} | {cpu_ratio} |", flush=True)
    print(f"(ms per call, wall clock, median of {a.repeats} x {a.iters}; CPU time: the process's, all its threads; "
          f"torch {torch.__version__}; {why})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "threads": a.threads, "iters": a.iters, "warmup": a.warmup,
                       "repeats": a.repeats, "torch": torch.__version__, "mbrl": why}, f, indent=1)


if __name__ == "__main__":
    main()
