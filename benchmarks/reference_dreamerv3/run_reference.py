"""Run the reference DreamerV3 (danijar/dreamerv3 1.5.0, JAX) on proprio DMC with our tiny-matched config.

Runs in its own venv (refvenv, see setup_refvenv.sh), not the project's:

    refvenv/bin/python benchmarks/reference_dreamerv3/run_reference.py \
        --task cartpole_balance --seed 0 --out benchmarks/results/dreamer_vs_reference/reference/cartpole-balance/seed0

Config: the reference's ``defaults`` + ``dmc_proprio`` blocks, then ``tiny`` from tiny.yaml, then any
``--key value`` flags the reference's own flag parser understands (``--run.steps 4000``,
``--run.train_ratio 128``, ...).

The loop is the reference's ``embodied.run.train_eval`` (1.5.0), copied so that it can
- write ``eval.csv`` (agent_step, env_frames, updates, wall_s, eval_return = mean over ``run.eval_eps``
  episodes of the reference's eval policy, which *samples* the actor; eval_return_greedy = the actor's
  mode, as our loop's greedy eval, when ``--greedy_eval 1``) every ``run.eval_every`` agent steps and
  at the end (the reference never evaluates after its last chunk);
- write ``train.csv`` (one row per training episode) and ``timing.json`` (seconds per update,
  per policy step, per env step, env frames per second);
- fix 1.5.0's action-repeat wrapper (danijar/dreamerv3 PR #67, ``--fix_action_repeat 0`` to keep the
  bug: from the second episode on it repeats every action once, so episodes get 1000 agent steps);
- keep the replay in memory only (the reference's ``train.py`` streams it to ``logdir/replay``) and
  skip checkpoints and ``agent.report`` (open-loop video predictions; nothing here uses them).
Unchanged: the prefill with a uniform random policy until the replay holds ``max(batch_steps,
run.train_fill)`` sequences (those steps count towards ``run.steps`` and the train ratio, as in the
reference), ``embodied.when.Ratio(train_ratio / batch_steps)`` updates after every policy step, the
carried train state (``--carry_state 0``: every batch from ``train_initial`` instead, an addition
for the comparison with ours at ``algo.carry_state=false``), the 100-step driver chunks, the replay (``embodied.replay.Uniform``, sampler
seed 0 as in the reference's ``make_replay``), the env wrappers (``train.wrap_env``). The DMC env is
built with ``render=False`` (proprio only: the reference renders a 64x64 image every step otherwise).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pathlib
import sys
import time

# One CPU thread for XLA (set before jax is imported).
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")  # not used: render=False
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import warnings

warnings.filterwarnings("ignore", ".*box bound precision lowered.*")
warnings.filterwarnings("ignore", ".*using stateful random seeds*")
warnings.filterwarnings("ignore", ".*is a deprecated alias for.*")
warnings.filterwarnings("ignore", ".*truncated to dtype int32.*")

import dreamerv3  # noqa: E402  (puts dreamerv3/ on sys.path, so `embodied` is importable top-level)
import embodied  # noqa: E402
import numpy as np  # noqa: E402
import ruamel.yaml as yaml  # noqa: E402
from dreamerv3 import agent as agt  # noqa: E402
from dreamerv3 import ninjax as nj  # noqa: E402
from dreamerv3.train import wrap_env  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent


def patch_greedy_policy():
    """Add a ``mode='greedy'`` to the reference policy: the actor's mode instead of a sample."""
    import jax.numpy as jnp

    inner = agt.Agent.inner
    orig = inner.policy

    def policy(self, obs, state, mode="train"):
        if mode != "greedy":
            return orig(self, obs, state, mode)
        obs = self.preprocess(obs)
        (prev_latent, prev_action), task_state, expl_state = state
        embed = self.wm.encoder(obs)
        latent, _ = self.wm.rssm.obs_step(prev_latent, prev_action, embed, obs["is_first"])
        self.expl_behavior.policy(latent, expl_state)
        task_outs, task_state = self.task_behavior.policy(latent, task_state)
        _, expl_state = self.expl_behavior.policy(latent, expl_state)
        outs = task_outs
        outs["action"] = outs["action"].mode()
        outs["log_entropy"] = jnp.zeros(outs["action"].shape[:1])
        state = ((latent, outs["action"]), task_state, expl_state)
        return outs, state

    inner.policy = policy


def patch_action_repeat():
    """danijar/dreamerv3 PR #67 (commit 8fa35f8, June 2023, by vint-1, the DreamSmooth author):
    1.5.0's ``ActionRepeat`` sets ``_done`` at an episode's last step and never clears it (the reset
    path returns early), so from the second episode on every action is applied once: action repeat 1
    and 1000-step episodes. The fixed wrapper is the one in the DreamSmooth code release."""
    import numpy as np
    from embodied.core import wrappers

    def step(self, action):
        if action["reset"]:
            return self.env.step(action)
        reward = 0.0
        for _ in range(self._repeat):
            obs = self.env.step(action)
            reward += obs["reward"]
            if obs["is_last"] or obs["is_terminal"]:
                break
        obs["reward"] = np.float32(reward)
        return obs

    wrappers.ActionRepeat.step = step


def make_config(argv):
    parsed, other = embodied.Flags(configs=["defaults", "dmc_proprio", "tiny"]).parse_known(argv)
    blocks = dict(agt.Agent.configs)
    blocks.update(yaml.YAML(typ="safe").load((HERE / "tiny.yaml").read_text()))
    config = embodied.Config(blocks["defaults"])
    for name in parsed.configs:
        if name != "defaults":
            config = config.update(blocks[name])
    config = embodied.Flags(config).parse(other)
    return config


def make_env(config, seed, render=False):
    """The DMC env of ``config.task`` in the reference's wrappers; ``render=True`` adds the 64 x 64
    ``image`` observation (the same-weights pixel check; the learning runs are proprio only)."""
    from embodied.envs.dmc import DMC

    suite, task = config.task.split("_", 1)
    assert suite == "dmc", config.task
    kw = dict(config.env.dmc)
    env = DMC(task, repeat=kw["repeat"], size=tuple(kw["size"]), camera=kw["camera"], render=render)
    if seed is not None:  # dm_control suite.load(domain, task) draws its own seed; fix it per run
        env._dmenv.task._random = np.random.RandomState(seed)
    env = wrap_env(env, config)
    return embodied.BatchEnv([env], parallel=False)


class Timed:
    def __init__(self):
        self.times, self.first = [], None

    def add(self, dt):
        if self.first is None:
            self.first = dt  # includes jit compilation
        else:
            self.times.append(dt)

    def mean(self):
        return float(np.mean(self.times)) if self.times else float("nan")

    def median(self):
        return float(np.median(self.times)) if self.times else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="cartpole_balance", help="dmc task, reference spelling (cartpole_balance)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="folder for eval.csv, train.csv, timing.json, config.yaml")
    ap.add_argument("--greedy_eval", type=int, default=1, help="also evaluate the actor's mode (our eval)")
    ap.add_argument("--fix_action_repeat", type=int, default=1, help="apply danijar/dreamerv3 PR #67 (0: 1.5.0 as released)")
    ap.add_argument("--carry_state", type=int, default=1,
                    help="1: each batch starts from the previous batch's last state (the reference); 0: from the "
                         "initial state (the agent's train_initial, as ours with algo.carry_state=false)")
    args, rest = ap.parse_known_args()
    argv = ["--task", f"dmc_{args.task}", "--seed", str(args.seed), *rest]
    config = make_config(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config.save(out / "config.yaml")
    print(config)
    if args.greedy_eval:
        patch_greedy_policy()
    if args.fix_action_repeat:
        patch_action_repeat()

    run = config.run
    batch_steps = config.batch_size * config.batch_length
    repeat = config.env.dmc.repeat
    step = embodied.Counter()
    logger = embodied.Logger(step, [
        embodied.logger.TerminalOutput(config.filter),
        embodied.logger.JSONLOutput(out, "metrics.jsonl"),
    ], repeat)

    env = make_env(config, args.seed)
    eval_env = make_env(config, args.seed + 10_000)
    replay = embodied.replay.Uniform(config.batch_length, config.replay_size, None, online=config.replay_online)
    agent = agt.Agent(env.obs_space, env.act_space, step, config)

    should_train = embodied.when.Ratio(run.train_ratio / batch_steps)
    should_log = embodied.when.Clock(run.log_every)
    updates = embodied.Counter()
    metrics = embodied.Metrics()
    t_train, t_data, t_policy = Timed(), Timed(), Timed()
    t_env = Timed()
    t0 = time.time()

    # env step timing: wrap the BatchEnv's step
    env_step = env.step

    def timed_step(action):
        s = time.perf_counter()
        o = env_step(action)
        t_env.add(time.perf_counter() - s)
        return o

    env.step = timed_step

    train_f = open(out / "train.csv", "w", newline="")
    train_w = csv.writer(train_f)
    train_w.writerow(["agent_step", "env_frames", "updates", "wall_s", "return", "length"])

    def per_train_episode(ep, worker):
        score = float(ep["reward"].astype(np.float64).sum())
        length = len(ep["reward"]) - 1
        train_w.writerow([int(step), int(step) * repeat, int(updates), round(time.time() - t0, 2), score, length])
        train_f.flush()
        logger.add({"length": length, "score": score}, prefix="episode")

    driver_train = embodied.Driver(env)
    driver_train.on_episode(per_train_episode)
    driver_train.on_step(lambda tran, _: step.increment())
    driver_train.on_step(replay.add)

    eval_scores = []
    driver_eval = embodied.Driver(eval_env)
    driver_eval.on_episode(lambda ep, worker: eval_scores.append(float(ep["reward"].astype(np.float64).sum())))

    random_agent = embodied.RandomAgent(env.act_space)
    print("Prefill train dataset.")
    while len(replay) < max(batch_steps, run.train_fill):
        driver_train(random_agent.policy, steps=100)
    logger.write()
    print(f"Prefill done: {int(step)} random agent steps, {len(replay)} replay sequences.", flush=True)

    dataset = agent.dataset(replay.dataset)
    state = [None]
    batch = [None]

    def train_step(tran, worker):
        for _ in range(should_train(step)):
            s = time.perf_counter()
            batch[0] = next(dataset)
            t_data.add(time.perf_counter() - s)
            s = time.perf_counter()
            outs, state[0], mets = agent.train(batch[0], state[0] if args.carry_state else None)
            # agent.train returns device arrays for the carry: block so the time is the update's
            import jax
            jax.block_until_ready(state[0])
            t_train.add(time.perf_counter() - s)
            metrics.add(mets, prefix="train")
            updates.increment()
        if should_log(step):
            logger.add(metrics.result())
            logger.add({"update_s": t_train.mean(), "data_s": t_data.mean(), "policy_s": t_policy.mean(), "env_step_s": t_env.mean(), "updates": int(updates)}, prefix="timer")
            logger.write(fps=True)

    driver_train.on_step(train_step)

    def policy_train(*a):
        s = time.perf_counter()
        r = agent.policy(*a, mode="train")
        t_policy.add(time.perf_counter() - s)
        return r

    eval_f = open(out / "eval.csv", "w", newline="")
    eval_w = csv.writer(eval_f)
    eval_w.writerow(["agent_step", "env_frames", "updates", "wall_s", "eval_return", "eval_return_std", "eval_episodes", "eval_return_greedy", "eval_return_greedy_std"])

    eval_time = [0.0]
    last_eval = [-1]

    def evaluate():
        s0 = time.time()
        last_eval[0] = int(step)
        row = {}
        for mode in ["eval", "greedy"] if args.greedy_eval else ["eval"]:
            eval_scores.clear()
            driver_eval.reset()
            driver_eval(lambda *a: agent.policy(*a, mode=mode), episodes=max(len(eval_env), run.eval_eps))
            row[mode] = (float(np.mean(eval_scores)), float(np.std(eval_scores)), len(eval_scores))
        g = row.get("greedy", (float("nan"), float("nan"), 0))
        eval_w.writerow([int(step), int(step) * repeat, int(updates), round(time.time() - t0, 2), *row["eval"], g[0], g[1]])
        eval_f.flush()
        logger.add({"score": row["eval"][0], "score_greedy": g[0]}, prefix="eval_episode")
        eval_time[0] += time.time() - s0
        print(f"Eval at agent step {int(step)}: sampled {row['eval'][0]:.1f}, greedy {g[0]:.1f} ({time.time() - s0:.1f} s)", flush=True)

    print("Start training loop.")
    next_eval = run.eval_every if run.eval_every else float("inf")
    if run.eval_initial:
        evaluate()
    t_loop = time.time()
    step_loop = int(step)
    while step < run.steps:
        driver_train(policy_train, steps=100)
        if int(step) >= next_eval:
            evaluate()
            while next_eval <= int(step):
                next_eval += run.eval_every
    if last_eval[0] != int(step):
        evaluate()
    loop_s = time.time() - t_loop - eval_time[0]
    logger.add(metrics.result())
    logger.write()
    timing = {
        "agent_steps": int(step), "env_frames": int(step) * repeat, "updates": int(updates),
        "wall_s_total": round(time.time() - t0, 2),
        "wall_s_train_loop": round(loop_s, 2),
        "wall_s_eval": round(eval_time[0], 2),
        "agent_steps_per_s_train_loop": (int(step) - step_loop) / loop_s,
        "env_frames_per_s_train_loop": (int(step) - step_loop) * repeat / loop_s,
        "agent_steps_per_s_train_loop_excl_first_update_and_policy_call": (int(step) - step_loop) / (loop_s - (t_train.first or 0) - (t_policy.first or 0)),
        "update_s_mean": t_train.mean(), "update_s_median": t_train.median(), "update_s_first_incl_compile": t_train.first,
        "data_s_mean": t_data.mean(), "policy_s_mean": t_policy.mean(), "env_step_s_mean": t_env.mean(),
        "policy_s_first_incl_compile": t_policy.first,
        "threads": {k: os.environ.get(k) for k in ("XLA_FLAGS", "OMP_NUM_THREADS")},
        "affinity": sorted(os.sched_getaffinity(0)),
        "note": "train loop = after prefill, eval episodes excluded; update_s excludes the first (compiling) update",
    }
    (out / "timing.json").write_text(json.dumps(timing, indent=1))
    print(json.dumps(timing, indent=1))
    train_f.close()
    eval_f.close()


if __name__ == "__main__":
    main()
