"""The ``--execution`` flag of every command that runs a team (generator/rollout/execution.py)."""

from __future__ import annotations


def add_execution_flag(p) -> None:
    """``--execution soft|sampled`` on parser ``p`` (default soft: what the shipped artifacts were made for)."""
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, EXECUTIONS

    p.add_argument("--execution", choices=EXECUTIONS, default=DEFAULT_EXECUTION,
                   help="how the team's policy is executed: sampled, a one-hot draw from pi per agent and step (from "
                        "streams keyed by a run secret that is never recorded); soft, the policy's own vector, "
                        f"which reveals pi (default {DEFAULT_EXECUTION}: what the shipped tables, black-box models "
                        "and adversarial policies were made for; an artifact made for the other mode is refused)")
