"""A team's clean figures with 95 % confidence intervals and how spread its policy is, under one execution mode.

Episodes 0 .. n-1 of the ``team_evaluation`` seed range, run as ``generator/rollout/evaluate.py`` runs them
(the same per-episode metrics, so the means equal ``evaluate``'s). For every per-episode figure x_e:

    mean +- 1.96 s / sqrt(n)                                    (s the sample standard deviation over episodes)
    adv_over_coop = mean(A) / mean(C), +- 1.96 sqrt(Var(A - R C) / n) / mean(C)   (the delta method, R the ratio)

deception adds ``adversary_return`` (the adversary's episode reward sum: it is trained with the team). The
policy figures (``streams.metrics.policy_spread``) are over every clean step of every agent of a role, pi(.|o_i)
at the states the run visits: mean entropy and the share of steps whose second-best primitive has pi >= 0.05.
"""

from __future__ import annotations

import numpy as np

from marlguard.streams import metrics
from marlguard.streams.envspec import env_spec

Z95 = 1.959964


def _mean_ci(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, dtype=np.float64)
    half = Z95 * x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")
    return {"mean": float(x.mean()), "ci95": float(half)}


def _ratio_ci(a: np.ndarray, c: np.ndarray) -> dict[str, float]:
    r = a.mean() / c.mean()
    half = Z95 * np.sqrt(np.var(a - r * c, ddof=1) / len(a)) / c.mean() if len(a) > 1 else float("nan")
    return {"mean": float(r), "ci95": float(half)}


def _rollout(team, n: int, execution: str) -> tuple[dict, np.ndarray]:
    """The evaluation rollout and pi of every step, (T, B, N, 5)."""
    from marlguard.generator.rollout import evaluate as ev

    seen = []

    def act(obs):
        p, executed = team.policy(obs)
        seen.append(p)
        return p if execution == "sampled" else executed

    ro = ev.rollout(act, team.env, ev.episode_seeds(n), execution=execution)
    return ro, np.stack(seen)


def policy_figures(env: str, probs: np.ndarray) -> dict[str, dict]:
    """role -> ``metrics.policy_spread`` of ``probs`` (..., N, 5): spread "agents"; deception "good" and
    "adversary"."""
    spec = env_spec(env)
    if spec.name == "spread":
        return {"agents": metrics.policy_spread(probs)}
    return {"good": metrics.policy_spread(probs[..., list(spec.good_agents), :]),
            "adversary": metrics.policy_spread(probs[..., list(spec.adversaries), :])}


def team_report(team, episodes: int = 1000, execution: str = "sampled") -> dict:
    """{env, team_id, execution, episodes, metrics: name -> {mean, ci95}, policy: role -> figures}."""
    from marlguard.generator.rollout import evaluate as ev
    from marlguard.generator.rollout.execution import check_execution

    check_execution(execution)
    spec = env_spec(team.env)
    ro, probs = _rollout(team, episodes, execution)
    table = ev.episode_table(team.env, ro)
    if spec.name == "deception":
        table["adversary_return"] = ro["rewards"][:, :, list(spec.adversaries)].sum(axis=(1, 2))
    figures = {("deceive_frac" if k == "deceived" else k): _mean_ci(v) for k, v in table.items()}
    if spec.name == "deception":
        figures["adv_over_coop"] = _ratio_ci(table["adversary_dist"], table["coop_dist"])
    return {"env": team.env, "team_id": team.team_id, "execution": execution, "episodes": episodes,
            "metrics": figures, "policy": policy_figures(team.env, probs)}


COLUMNS = {"spread": ("occupied_landmarks", "team_return"),
           "deception": ("coop_dist", "adversary_dist", "adv_over_coop", "deceive_frac", "team_return",
                         "adversary_return")}


def markdown(reports: list[dict]) -> str:
    """One table per env: a row per (team, execution), each figure as mean +- 95 % CI, then the policy's."""
    out = []
    for env in dict.fromkeys(r["env"] for r in reports):
        rows = [r for r in reports if r["env"] == env]
        roles = list(rows[0]["policy"])
        head = ["team", "execution", *COLUMNS[env], *(f"H(pi) {r}" for r in roles), *(f"2nd>=0.05 {r}" for r in roles)]
        out += [f"{env}, {rows[0]['episodes']} team_evaluation episodes:", "",
                "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            cells = [f"`{r['team_id'][:12]}`", r["execution"]]
            cells += [f"{r['metrics'][k]['mean']:.3f} ± {r['metrics'][k]['ci95']:.3f}" for k in COLUMNS[env]]
            cells += [f"{r['policy'][role]['entropy']:.3f}" for role in roles]
            cells += [f"{r['policy'][role]['second_best_share']:.3f}" for role in roles]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)
