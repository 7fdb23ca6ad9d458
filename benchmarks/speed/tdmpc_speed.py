#!/usr/bin/env python
"""TD-MPC (2022, ``tdmpc``) and TD-MPC2 (``tdmpc2``) speed on the machine it runs on, side by side:
updates/s and planning steps/s, tiny and paper sizes.

    python benchmarks/speed/tdmpc_speed.py                       # both algos x presets x obs, 1 thread
    python benchmarks/speed/tdmpc_speed.py --algos tdmpc --presets tiny --obs state --out speed.json

For each algorithm, preset (``tiny``, ``paper``) and observation type (``state``: a 24-dim vector,
``pixels``: uint8 [3, 64, 64]; TD-MPC stacks 3 of them), with a 6-dim action, this builds the
backend's networks, learner and planner as ``train`` does (presets.resolve with a 1000-step
episode) and times, after warm-up, the median of:

* ``update``: one full update (model + policy + target network) on a random batch of the
  preset's ``batch_size`` windows of ``horizon`` steps;
* ``plan``: one planning step for one env (the collector's case); TD-MPC at its full horizon
  (the end of its horizon schedule);
* ``plan x4``: one planning step for 4 envs at once with the batched planner, and the same 4 envs
  planned one after the other (TD-MPC2: torchrl's ``TdMpc2Planner``, which loops over envs in
  Python; TD-MPC: our planner called once per env); ``loop/batched`` is their ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import TdMpc2Planner

from dreamsmooth.backends.common.agent import LoopClock
from dreamsmooth.backends.tdmpc import presets as tdmpc_presets
from dreamsmooth.backends.tdmpc.agent import TdMpc
from dreamsmooth.backends.tdmpc2.learner import TdMpc2Learner
from dreamsmooth.backends.tdmpc2.model import build_networks
from dreamsmooth.backends.tdmpc2.planner import BatchedTdMpc2Planner
from dreamsmooth.backends.tdmpc2.presets import planner_iterations_arg, resolve

OBS_DIM, ACT_DIM = 24, 6


def _median_time(fn, reps: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def build(preset: str, pixels: bool):
    p = resolve({"preset": preset}, pixels=pixels, episode_length=1000)
    nets = build_networks(
        pixels=pixels, obs_dim=None if pixels else OBS_DIM, action_dim=ACT_DIM,
        latent_dim=p.latent_dim, mlp_dim=p.mlp_dim, enc_dim=p.enc_dim,
        num_enc_layers=p.num_enc_layers, num_channels=p.num_channels, num_q=p.num_q,
        num_bins=p.num_bins, vmin=p.vmin, vmax=p.vmax, dropout=p.dropout,
        simnorm_dim=p.simnorm_dim, log_std_min=p.log_std_min, log_std_max=p.log_std_max)
    plan_kw = dict(horizon=p.horizon, discount=p.discount, num_samples=p.num_samples,
                   num_elites=p.num_elites, num_pi_trajs=p.num_pi_trajs,
                   iterations=planner_iterations_arg(p, ACT_DIM), min_std=p.min_std,
                   max_std=p.max_std,
                   temperature=p.temperature, action_dim=ACT_DIM)
    learner = TdMpc2Learner(
        nets, horizon=p.horizon, discount=p.discount, rho=p.rho,
        consistency_coef=p.consistency_coef, reward_coef=p.reward_coef,
        value_coef=p.value_coef, entropy_coef=p.entropy_coef, lr=p.lr,
        enc_lr_scale=p.enc_lr_scale, grad_clip_norm=p.grad_clip_norm, tau=p.tau)
    return p, nets, learner, plan_kw


def obs_batch(pixels: bool, shape):
    if pixels:
        return {"pixels": torch.randint(0, 256, (*shape, 3, 64, 64), dtype=torch.uint8)}
    return {"observation": torch.randn(*shape, OBS_DIM)}


def run_tdmpc(preset: str, obs: str, reps: int) -> dict:
    """TD-MPC 2022 (``algo=tdmpc``): its agent as ``build_agent`` makes it."""
    pixels = obs == "pixels"
    p = tdmpc_presets.resolve({"preset": preset}, pixels=pixels, episode_length=1000)
    agent = TdMpc(p, pixels=pixels, obs_dim=None if pixels else OBS_DIM, action_dim=ACT_DIM, scale_actions=False,
                  device="cpu")
    agent.bind_clock(LoopClock(agent_steps=10**7))  # the schedules' end: full planning horizon, smallest std
    B, H, k = p.batch_size, p.horizon, agent.k
    o = (torch.randint(0, 256, (B, H + 1, 3 * k, 64, 64), dtype=torch.uint8) if pixels
         else torch.randn(B, H + 1, OBS_DIM))
    args = (o, torch.rand(B, H, ACT_DIM) * 2 - 1, torch.randn(B, H, 1), torch.zeros(B, H, 1), torch.ones(B))
    t_update = _median_time(lambda: agent.learner.update(*args), reps)

    def td(n):
        return TensorDict({**obs_batch(pixels, (n,)), "is_init": torch.ones(n, 1, dtype=torch.bool)}, [n])

    one, four = td(1), td(4)
    t_plan = _median_time(lambda: agent.act(one, None, True), reps)
    t_plan4 = _median_time(lambda: agent.act(four, None, True), reps)
    t_loop4 = _median_time(lambda: [agent.act(four[i:i + 1], None, True) for i in range(4)], reps)
    return {"algo": "tdmpc", "preset": preset, "obs": obs, "batch": B, "samples": p.num_samples + p.num_pi_trajs,
            "iterations": p.iterations, "update_s": t_update, "updates_per_s": 1 / t_update,
            "plan_s": t_plan, "plan_steps_per_s": 1 / t_plan, "plan4_batched_s": t_plan4, "plan4_loop_s": t_loop4}


def run_tdmpc2(preset: str, obs: str, reps: int) -> dict:
    """TD-MPC2 (``algo=tdmpc2``)."""
    pixels = obs == "pixels"
    p, nets, learner, plan_kw = build(preset, pixels)
    B, H = p.batch_size, p.horizon
    key = nets.observation_key
    if pixels:
        o = torch.randint(0, 256, (B, H + 1, 3 * 64 * 64), dtype=torch.uint8)
    else:
        o = torch.randn(B, H + 1, OBS_DIM)
    batch = TensorDict({key: o[:, :-1], "action": torch.rand(B, H, ACT_DIM) * 2 - 1,
                        "next": {key: o[:, 1:], "reward": torch.randn(B, H, 1),
                                 "terminated": torch.zeros(B, H, 1, dtype=torch.bool)}}, [B, H])
    t_update = _median_time(lambda: learner.update(batch), reps)

    ours = BatchedTdMpc2Planner(nets.world_model, nets.policy_prior, nets.q_ensemble, **plan_kw)
    theirs = TdMpc2Planner(nets.world_model, nets.policy_prior, nets.q_ensemble, **plan_kw)

    def td(n):
        return TensorDict({**obs_batch(pixels, (n,)), "is_init": torch.zeros(n, 1, dtype=torch.bool),
                           "_tdmpc2_prev_mean": torch.zeros(n, H, ACT_DIM)}, [n])

    one, four = td(1), td(4)
    with set_exploration_type(ExplorationType.RANDOM):
        t_plan = _median_time(lambda: ours(one.clone()), reps)
        t_plan4 = _median_time(lambda: ours(four.clone()), reps)
        t_plan4_torchrl = (None if pixels else  # torchrl's planner reshapes obs as vectors
                           _median_time(lambda: theirs(four.clone()), reps))
    return {
        "algo": "tdmpc2", "preset": preset, "obs": obs, "batch": B, "samples": p.num_samples,
        "iterations": ours.iterations, "update_s": t_update, "updates_per_s": 1 / t_update,
        "plan_s": t_plan, "plan_steps_per_s": 1 / t_plan,
        "plan4_batched_s": t_plan4, "plan4_loop_s": t_plan4_torchrl,
    }


RUNNERS = {"tdmpc": run_tdmpc, "tdmpc2": run_tdmpc2}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--algos", nargs="+", default=sorted(RUNNERS), choices=sorted(RUNNERS))
    ap.add_argument("--presets", nargs="+", default=["tiny", "paper"])
    ap.add_argument("--obs", nargs="+", default=["state", "pixels"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", default=None, help="write results as JSON here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    results = [RUNNERS[al](pr, ob, args.reps) for pr in args.presets for ob in args.obs for al in args.algos]
    print(f"torch {torch.__version__}, {args.threads} thread(s), median of {args.reps}")
    print("| algo | preset | obs | batch | samples x iters | update s | updates/s | plan s | plan steps/s"
          " | plan 4 envs: batched s | per-env loop s | loop/batched |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        loop = r["plan4_loop_s"]
        loop_s = "n/a (vectors only)" if loop is None else f"{loop:.3f}"
        ratio = "" if loop is None else f"{loop / r['plan4_batched_s']:.2f}x"
        print(f"| {r['algo']} | {r['preset']} | {r['obs']} | {r['batch']} | {r['samples']} x {r['iterations']} "
              f"| {r['update_s']:.3f} | {r['updates_per_s']:.1f} | {r['plan_s']:.3f} "
              f"| {r['plan_steps_per_s']:.1f} | {r['plan4_batched_s']:.3f} | {loop_s} | {ratio} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
