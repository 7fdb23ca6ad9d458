"""One GPU check of every backend: the paper preset's update speed, memory and env throughput.

    python benchmarks/speed/gpu_check.py [--out gpu_check.json] [--updates 300] [--env dmc-cheetah-run]
    python benchmarks/speed/gpu_check.py --dry-run      # without a GPU: the same steps, tiny, on the CPU

For each backend of :mod:`dreamsmooth.backends.registry`, on CUDA:

1. builds the agent of ``algo.preset=paper`` through the registry for ``--env`` (the harness's own
   config, composed from ``benchmarks/conf``), with the paper's precision (DreamerV3: ``precision:
   auto``, bfloat16 autocast on a GPU with native bfloat16; the other backends train in float32, as
   their papers' code does);
2. feeds it windows of random transitions of the replay's shapes (observations, actions, rewards
   drawn from the env's specs; :func:`~dreamsmooth.backends.common.replay.transitions` builds the
   batch as the loop does; an agent with an ``observe`` hook gets them there too, as the loop
   gives it every written step) and times ``--updates`` updates after ``--warmup``, synchronising
   the device: updates/s and ms per update, and ``torch.cuda.max_memory_allocated`` (peak GPU
   memory). MBPO: its first update fits the model and rolls it out (in the warmup); the timed
   updates are its SAC steps, since outside a loop its clock stands still (no refit is due);
3. runs ``benchmarks/run.py`` for ``--env-steps`` agent steps at the paper preset with
   ``env.workers=auto``, random steps cut to a few hundred so that most steps run at the preset's
   train ratio, and reads env steps/s (frames: agent steps x action repeat) from the last two rows
   of its ``metrics.csv``.

Then DreamerV3 at size L (``algo.size=L``, the Hand and RoboDesk runs' size): ms per update and
peak memory. Everything goes into one JSON (``--out``): ``device``, ``dry_run``, ``torch``,
``backends.<name>`` = {``updates_per_s``, ``update_ms``, ``peak_memory_mb``, ``precision``,
``batch_size``, ``length``, ``update_ratio``, ``env_steps_per_s``, ``env_workers``}, and
``dreamer_L`` = {``update_ms``, ``peak_memory_mb``, ``precision``}. A case that fails records
``error`` instead of its numbers, and the script exits non-zero.

``--dry-run`` (no GPU): the CPU, the ``tiny`` preset, 2 updates per backend (DreamerV3 L: tiny
training settings at size L's widths would take minutes on a CPU, so the tiny preset), a 300-step
harness run each; the same JSON keys, ``device: cpu`` and ``dry_run: true``. The slow test suite
runs it (tests/test_gpu_check.py). The numbers on a GPU come from running
``benchmarks/speed/gpu_check.sh`` on one.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import traceback

HERE = pathlib.Path(__file__).resolve().parent
BENCH = HERE.parent
sys.path.insert(0, str(BENCH))

#: the backend keys that set the random-policy steps before updates (shortened for the env-steps run)
WARMUP_KEYS = {"dreamer": {"prefill": 256}, "tdmpc": {"seed_steps": 256, "pretrain_updates": 16},
               "tdmpc2": {"seed_steps": 256, "pretrain_updates": 16}, "mbpo": {"learning_starts": 256}}


def compose(algo: str, env: str, device: str, preset: str, extra: list[str] = ()):
    """The harness config (benchmarks/conf) for ``algo`` on ``env``, as benchmarks/run.py composes it."""
    import run as run_mod
    from hydra import compose as hydra_compose, initialize_config_dir

    run_mod.isolate_config_store()
    overrides = [f"algo={algo}", f"algo.preset={preset}", f"env={env}", f"device={device}", "logger=csv", *extra]
    with initialize_config_dir(config_dir=str(run_mod.CONF_DIR), version_base="1.3", job_name="gpu_check"):
        return hydra_compose(config_name="config", overrides=overrides)


def random_batch(env, spec, device):
    """``[batch_size, length]`` transitions of random content with the replay's keys and shapes:
    ``length + 1`` entries per window as the replay stores them, through ``transitions``."""
    import torch
    from tensordict import TensorDict

    from dreamsmooth.backends.common.replay import RESET_KEY, transitions

    b, n = int(spec.batch_size), int(spec.length) + 1
    nxt = TensorDict({k: env.observation_spec[k].rand((b, n)) for k in spec.obs_keys}, batch_size=[b, n])
    reward = env.full_reward_spec.zero((b, n))
    for key in reward.keys(True, True):
        reward.set(key, torch.randn_like(reward.get(key).float()).to(reward.get(key).dtype))
    nxt.update(reward)
    nxt.set("reward_raw", reward.get("reward").clone())
    nxt.update(env.full_done_spec.zero((b, n)))
    window = TensorDict({"action": env.action_spec.rand((b, n)), "next": nxt,
                         "is_init": torch.zeros(b, n, 1, dtype=torch.bool),
                         RESET_KEY: torch.zeros(b, n, 1, dtype=torch.bool)}, batch_size=[b, n])
    return transitions(window, spec.obs_keys).to(device)


def sync(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_updates(algo: str, env_name: str, device_name: str, preset: str, updates: int, warmup: int,
                 extra: list[str] = ()) -> dict:
    """Build ``algo``'s agent through the registry and time ``updates`` updates on random batches."""
    import torch

    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common.config import RunConfig
    from dreamsmooth.backends.common.loop import make_env

    cfg = compose(algo, env_name, device_name, preset, extra)
    run = RunConfig.from_config(cfg)
    device = torch.device(device_name)
    env = make_env(run.env.name, run.env.make_options(), 0)
    try:
        agent = registry.build_agent(algo, run, env, device)
        batches = [random_batch(env, agent.spec, device) for _ in range(2)]
    finally:
        env.close()
    if getattr(agent, "observe", None) is not None:  # as the loop hands it every written step (MBPO's data)
        for batch in batches:
            agent.observe(batch.reshape(-1))
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    for i in range(warmup):
        agent.update(batches[i % 2])
    sync(device)
    start = time.perf_counter()
    for i in range(updates):
        agent.update(batches[i % 2])
    sync(device)
    seconds = (time.perf_counter() - start) / updates
    precision = getattr(getattr(agent, "cfg", None), "precision", None) or "float32"
    return {"updates_per_s": 1.0 / seconds, "update_ms": 1000.0 * seconds,
            "peak_memory_mb": torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None,
            "precision": str(precision), "batch_size": int(agent.spec.batch_size), "length": int(agent.spec.length),
            "update_ratio": float(agent.spec.update_ratio)}


def env_steps_per_s(algo: str, env_name: str, device_name: str, preset: str, steps: int, timeout: float) -> dict:
    """A ``steps``-agent-step harness run with ``env.workers=auto``; env steps per second between the
    last two rows of its metrics.csv (after the shortened random steps, at the preset's train ratio)."""
    warm = [f"algo.{k}={v}" for k, v in WARMUP_KEYS.get(algo, {}).items()]
    with tempfile.TemporaryDirectory(prefix="gpu_check_") as tmp:
        run_dir = pathlib.Path(tmp) / "run"
        cmd = [sys.executable, str(BENCH / "run.py"), f"algo={algo}", f"algo.preset={preset}", f"env={env_name}",
               f"device={device_name}", "env.workers=auto", f"steps={steps}", f"log_every={max(1, steps // 4)}",
               f"eval_every={10 * steps}", "eval_episodes=1", f"checkpoint_every={10 * steps}", "logger=csv",
               "progress=false", "plot=false", "video=false", "threads=1", *warm, f"hydra.run.dir={run_dir}"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=tmp)
        if proc.returncode != 0:
            raise RuntimeError(f"benchmarks/run.py exited {proc.returncode}: {proc.stderr[-1500:]}")
        with open(run_dir / "metrics.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get("env_steps") and r.get("wall_time_s")]
    if len(rows) < 2:
        raise RuntimeError(f"metrics.csv has {len(rows)} rows with env_steps and wall_time_s; need 2")
    a, b = rows[-2], rows[-1]
    frames = float(b["env_steps"]) - float(a["env_steps"])
    return {"env_steps_per_s": frames / (float(b["wall_time_s"]) - float(a["wall_time_s"])), "env_workers": "auto"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="gpu_check.json")
    parser.add_argument("--env", default="dmc-cheetah-run", help="env of every case (the paper's DMC setting)")
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--env-steps", type=int, default=2000, help="most agent steps of each harness run")
    parser.add_argument("--run-seconds", type=float, default=45.0,
                        help="the updates of each harness run are sized to take about this long (from the updates/s)")
    parser.add_argument("--backends", nargs="*", default=None, help="default: every registered backend")
    parser.add_argument("--dry-run", action="store_true", help="CPU, tiny preset, 2 updates: checks the script")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per harness run")
    args = parser.parse_args(argv)

    import torch

    from dreamsmooth.backends import registry

    if args.dry_run:
        device, preset, updates, warmup, steps = "cpu", "tiny", 2, 1, 300
    else:
        if not torch.cuda.is_available():
            parser.error("no CUDA device: run with --dry-run (CPU), or on a machine with a GPU")
        device, preset, updates, warmup, steps = "cuda", "paper", args.updates, args.warmup, args.env_steps
    torch.set_num_threads(max(1, min(4, os.cpu_count() or 1)))
    report = {"device": torch.cuda.get_device_name(0) if device == "cuda" else "cpu", "dry_run": bool(args.dry_run),
              "torch": torch.__version__, "env": args.env, "preset": preset, "updates": updates, "backends": {}}
    failed = False
    for algo in args.backends or registry.names():
        entry = {}
        try:
            entry.update(time_updates(algo, args.env, device, preset, updates, warmup))
            # past the shortened random steps, as many steps as the updates fit in --run-seconds
            fit = int(args.run_seconds * entry["updates_per_s"] / max(entry["update_ratio"], 1e-9))
            run_steps = steps if args.dry_run else 256 + max(200, min(steps, fit))
            entry.update(env_steps_per_s(algo, args.env, device, preset, run_steps, args.timeout))
            entry["env_run_agent_steps"] = run_steps
        except Exception as e:  # noqa: BLE001 - one backend's failure is recorded; the others still run
            failed = True
            entry["error"] = f"{type(e).__name__}: {e}"
            traceback.print_exc()
        report["backends"][algo] = entry
        print(f"{algo}: " + json.dumps(entry), flush=True)
    try:
        size = [] if args.dry_run else ["algo.size=L"]
        big = time_updates("dreamer", args.env, device, preset, max(2, updates // 10), warmup, size)
        report["dreamer_L"] = {k: big[k] for k in ("update_ms", "peak_memory_mb", "precision")}
    except Exception as e:  # noqa: BLE001
        failed = True
        report["dreamer_L"] = {"error": f"{type(e).__name__}: {e}"}
        traceback.print_exc()
    print("dreamer_L: " + json.dumps(report["dreamer_L"]), flush=True)
    pathlib.Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
