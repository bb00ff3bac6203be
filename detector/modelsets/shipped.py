"""Where the shipped model sets live: ``detector/model_sets/<execution>/<env>/``.

A set is made for one execution mode of the team (the mode of the data it was fitted on, recorded in its
manifest: ``ModelSet.execution``), so the shipped sets are keyed by (mode, env): a command picks the set of
the mode its data was generated under, never the other one.
"""

from __future__ import annotations

from pathlib import Path

from marlguard.streams.errors import UsageError

MODEL_SETS_DIR = Path(__file__).resolve().parent.parent / "model_sets"
SHIPPED_EXECUTIONS = ("soft", "sampled")  # the generator's modes (generator/rollout/execution.py EXECUTIONS)


def shipped_model_set_dir(env: str, execution: str) -> Path:
    """The folder of the shipped set for ``env`` data executed ``execution``; UsageError for an unknown mode."""
    if execution not in SHIPPED_EXECUTIONS:
        raise UsageError(f"no shipped model sets for {execution!r} execution; known: {', '.join(SHIPPED_EXECUTIONS)}")
    return MODEL_SETS_DIR / execution / env


def check_set_execution(ms, folder, execution: str) -> None:
    """Refuses (UsageError, one line naming ``folder``) model set ``ms`` when it was fitted on data of another
    execution mode than ``execution``, the mode of the data it is to score."""
    if ms.execution != execution:
        raise UsageError(f"{folder}: model set {ms.id} was fitted on {ms.execution} execution, the data is "
                         f"{execution}; use a set fitted on {execution} data (the shipped one: leave out --models)")
