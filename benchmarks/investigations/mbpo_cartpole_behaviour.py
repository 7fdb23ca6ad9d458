#!/usr/bin/env python
"""What does a greedy MBPO policy with a return of about 500 do on dmc-cartpole-balance?

    python benchmarks/investigations/mbpo_cartpole_behaviour.py <run_dir> [<run_dir> ...] [episodes=5]

Each run dir's newest intact checkpoint is loaded read-only (:mod:`dreamsmooth.backends.common.eval_only`:
the run's own eval env and seed) and ``episodes`` greedy episodes are played. The observation is
DMC cartpole's ``[cart x, cos(pole), sin(pole), cart velocity, pole angular velocity]``; the reward
of a frame is ``upright * centred * small_control * small_velocity`` (dm_control's ``cartpole.py``),
summed over the 2 frames of an agent step, so an episode of 500 agent steps scores at most 1000.
Per episode it prints:

* ``return``: the env's return;
* ``up``: agent steps with the pole within ~25 degrees of upright (cos > 0.9);
* ``lost at``: the first agent step after which the pole stays below that for 10 steps (``-``: never);
* ``|x| max up``: the largest cart offset while the pole was up, and ``rail``: whether the cart
  reached the slider's limit (|x| >= 1.75; the joint range is +-1.8) before the pole was lost;
* the mean of each reward factor over the episode, recomputed from the observations and actions
  at the agent step (an approximation of the per-frame factors): ``upright``, ``centred``,
  ``control``, ``velocity``.

A policy that balances but drifts keeps ``up`` near 500 with ``centred`` well below 1; one that
loses the pole shows a ``lost at`` step and ``upright`` near 0.5 (the pole swinging below).
"""

from __future__ import annotations

import sys

import numpy as np

UP_COS = 0.9
RAIL = 1.75
LOST_FOR = 10


def _factors(obs: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
    from dm_control.utils import rewards

    x, cos, ang_vel = obs[:, 0], obs[:, 1], obs[:, 4]
    upright = (cos + 1) / 2
    centred = (1 + rewards.tolerance(x, margin=2)) / 2
    control = (4 + rewards.tolerance(action[:, 0], margin=1, value_at_margin=0, sigmoid="quadratic")) / 5
    velocity = (1 + rewards.tolerance(ang_vel, margin=5)) / 2
    return {"upright": upright, "centred": centred, "control": control, "velocity": velocity}


def describe(episode) -> dict[str, float | str]:
    """The per-episode summary of the module docstring for one greedy episode ``[T]``."""
    obs = episode.get(("next", "observation")).numpy()
    action = episode.get("action").numpy().reshape(len(obs), -1)
    reward = episode.get(("next", "reward")).numpy().reshape(-1)
    up = obs[:, 1] > UP_COS
    lost = "-"
    for t in range(len(up) - LOST_FOR + 1):
        if not up[t:t + LOST_FOR].any():
            lost = t
            break
    end = len(up) if lost == "-" else int(lost)
    x_up = np.abs(obs[:end, 0][up[:end]]) if up[:end].any() else np.zeros(1)
    out: dict[str, float | str] = {"return": float(reward.sum()), "up": int(up.sum()), "lost at": lost,
                                   "|x| max up": float(x_up.max()), "rail": "yes" if x_up.max() >= RAIL else "no"}
    out.update({k: float(v.mean()) for k, v in _factors(obs, action).items()})
    return out


def main(argv: list[str]) -> None:
    from dreamsmooth.backends.common.eval_only import greedy_episodes, load_trained

    episodes = 5
    dirs = []
    for a in argv:
        if a.startswith("episodes="):
            episodes = int(a.partition("=")[2])
            if episodes < 1:
                raise SystemExit(f"episodes: must be an integer >= 1, got {a!r}")
        else:
            dirs.append(a)
    if not dirs:
        raise SystemExit(__doc__)
    cols = ["return", "up", "lost at", "|x| max up", "rail", "upright", "centred", "control", "velocity"]
    print("| run | agent steps | episode | " + " | ".join(cols) + " |")
    print("|---" * (3 + len(cols)) + "|")
    for run_dir in dirs:
        trained = load_trained(run_dir, device="cpu")
        try:
            if str(trained.run.env.name) != "dmc-cartpole-balance":
                raise SystemExit(f"{run_dir}: env {trained.run.env.name!r}, expected 'dmc-cartpole-balance'")
            for i, ep in enumerate(greedy_episodes(trained, episodes)):
                row = describe(ep)
                cells = [f"{row[c]:.2f}" if isinstance(row[c], float) and c not in ("return",) else
                         (f"{row[c]:.0f}" if c == "return" else str(row[c])) for c in cols]
                print(f"| {run_dir} | {trained.step} | {i} | " + " | ".join(cells) + " |")
        finally:
            trained.close()


if __name__ == "__main__":
    main(sys.argv[1:])
