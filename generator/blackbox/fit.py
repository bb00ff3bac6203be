"""Training the black-box models on reconnaissance episodes.

Behavioural cloning minimises, over every agent j and recorded step t, the cross-entropy between the
policy read back from the executed action and the replica,
    L_BC = - sum_a pi*_j(a) log pi_j(a | window),   pi*_j = ActionCodec.decode(a_t^j)
(for soft execution this is KL(pi* || pi_j) plus a constant, so the replica can match the true policy
exactly), plus lambda times the squared error of the centred log-probabilities,
    lambda * mean_a ( (log pi_j(a) - mean log pi_j) - (log pi*_j(a) - mean log pi*_j) )^2,
log pi* floored at log 1e-6: cross-entropy barely weighs actions of probability 1e-4, yet the
least-preferred override needs exactly their order. Under sampled execution the targets are one-hot draws,
whose log-probabilities say nothing about the unlikely actions: the loss is the plain cross-entropy there
(the maximum-likelihood fit of pi) and ``logit_weight`` is not used. The transition model minimises the mean squared error of the normalised change
    L_T = || (s_{t+1} - s_t - mu_out) / sigma_out - f(x_t) ||^2   over t = 0 .. T-2.
Both use Adam with minibatches drawn by a seeded generator; normalisers are fitted first, on the same data.
Every epoch is reported to a ``marlguard.streams.progress`` bar (one unit per epoch, the loss as its status).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from marlguard.generator.blackbox.actions import ActionCodec
from marlguard.generator.blackbox.bc_model import BCNet
from marlguard.generator.blackbox.recon import ReconData
from marlguard.generator.blackbox.replica import BlackBoxModels
from marlguard.generator.blackbox.transition import TransitionNet
from marlguard.generator.blackbox.windows import episode_windows
from marlguard.streams.progress import NoProgress, Progress, as_progress


@dataclass
class FitConfig:
    """Model sizes and training schedule (defaults: the shipped models; a few CPU-minutes per env)."""

    window: int = 4  # steps of observation history (the paper's 3 previous + current)
    hidden: int = 64  # trunk LSTM width (2 layers)
    head_hidden: int = 32  # per-agent head LSTM width
    transition_hidden: int = 96  # transition MLP width (2 hidden layers)
    bc_epochs: int = 6
    transition_epochs: int = 10
    batch: int = 1024
    lr: float = 5e-3
    logit_weight: float = 0.3  # weight of the log-probability match (ranks the unlikely actions too)
    seed: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


def _train(net, n: int, loss_of, epochs: int, cfg, rng: np.random.Generator, progress: Progress, name: str,
           per_row: int = 1):
    """Adam with a cosine schedule over ``epochs`` seeded passes of minibatches; ``loss_of(rows)`` is a
    minibatch's mean loss; each pass is one unit of ``progress``, with "<name> loss <mean loss>"."""
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, epochs))
    net.train()
    for _ in range(epochs):
        order, total = rng.permutation(n), 0.0
        for start in range(0, n, cfg.batch):
            idx = torch.from_numpy(order[start : start + cfg.batch])
            loss = loss_of(idx)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        progress.set_postfix_str(f"{name} loss {total / n / per_row:.4f}", refresh=False)
        progress.update(1)
    return net.eval()


LOG_FLOOR = 1e-6


def centred(z: torch.Tensor) -> torch.Tensor:
    return z - z.mean(-1, keepdim=True)


def bc_loss(logits: torch.Tensor, target: torch.Tensor, log_target: torch.Tensor, weight: float) -> torch.Tensor:
    """Soft-target cross-entropy plus ``weight`` x the centred log-probability squared error."""
    logp = torch.log_softmax(logits, -1)
    ce = -(target * logp).sum(-1).mean()
    return ce + weight * ((centred(logp) - log_target) ** 2).mean() if weight else ce


def fit_bc(data: ReconData, codec: ActionCodec, cfg: FitConfig, progress: Progress | None = None) -> BCNet:
    """The multi-head replica of every agent, trained on ``data``."""
    torch.manual_seed(cfg.seed)
    sizes = tuple(o.shape[2] for o in data.obs)
    net = BCNet(sizes, cfg.hidden, cfg.head_hidden)
    net.fit_normaliser(data.obs)
    wins, valid, _ = episode_windows(data.obs, cfg.window)
    n_agents = len(sizes)
    w = [torch.from_numpy(x.reshape(-1, cfg.window, x.shape[-1])) for x in wins]
    v = [torch.from_numpy(x.reshape(-1, cfg.window)) for x in valid]
    target = torch.from_numpy(codec.decode(data.actions).reshape(-1, n_agents, 5).astype(np.float32))
    log_target = centred(torch.log(target.clamp_min(LOG_FLOOR)))
    weight = cfg.logit_weight if data.execution == "soft" else 0.0  # one-hot draws: no log-probabilities to match

    def loss_of(i):
        logits = net.logits([(j, w[j][i], v[j][i]) for j in range(n_agents)])
        return sum(bc_loss(z, target[i, j], log_target[i, j], weight) for j, z in enumerate(logits))

    return _train(net, len(target), loss_of, cfg.bc_epochs, cfg, np.random.default_rng([cfg.seed, 1]),
                  progress or NoProgress(), "bc", per_row=n_agents)


def transition_pairs(data: ReconData, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inputs (M, 2J + 5N), change s_{t+1} - s_t (M, J), s_t (M, J)) over every t < T - 1."""
    _, _, prev = episode_windows(data.obs, window)
    s = np.concatenate(data.obs, axis=2)
    sp = np.concatenate(prev, axis=2)
    j, n = s.shape[2], data.actions.shape[2]
    x = TransitionNet.inputs(s[:, :-1].reshape(-1, j), sp[:, :-1].reshape(-1, j),
                             data.actions[:, :-1].reshape(-1, n, 5))
    delta = (s[:, 1:] - s[:, :-1]).reshape(-1, j)
    return x, delta, s[:, :-1].reshape(-1, j)


def fit_transition(data: ReconData, cfg: FitConfig, progress: Progress | None = None) -> TransitionNet:
    """The transition model, trained on every consecutive pair of steps in ``data``."""
    torch.manual_seed(cfg.seed + 1)
    net = TransitionNet(tuple(o.shape[2] for o in data.obs), cfg.transition_hidden)
    x, delta, _ = transition_pairs(data, cfg.window)
    net.fit_normaliser(x, delta)
    xt = torch.from_numpy(x)
    yt = (torch.from_numpy(delta) - net.out_mean) / net.out_std
    return _train(net, len(x), lambda i: ((net.normalised_delta(xt[i]) - yt[i]) ** 2).mean(), cfg.transition_epochs,
                  cfg, np.random.default_rng([cfg.seed, 2]), progress or NoProgress(), "transition")


def fit(data: ReconData, cfg: FitConfig | None = None, progress: Progress | bool | None = None) -> BlackBoxModels:
    """Every black-box model of ``data``'s team: action codec, replica policies, transition. Epochs are
    reported to ``progress`` (None: a ``progress_bar``; False: nowhere)."""
    cfg = cfg or FitConfig()
    codec = ActionCodec.fit(data.actions)
    bar, own_bar = as_progress(progress, cfg.bc_epochs + cfg.transition_epochs, "fit", "epoch")
    try:
        bc = fit_bc(data, codec, cfg, bar)
        tr = fit_transition(data, cfg, bar)
    finally:
        if own_bar:
            bar.close()
    return BlackBoxModels(data.env, data.team_id, bc, tr, codec, cfg.window,
                          manifest={"config": cfg.as_dict(), "gain": codec.gain, "execution": data.execution})
