"""Which ball_in_cup-catch evaluation episodes start with the ball already in the cup?

    python benchmarks/investigations/ball_in_cup_starts.py [--early K] DIR [DIR ...]

DMC's ball_in_cup-catch pays 1 per frame while the ball is in the cup, and its initial state is
random, so an evaluation episode can begin with the ball inside: then a policy that only keeps
still scores up to 1000 without ever catching. This reads every run under the given directories
(a run dir holds ``config.yaml`` and ``curves/step<N>_ep<i>.npz``, each with ``raw`` reward per
agent step, shape ``[T]``, as ``benchmarks/run.py`` writes them) and prints, per run and
evaluation step, each episode's raw return and the first agent step with a reward (0 = the ball
started in the cup; "-" = never in the cup), then the final evaluation's episodes that caught the
ball at agent step K or later (``--early``, default 10 agent steps = 20 frames: sooner than that
the ball started in or right above the cup), and counts the episodes per class over all runs.
"""

from __future__ import annotations

import collections
import pathlib
import re
import sys

import numpy as np

CURVE = re.compile(r"step(\d+)_ep(\d+)\.npz$")


def episodes(run: pathlib.Path):
    """(eval step, episode index, raw return, first rewarded agent step or None) per curve file."""
    for path in sorted((run / "curves").glob("*.npz")):
        m = CURVE.search(path.name)
        if not m:
            continue
        raw = np.load(path)["raw"]
        hit = np.flatnonzero(raw > 0)
        yield int(m.group(1)), int(m.group(2)), float(raw.sum()), (int(hit[0]) if hit.size else None)


def runs_under(root: pathlib.Path):
    """Run dirs of ball_in_cup-catch under ``root`` (the env name is read from config.yaml)."""
    for cfg in sorted(root.rglob("config.yaml")):
        run = cfg.parent
        if (run / "curves").is_dir() and "dmc-ball_in_cup-catch" in cfg.read_text():
            yield run


def main(argv: list[str]) -> int:
    early = 10
    if argv[:1] == ["--early"]:
        if len(argv) < 2 or not argv[1].isdigit():
            raise SystemExit("ball_in_cup_starts: --early takes a whole number of agent steps")
        early, argv = int(argv[1]), argv[2:]
    if not argv:
        print(__doc__)
        return 2
    counts = collections.Counter()
    for root in map(pathlib.Path, argv):
        if not root.is_dir():
            raise SystemExit(f"ball_in_cup_starts: not a directory: {root}")
        for run in runs_under(root):
            by_step = collections.defaultdict(list)
            for step, ep, ret, first in episodes(run):
                by_step[step].append((ep, ret, first))
                kind = ("never in cup" if first is None else "starts in cup" if first == 0
                        else f"in cup before step {early}" if first < early else "caught")
                counts[kind] += 1
            cells = []
            for step in sorted(by_step):
                eps = sorted(by_step[step])
                cells.append(f"{step}: " + ", ".join(f"{ret:g}@{'-' if first is None else first}"
                                                      for _, ret, first in eps))
            last = max(by_step) if by_step else None
            caught = [ret for _, ret, first in by_step.get(last, []) if first is not None and first >= early]
            print(f"{run}\n    " + "; ".join(cells)
                  + f"\n    final eval ({last}): {len(caught)} of {len(by_step.get(last, []))} episodes caught "
                  f"at step >= {early}, mean return over all {np.mean([r for _, r, _ in by_step.get(last, [])]):g}")
    print("\nepisodes (return@first rewarded step above):", dict(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
