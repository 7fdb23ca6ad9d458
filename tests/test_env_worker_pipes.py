"""What crosses the env workers' pipes and how the workers start (backends/common/env_pool.py).

Tensors are pickled by value (their bytes, dtype and shape) while the pool talks to its workers:
every dtype and layout a step can hold must come back equal to the original, owning its memory;
the worker processes start as quietly as the learner's (no gymnasium-robotics notice), with their
share of the cores as software render threads (none where a worker has one core or less).
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import subprocess
import sys
import textwrap
from multiprocessing.reduction import ForkingPickler

import pytest
import torch
from tensordict import TensorDict

from dreamsmooth.backends.common.env_pool import (RENDER_THREADS_VAR, _set_render_threads, _tensors_by_value,
                                                  make_pool, worker_render_threads)

torch.set_num_threads(1)


def _through_pipe(obj):
    saved = _tensors_by_value(True)
    try:
        return ForkingPickler.loads(ForkingPickler.dumps(obj))
    finally:
        _tensors_by_value(False, saved)


CASES = {
    "pixels": torch.arange(3 * 8 * 8, dtype=torch.int32).reshape(3, 8, 8).to(torch.uint8),
    "expanded one element (stride 0)": torch.tensor([2.5]).expand(1),
    "expanded": torch.tensor([[1.0], [2.0]]).expand(2, 3),
    "transposed": torch.arange(6.0).reshape(2, 3).t(),
    "strided slice": torch.arange(10)[::3],
    "view into a larger storage": torch.arange(100.0)[10:13],
    "scalar": torch.tensor(-4.0),
    "empty": torch.zeros(0, 3),
    "bool": torch.tensor([True, False, True]),
    "bfloat16": torch.tensor([1.5, -2.25], dtype=torch.bfloat16),
    "float64": torch.tensor([1e-300, 3.0], dtype=torch.float64),
    "conjugated complex": torch.tensor([1 + 2j, 3 - 1j], dtype=torch.complex64).conj(),
}


@pytest.mark.parametrize("name", list(CASES))
def test_a_tensor_through_the_pipe_is_an_equal_copy(name):
    x = CASES[name]
    y = _through_pipe(x)
    assert y.dtype == x.dtype and y.shape == x.shape
    assert torch.equal(y, x.resolve_conj())
    if x.numel():
        assert y.untyped_storage().data_ptr() != x.untyped_storage().data_ptr()
        assert y.untyped_storage().nbytes() == x.numel() * x.element_size()  # its own bytes, not the whole storage
    y.add_(1) if y.dtype not in (torch.bool,) else y.logical_not_()  # writable
    assert torch.equal(x, CASES[name])  # the original is untouched


def test_a_step_tensordict_through_the_pipe_is_equal():
    td = TensorDict({"pixels": torch.randint(0, 255, (3, 64, 64), dtype=torch.uint8), "reward": torch.tensor([0.5]),
                     "done": torch.tensor([False]), "nested": {"step_count": torch.tensor([7])}}, batch_size=[])
    got = _through_pipe(td)
    assert set(got.keys(True, True)) == set(td.keys(True, True))
    for key in td.keys(True, True):
        assert torch.equal(got.get(key), td.get(key)) and got.get(key).dtype == td.get(key).dtype


def test_tensors_that_need_torchs_pickling_keep_it():
    p = torch.nn.Parameter(torch.tensor([1.0, 2.0]))
    g = torch.tensor([3.0], requires_grad=True)
    got_p, got_g = _through_pipe([p, g])
    assert isinstance(got_p, torch.nn.Parameter) and torch.equal(got_p.detach(), p.detach())
    assert got_g.requires_grad and torch.equal(got_g.detach(), g.detach())


def test_the_pickling_is_restored_after_talking_to_the_workers():
    from multiprocessing.reduction import ForkingPickler as FP

    import torch.multiprocessing  # noqa: F401 - torch's reducers registered

    before = dict(FP._extra_reducers)
    saved = _tensors_by_value(True)
    assert FP._extra_reducers[torch.Tensor] is not before.get(torch.Tensor)
    _tensors_by_value(False, saved)
    assert FP._extra_reducers == before


# ---------------------------------------------------------------------------- a quiet start
NOTICE = "reward functions were updated"

HAND_SCRIPT = textwrap.dedent(
    """
    import torch
    from dreamsmooth.backends.common.env_pool import make_pool

    if __name__ == "__main__":  # the workers import this script again
        local = make_pool("hand", {}, 0, 1, 0, lambda e: e)  # in this process
        local.reset([0])
        pool = make_pool("hand", {}, 0, 1, 1, lambda e: e)  # a worker process
        tds = pool.reset([0])
        for i, td in enumerate(tds):
            td.set("action", pool.rand_action(i, td))
        pool.step(tds)
        pool.close()
        local.close()
        print("done")
    """
)


@pytest.mark.skipif(importlib.util.find_spec("gymnasium_robotics") is None, reason="needs gymnasium-robotics")
def test_the_learner_and_its_env_workers_print_no_adroit_notice(tmp_path):
    script = tmp_path / "hand_workers.py"
    script.write_text(HAND_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "DREAMSMOOTH_VERBOSE"}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("done")
    assert NOTICE not in proc.stdout + proc.stderr, proc.stderr[-3000:]


# ---------------------------------------------------------------------------- render threads
def test_worker_render_threads_are_the_workers_share_of_the_cores():
    assert worker_render_threads(2, cores=2) == 0  # a core each: no render threads
    assert worker_render_threads(4, cores=2) == 0
    assert worker_render_threads(2, cores=3) == 0
    assert worker_render_threads(1, cores=2) == 2
    assert worker_render_threads(2, cores=16) == 8
    assert worker_render_threads(3, cores=16) == 5


def test_a_render_thread_count_the_user_set_is_kept(monkeypatch):
    monkeypatch.setenv(RENDER_THREADS_VAR, "3")
    _set_render_threads(0)
    assert os.environ[RENDER_THREADS_VAR] == "3"
    monkeypatch.delenv(RENDER_THREADS_VAR)
    _set_render_threads(0)
    assert os.environ[RENDER_THREADS_VAR] == "0"


def _render_threads_of(pid: int) -> int:
    tasks = pathlib.Path(f"/proc/{pid}/task")
    return sum((t / "comm").read_text().startswith("llvmpipe") for t in tasks.iterdir())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.skipif(RENDER_THREADS_VAR in os.environ, reason="the user's LP_NUM_THREADS is kept")
def test_pixel_env_workers_render_with_their_share_of_the_cores():
    pytest.importorskip("dm_control")
    name = "dmc-cartpole-balance-pixel"
    from dreamsmooth.backends.common.loop import make_env

    local = make_env(name, {}, 0)  # this process renders with llvmpipe's default: a thread per core
    local.reset()
    if _render_threads_of(os.getpid()) == 0:
        local.close()
        pytest.skip("not Mesa's llvmpipe (a GPU, or no render threads)")
    pool = make_pool(name, {}, 0, 2, 2, lambda e: e)
    try:
        pool.reset([0, 1])
        pids = [p.pid for p in pool.worker_processes()]
        assert len(pids) == 2
        assert [_render_threads_of(p) for p in pids] == [worker_render_threads(2)] * 2
        assert RENDER_THREADS_VAR not in os.environ  # the learner's own setting is unchanged
    finally:
        pool.close()
        local.close()
