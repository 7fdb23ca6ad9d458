"""Does bfloat16 autocast change a DreamerV3 update? Same weights, same batch, same random draws:
the losses and gradients of one world-model and one actor/critic update in float32 and in bfloat16.

    python benchmarks/dreamer_precision_check.py [--preset tiny] [--seeds 3]

For each seed: a fresh agent (``--preset`` settings), one random batch (benchmarks/dreamer_speed.py's
``fake_batch``: 24-d vector observation, 6-d continuous action), then the world-model loss and its
gradient, and the actor and critic losses and gradients from the world model's posterior starts,
computed twice from the same weights and the same torch seed (so the same categorical and action
draws as far as the logits agree): once in float32 and once under bfloat16 autocast. Prints the
relative loss differences and, per parameter group, the cosine similarity and norm ratio of the two
gradients. No optimiser step is taken. A measurement, not a test: it says how far the bfloat16 path
is from float32 for one update, not whether learning differs.
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(__file__))
from dreamer_speed import fake_batch  # noqa: E402

from dreamsmooth.backends.dreamer.agent import DreamerAgent, autocast  # noqa: E402
from dreamsmooth.backends.dreamer.presets import make_config  # noqa: E402


def losses_and_grads(agent: DreamerAgent, batch: dict, bf16: bool, seed: int) -> tuple[dict, dict]:
    """Losses (floats) and flattened gradients of the world model, actor and critic for one update."""
    groups = {"world model": list(agent.wm.parameters()), "actor": list(agent.ac.actor.parameters()),
              "critic": list(agent.ac.critic.parameters())}
    cfg = agent.cfg.replace(precision="bfloat16" if bf16 else "float32")
    torch.manual_seed(seed)
    with autocast(cfg, agent.device):
        wm_loss, _, starts = agent.wm.loss(batch, None)
    starts.pop("last")
    wm_grad = torch.autograd.grad(wm_loss, groups["world model"], allow_unused=True)
    starts = {k: v.detach() for k, v in starts.items()}
    with autocast(cfg, agent.device):
        actor_loss, _, traj = agent.ac.actor_loss(agent.wm, starts)
    actor_grad = torch.autograd.grad(actor_loss, groups["actor"], allow_unused=True, retain_graph=True)
    with autocast(cfg, agent.device):
        critic_loss, _ = agent.ac.critic_loss(traj)
    critic_grad = torch.autograd.grad(critic_loss, groups["critic"], allow_unused=True)

    def flat(grads, params):
        return torch.cat([(torch.zeros_like(p) if g is None else g).float().flatten() for g, p in zip(grads, params)])

    losses = {"world model": float(wm_loss.detach()), "actor": float(actor_loss.detach()), "critic": float(critic_loss.detach())}
    grads = {"world model": flat(wm_grad, groups["world model"]), "actor": flat(actor_grad, groups["actor"]),
             "critic": flat(critic_grad, groups["critic"])}
    return losses, grads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny", choices=["tiny", "paper"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = make_config(args.preset, precision="float32")
    obs_shapes = {"observation": (24,)}
    print(f"torch {torch.__version__}, preset {args.preset}, batch {cfg.batch_size}x{cfg.batch_length}")
    print("| seed | part | loss float32 | loss bfloat16 | rel. diff | grad cosine | grad norm ratio (bf16 / fp32) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for seed in range(args.seeds):
        torch.manual_seed(1000 + seed)
        agent = DreamerAgent(obs_shapes, 6, False, cfg)
        batch = fake_batch(cfg, obs_shapes, 6)
        l32, g32 = losses_and_grads(agent, batch, bf16=False, seed=seed)
        l16, g16 = losses_and_grads(agent, batch, bf16=True, seed=seed)
        for part in l32:
            cos = float(torch.nn.functional.cosine_similarity(g32[part], g16[part], dim=0))
            ratio = float(g16[part].norm() / g32[part].norm())
            rel = abs(l16[part] - l32[part]) / max(abs(l32[part]), 1e-12)
            print(f"| {seed} | {part} | {l32[part]:.5g} | {l16[part]:.5g} | {rel:.2e} | {cos:.4f} | {ratio:.4f} |")


if __name__ == "__main__":
    main()
