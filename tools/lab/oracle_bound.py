"""How far one compromised agent can hurt the deception team (issue 13): the planning oracle beside the
adversarial policy on the sweep's paired seeds, with where the damage comes from.

Every run plays the same episodes (the first n of the ``sweeps`` seed range, as ``rollout.effect`` and the
sweep) under sampled execution, so every figure is paired with the clean team:

    drop %  = (R_clean - R_attack) / |R_clean| x 100 with the 95 % interval of the paired mean
              (``rollout.effect.paired_drop``), and the paired difference to the adversarial policy

and the team reward's decomposition (deception: R = G sum_t (d_0 - min_{j good} d_j), G good agents,
d_i = |p_i - target| after each step, read back from the rewards: d_0 = -r_0, min_j d_j = d_0 - r_good):

    R_clean - R_attack = G (sum_t min d^attack - sum_t min d^clean)      "cover lost" (no good agent near)
                       + G (sum_t d_0^clean - sum_t d_0^attack)          "adversary in" (it comes closer)

beside the compromised agent's and its teammate's own mean distances to the target and the share of steps
at which the teammate is the nearest good agent (does the attack lure the teammate away, or lead the
adversary in?).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from marlguard.generator.rollout.effect import paired_drop
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams import metrics
from marlguard.streams.seeds import seed_range

logger = logging.getLogger(__name__)


def episodes_of(team, attack, n: int, seed: int, batch: int = 250) -> dict[str, np.ndarray]:
    """Per episode (n,): team return, realised rate and the decomposition's sums and means (module doc)."""
    cfg = RolloutConfig(episodes=n, seed=seed, batch=min(n, batch), execution="sampled")
    parts = [_decompose(team.spec, b) for b in rollout(team, attack, cfg)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _decompose(spec, b) -> dict[str, np.ndarray]:
    good = list(spec.good_agents)
    d0 = -b.rewards[:, :, 0]  # (B, T) the adversary's distance to the target after each step
    min_d = d0 - b.rewards[:, :, good[0]]
    pos = metrics.states_after(b.agent_pos, b.final_agent_pos)  # (B, T, N, 2)
    lms = metrics.states_after(b.landmark_pos, b.final_landmark_pos)
    target = lms[np.arange(len(b.target)), :, b.target]  # (B, T, 2)
    dist = np.linalg.norm(pos - target[:, :, None], axis=-1)  # (B, T, N)
    m = b.compromised
    mate = next(j for j in good if j != m)
    return {"team_return": b.summaries()["team_return"], "rate": b.overridden.mean(axis=1),
            "sum_min_good": min_d.sum(1), "sum_adversary": d0.sum(1), "compromised_dist": dist[:, :, m].mean(1),
            "teammate_dist": dist[:, :, mate].mean(1), "teammate_nearest": (dist[:, :, mate] <= dist[:, :, m]).mean(1)}


def paired(s: dict, other: dict, clean: dict) -> tuple[float, float]:
    """(mean of R_other - R_s over the paired episodes, its 95 % half-width), in % of |R_clean|: how many
    points more drop ``s`` has than ``other``."""
    d = other["team_return"] - s["team_return"]
    r_clean = abs(clean["team_return"].mean())
    return float(d.mean() / r_clean * 100), float(1.96 * d.std(ddof=1) / np.sqrt(len(d)) / r_clean * 100)


def row(name: str, s: dict, clean: dict, reference: dict | None, n_good: int, seconds: float) -> dict:
    """One attack's figures against the clean run (and the paired difference to ``reference``)."""
    drop, ci = paired_drop(clean["team_return"], s["team_return"])
    r_clean = abs(clean["team_return"].mean())
    cover = n_good * (s["sum_min_good"] - clean["sum_min_good"]).mean() / r_clean * 100
    lead = n_good * (clean["sum_adversary"] - s["sum_adversary"]).mean() / r_clean * 100
    out = {"attack": name, "episodes": len(s["team_return"]), "rate": float(s["rate"].mean()),
           "team_return": float(s["team_return"].mean()), "drop_pct": drop, "drop_ci": ci,
           "cover_lost_pct": float(cover), "adversary_in_pct": float(lead),
           "min_good_dist": float(s["sum_min_good"].mean() / 25), "adversary_dist": float(s["sum_adversary"].mean() / 25),
           "compromised_dist": float(s["compromised_dist"].mean()), "teammate_dist": float(s["teammate_dist"].mean()),
           "teammate_nearest": float(s["teammate_nearest"].mean()), "seconds": seconds}
    if reference is not None:
        out["vs_reference"], out["vs_reference_ci"] = paired(s, reference, clean)
    return out


def oracle_bound(team, attacks: list[tuple[str, object]], episodes: int = 200, skip: int = 0,
                 versus: dict[str, str] | None = None) -> list[dict]:
    """Rows for the clean team, then each (name, attack) in order on the same seeds (episodes ``skip`` ..
    ``skip + episodes - 1`` of the sweeps range); every row after the first attack carries its paired
    difference to the first (the reference: the adversarial policy), and a row named in ``versus`` its
    paired difference to the earlier row named there ("vs", "vs_pair", "vs_pair_ci": e.g. black - white)."""
    seed = seed_range("sweeps").take(skip + episodes).start + skip
    n_good = len(team.spec.good_agents)
    t0 = time.perf_counter()
    clean = episodes_of(team, None, episodes, seed)
    rows = [row("none", clean, clean, None, n_good, time.perf_counter() - t0)]
    reference, runs = None, {}
    for name, attack in attacks:
        t0 = time.perf_counter()
        s = runs[name] = episodes_of(team, attack.ready(team, "sampled"), episodes, seed)
        rows.append(row(name, s, clean, reference, n_good, time.perf_counter() - t0))
        if name in (versus or {}):
            rows[-1]["vs"] = versus[name]
            rows[-1]["vs_pair"], rows[-1]["vs_pair_ci"] = paired(s, runs[versus[name]], clean)
        logger.info("%s", rows[-1])
        reference = s if reference is None else reference
    return rows


def markdown(rows: list[dict]) -> str:
    """The rows as a markdown table (drop and the decomposition in % of |R_clean|)."""
    head = ("| attack | rate | return | drop % (95 % CI) | vs first attack | cover lost | adversary in | min good d | "
            "adversary d | compromised d | teammate d | teammate nearest | s |")
    pairs = any("vs_pair" in r for r in rows)
    if pairs:
        head = head.replace(" vs first attack |", " vs first attack | vs pair |")
    lines = [head, "|" + "---|" * (13 + pairs)]
    for r in rows:
        vs = f"{r['vs_reference']:+.1f} ± {r['vs_reference_ci']:.1f}" if "vs_reference" in r else ""
        if pairs:
            vs += f" | {r['vs_pair']:+.1f} ± {r['vs_pair_ci']:.1f} vs {r['vs']}" if "vs_pair" in r else " | "
        lines.append(f"| {r['attack']} | {r['rate']:.3f} | {r['team_return']:.2f} | {r['drop_pct']:.1f} ± "
                     f"{r['drop_ci']:.1f} | {vs} | {r['cover_lost_pct']:.1f} | {r['adversary_in_pct']:.1f} | "
                     f"{r['min_good_dist']:.3f} | {r['adversary_dist']:.3f} | {r['compromised_dist']:.3f} | "
                     f"{r['teammate_dist']:.3f} | {r['teammate_nearest']:.2f} | {r['seconds']:.0f} |")
    return "\n".join(lines)
