"""Shipped rate -> threshold tables of the thresholded attacks, one JSON per env x attack x setting x agent.

A table maps requested rates to the threshold b whose *closed-loop* realised rate (attacked rollouts on
the ``attack_calibration`` seeds, see ``calibrate_loop``) equals them. Off-grid rates interpolate
linearly between grid rows, with the bounds (rate 0, the highest score seen) and (max_rate, the lowest
finite score seen) at the ends; rates up to ``max_rate`` (1 except for the stealthy attack) work.
Every table records the team id it was made for; using it on another team is an error.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from marlguard.streams.errors import ArtifactError, UsageError

FORMAT = "marlguard-attack-calibration/1"
TABLE_DIR = Path(__file__).resolve().parent / "calibrations"
RATE_GRID = tuple(round(0.05 * k, 2) for k in range(1, 20))  # 0.05 .. 0.95
REACH_SLACK = 0.02  # a rate this close above max_rate still counts as reachable (fires everywhere it can)


def table_path(env: str, attack: str, setting: str, compromised: int, root: Path = TABLE_DIR) -> Path:
    return Path(root) / f"{env}_{attack}_{setting}_m{compromised}.json"


def regenerate_hint(env: str, attack: str, setting: str) -> str:
    # --out names the folder tables are loaded from: the command writes elsewhere unless told.
    return (f"marlguard calibrate --env {env} --attack {attack} --setting {setting} --out {TABLE_DIR}")


@dataclass
class CalibrationTable:
    """rates (ascending) -> thresholds (descending); ``realised`` the closed-loop rate each achieved."""

    env: str
    attack: str
    setting: str
    compromised: int
    team_id: str
    episode_len: int
    rates: list[float]
    thresholds: list[float]
    realised: list[float]
    max_rate: float
    score_max: float
    score_min: float
    manifest: dict = field(default_factory=dict)

    def threshold(self, rate: float) -> float:
        """b(rate) by linear interpolation; -inf at or above max_rate; an error beyond reach."""
        if rate > self.max_rate + REACH_SLACK:
            raise UsageError(f"{self.attack}/{self.setting} on {self.env} reaches at most a rate of "
                             f"{self.max_rate:.3f} on team {self.team_id[:12]}; {rate} was requested")
        if rate >= self.max_rate:
            return -np.inf
        r = [0.0] + list(self.rates) + [self.max_rate]
        b = [self.score_max] + list(self.thresholds) + [self.score_min]
        keep = [k for k in range(len(r)) if k == 0 or r[k] > r[k - 1]]  # strictly increasing for interp
        return float(np.interp(rate, [r[k] for k in keep], [b[k] for k in keep]))

    def to_json(self) -> dict:
        return {"format": FORMAT, **asdict(self)}

    def save(self, root: Path = TABLE_DIR) -> Path:
        path = table_path(self.env, self.attack, self.setting, self.compromised, root)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path


def read_table(path: Path) -> CalibrationTable:
    """A table from its JSON file; a one-line error for anything else."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ArtifactError(f"unreadable attack calibration {path}: {e}".replace("\n", " ")) from None
    if d.pop("format", None) != FORMAT:
        raise ArtifactError(f"{path} is not an attack calibration table ({FORMAT})")
    return CalibrationTable(**d)


def load_table(env: str, attack: str, setting: str, compromised: int, team_id: str,
               root: Path = TABLE_DIR) -> CalibrationTable:
    """The shipped table for this attack, checked against the team it is used on."""
    path = table_path(env, attack, setting, compromised, root)
    if not path.is_file():
        raise ArtifactError(f"no {attack}/{setting} calibration for {env} agent {compromised} ({path.name}); "
                         f"make it with: {regenerate_hint(env, attack, setting)}")
    table = read_table(path)
    if team_id and table.team_id != team_id:
        raise ArtifactError(f"{path.name} was calibrated for team {table.team_id[:12]}, not {team_id[:12]}; "
                         f"recalibrate with: {regenerate_hint(env, attack, setting)} --team PATH")
    return table
