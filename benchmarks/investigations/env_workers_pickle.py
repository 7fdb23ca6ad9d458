"""CPU time to pickle and unpickle one hand-pixel step (its "next" entry and its action) through
multiprocessing's ForkingPickler: consolidated as torchrl does by default, plain with tensors'
storages by value (before), plain with tensors by value (env_pool._reduce_tensor, now).

    python benchmarks/investigations/env_workers_pickle.py
"""
import torch, time
from multiprocessing.reduction import ForkingPickler
from tensordict import TensorDict
from dreamsmooth.backends.common.env_pool import _tensors_by_value, _reduce_tensor as committed_reduce
td = TensorDict({"done": torch.zeros(1, dtype=torch.bool), "goal_index": torch.zeros(1, dtype=torch.long), "goals_reached": torch.zeros(1, dtype=torch.long),
 "pixels": torch.zeros(3,64,64,dtype=torch.uint8), "reward": torch.zeros(1), "reward_source": torch.zeros(1, dtype=torch.long), "step_count": torch.zeros(1, dtype=torch.long),
 "terminated": torch.zeros(1, dtype=torch.bool), "truncated": torch.zeros(1, dtype=torch.bool)}, batch_size=[])
act = TensorDict({"action": torch.zeros(20), "step_count": torch.zeros(1, dtype=torch.long)}, [])
s = _tensors_by_value(True)
ForkingPickler._extra_reducers.pop(torch.Tensor, None)  # before: storages by value only
def bench(label, f, n=2000):
    f(); t0 = time.process_time()
    for _ in range(n): f()
    print(f"{label}: {(time.process_time()-t0)/n*1e6:.0f} us")
bench("consolidated next (worker consolidate+dumps)", lambda: ForkingPickler.dumps(td.consolidate(share_memory=False, inplace=False, num_threads=1)))
b = ForkingPickler.dumps(td.consolidate(share_memory=False, inplace=False, num_threads=1))
bench("consolidated next loads (learner)", lambda: ForkingPickler.loads(b))
bench("plain next dumps (storage reducer)", lambda: ForkingPickler.dumps(td))
b2 = ForkingPickler.dumps(td)
bench("plain next loads (storage reducer)", lambda: ForkingPickler.loads(b2))
ForkingPickler._extra_reducers[torch.Tensor] = committed_reduce
bench("plain next dumps (tensor reducer)", lambda: ForkingPickler.dumps(td))
b3 = ForkingPickler.dumps(td)
bench("plain next loads (tensor reducer)", lambda: ForkingPickler.loads(b3))
bench("consolidated action (learner consolidate+dumps) tensor reducer", lambda: ForkingPickler.dumps(act.consolidate(share_memory=False, inplace=False, num_threads=1)))
bench("plain action dumps tensor reducer", lambda: ForkingPickler.dumps(act))
print(len(b), len(b2), len(b3))
