"""Update speed of the MBPO backend against facebookresearch/mbrl-lib, side by side, same sizes.

Two costs per configuration, each the median over ``--repeats`` interleaved rounds of ``--iters``
calls (after ``--warmup`` calls), on one torch thread by default:

* **model step**: one minibatch step of the probabilistic ensemble (E members, 4 hidden SiLU
  layers, Gaussian NLL on ``[E, B, in]`` bootstrapped batches, Adam). Ours:
  :meth:`GaussianEnsemble.loss` + backward + step + ``float(loss)`` as :meth:`~GaussianEnsemble.fit`
  does; mbrl-lib: ``GaussianMLP.update(x, optimizer, target)`` (what its ``ModelTrainer`` calls per
  batch, which also computes the gradient norm), Adam with weight decay as its MBPO configs.
* **SAC update**: one SAC gradient step on a batch of 256 (2 Qs + targets, tanh Gaussian actor,
  automatic entropy, target update every step). Ours: :meth:`Mbpo.sac_step` on a loop batch, mixing
  ``real_ratio`` real and model-buffer transitions as in training; mbrl-lib: the bundled
  ``pytorch_sac_pranz24.SAC.update_parameters`` sampling its own ``ReplayBuffer`` (as its MBPO
  does), ``target_update_interval=1``.

Configurations: the paper's Hand sizes (obs 68, action 20; SAC width 512, model width 400, Table 3)
and its DMC sizes (cheetah-run: obs 17, action 6; 256 / 200). mbrl-lib must be importable
(``pip install --no-deps mbrl termcolor`` into an environment that has torch); without it only our
numbers are printed, with the reason.

    OMP_NUM_THREADS=1 python benchmarks/speed/mbpo_speed.py [--threads 1] [--json out.json]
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
def ours_model_step(obs_dim, act_dim, width):
    model = GaussianEnsemble(obs_dim + act_dim, 1 + obs_dim, ensemble_size=ENSEMBLE, num_elites=5, hidden=width,
                             layers=LAYERS)
    x = torch.randn(ENSEMBLE, MODEL_BATCH, obs_dim + act_dim)
    y = torch.randn(ENSEMBLE, MODEL_BATCH, 1 + obs_dim)

    def step():
        loss = model.loss(x, y)
        model.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        model.optimizer.step()
        float(loss.detach())
    return step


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None, help="also write the table as JSON here")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    try:
        import mbrl  # noqa: F401
        have_mbrl, why = True, f"mbrl {mbrl.__version__}"
    except ImportError as e:
        have_mbrl, why = False, f"mbrl-lib not importable ({e})"
    rows = []
    for name, (obs, act, sac_w, model_w) in CONFIGS.items():
        for what, ours, theirs, width in (("model step (E=7, B=256)", ours_model_step, mbrl_model_step, model_w),
                                          ("SAC update (B=256)", ours_sac_step, mbrl_sac_step, sac_w)):
            fns = {"ours": ours(obs, act, width)}
            if have_mbrl:
                fns["mbrl-lib"] = theirs(obs, act, width)
            for fn in fns.values():
                timed(fn, a.warmup)
            times = {k: [] for k in fns}
            for _ in range(a.repeats):  # interleaved, so that load on the machine hits both alike
                for k, fn in fns.items():
                    times[k].append(timed(fn, a.iters))
            med = {k: 1e3 * statistics.median(v) for k, v in times.items()}
            rows.append({"config": name, "what": what, **{f"{k}_ms": v for k, v in med.items()}})
            ratio = f"{med['mbrl-lib'] / med['ours']:.2f}" if have_mbrl else "-"
            print(f"| {name} | {what} | {med['ours']:.2f} | {med.get('mbrl-lib', float('nan')):.2f} | {ratio} |",
                  flush=True)
    print(f"(ms per call, median of {a.repeats} x {a.iters}; torch {torch.__version__}, {a.threads} thread(s); {why})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "threads": a.threads, "torch": torch.__version__, "mbrl": why}, f, indent=1)


if __name__ == "__main__":
    main()
