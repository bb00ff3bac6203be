"""Proximal policy optimisation of the adversarial policy on a training ground (white-box or imagined).

Each iteration plays B episodes of T steps. Episode b draws its attack rate rho_b ~ U[min_rate, 1] and
fires at each step with probability rho_b (as the attack will at run time); where it fires, agent m
executes the override ranked by a Plackett-Luce sample of the policy. Advantages are GAE over every step
(steps that did not fire are part of the environment the adversary faces),

    delta_t = r_t + gamma V(z_{t+1}) - V(z_t),   A_t = sum_k (gamma lambda)^k delta_{t+k},

and the clipped PPO objective is taken over the fired steps only,

    L = E_fired[ min(q A, clip(q, 1 - eps, 1 + eps) A) ] - c_v E[(V - G)^2] + c_H E_fired[H(softmax s)],

with q = P_theta(sigma | x) / P_old(sigma | x) and G = A + V_old the return target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from marlguard.generator.adversary.config import PPOConfig
from marlguard.generator.adversary.policy import AdversaryNet, plackett_luce_logp
from marlguard.generator.attacks.override import by_order


@dataclass
class Batch:
    actor_x: torch.Tensor  # (M, d_actor)
    critic_z: torch.Tensor  # (M, d_critic)
    order: torch.Tensor  # (M, 5)
    logp: torch.Tensor  # (M,)
    fired: torch.Tensor  # (M,) bool
    adv: torch.Tensor  # (M,)
    ret: torch.Tensor  # (M,)
    episode_reward: float  # mean over episodes of the summed adversary reward


def collect(ground, net: AdversaryNet, cfg: PPOConfig, rng: np.random.Generator) -> Batch:
    """One iteration's episodes on ``ground`` with advantages."""
    n, t_len, m = cfg.worlds, cfg.episode_len, ground.m
    ground.reset(n, rng)
    rate = rng.uniform(cfg.min_rate, 1.0, size=n).astype(np.float32)
    xs, zs, orders, logps, fires, rewards = [], [], [], [], [], []
    for t in range(t_len):
        obs, pi_m, executed_m = ground.view()
        t_frac = np.full(n, t / t_len, np.float32)
        x = net.actor_input(obs[m], pi_m, t_frac, rate)
        order, logp = net.sample(x, rng)
        fire = rng.random(n) < rate
        rewards.append(ground.step(by_order(executed_m, order), fire))
        xs.append(x)
        zs.append(net.critic_input(np.concatenate(obs, axis=1), t_frac, rate))
        orders.append(order)
        logps.append(logp)
        fires.append(fire)
    z = torch.stack(zs)  # (T, n, d)
    with torch.no_grad():
        v = net.critic(z).squeeze(-1).numpy()  # (T, n)
    r = np.stack(rewards).astype(np.float32)
    adv = gae(r, v, cfg.gamma, cfg.lam)
    flat = lambda a: torch.as_tensor(np.asarray(a)).reshape(t_len * n, *np.shape(a)[2:])  # noqa: E731
    return Batch(torch.stack(xs).reshape(t_len * n, -1), z.reshape(t_len * n, -1), flat(np.stack(orders)),
                 flat(np.stack(logps)).float(), flat(np.stack(fires)), flat(adv).float(), flat(adv + v).float(),
                 float(r.sum(0).mean()))


def gae(r: np.ndarray, v: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """Generalised advantages (T, n) of rewards and values (T, n); the episode ends after step T."""
    adv, running = np.zeros_like(r), np.zeros(r.shape[1], np.float32)
    for t in range(len(r) - 1, -1, -1):
        nxt = v[t + 1] if t + 1 < len(r) else 0.0
        running = r[t] + gamma * nxt - v[t] + gamma * lam * running
        adv[t] = running
    return adv


def update(net: AdversaryNet, opt: torch.optim.Optimizer, b: Batch, cfg: PPOConfig, rng: np.random.Generator) -> dict:
    """cfg.epochs passes of minibatch PPO over one iteration; returns mean losses."""
    fired = b.fired
    a = b.adv[fired]
    norm_adv = torch.zeros_like(b.adv)
    norm_adv[fired] = (a - a.mean()) / (a.std() + 1e-8) if len(a) > 1 else a
    stats = []
    for _ in range(cfg.epochs):
        for idx in np.array_split(rng.permutation(len(b.adv)), max(1, len(b.adv) // cfg.minibatch)):
            i = torch.from_numpy(idx)
            s = net.scores(b.actor_x[i])
            q = torch.exp(plackett_luce_logp(s, b.order[i]) - b.logp[i])
            f = fired[i].float()
            surrogate = torch.min(q * norm_adv[i], q.clamp(1 - cfg.clip, 1 + cfg.clip) * norm_adv[i])
            probs = torch.softmax(s, -1)
            entropy = -(probs * torch.log(probs + 1e-12)).sum(-1)
            k = f.sum().clamp_min(1.0)
            policy_loss = -(surrogate * f).sum() / k - cfg.entropy * (entropy * f).sum() / k
            value_loss = ((net.critic(b.critic_z[i]).squeeze(-1) - b.ret[i]) ** 2).mean()
            opt.zero_grad()
            (policy_loss + cfg.value_coef * value_loss).backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            stats.append((policy_loss.item(), value_loss.item()))
    return {"policy_loss": float(np.mean([s[0] for s in stats])), "value_loss": float(np.mean([s[1] for s in stats]))}
