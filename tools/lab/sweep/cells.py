"""Which sweep cells can run: each (attack, setting, rate) is put through the checks `marlguard generate`
makes before a run (make_attack, the black-box models, the calibration table), and a refusal becomes a
status with the generator's own one-line reason instead of a crash.

    setting unavailable   make_attack refused the setting, or the black-box models could not be loaded
    rate unreachable      the calibration table's max_rate is below the requested rate (stealthy)
    not calibrated        any other refusal of the threshold (no table, a table of another team)
    not trained           no adversarial policy for this env, setting, agent and team

Every check is made for the sweep's execution mode: an artifact made for the other one is a refusal.

An attack whose table caps its reach (``capped``) and that could not reach a requested rate also gets a
cell at its highest reachable rate, so its curve ends where the attack really ends.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.tools.lab.evaluation.protocol import plan


@dataclass
class SweepCell:
    key: tuple[str, str, float]  # (attack, setting, requested rate)
    status: str = "ok"
    note: str = ""


@dataclass
class CheckedGrid:
    team: object
    replica: object | None
    cells: list[SweepCell] = field(default_factory=list)


def check_cells(env: str, attacks: list[str] | None, settings: list[str], rates: list[float],
                models: str | None = None, compromised: int | None = None,
                extend_reach: bool = True, adversary: str | None = None,
                team_dir: str | None = None, execution: str = DEFAULT_EXECUTION) -> CheckedGrid:
    """The shipped team of ``env`` (or the one in ``team_dir``) and every cell of the grid with its status
    under ``execution`` (ValueError: no such team)."""
    from marlguard.generator.maddpg.team import load_shipped, load_team

    team = load_team(team_dir, env=env) if team_dir else load_shipped(env)
    if compromised is not None and not 0 <= compromised < team.spec.n_agents:
        raise ValueError(f"--compromised: agent {compromised} is not one of 0..{team.spec.n_agents - 1} in {env}")
    replica, why = _replica(team, models, execution) if "black" in settings else (None, "")
    grid = CheckedGrid(team, replica)
    for key in plan(env, attacks, settings, rates, execution):
        status, note, reach = _check(team, key, replica, why, compromised, adversary, execution)
        grid.cells.append(SweepCell(key, status, note))
        extra = (key[0], key[1], reach)
        if (extend_reach and status == "rate unreachable" and reach is not None and reach > 0
                and all(c.key != extra for c in grid.cells)):
            grid.cells.append(SweepCell(extra, "ok", f"highest rate its calibration table reaches ({reach:.3f})"))
    return grid


def _replica(team, models: str | None, execution: str):
    """(the attacker's black-box models, "") or (None, why they cannot be had here)."""
    from marlguard.generator.blackbox import load_for_team

    try:
        return load_for_team(team, models, execution=execution), ""
    except ValueError as err:
        return None, f"black-box models unavailable: {err}"


def _check(team, key, replica, why: str, compromised: int | None,
           adversary: str | None = None, execution: str = DEFAULT_EXECUTION) -> tuple[str, str, float | None]:
    """(status, note, max reachable rate or None) of one cell, by the generator's own refusals."""
    from marlguard.generator.attacks import attack_options, make_attack

    name, setting, rate = key
    try:
        attack = make_attack(name, rate, setting, compromised, **attack_options(adversary).get(name, {}))
    except ValueError as err:
        return "setting unavailable", str(err), None
    if setting == "black":
        if replica is None:
            return "setting unavailable", why, None
        attack.use_replica(replica)
    if not attack.needs_threshold_table:
        try:
            attack.ready(team, execution)
        except ValueError as err:
            return "not trained", str(err), None
        return "ok", "", None
    try:
        attack.ready(team, execution)
    except ValueError as err:
        reach = _max_rate(team, attack, execution)
        return ("rate unreachable" if reach is not None and rate > reach else "not calibrated"), str(err), reach
    return "ok", "", None


def _max_rate(team, attack, execution: str) -> float | None:
    """The highest rate the attack's table reaches on ``team`` (None: no usable table)."""
    from marlguard.generator.attacks.calibration import load_table

    try:
        return load_table(team.env, attack.name, attack.setting, attack.m_, team.team_id,
                          execution=execution).max_rate
    except ValueError:
        return None
