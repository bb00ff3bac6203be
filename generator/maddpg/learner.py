"""MADDPG (Lowe et al. 2017) over groups of agents that share an actor and a critic.

Agents with the same role may share parameters (spread: all three; deception: the two good agents, while the
adversary has its own). For agent i in group g, with o the joint observation and a the joint action (agent i's
parts first, then the others' in index order):

    critic:  y   = s r_i + d * Q'_g(o'_i, o'_-i, a'_i, a'_-i),   a'_j = relax(mu'_{g(j)}(o'_j))
             (d = gamma for one-step rows; n-step rows carry r = sum_j gamma^j r_t+j and d = gamma^k)
             L_Q = E[(Q_g(o_i, o_-i, a_i, a_-i) - y)^2]               (twin: both heads regress on min(Q1', Q2'))
    actor:   L_mu = -E[Q1_g(o_i, o_-i, relax(mu_g(o_i)), a_-i)] + c E[z^2]     a_-i from the replay buffer
    targets: theta' <- tau theta + (1 - tau) theta'                    after every update

relax is the Gumbel-softmax sample of Lowe et al. ("gumbel") or the plain softmax ("softmax"), executed as
x(y) = min(1, k y) with the action gain k (k = 1: the vector itself; k = 2 lets two primitives at 0.5 each push
at full force, e.g. diagonally); buffered actions are the executed x. For a team trained under sampled
execution (buffered actions are one-hot draws e_K, K ~ softmax(z)) it is the straight-through Gumbel sample
("gumbel_hard"): x = e_K + y - stop_gradient(y), K = argmax(z + g), y = softmax(z + g): the critic sees the
one-hot it was trained on, the gradient is the Gumbel-softmax one (the gain does not apply: min(1, k e_K) = e_K). The actor may be
updated only every ``policy_delay`` critic updates (TD3). Gradients are clipped to ``grad_clip`` in norm. Each
group's batch stacks its members, so one forward pass updates a whole group.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from marlguard.generator.maddpg.gumbel import gumbel_softmax
from marlguard.generator.maddpg.nets import Actor, Critic, soft_update

N_ACTIONS = 5


@dataclass(frozen=True)
class LearnerConfig:
    """The update's hyper-parameters (defaults: Lowe et al. except where noted)."""

    lr_actor: float = 1e-2
    lr_critic: float = 1e-2
    gamma: float = 0.95
    tau: float = 0.01
    hidden: int = 64
    grad_clip: float = 0.5
    actor_reg: float = 1e-3
    reward_scale: float = 1.0
    twin_critic: bool = False  # TD3 clipped double Q
    policy_delay: int = 1  # TD3 delayed actor updates
    actor_relax: str = "gumbel"  # "gumbel" (Lowe et al.), "softmax" (deterministic, DDPG-like) or "gumbel_hard"
    target_relax: str = "gumbel"  # next actions in the target: "gumbel" (smoothing), "softmax" or "gumbel_hard"
    agent_id: bool = False  # append a one-hot id of the agent within its group to the actor's input
    action_gain: float = 1.0  # executed action x = min(1, gain * y) of a relaxed sample / softmax y


def agent_groups(roles: tuple[int, ...], share: bool) -> list[tuple[int, ...]]:
    """Agents grouped by role when sharing parameters (order of first appearance), singletons otherwise."""
    if not share:
        return [(i,) for i in range(len(roles))]
    groups: dict[int, list[int]] = {}
    for i, r in enumerate(roles):
        groups.setdefault(r, []).append(i)
    return [tuple(v) for v in groups.values()]


class Group:
    """One actor/critic pair, their targets and optimisers, serving the agents ``members``."""

    def __init__(self, members: tuple[int, ...], obs_sizes: tuple[int, ...], cfg: LearnerConfig):
        self.members = members
        n = len(obs_sizes)
        sizes = {obs_sizes[i] for i in members}
        if len(sizes) != 1:
            raise ValueError(f"agents {members} share parameters but have observation sizes {sizes}")
        self.obs_size = sizes.pop()
        self.n_ids = len(members) if (cfg.agent_id and len(members) > 1) else 0
        offs = np.concatenate([[0], np.cumsum(obs_sizes)])
        rng_of = [np.arange(offs[i], offs[i + 1]) for i in range(n)]
        own_obs, crit_obs, crit_act = [], [], []
        for i in members:
            order = [i] + [j for j in range(n) if j != i]
            own_obs.append(rng_of[i])
            crit_obs.append(np.concatenate([rng_of[j] for j in order]))
            crit_act.append(np.concatenate([np.arange(j * N_ACTIONS, (j + 1) * N_ACTIONS) for j in order[1:]]))
        self.own_obs = torch.as_tensor(np.stack(own_obs))  # (M, d_i)
        self.crit_obs = torch.as_tensor(np.stack(crit_obs))  # (M, D_o)
        self.other_act = torch.as_tensor(np.stack(crit_act))  # (M, (N-1)*5)
        self.own_act = torch.as_tensor(np.stack([np.arange(i * N_ACTIONS, (i + 1) * N_ACTIONS) for i in members]))
        self.ids = torch.eye(len(members)) if self.n_ids else None
        self.actor = Actor(self.obs_size, self.n_ids, cfg.hidden)
        self.critic = Critic(int(offs[-1]) + n * N_ACTIONS, cfg.hidden, cfg.twin_critic)
        self.actor_t = copy.deepcopy(self.actor)
        self.critic_t = copy.deepcopy(self.critic)
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic)

    def actor_input(self, joint_obs: torch.Tensor) -> torch.Tensor:
        """(M*B, d_i [+ M]) inputs of every member, member-major."""
        x = joint_obs[:, self.own_obs].transpose(0, 1)  # (M, B, d)
        if self.ids is not None:
            ids = self.ids[:, None, :].expand(-1, x.shape[1], -1)
            x = torch.cat([x, ids], dim=-1)
        return x.reshape(-1, x.shape[-1])

    def critic_input(self, joint_obs, joint_act, own_act=None) -> torch.Tensor:
        """(M*B, D) critic inputs; ``own_act`` (M*B, 5) replaces each member's own buffered action."""
        b = joint_obs.shape[0]
        o = joint_obs[:, self.crit_obs].transpose(0, 1).reshape(-1, self.crit_obs.shape[1])
        if own_act is None:
            own_act = joint_act[:, self.own_act].transpose(0, 1).reshape(-1, N_ACTIONS)
        oth = joint_act[:, self.other_act].transpose(0, 1).reshape(len(self.members) * b, -1)
        return torch.cat([o, own_act, oth], dim=-1)


RELAXATIONS = ("gumbel", "softmax", "gumbel_hard")


def relax(z: torch.Tensor, how: str, gain: float = 1.0) -> torch.Tensor:
    """The executed action min(1, gain * y) of y = Gumbel-softmax sample or softmax of logits z; "gumbel_hard":
    the straight-through one-hot e_K + y - stop_gradient(y), K = argmax(z + g) (a draw of softmax(z))."""
    if how == "gumbel_hard":
        y = gumbel_softmax(z)
        hard = torch.nn.functional.one_hot(y.argmax(-1), z.shape[-1]).to(y.dtype)
        return hard + (y - y.detach())  # exactly e_K forward (y - y = 0), the gradient of y
    if how not in RELAXATIONS:
        raise ValueError(f"unknown relaxation {how!r}; known: {', '.join(RELAXATIONS)}")
    y = gumbel_softmax(z) if how == "gumbel" else torch.softmax(z, dim=-1)
    return y if gain == 1.0 else torch.clamp(gain * y, max=1.0)


class Maddpg:
    """All groups of one environment and the update step."""

    def __init__(self, obs_sizes: tuple[int, ...], roles: tuple[int, ...], share: bool, cfg: LearnerConfig):
        self.cfg = cfg
        self.obs_sizes = tuple(obs_sizes)
        self.n_agents = len(obs_sizes)
        self.groups = [Group(m, self.obs_sizes, cfg) for m in agent_groups(roles, share)]
        self.n_updates = 0
        self.actors_frozen_until = 0  # updates before which only the critics learn (``update``)

    # -- acting ---------------------------------------------------------------------------------------
    @torch.no_grad()
    def logits(self, joint_obs: torch.Tensor, target: bool = False) -> torch.Tensor:
        """(B, N, 5) logits of every agent's (target) actor."""
        b = joint_obs.shape[0]
        out = torch.empty(b, self.n_agents, N_ACTIONS)
        for g in self.groups:
            net = g.actor_t if target else g.actor
            z = net(g.actor_input(joint_obs)).reshape(len(g.members), b, N_ACTIONS)
            out[:, list(g.members)] = z.transpose(0, 1)
        return out

    # -- learning -------------------------------------------------------------------------------------
    def update(self, obs, act, rew, next_obs, disc) -> dict[str, float]:
        """One MADDPG update of every group from a sampled batch (numpy arrays); returns losses. The first
        ``actors_frozen_until`` updates move the critics only (a critic warm-up under frozen actors, whose
        targets stay as they are)."""
        cfg = self.cfg
        obs, act, rew, next_obs, disc = (torch.as_tensor(x) for x in (obs, act, rew, next_obs, disc))
        b = obs.shape[0]
        with torch.no_grad():
            next_act = relax(self.logits(next_obs, target=True), cfg.target_relax, cfg.action_gain).reshape(b, -1)
        do_actor = self.n_updates >= self.actors_frozen_until and self.n_updates % cfg.policy_delay == 0
        stats = {}
        for k, g in enumerate(self.groups):
            m = list(g.members)
            with torch.no_grad():
                y = cfg.reward_scale * rew[:, m].transpose(0, 1).reshape(-1)
                y = y + disc.repeat(len(m)) * g.critic_t.target_value(g.critic_input(next_obs, next_act))
            q1, q2 = g.critic(g.critic_input(obs, act))
            loss_q = ((q1 - y) ** 2).mean()
            if q2 is not None:
                loss_q = loss_q + ((q2 - y) ** 2).mean()
            g.opt_critic.zero_grad(set_to_none=True)
            loss_q.backward()
            nn.utils.clip_grad_norm_(g.critic.parameters(), cfg.grad_clip)
            g.opt_critic.step()
            stats[f"q_loss{k}"] = float(loss_q.detach())
            if do_actor:
                z = g.actor(g.actor_input(obs))
                q, _ = g.critic(g.critic_input(obs, act, own_act=relax(z, cfg.actor_relax, cfg.action_gain)))
                loss_pi = -q.mean() + cfg.actor_reg * (z ** 2).mean()
                g.opt_actor.zero_grad(set_to_none=True)
                loss_pi.backward()
                nn.utils.clip_grad_norm_(g.actor.parameters(), cfg.grad_clip)
                g.opt_actor.step()
                stats[f"pi_loss{k}"] = float(loss_pi.detach())
        for g in self.groups:
            soft_update(g.critic_t, g.critic, cfg.tau)
            if do_actor:
                soft_update(g.actor_t, g.actor, cfg.tau)
        self.n_updates += 1
        return stats

    def set_lr(self, lr_actor: float, lr_critic: float) -> None:
        for g in self.groups:
            for pg in g.opt_actor.param_groups:
                pg["lr"] = lr_actor
            for pg in g.opt_critic.param_groups:
                pg["lr"] = lr_critic
