"""The reference half of the same-weights comparison: the reference DreamerV3 (1.5.0, JAX)
trained for ``--updates`` updates on fixed batches of real DMC data, with every random draw replaced
by its mode, so that the run is deterministic and ours can repeat it from the same weights.

    refvenv/bin/python benchmarks/reference_dreamerv3/same_weights_reference.py \
        --task cartpole_swingup --out benchmarks/results/dreamer_vs_reference/same_weights/reference

Writes to ``--out``:
- ``data.npz``: ``--steps`` agent steps of the env under a uniform random policy (the reference's
  keys: position, velocity, ... [N, D], with ``--pixels 1`` also image [N, 64, 64, 3] uint8; reward, is_first, is_last, is_terminal [N]; ``action`` [N, A]
  the action taken *at* step t), and ``starts`` [updates, batch_size]: the first index of every window;
- ``params_init.npz`` / ``params_after1.npz`` / ``params_final.npz``: the reference's parameters
  (``/`` in names replaced by ``.``) before training, after the first and after the last update;
- ``metrics.jsonl``: the reference's training metrics of every update (``jax.metrics_every 1``);
- ``config.yaml``.

Determinism: the RSSM's categorical samples (``OneHotDist.sample``) become the one-hot of the mode
with the same straight-through gradient (``+ probs - sg(probs)``), and the actor's Normal sample
becomes its mean ``tanh(out)`` (gradient through the mean). Nothing else is changed: the agent, its
losses, optimisers, return normalisation and slow critic run as in a training run. Windows are
``batch_length`` steps that neither start at nor contain an episode's first step (and whose step
before is of the same episode), so that the torchrl layout of ours sees the same transitions (see
benchmarks/investigations/dreamer_same_weights.py). Config: as run_reference.py (``defaults`` + ``dmc_proprio`` +
``tiny``), then the flags (default ``--run.train_ratio 128``: today's tiny; the ratio does not enter
here, only the batches do).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import run_reference as rr  # noqa: E402  (sets the XLA / OMP environment before jax is imported)

import embodied  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from dreamerv3 import agent as agt  # noqa: E402
from dreamerv3 import jaxutils, nets  # noqa: E402

sg = jax.lax.stop_gradient


def patch_modes():
    """Replace the two random draws of a training update by their modes (see the module docstring)."""

    def onehot_mode_sample(self, sample_shape=(), seed=None):
        shape = tuple(int(x) for x in np.atleast_1d(np.asarray(sample_shape))) if np.size(sample_shape) else ()
        mode = sg(jnp.broadcast_to(self.mode(), shape + tuple(self.mode().shape)))
        probs = self._pad(self.probs_parameter(), mode.shape)
        return mode + (probs - sg(probs)).astype(mode.dtype)

    jaxutils.OneHotDist.sample = onehot_mode_sample
    inner = nets.Dist.inner

    def dist_inner(self, inputs):
        dist = inner(self, inputs)
        if self._dist == "normal":
            dist.sample = lambda sample_shape=(), seed=None: dist.mode()
        return dist

    nets.Dist.inner = dist_inner


def collect(env, steps: int, seed: int) -> dict[str, np.ndarray]:
    """``steps`` steps of a uniform random policy in the reference's env wrappers, reference layout."""
    rng = np.random.default_rng(seed)
    act_space = env.act_space["action"]
    rows, reset = [], True
    for _ in range(steps):
        if act_space.discrete:  # --discretize: one-hot [dims, bins], a uniform bin per dim
            action = np.eye(act_space.shape[-1], dtype=np.float32)[rng.integers(0, act_space.shape[-1], act_space.shape[:-1])][None]
        else:
            action = rng.uniform(-1, 1, (1, *act_space.shape)).astype(np.float32)
        obs = env.step({"action": action, "reset": np.array([reset])})
        obs = {k: v[0] for k, v in obs.items() if not k.startswith("log_")}
        obs["action"] = action[0]  # the action taken at this step (sent with the next env.step)
        rows.append(obs)
        reset = bool(obs["is_last"])
    return {k: np.stack([r[k] for r in rows]) for k in rows[0]}


def window_starts(data: dict, length: int, count: int, batch: int, seed: int) -> np.ndarray:
    """[count, batch] window starts s: steps s-1 .. s+length-1 lie in one episode, none is its first."""
    first = data["is_first"].astype(bool)
    n = len(first)
    ok = []
    for s in range(1, n - length + 1):
        if not first[s - 1: s + length].any() and not data["is_last"][s - 1: s + length - 1].any():
            ok.append(s)
    rng = np.random.default_rng(seed)
    return rng.choice(np.array(ok), size=(count, batch))


def params_of(varibs) -> dict[str, np.ndarray]:
    """The trainable parameters (no optimiser state, counters or return-norm statistics)."""
    skip = ("_opt/", "/retnorm_", "/updates/")
    return {k.replace("/", "."): np.asarray(v) for k, v in varibs.items()
            if hasattr(v, "shape") and not any(s in k for s in skip)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="cartpole_swingup")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=3000, help="env steps of random data")
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--reward_scale", type=float, default=1.0,
                    help="multiply the collected rewards (e.g. 30: lambda-returns whose 5-95 percentile range exceeds 1, "
                         "so that the return normalisation's scale is exercised)")
    ap.add_argument("--pixels", type=int, default=0,
                    help="1: 64 x 64 image observations (the reference's dmc_vision block instead of dmc_proprio)")
    ap.add_argument("--discretize", type=int, default=0,
                    help="N > 0: the reference's DiscretizeAction wrapper (N bins per action dim, one-hot): "
                         "discrete actions, so the onehot actor and its REINFORCE gradient are compared")
    ap.add_argument("--out", required=True)
    args, rest = ap.parse_known_args()
    argv = ["--task", f"dmc_{args.task}", "--seed", str(args.seed), "--run.train_ratio", "128",
            "--jax.metrics_every", "1", *rest]
    if args.discretize:
        argv += ["--wrapper.discretize", str(args.discretize)]
    if args.pixels:
        argv = ["--configs", "defaults", "dmc_vision", "tiny", *argv]
    config = rr.make_config(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config.save(out / "config.yaml")
    rr.patch_action_repeat()
    patch_modes()

    env = rr.make_env(config, args.seed, render=bool(args.pixels))
    data = collect(env, args.steps, args.seed)
    data["reward"] = (data["reward"] * args.reward_scale).astype(data["reward"].dtype)
    starts = window_starts(data, config.batch_length, args.updates, config.batch_size, args.seed)
    np.savez(out / "data.npz", starts=starts, **data)

    agent = agt.Agent(env.obs_space, env.act_space, embodied.Counter(), config)
    np.savez(out / "params_init.npz", **params_of(agent.varibs))
    keys = [k for k in data if k != "action"] + ["action"]
    with open(out / "metrics.jsonl", "w") as f:
        for i, rows in enumerate(starts):
            batch = {k: np.stack([data[k][s: s + config.batch_length] for s in rows]) for k in keys}
            batch = agent._convert_inps(batch, agent.train_devices)
            _, _, mets = agent.train(batch, None)  # carry_state 0: every batch from train_initial
            mets = {k: float(np.asarray(v)) for k, v in mets.items() if np.asarray(v).size == 1}
            f.write(json.dumps({"update": i + 1, **mets}) + "\n")
            if i == 0:
                np.savez(out / "params_after1.npz", **params_of(agent.varibs))
            if (i + 1) % 50 == 0:
                print(f"update {i + 1}: model loss {mets['train/model_loss_mean'] if 'train/model_loss_mean' in mets else mets.get('model_loss_mean')}", flush=True)
    np.savez(out / "params_final.npz", **params_of(agent.varibs))


if __name__ == "__main__":
    main()
