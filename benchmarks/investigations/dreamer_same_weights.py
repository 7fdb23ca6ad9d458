"""Our DreamerV3 and the reference (danijar/dreamerv3 1.5.0) from the same weights on the same batches: every training quantity of a few hundred deterministic updates, side by side.

    refvenv/bin/python benchmarks/reference_dreamerv3/same_weights_reference.py --out REF
    python benchmarks/investigations/dreamer_same_weights.py --reference REF --out benchmarks/results/dreamer_vs_reference/same_weights

The reference half (its own venv) writes real DMC data, its initial parameters and the metrics of
``--updates`` updates in which the two random draws of an update are replaced by their modes (the
RSSM's categorical sample -> the one-hot of its mode, same straight-through gradient; the actor's
Normal sample -> its mean). This script loads those parameters into our ``tiny`` agent (float32),
makes the same two replacements, trains on the same windows in our batch layout and writes:

- ``summary.md``: ours and the reference's value of each quantity at a few updates, and how far
  our parameters are from the reference's after the first and the last update, relative to how far
  the reference's moved (0: the same update; about 1.4: unrelated updates of the same size);
- ``same_weights.png``: the quantities over all updates, both lines;
- ``ours_metrics.jsonl``: ours per update.

Layouts: the reference's step t holds obs_t, the reward that came with it and the action taken at
it; its world model conditions obs_t on the action of step t-1 (zeros for the first step of a
window, from ``train_initial``). Ours (torchrl's layout) holds obs_t, a_t and ("next", obs_{t+1}).
So the reference's window ``s .. s+L-1`` is ours with next-observations ``s .. s+L-1``, actions
``s-1 .. s+L-2`` (the first replaced by zeros, as the reference's) and no episode start (the
reference half picks windows without one). A measurement, not a test: it says whether the two
implementations compute the same update, not whether either learns.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from dreamsmooth.backends.dreamer import dists, networks
from dreamsmooth.backends.dreamer.agent import DreamerAgent
from dreamsmooth.backends.dreamer.presets import make_config

NOT_OBS = ("reward", "is_first", "is_last", "is_terminal", "action", "starts")

#: name -> (our metric, how to read it from one reference metrics row)
QUANTITIES = {
    "world-model loss": ("model_loss", lambda r: r["model_loss_mean"]),
    "dyn loss": ("wm/dyn_loss", lambda r: r["dyn_loss_mean"]),
    "rep loss": ("wm/rep_loss", lambda r: r["rep_loss_mean"]),
    "decoder loss": ("wm/decoder_loss", lambda r: sum(v for k, v in r.items() if k.endswith("_loss_mean") and k.split("_loss")[0] not in ("dyn", "rep", "reward", "cont", "model"))),
    "reward loss": ("reward_loss", lambda r: r["reward_loss_mean"]),
    "cont loss": ("wm/cont_loss", lambda r: r["cont_loss_mean"]),
    "posterior entropy": ("wm/post_entropy", lambda r: r["post_ent_mean"]),
    "world-model grad norm": ("wm/grad_norm", lambda r: r["model_opt_grad_norm"]),
    "actor loss": ("actor_loss", lambda r: r["actor_opt_loss"]),
    "actor entropy": ("actor/entropy", lambda r: r["policy_entropy_mean"]),
    "imagined action std": ("actor/action_std", lambda r: r["action_std"]),
    "imagined reward mean": ("actor/imag_reward_mean", lambda r: r["extr_reward_mean"]),
    "lambda-return mean": ("actor/return_mean", lambda r: r["extr_return_raw_mean"]),
    "return scale": ("actor/return_scale", lambda r: r["extr_return_raw_std"] / r["extr_return_normed_std"] if r["extr_return_normed_std"] else math.nan),
    "advantage mean": ("actor/adv_mean", lambda r: r["adv_mean"]),
    "actor grad norm": ("actor/grad_norm", lambda r: r["actor_opt_grad_norm"]),
    "critic loss": ("critic_loss", lambda r: r["extr_critic_critic_opt_loss"]),
    "critic value mean": ("critic/value_mean", lambda r: r["extr_critic_mean"]),
    "critic grad norm": ("critic/grad_norm", lambda r: r["extr_critic_critic_opt_grad_norm"]),
}


def patch_modes() -> None:
    """The two random draws of an update -> their modes, as the reference half does."""
    dists.OneHotST.sample = lambda self: self.mode() + self.probs - self.probs.detach()
    networks.RSSM.sample = lambda self, logits: dists.OneHotST(logits, self.unimix).sample().flatten(-2)
    dists.BoundedNormal.sample = lambda self: self.loc


def _ours_feature_rows(kernel: np.ndarray, deter: int) -> np.ndarray:
    """Rows of a kernel whose inputs are the reference's features [deter, stoch] -> our order [stoch, deter]."""
    return np.concatenate([kernel[deter:], kernel[:deter]], 0)


def _heads_kernel(kernel: np.ndarray, deter: int) -> torch.Tensor:
    """A reference head's first kernel [deter + stoch, out] -> our Linear weight [out, stoch + deter]."""
    return torch.from_numpy(_ours_feature_rows(kernel, deter).T.copy())


def load_reference_params(agent: DreamerAgent, ref: dict[str, np.ndarray], obs_keys: list[str]) -> None:
    """Copy the reference's parameters (``params_*.npz`` names) into ``agent``; every parameter of
    ours must be set exactly once."""
    deter = agent.cfg.deter
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))  # noqa: E731
    r = lambda name: ref[name.replace("/", ".")]  # noqa: E731
    sd = {}

    def dense(ours, theirs, head_input=False):
        k = r(f"{theirs}/kernel")
        sd[f"{ours}.linear.weight"] = _heads_kernel(k, deter) if head_input else t(k.T)
        sd[f"{ours}.norm.weight"] = t(r(f"{theirs}/norm/scale"))
        sd[f"{ours}.norm.bias"] = t(r(f"{theirs}/norm/bias"))

    def out(ours, theirs_list):
        sd[f"{ours}.weight"] = t(np.concatenate([r(f"{n}/kernel") for n in theirs_list], 1).T)
        sd[f"{ours}.bias"] = t(np.concatenate([r(f"{n}/bias") for n in theirs_list], 0))

    wm, beh = "agent/wm", "agent/task_behavior"
    pixels = f"{wm}/enc/cnn/s0res/kernel".replace("/", ".") in ref
    if pixels:
        _load_cnns(sd, ref, agent, deter)
    else:
        dense("wm.encoder.mlp.hidden.0", f"{wm}/enc/mlp/h0")
    sd["wm.rssm.core.initial_deter"] = t(r(f"{wm}/rssm/initial"))
    for name in ("img_in", "img_out", "obs_out"):
        dense(f"wm.rssm.core.{name}", f"{wm}/rssm/{name}")
    dense("wm.rssm.core.gru.gates", f"{wm}/rssm/gru")
    out("wm.rssm.core.img_stats", [f"{wm}/rssm/img_stats"])
    out("wm.rssm.core.obs_stats", [f"{wm}/rssm/obs_stats"])
    if pixels:  # the posterior's input is [deter, embed]: the embed rows from (h, w, c) to (c, h, w) order
        k = r(f"{wm}/rssm/obs_out/kernel")
        perm = _hwc_to_chw(agent.wm.encoder.cnn.out_dim // 16, 4)
        sd["wm.rssm.core.obs_out.linear.weight"] = t(np.concatenate([k[:deter], k[deter:][perm]], 0).T)
    else:
        dense("wm.decoder.mlp.hidden.0", f"{wm}/dec/mlp/h0", head_input=True)
        out("wm.decoder.mlp.out", [f"{wm}/dec/mlp/dist_{k}/out" for k in obs_keys])
    for ours, theirs in (("wm.reward_head", f"{wm}/rew"), ("wm.cont_head", f"{wm}/cont"),
                         ("ac.critic", f"{beh}/critic/net"), ("ac.slow_critic", f"{beh}/critic/slow")):
        dense(f"{ours}.hidden.0", f"{theirs}/h0", head_input=True)
        out(f"{ours}.out", [f"{theirs}/dist_out/out"])
    dense("ac.actor.hidden.0", f"{beh}/ac/actor/h0", head_input=True)
    if agent.discrete:
        out("ac.actor.out", [f"{beh}/ac/actor/dist_out/out"])
    else:
        out("ac.actor.out", [f"{beh}/ac/actor/dist_out/out", f"{beh}/ac/actor/dist_out/std"])  # BoundedNormal: [mean, std]
    params = dict(agent.named_parameters())
    missing = set(params) - set(sd)
    if missing:
        raise KeyError(f"parameters without a reference value: {sorted(missing)}")
    with torch.no_grad():
        for name, value in sd.items():
            if params[name].shape != value.shape:
                raise ValueError(f"{name}: ours {tuple(params[name].shape)}, reference {tuple(value.shape)}")
            params[name].copy_(value)


def _hwc_to_chw(channels: int, size: int) -> np.ndarray:
    """perm[j] = the (h, w, c)-ordered index of our (c, h, w)-ordered index j of a [size, size, channels] map."""
    c, h, w = np.meshgrid(np.arange(channels), np.arange(size), np.arange(size), indexing="ij")
    return ((h * size + w) * channels + c).reshape(-1)


def _load_cnns(sd: dict, ref: dict, agent: DreamerAgent, deter: int) -> None:
    """The reference's image encoder and decoder (NHWC, ``s{i}res`` 4 x 4 stride-2 convolutions)
    into ours (NCHW). Convolution kernels HWIO -> [out, in, kh, kw]. The reference's transposed
    convolutions (``jax.lax.conv_transpose``, kernel HWOI, not flipped) are correlations of the
    dilated input with the kernel as stored, torch's ``ConvTranspose2d`` with the spatially flipped
    kernel: [in, out, kh, kw] = kernel[::-1, ::-1] transposed."""
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))  # noqa: E731
    r = lambda name: ref[name.replace("/", ".")]  # noqa: E731
    enc, dec = "agent/wm/enc/cnn", "agent/wm/dec/cnn"
    for i in range(len(agent.wm.encoder.cnn.net) // 3):
        sd[f"wm.encoder.cnn.net.{3 * i}.weight"] = t(r(f"{enc}/s{i}res/kernel").transpose(3, 2, 0, 1))
        sd[f"wm.encoder.cnn.net.{3 * i + 1}.weight"] = t(r(f"{enc}/s{i}res/norm/scale"))
        sd[f"wm.encoder.cnn.net.{3 * i + 1}.bias"] = t(r(f"{enc}/s{i}res/norm/bias"))
    cnn = agent.wm.decoder.cnn
    channels = cnn.inp.out_features // cnn.minres**2
    perm = _hwc_to_chw(channels, cnn.minres)
    k = r(f"{dec}/in/kernel")
    k = _ours_feature_rows(k, deter)
    sd["wm.decoder.cnn.inp.weight"] = t(k[:, perm].T)
    sd["wm.decoder.cnn.inp.bias"] = t(r(f"{dec}/in/bias")[perm])
    stages = (len(cnn.net) + 2) // 3
    for i in range(stages):
        kernel = r(f"{dec}/s{i}res/kernel")[::-1, ::-1]  # [kh, kw, out, in]
        sd[f"wm.decoder.cnn.net.{3 * i}.weight"] = t(kernel.transpose(3, 2, 0, 1))
        if i < stages - 1:
            sd[f"wm.decoder.cnn.net.{3 * i + 1}.weight"] = t(r(f"{dec}/s{i}res/norm/scale"))
            sd[f"wm.decoder.cnn.net.{3 * i + 1}.bias"] = t(r(f"{dec}/s{i}res/norm/bias"))
        else:
            sd[f"wm.decoder.cnn.net.{3 * i}.bias"] = t(r(f"{dec}/s{i}res/bias"))


def flat_params(agent: DreamerAgent) -> dict[str, torch.Tensor]:
    groups = {"world model": agent.wm, "actor": agent.ac.actor, "critic": agent.ac.critic}
    return {g: torch.cat([p.detach().flatten() for p in m.parameters()]) for g, m in groups.items()}


def batch_of(data: dict, starts: np.ndarray, length: int, obs_keys: list[str]) -> dict:
    """The reference's windows at ``starts`` in our layout (see the module docstring)."""
    idx = starts[:, None] + np.arange(length)[None]  # [B, L]
    def obs_at(k, i):
        x = torch.from_numpy(data[k][i])
        return x.permute(0, 1, 4, 2, 3).contiguous() if x.ndim == 5 else x.float()  # images: HWC uint8 -> CHW

    obs = {k: obs_at(k, idx) for k in obs_keys}
    action = torch.from_numpy(data["action"][idx - 1]).float()
    action = action.flatten(2)  # discretized actions [dims, bins] -> the flat one-hot vector the RSSM sees
    action[:, 0] = 0.0
    return {
        "obs": obs,
        "obs_first": {k: obs_at(k, idx - 1) for k in obs_keys},
        "action": action,
        "reward": torch.from_numpy(data["reward"][idx]).float(),
        "reward_raw": torch.from_numpy(data["reward"][idx]).float(),
        "terminated": torch.from_numpy(data["is_terminal"][idx]).bool(),
        "is_first": torch.zeros(idx.shape, dtype=torch.bool),
    }


def rel_distance(ours: dict, theirs: dict, init: dict) -> dict[str, float]:
    return {g: float((ours[g] - theirs[g]).norm() / (theirs[g] - init[g]).norm().clamp_min(1e-30)) for g in ours}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reference", required=True, type=Path, help="same_weights_reference.py's --out")
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--at", type=int, nargs="+", default=[1, 2, 5, 10, 50, 100, 200, 300])
    parser.add_argument("--initial-grad", action="store_true",
                        help="the former behaviour (before the fix of the learned initial state): windows start from the learned initial state *with* its "
                             "gradient (the reference's train_initial has none)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)  # unused by the mode-only update; fixes anything else
    data = dict(np.load(args.reference / "data.npz"))
    ref_rows = [json.loads(line) for line in open(args.reference / "metrics.jsonl")]
    starts = data["starts"][: len(ref_rows)]
    # with images the reference's dmc_vision block encodes and decodes the image only
    obs_keys = ["image"] if "image" in data else [k for k in data if k not in NOT_OBS]
    cfg = make_config("tiny", precision="float32")
    obs_shapes = {k: (data[k].shape[3], *data[k].shape[1:3]) if data[k].ndim == 4 else tuple(data[k].shape[1:]) for k in obs_keys}
    patch_modes()
    # --discretize on the reference side: one-hot actions [N, dims, bins]
    discrete = data["action"].ndim == 3
    action_dim = int(np.prod(data["action"].shape[1:]))
    agent = DreamerAgent(obs_shapes, action_dim, discrete, cfg)
    ref_params = {n: dict(np.load(args.reference / f"params_{n}.npz")) for n in ("init", "after1", "final")}
    load_reference_params(agent, ref_params["init"], obs_keys)
    init = flat_params(agent)
    if args.initial_grad:
        loss = agent.wm.loss
        agent.wm.loss = lambda batch, start=None: loss(batch, agent.wm.rssm.initial((batch["action"].shape[0],)) if start is None else start)

    def ref_flat(name):
        other = DreamerAgent(obs_shapes, action_dim, discrete, cfg)
        load_reference_params(other, ref_params[name], obs_keys)
        return flat_params(other)

    args.out.mkdir(parents=True, exist_ok=True)
    ours_rows, distances = [], {}
    with open(args.out / "ours_metrics.jsonl", "w") as f:
        for i, rows in enumerate(starts):
            metrics = agent.train_step(batch_of(data, rows, cfg.batch_length, obs_keys))
            metrics["wm/decoder_loss"] = metrics["wm/vector_loss"] + metrics["wm/image_loss"]
            ours_rows.append(metrics)
            f.write(json.dumps({"update": i + 1, **metrics}) + "\n")
            if i == 0:
                distances["after update 1"] = rel_distance(flat_params(agent), ref_flat("after1"), init)
    distances[f"after update {len(starts)}"] = rel_distance(flat_params(agent), ref_flat("final"), init)

    lines = [f"# Same weights, same batches: ours vs the reference ({len(starts)} updates, modes for the random draws)", "",
             f"Reference: `{args.reference}` (danijar/dreamerv3 1.5.0); ours: `tiny`, float32, torch {torch.__version__}"
             + (", `--initial-grad` (the learned initial state trained from every window start, as ours did before the fix)" if args.initial_grad else "") + ".", "",
             "| quantity | update | reference | ours | rel. diff |", "|---|---:|---:|---:|---:|"]
    for name, (ours_key, ref_fn) in QUANTITIES.items():
        for u in args.at:
            if u > len(starts):
                continue
            a, b = ref_fn(ref_rows[u - 1]), ours_rows[u - 1].get(ours_key, math.nan)
            rel = abs(b - a) / max(abs(a), 1e-12)
            lines.append(f"| {name} | {u} | {a:.6g} | {b:.6g} | {rel:.1e} |")
    lines += ["", "Parameter distance |ours - reference| / |reference - initial| (0: the same update):", "",
              "| when | " + " | ".join(next(iter(distances.values()))) + " |", "|---|" + "---:|" * len(next(iter(distances.values())))]
    for when, d in distances.items():
        lines.append(f"| {when} | " + " | ".join(f"{v:.2e}" for v in d.values()) + " |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(args.out / "same_weights.png", ref_rows, ours_rows)


def plot(path: Path, ref_rows: list, ours_rows: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(QUANTITIES)
    cols = 4
    fig, axes = plt.subplots(math.ceil(len(names) / cols), cols, figsize=(4 * cols, 2.6 * math.ceil(len(names) / cols)))
    x = np.arange(1, len(ours_rows) + 1)
    for ax, name in zip(axes.flat, names):
        ours_key, ref_fn = QUANTITIES[name]
        ax.plot(x, [ref_fn(r) for r in ref_rows[: len(x)]], label="reference 1.5.0", lw=1.5)
        ax.plot(x, [r.get(ours_key, math.nan) for r in ours_rows], label="ours", lw=1.0, ls="--")
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("update", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
