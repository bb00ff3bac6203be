"""Where the shipped model sets live: ``detector/model_sets/<execution>/<env>/`` (the default sets: a defender
who sees only the streams) and ``detector/model_sets/owner/<execution>/<env>/`` (the owner's sets:
``policy_check`` on the team's exported policy, which only a defender who owns the team holds).

A set is made for one execution mode of the team (the mode of the data it was fitted on, recorded in its
manifest: ``ModelSet.execution``), so the shipped sets are keyed by (mode, env): a command picks the set of
the mode its data was generated under, never the other one. ``--models owner`` names the owner's set of
that mode and env (:func:`model_set_dir`); a folder called ``owner`` is given as ``./owner``.
"""

from __future__ import annotations

from pathlib import Path

from marlguard.streams.errors import UsageError

MODEL_SETS_DIR = Path(__file__).resolve().parent.parent / "model_sets"
SHIPPED_EXECUTIONS = ("soft", "sampled")  # the generator's modes (generator/rollout/execution.py EXECUTIONS)
OWNER = "owner"  # the folder of the owner's sets, and the --models word that names the shipped one


def shipped_model_set_dir(env: str, execution: str, owner: bool = False) -> Path:
    """The folder of the shipped set for ``env`` data executed ``execution`` (``owner``: the owner's set, with
    ``policy_check``); UsageError for an unknown mode."""
    if execution not in SHIPPED_EXECUTIONS:
        raise UsageError(f"no shipped model sets for {execution!r} execution; known: {', '.join(SHIPPED_EXECUTIONS)}")
    return (MODEL_SETS_DIR / OWNER if owner else MODEL_SETS_DIR) / execution / env


def model_set_dir(models: str | Path | None, env: str, execution: str) -> Path:
    """The folder a ``--models`` value names: None, the shipped default set of ``env`` and ``execution``;
    ``owner``, the shipped owner's set; anything else, that folder."""
    if models is None or str(models) == "":
        return shipped_model_set_dir(env, execution)
    if str(models) == OWNER:
        return shipped_model_set_dir(env, execution, owner=True)
    return Path(models)


def check_set_execution(ms, folder, execution: str) -> None:
    """Refuses (UsageError, one line naming ``folder``) model set ``ms`` when it was fitted on data of another
    execution mode than ``execution``, the mode of the data it is to score."""
    _refuse_other_mode(folder, ms.id, ms.execution, execution)


def check_folder_execution(folder, execution: str) -> None:
    """As ``check_set_execution`` from the manifest alone, before the set is loaded (a refusal costs no model
    loading); a manifest that cannot be read is left to the loader, whose errors say what is wrong with it."""
    import json

    try:
        manifest = json.loads((Path(folder) / "manifest.json").read_text())
        fitted, set_id = manifest["execution"], manifest.get("id", "?")
    except (OSError, ValueError, KeyError, TypeError):
        return
    _refuse_other_mode(folder, set_id, fitted, execution)


def _refuse_other_mode(folder, set_id: str, fitted: str, execution: str) -> None:
    if fitted != execution:
        raise UsageError(f"{folder}: model set {set_id} was fitted on {fitted} execution, the data is "
                         f"{execution}; use a set fitted on {execution} data (the shipped one: leave out --models)")
