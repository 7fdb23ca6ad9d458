"""Why MBPO's ensemble predicts none of the sparse rewards.

Fits backends/mbpo's GaussianEnsemble at the tiny preset's model settings (7 members, 5 elites,
4 x 64 swish layers, Adam 1e-3, batch 128, held-out 0.2 of at most 1000, at most 20 epochs per
fit, 2 fits) on the reward-model study's random dmc-cartpole-balance_sparse episodes (16 trained
on, 8 held out: the study's split, from its data cache), once per loss variant, and prints the
elites' mean reward prediction at the held-out event steps, the rate (prediction > 0.5 x target),
and the reward output's learned log-variance (in standardised target units) at event and other
steps. Variants:

  nll        the ensemble's loss (MBPO's Gaussian NLL, targets standardised)
  nll_long   the same with the paper's early stopping (no epoch cap, patience 5), 1 fit
  inputonly  NLL with the targets in raw units (inputs standardised only, as jannerm/mbpo and mbrl-lib)
  mse        the mean fitted by MSE (variance not trained)
  beta0.5    beta-NLL, beta 0.5 (model_nll_beta=0.5)
  beta1      beta-NLL, beta 1 (model_nll_beta=1.0)

    python benchmarks/investigations/mbpo_nll_diagnosis.py [variant ...]

Needs runs/rp_cache/ (filled by the study's commands.sh). No file written: see output.txt.
"""

import glob
import sys
import time

import torch

from dreamsmooth.backends.common import safe_load
from dreamsmooth.backends.common.replay import transitions
from dreamsmooth.backends.mbpo.ensemble import GaussianEnsemble

torch.set_num_threads(1)


def split():
    (path,) = glob.glob("runs/rp_cache/dmc-cartpole-balance_sparse_*.pt")
    episodes = safe_load.load(path, what="study cache")  # runs no code from the file

    def xy(ep):
        ep = transitions(ep[None], ["observation"])[0]
        x = torch.cat([ep["observation"], ep["action"]], -1).float()
        y = torch.cat([ep["next", "reward"], ep["next", "observation"] - ep["observation"]], -1).float()
        return x, y, ep["next", "reward_source"].reshape(-1)

    train, test = [xy(e) for e in episodes[:16]], [xy(e) for e in episodes[16:]]
    cat = lambda parts, i: torch.cat([p[i] for p in parts])  # noqa: E731
    return (cat(train, 0), cat(train, 1)), (cat(test, 0), cat(test, 1), cat(test, 2))


def run(variant: str, train, test) -> None:
    (x, y), (xt, yt, st) = train, test
    torch.manual_seed(0)
    beta = float(variant[4:]) if variant.startswith("beta") else 0.0
    m = GaussianEnsemble(x.shape[1], y.shape[1], ensemble_size=7, num_elites=5, hidden=64, layers=4, lr=1e-3,
                         weight_decay=(2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4), nll_beta=beta)
    if variant == "mse":
        def mse_loss(xn, yn):  # the weight decay is the optimiser's, as for the NLL
            mean, _ = m._forward_normalised(xn)
            return ((mean - yn) ** 2).mean(dim=(1, 2)).sum()
        m.loss = mse_loss
    if variant == "inputonly":
        standardise = m.set_normaliser

        def inputs_only(a, b):
            standardise(a, b)
            m.out_mean.zero_()
            m.out_std.fill_(1.0)
        m.set_normaliser = inputs_only
    epochs, fits = (None, 1) if variant == "nll_long" else (20, 2)
    t0 = time.time()
    for fit in range(fits):
        out = m.fit(x, y, batch_size=128, holdout_ratio=0.2, max_holdout=1000, max_epochs=epochs, patience=5)
    mean, _ = m.predict(xt)
    pred, target, event = mean[m.elites, :, 0].mean(0), yt[:, 0], st > 0
    with torch.no_grad():
        _, logvar = m._forward_normalised((xt - m.in_mean) / m.in_std)
    lv = logvar[m.elites][..., 0]
    print(f"{variant:9s}: {fits} fit(s), last {int(out['model/epochs'])} epochs | held-out events {int(event.sum())}: "
          f"rate {float((pred[event] > 0.5 * target[event]).float().mean()):.2f}, "
          f"mean prediction {float(pred[event].mean()):.3f} on targets {float(target[event].mean()):.2f}; "
          f"other steps |prediction| {float(pred[~event].abs().mean()):.4f} | reward log-variance: "
          f"events {float(lv[:, event].mean()):.2f}, other steps {float(lv[:, ~event].mean()):.2f} | "
          f"{time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    train, test = split()
    for v in sys.argv[1:] or ["nll", "nll_long", "inputonly", "mse", "beta0.5", "beta1"]:
        run(v, train, test)
