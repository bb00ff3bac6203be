"""The networks of MADDPG: a decentralised actor per agent group and a centralised critic.

Actor (one per group of agents that share parameters):
    z = mu_theta(x),  x = [o_i, onehot(position of i in its group)]  (the id part only with ``agent_id``)
    pi(a | o_i) = softmax(z)                                          over the 5 primitives
Critic (centralised; sees every agent's observation and action, the agent's own first):
    Q_phi(o_i, o_-i, a_i, a_-i)
With ``twin`` it holds two independent heads Q1, Q2 (TD3's clipped double Q: the target takes their min).
Both are MLPs with two hidden layers (64 units, ReLU, as Lowe et al.).
"""

from __future__ import annotations

import torch
from torch import nn


def mlp(n_in: int, n_out: int, hidden: int = 64, layers: int = 2) -> nn.Sequential:
    """n_in -> hidden -> ... -> n_out with ReLU between (``layers`` hidden layers)."""
    mods: list[nn.Module] = []
    d = n_in
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, n_out))
    return nn.Sequential(*mods)


class Actor(nn.Module):
    """Logits z = mu(x) of pi(a|o) for one agent group; ``n_ids`` > 0 appends a one-hot agent id."""

    def __init__(self, obs_size: int, n_ids: int = 0, hidden: int = 64, n_actions: int = 5):
        super().__init__()
        self.obs_size, self.n_ids, self.hidden, self.n_actions = obs_size, n_ids, hidden, n_actions
        self.net = mlp(obs_size + n_ids, n_actions, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Critic(nn.Module):
    """Q(joint observation, joint action) -> (batch,) per head; ``twin`` gives two heads."""

    def __init__(self, n_in: int, hidden: int = 64, twin: bool = False):
        super().__init__()
        self.q1 = mlp(n_in, 1, hidden)
        self.q2 = mlp(n_in, 1, hidden) if twin else None

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        q1 = self.q1(x).squeeze(-1)
        q2 = self.q2(x).squeeze(-1) if self.q2 is not None else None
        return q1, q2

    def target_value(self, x: torch.Tensor) -> torch.Tensor:
        """min(Q1, Q2) with twin heads, Q1 otherwise."""
        q1, q2 = self(x)
        return q1 if q2 is None else torch.minimum(q1, q2)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta'  (Polyak averaging of the target network)."""
    for pt, ps in zip(target.parameters(), source.parameters(), strict=True):
        pt.mul_(1.0 - tau).add_(ps, alpha=tau)
