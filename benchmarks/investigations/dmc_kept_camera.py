"""What does rendering DMC pixels through one kept camera save per agent step?

dm_control's ``Physics.render`` builds a ``Camera`` (with a fresh ``MjvScene``) for every frame;
``dreamsmooth.envs.dmc`` keeps one per env (same images: ``tests/test_envs_dmc.py``). This steps
one pixel env in this process with random actions, dm_control's stock pixels wrapper and the kept
camera in turn (``--repeats`` times ``--seconds`` each), and prints the median ms per agent step
of each and their ratio, at llvmpipe's default render threads or whatever ``LP_NUM_THREADS`` says::

    python benchmarks/investigations/dmc_kept_camera.py dmc-cartpole-swingup-pixel dmc-walker-walk-pixel
    LP_NUM_THREADS=0 python benchmarks/investigations/dmc_kept_camera.py dmc-cartpole-swingup-pixel
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

import dreamsmooth.envs as envs  # first: chooses MUJOCO_GL before dm_control loads
from dreamsmooth.envs import dmc


def stock_pixels_env(env, *, pixels_only: bool, size: int, camera: int):
    from dm_control.suite.wrappers import pixels as dm_pixels

    return dm_pixels.Wrapper(env, pixels_only=pixels_only,
                             render_kwargs={"height": size, "width": size, "camera_id": camera})


def make(name: str, stock: bool):
    kept = dmc._pixels_env  # noqa: SLF001
    if stock:
        dmc._pixels_env = stock_pixels_env  # noqa: SLF001
    try:
        return envs.make(name, seed=0)
    finally:
        dmc._pixels_env = kept  # noqa: SLF001


def ms_per_step(env, state: dict, seconds: float) -> float:
    td, n, start = state["td"], 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        td = env.rand_step(td)["next"]
        n += 1
        if bool(td["done"]):
            td = env.reset()
    state["td"] = td
    return (time.perf_counter() - start) / n * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("envs", nargs="+")
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'default')}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"load {os.getloadavg()[0]:.2f}")
    for name in args.envs:
        sides = {"stock": make(name, True), "kept": make(name, False)}
        states = {k: {"td": env.reset()} for k, env in sides.items()}
        for k, env in sides.items():
            ms_per_step(env, states[k], 1.0)  # warm-up
        times = {k: [] for k in sides}
        for r in range(args.repeats):
            for k in (("stock", "kept") if r % 2 == 0 else ("kept", "stock")):
                times[k].append(ms_per_step(sides[k], states[k], args.seconds))
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"{name}: stock {med['stock']:.2f} ms/step, kept camera {med['kept']:.2f} ms/step, "
              f"{med['stock'] / med['kept']:.3f}x (runs stock {[round(t, 1) for t in times['stock']]}, "
              f"kept {[round(t, 1) for t in times['kept']]})")
        for env in sides.values():
            env.close()


if __name__ == "__main__":
    main()
