#!/usr/bin/env python
"""Write a demonstrations file (``algo.demos=<file.pt>``) from a run's episodes.

    python benchmarks/export_demos.py run_dir=<teacher run dir> out=demos/hand.pt                  # its replay
    python benchmarks/export_demos.py run_dir=<teacher run dir> out=demos/hand.pt source=greedy episodes=100

``source=replay`` (default): the complete episodes of the run's stored replay (its newest intact
checkpoint; read only), the ``episodes`` best by raw return when given (all otherwise).
``source=greedy``: ``episodes`` new greedy episodes of the run's trained agent
(:mod:`dreamsmooth.backends.common.eval_only`, as ``benchmarks/evaluate.py`` runs them).

The file holds what :mod:`dreamsmooth.backends.common.demos` reads, with the state observation
as ``"observation"``, the key MBPO reads: a state run's own observations, or the state a pixel
run recorded (``env.record_state=true``, :mod:`dreamsmooth.backends.common.record_state`); a
pixel run without it is refused. Actions are in the run's stored units, rewards raw. Nothing is
written into the run dir.

Keys: ``run_dir``, ``out`` (a ``.pt`` file; both required), ``source`` (``replay`` | ``greedy``),
``episodes``, ``device`` (greedy; default: the run's).
"""

from __future__ import annotations

import pathlib
import sys

import importlib.util

_spec = importlib.util.spec_from_file_location("_ds_evaluate", pathlib.Path(__file__).resolve().parent / "evaluate.py")
_evaluate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_evaluate)  # benchmarks/evaluate.py (its argument parsing)
parse_args, positive_int = _evaluate.parse_args, _evaluate.positive_int

KEYS = ("run_dir", "out", "source", "episodes", "device")
SOURCES = ("replay", "greedy")
#: the observation key of the written episodes (MBPO's)
OBS_KEYS = ("observation",)


def export(run_dir, out, source: str = "replay", episodes: int | None = None, device: str | None = None) -> list[dict]:
    """Write the demonstrations of ``run_dir`` to ``out`` (module docstring); returns the episodes."""
    from dreamsmooth.backends.common import demos, eval_only

    run_dir, out = pathlib.Path(run_dir), pathlib.Path(out)
    if source not in SOURCES:
        raise SystemExit(f"source: expected one of {', '.join(SOURCES)}, got {source!r}")
    if out.suffix != ".pt":
        raise SystemExit(f"out: expected a .pt file, got {str(out)!r}")
    if not run_dir.is_dir():
        raise SystemExit(f"run_dir: {run_dir} is not a directory")
    if source == "replay":
        eval_only.run_config(run_dir)  # a run dir of benchmarks/run.py (names config.yaml if not)
        count = int(episodes) if episodes is not None else 2**62
        eps = demos.load(demos.DemoSource(str(run_dir), count), OBS_KEYS)
    else:
        if episodes is None:
            raise SystemExit("source=greedy needs episodes=<N>")
        trained = eval_only.load_trained(run_dir, device=device)
        try:
            sources = demos.observation_sources(trained.env.observation_spec.keys(), OBS_KEYS,
                                                f"the env of {run_dir} ({trained.run.env.name})")
            steps = eval_only.greedy_episodes(trained, int(episodes))
        finally:
            trained.close()
        eps = [demos.episode_from_steps(ep, OBS_KEYS, sources) for ep in steps]
    demos.save(out, eps)
    return eps


def main(argv: list[str]) -> list[dict]:
    args = parse_args(argv, KEYS, required=("run_dir", "out"))
    n = positive_int("episodes", args["episodes"]) if "episodes" in args else None
    eps = export(args["run_dir"], args["out"], args.get("source", "replay"), n, args.get("device"))
    from dreamsmooth.backends.common import demos

    returns = [demos.raw_return(ep) for ep in eps]
    steps = sum(int(ep["reward"].shape[0]) for ep in eps)
    print(f"export_demos: {len(eps)} episodes ({steps} steps, raw returns {min(returns):.1f}..{max(returns):.1f}, "
          f"mean {sum(returns) / len(returns):.2f}) from {args['run_dir']} ({args.get('source', 'replay')}) "
          f"written to {args['out']} (algo.demos={args['out']})")
    return eps


if __name__ == "__main__":
    main(sys.argv[1:])
