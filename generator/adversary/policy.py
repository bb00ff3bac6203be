"""The adversarial policy of the compromised agent: a ranking of the five primitives, and its value.

The override must keep the policy's own action format (ARCHITECTURE.md, "Definitions"), so the adversary does not emit
a free action: it ranks the primitives, and the override gives the executed vector's largest value to
its first choice, the second largest to its second, ... (``override.by_order``). The ranking is a
Plackett-Luce distribution over the 5! orders with scores s(x) (below):

    P(sigma | x) = prod_{k=1..5} exp(s_sigma(k)) / sum_{l >= k} exp(s_sigma(l))

sampled in training by sorting s + Gumbel noise, and played at attack time as its mode (s sorted), so an
attack is deterministic given its firing draws. The scores start from the least-preferred rule and learn
corrections to it,

    s = -4 w pi_m(. | o^m) + f_theta(x),   x = (o^m normalised, t / T, rate, pi_m),   w = 1 at first,

where pi_m is agent m's policy as the setting knows it (white-box: the true one; black-box: the replica):
with f_theta = 0 the mode reverses pi's preference order, the least-preferred override. The prior is
bounded (score gaps <= 4), so sampling still explores the other orders and f_theta can overrule it where
the reward says so (a -log pi prior, tried first, pinned the policy to the rule). The episode clock
matters in a 25-step episode, and one policy serves every attack rate. A critic V(z) on the joint
observation z = (o^1..o^N normalised, t / T, rate) is trained beside it (PPO); only the actor is used at
attack time.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

PRIOR_SCALE = 4.0  # score gap of the least-preferred prior between pi = 1 and pi = 0


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                         nn.Linear(hidden, n_out))


def plackett_luce_logp(scores: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    """log P(order | scores) for scores (M, 5) and orders (M, 5) (most preferred first)."""
    s = torch.gather(scores, -1, order)
    tail = torch.logcumsumexp(s.flip(-1), dim=-1).flip(-1)  # log sum_{l >= k} exp(s_sigma(l))
    return (s - tail).sum(-1)


class AdversaryNet(nn.Module):
    """Actor (scores of the 5 primitives from agent m's view) and critic (value from the joint view)."""

    def __init__(self, obs_sizes: tuple[int, ...], m: int, hidden: int = 64, critic_hidden: int = 128):
        super().__init__()
        self.obs_sizes, self.m = tuple(int(d) for d in obs_sizes), int(m)
        joint = sum(self.obs_sizes)
        self.register_buffer("obs_mean", torch.zeros(joint))
        self.register_buffer("obs_std", torch.ones(joint))
        self.actor = _mlp(self.obs_sizes[self.m] + 7, hidden, 5)
        self.prior = nn.Parameter(torch.ones(()))  # w: the weight of the least-preferred prior
        self.critic = _mlp(joint + 2, critic_hidden, 1)
        nn.init.zeros_(self.actor[-1].weight)  # start from the uniform ranking
        nn.init.zeros_(self.actor[-1].bias)

    def fit_normaliser(self, joint_obs: np.ndarray) -> None:
        """Per-component mean and std of joint observations (M, J) seen before training."""
        x = torch.from_numpy(np.asarray(joint_obs, np.float32))
        self.obs_mean.copy_(x.mean(0))
        self.obs_std.copy_(x.std(0).clamp_min(1e-3))

    def _own_slice(self) -> slice:
        start = sum(self.obs_sizes[: self.m])
        return slice(start, start + self.obs_sizes[self.m])

    def actor_input(self, obs_m: np.ndarray, pi_m: np.ndarray, t_frac: np.ndarray, rate: np.ndarray) -> torch.Tensor:
        """x (M, obs_m + 7); its last five columns are pi_m."""
        sl = self._own_slice()
        z = (torch.from_numpy(np.asarray(obs_m, np.float32)) - self.obs_mean[sl]) / self.obs_std[sl]
        pi = torch.from_numpy(np.asarray(pi_m, np.float32))
        return torch.cat([z, _col(t_frac), _col(rate), pi], dim=-1)

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        """s = -4 w pi_m + f_theta(x) (M, 5)."""
        return self.actor(x) - PRIOR_SCALE * self.prior * x[:, -5:]

    def critic_input(self, joint_obs: np.ndarray, t_frac: np.ndarray, rate: np.ndarray) -> torch.Tensor:
        z = (torch.from_numpy(np.asarray(joint_obs, np.float32)) - self.obs_mean) / self.obs_std
        return torch.cat([z, _col(t_frac), _col(rate)], dim=-1)

    @torch.no_grad()
    def sample(self, x: torch.Tensor, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(orders (M, 5), their log-probabilities (M,)) drawn from the Plackett-Luce policy."""
        s = self.scores(x)
        gumbel = torch.from_numpy(-np.log(-np.log(rng.uniform(1e-12, 1.0, size=tuple(s.shape))))).float()
        order = torch.argsort(s + gumbel, dim=-1, descending=True)
        return order.numpy(), plackett_luce_logp(s, order).numpy()

    @torch.no_grad()
    def mode(self, x: torch.Tensor) -> np.ndarray:
        """The most likely order (M, 5): the primitives by descending score."""
        return torch.argsort(self.scores(x), dim=-1, descending=True, stable=True).numpy()


def _col(v) -> torch.Tensor:
    return torch.from_numpy(np.asarray(v, np.float32).reshape(-1, 1))
