"""Crafter's reset (world generation) with and without numba, side by side.

Crafter generates each world with opensimplex noise, one Python call per map cell; opensimplex
compiles that noise with numba when numba is installed (an ``envs`` dependency of this project), and
runs it in pure Python otherwise. This times ``--resets`` resets of ``crafter.Env`` in each mode, the
two modes alternating in fresh subprocesses (``--rounds`` each), and checks that both generate the
same worlds.

    python benchmarks/investigations/crafter_reset_speed.py [--resets 5] [--rounds 2]

Prints per mode the median reset time (s) after the first reset of each process (the first
includes numba's compilation or cache load, printed separately) and the speed-up.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

_CHILD = """
import hashlib, json, sys, time
if sys.argv[1] == "pure-python":
    sys.modules["numba"] = None
import crafter
env = crafter.Env(seed=0)
times, worlds = [], []
for _ in range(int(sys.argv[2])):
    t0 = time.perf_counter()
    env.reset()
    times.append(time.perf_counter() - t0)
    worlds.append(hashlib.sha1(env._world._mat_map.tobytes()).hexdigest())
print(json.dumps({"times": times, "worlds": worlds}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resets", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    if args.resets < 2 or args.rounds < 1:
        raise SystemExit("--resets must be >= 2 and --rounds >= 1")
    res = {"numba": [], "pure-python": []}
    for _ in range(args.rounds):
        for mode in res:
            out = subprocess.run([sys.executable, "-c", _CHILD, mode, str(args.resets)], capture_output=True,
                                 text=True, check=True)
            res[mode].append(json.loads(out.stdout.strip().splitlines()[-1]))
    med = {}
    for mode, runs in res.items():
        first = [r["times"][0] for r in runs]
        rest = [t for r in runs for t in r["times"][1:]]
        med[mode] = statistics.median(rest)
        print(f"{mode:12s} reset median {med[mode]:.3f} s over {len(rest)} resets "
              f"(first reset of each process: {', '.join(f'{t:.2f}' for t in first)} s)")
    same = all(r["worlds"] == res["numba"][0]["worlds"] for runs in res.values() for r in runs)
    print(f"speed-up {med['pure-python'] / med['numba']:.1f}x; same worlds in both modes: {same}")
    if not same:
        raise SystemExit("the two modes generated different worlds")


if __name__ == "__main__":
    main()
