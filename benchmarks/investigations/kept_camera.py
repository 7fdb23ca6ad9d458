"""What does rendering pixels through one kept camera save per agent step (DMC, RoboDesk)?

dm_control's ``Physics.render`` and upstream RoboDesk build a ``Camera`` (with a fresh
``MjvScene``) for every frame; ``dreamsmooth.envs.dmc`` and ``dreamsmooth.envs.robodesk`` keep one
per env (same images: ``tests/test_envs_dmc.py``, ``tests/test_envs_robodesk.py``). This steps two
copies of one pixel env in this process with random actions, one freeing its camera after every
frame (so building one per frame, as before) and one keeping it, in turn (``--repeats`` times
``--seconds`` each), and prints the median ms per agent step of each and their ratio, at
llvmpipe's default render threads or whatever ``LP_NUM_THREADS`` says; ``name:fast`` builds the env
with ``fast_render``::

    python benchmarks/investigations/kept_camera.py dmc-cartpole-swingup-pixel robodesk-pixel:fast
    LP_NUM_THREADS=0 python benchmarks/investigations/kept_camera.py dmc-cartpole-swingup-pixel
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

import dreamsmooth.envs as envs  # first: chooses MUJOCO_GL before dm_control loads


def make(name: str, per_frame: bool):
    """The env, and (``per_frame``) its renderer made to free the kept camera after every frame."""
    base, _, flag = name.partition(":")
    env = envs.make(base, seed=0, **({"fast_render": True} if flag == "fast" else {}))
    if per_frame:
        inner = env.base_env._env  # noqa: SLF001 (RoboDesk's gymnasium env, or DMC's pixels wrapper)
        kept = inner.desk._camera if hasattr(inner, "desk") else inner.camera  # noqa: SLF001
        render = kept.render

        def render_then_free(physics):
            image = render(physics)
            kept.free()
            return image

        kept.render = render_then_free
    return env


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
        sides = {"stock": make(name, True), "kept": make(name, False)}  # stock: a camera per frame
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
