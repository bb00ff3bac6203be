"""Saving and loading black-box models: ``models.pt`` (torch state dicts, read with weights_only) and
``manifest.json`` (provenance, held-out figures, the sha256 of models.pt, and the team id and execution mode
they were made for: models that record no mode are soft); optionally ``action_effect.json`` (the learned
action effect, ``action_effect``), its sha256 and how it was made under the manifest's "action_effect". Loading checks the checksum and refuses models
made for another team or another execution mode with a one-line error. The shipped models are kept per
execution mode, ``blackbox_models/<mode>/<env>/`` (``shipped_dir``): a run loads the folder of its own mode.
"""

from __future__ import annotations

from pathlib import Path

import torch

from marlguard.generator.blackbox.actions import ActionCodec
from marlguard.generator.blackbox.bc_model import BCNet
from marlguard.generator.blackbox.replica import BlackBoxModels
from marlguard.generator.blackbox.transition import TransitionNet
from marlguard.generator.maddpg.team import shipped_team_dir
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, check_execution, check_made_for, made_for
from marlguard.streams.artifacts import (
    atomic_path,
    read_json,
    sha256_file,
    verify_sha256,
    with_provenance,
    write_json,
)
from marlguard.streams.errors import ArtifactError

FORMAT = "marlguard-blackbox/1"
SHIPPED = Path(__file__).resolve().parent.parent / "blackbox_models"  # <mode>/<env>/ below it


class BlackBoxLoadError(ArtifactError):
    """Black-box models that cannot be used here; the message says what does not match."""


def save(models: BlackBoxModels, out_dir: str | Path, manifest: dict | None = None) -> dict:
    """Write models.pt and manifest.json (with provenance) into ``out_dir``, each whole or not at all;
    returns the manifest."""
    out = Path(out_dir)
    cfg = models.manifest.get("config", {})
    payload = {"format": FORMAT, "env": models.env, "team_id": models.team_id, "window": models.window,
               "gain": models.codec.gain, "obs_sizes": list(models.spec.obs_sizes),
               "hidden": models.bc.trunk.hidden_size, "head_hidden": models.bc.heads[0].hidden_size,
               "transition_hidden": models.transition.net[0].out_features,
               "bc": models.bc.state_dict(), "transition": models.transition.state_dict()}
    pt = out / "models.pt"
    with atomic_path(pt) as tmp:
        torch.save(payload, tmp)
    man = with_provenance({**(manifest or {}), "format": FORMAT, "env": models.env, "team_id": models.team_id,
                           "window": models.window, "gain": models.codec.gain, "config": cfg,
                           "execution": made_for(models.manifest), "file": "models.pt",
                           "sha256": sha256_file(pt)})
    write_json(out / "manifest.json", man, indent=2)
    models.manifest = man
    return man


def _read_manifest(path: Path) -> dict:
    man = read_json(path, "black-box manifest", BlackBoxLoadError)
    if not isinstance(man, dict):
        raise BlackBoxLoadError(f"black-box manifest {path} is not a JSON object")
    return man


def load(path: str | Path, team_id: str | None = None, compromised: int | None = None,
         execution: str = DEFAULT_EXECUTION) -> BlackBoxModels:
    """Black-box models from a directory; ``team_id`` given: refuse models made for another team; refuse
    models made for another execution mode than ``execution``."""
    d = Path(path)
    man = _read_manifest(d / "manifest.json")
    pt = d / "models.pt"
    if not pt.is_file():
        raise BlackBoxLoadError(f"black-box models not found: {pt}")
    if man.get("format") != FORMAT:
        raise BlackBoxLoadError(f"{d}: format {man.get('format')!r}, expected {FORMAT!r}")
    if team_id is not None and man.get("team_id") != team_id:
        raise BlackBoxLoadError(f"black-box models at {d} were made for team {str(man.get('team_id'))[:16]}..., "
                                f"not team {team_id[:16]}...")
    check_made_for(made_for(man), execution, d / "manifest.json", BlackBoxLoadError)
    verify_sha256(pt, man.get("sha256"), BlackBoxLoadError)
    try:
        p = torch.load(pt, map_location="cpu", weights_only=True)
        if p.get("team_id") != man.get("team_id") or p.get("env") != man.get("env"):
            raise BlackBoxLoadError(f"{pt}: team or env differ from the manifest's")
        sizes = tuple(int(s) for s in p["obs_sizes"])
        bc = BCNet(sizes, int(p["hidden"]), int(p["head_hidden"]))
        bc.load_state_dict(p["bc"])
        tr = TransitionNet(sizes, int(p["transition_hidden"]))
        tr.load_state_dict(p["transition"])
        models = BlackBoxModels(p["env"], p["team_id"], bc, tr, ActionCodec(float(p["gain"])), int(p["window"]),
                                compromised, man)
    except BlackBoxLoadError:
        raise
    except Exception as e:  # noqa: BLE001 - any unpickling or shape failure is a bad checkpoint
        raise BlackBoxLoadError(f"cannot read black-box models {pt}: {type(e).__name__}: {e}".replace("\n", " ")) from None
    if models.spec.obs_sizes != sizes:
        raise BlackBoxLoadError(f"{pt}: observation sizes {sizes} differ from {models.env}'s {models.spec.obs_sizes}")
    return models.use_effect(_effect(d, man))


def _effect(d: Path, man: dict):
    """The action effect the manifest records, checked against its sha256 and the models' team; None if none."""
    entry = man.get("action_effect")
    if entry is None:
        return None
    from marlguard.generator.blackbox.action_effect import FILE, read_effect

    if not isinstance(entry, dict) or "sha256" not in entry:
        raise BlackBoxLoadError(f"{d / 'manifest.json'}: its action_effect entry records no sha256")
    effect = read_effect(d / FILE, entry["sha256"], BlackBoxLoadError)
    if effect.team_id != man.get("team_id") or effect.env != man.get("env"):
        raise BlackBoxLoadError(f"{d / FILE}: team or env differ from the manifest's")
    return effect


def save_effect(effect, out_dir: str | Path, command: str = "") -> dict:
    """Writes ``action_effect.json`` into the models folder ``out_dir`` and records its sha256 (and the
    command, episodes, residual) in their manifest; returns the entry."""
    d = Path(out_dir)
    man = _read_manifest(d / "manifest.json")
    if effect.team_id != man.get("team_id") or effect.env != man.get("env"):
        raise BlackBoxLoadError(f"the action effect was fitted for another team or env than the models in {d}")
    path = effect.save(d)
    man["action_effect"] = with_provenance({"file": path.name, "sha256": sha256_file(path), "episodes": effect.episodes,
                                            "residual": effect.residual, "command": command})
    write_json(d / "manifest.json", man, indent=2)
    return man["action_effect"]


def shipped_dir(env: str, execution: str) -> Path:
    """The folder of the shipped models of ``env`` made under ``execution``."""
    return SHIPPED / check_execution(execution) / env


def load_shipped_blackbox(env: str, team_id: str | None = None, compromised: int | None = None,
                          execution: str = DEFAULT_EXECUTION) -> BlackBoxModels:
    """The shipped black-box models of ``env``, checked against ``team_id`` (default: the shipped team's) and
    ``execution``."""
    if team_id is None:
        team_id = _read_manifest(shipped_team_dir(env) / "manifest.json")["sha256"]
    d = shipped_dir(env, execution)
    if not (d / "manifest.json").is_file():
        raise BlackBoxLoadError(f"no shipped black-box models of {env} for {execution} execution in {d}; make them "
                                f"with `marlguard recon --env {env} --execution {execution} --out DIR`, pass --blackbox DIR")
    return load(d, team_id, compromised, execution)


def load_for_team(team, path: str | Path | None = None, compromised: int | None = None,
                  execution: str = DEFAULT_EXECUTION) -> BlackBoxModels:
    """The attacker's learned models for ``team`` (the object ``Attack.use_replica`` takes): those in ``path``,
    or with ``path`` None the shipped ones of the team's environment; refused when made for another team or
    another execution mode."""
    if path:
        return load(path, team.team_id, compromised, execution)
    return load_shipped_blackbox(team.env, team.team_id, compromised, execution)
