#!/usr/bin/env python
"""Evaluate a trained run: its newest intact checkpoint, ``episodes`` greedy episodes.

    python benchmarks/evaluate.py run_dir=runs/dreamer/hand-pixel/default episodes=10
    python benchmarks/evaluate.py run_dir=<dir> episodes=10 out=eval/hand.json video=true device=cpu

The agent is built as the run built it (``run_dir/config.yaml``) and loaded read-only
(:mod:`dreamsmooth.backends.common.eval_only`). Printed, and written to ``out`` (a ``.json``
file) when given: the metrics the run logs at its evaluations, under the same names (``eval/return``,
``eval/score``, ``eval/rate/all``, ... of :mod:`dreamsmooth.backends.common.metrics`), plus the
checkpoint's ``agent_steps``, ``env_steps`` and ``updates``. With ``out``, the reward curves go to
``<out without .json>_curves/`` and, with ``video=true``, the first episode's GIF to
``<out without .json>.gif``. Nothing is written into the run dir, and no run lock is taken: a run
that is training can be evaluated beside it. The eval env is the training loop's: in a worker
process of its own for a run trained with ``env.workers`` >= 1 (and ``env.eval_worker``), in this
process otherwise and for a video of the env's ``render_rgb()``.

Keys: ``run_dir`` (required), ``episodes`` (default: the run's ``eval_episodes``), ``out``,
``video`` (``true``/``false``, default false; needs ``out``), ``device`` (default: the run's).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import sys

KEYS = ("run_dir", "episodes", "out", "video", "device")


def parse_args(argv: list[str], keys, required=("run_dir",)) -> dict[str, str]:
    """``key=value`` arguments; ``SystemExit`` naming an unknown or missing key."""
    args = {}
    for a in argv:
        key, eq, value = a.partition("=")
        if not eq or key not in keys:
            raise SystemExit(f"{pathlib.Path(sys.argv[0]).name}: expected key=value with key in {', '.join(keys)}, "
                             f"got {a!r}")
        args[key] = value
    missing = [k for k in required if not args.get(k)]
    if missing:
        raise SystemExit(f"{pathlib.Path(sys.argv[0]).name}: {missing[0]}=<...> is required")
    return args


def positive_int(key: str, value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise SystemExit(f"{key}: must be an integer >= 1, got {value!r}")
    return n


def boolean(key: str, value: str) -> bool:
    if value.lower() not in ("true", "false"):
        raise SystemExit(f"{key}: expected true or false, got {value!r}")
    return value.lower() == "true"


def evaluate_run(run_dir, episodes: int | None = None, out=None, video: bool = False,
                 device: str | None = None) -> dict[str, float]:
    """Evaluate ``run_dir`` (module docstring); returns the metrics."""
    from dreamsmooth.backends.common import eval_only, video as video_lib

    out = pathlib.Path(out) if out else None
    if out is not None and out.suffix != ".json":
        raise SystemExit(f"out: expected a .json file, got {str(out)!r}")
    if video and out is None:
        raise SystemExit("video=true needs out=<file.json> (the GIF is written beside it)")
    run_dir = pathlib.Path(run_dir)
    if out is not None and run_dir.resolve() in out.resolve().parents:
        first = out.resolve().relative_to(run_dir.resolve()).parts[0]
        if first.startswith(("checkpoint", "replay_log")) or first == "metrics.csv":
            raise SystemExit(f"out: {out} is inside the run's checkpoints or replay; write it elsewhere")
    trained = eval_only.load_trained(run_dir, device=device, video="true" if video else "false")
    try:
        n = int(episodes) if episodes is not None else trained.run.eval_episodes
        frames = []
        curves = None
        if out is not None:
            curves = out.with_name(out.stem + "_curves")
        result = eval_only.evaluate_trained(trained, n, out_dir=curves, on_video=frames.append if video else None)
    finally:
        trained.close()
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        record = {"run_dir": str(run_dir), "episodes": n, "metrics": result}
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(record, indent=2) + "\n")
        os.replace(tmp, out)
        if frames:
            gif = out.with_suffix(".gif")
            gif.write_bytes(video_lib.encode_gif(video_lib.to_hwc(frames[0])))
    return result


def format_metrics(result: dict[str, float]) -> str:
    width = max(map(len, result))
    return "\n".join(f"{k:<{width}}  {v:.6g}" if math.isfinite(v) else f"{k:<{width}}  {v}"
                     for k, v in sorted(result.items()))


def main(argv: list[str]) -> dict[str, float]:
    args = parse_args(argv, KEYS)
    result = evaluate_run(args["run_dir"], positive_int("episodes", args["episodes"]) if "episodes" in args else None,
                          out=args.get("out"), video=boolean("video", args.get("video", "false")),
                          device=args.get("device"))
    print(f"evaluate: {args['run_dir']} at agent step {int(result['agent_steps'])}")
    print(format_metrics(result))
    if args.get("out"):
        print(f"written to {args['out']}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
