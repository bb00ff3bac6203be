"""Saving and loading adversarial policies.

A directory holds one weights file per (setting, compromised agent), ``<setting>-agent<m>.pt`` (a torch
state dict with its sizes, read with weights_only), and ``manifest.json`` with one entry per file:
provenance (command, seed, config, wall time), the training curve's ends, the team id the policy was
trained against, the execution mode it was trained under (an entry without one is soft) and the file's
sha256. Loading checks all of them and says in one line what does not fit. The shipped policies are kept
per execution mode, ``adversary_policies/<mode>/<env>/`` (``shipped_dir``): a run loads its own mode's.
"""

from __future__ import annotations

from pathlib import Path

import torch

from marlguard.generator.adversary.policy import AdversaryNet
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

FORMAT = "marlguard-adversary/1"
SHIPPED = Path(__file__).resolve().parent.parent / "adversary_policies"  # <mode>/<env>/ below it


class AdversaryLoadError(ArtifactError):
    """An adversarial policy that cannot be used here; the message says what does not match."""


def file_name(setting: str, m: int) -> str:
    return f"{setting}-agent{int(m)}.pt"


def shipped_dir(env: str, execution: str) -> Path:
    """The folder of the shipped policies of ``env`` trained under ``execution``."""
    return SHIPPED / check_execution(execution) / env


def read_manifest(d: Path) -> dict:
    path = d / "manifest.json"
    man = read_json(path, "adversary manifest", AdversaryLoadError, missing_ok=True)
    if man is None:
        return {}
    if not isinstance(man, dict):
        raise AdversaryLoadError(f"adversary manifest {path} is not a JSON object")
    return man


def save(net: AdversaryNet, out_dir: str | Path, env: str, setting: str, team_id: str, entry: dict,
         execution: str = DEFAULT_EXECUTION) -> dict:
    """Write the weights and this policy's manifest entry (with provenance and the ``execution`` mode it was
    trained under; other entries kept), each whole or not at all; returns the entry."""
    d = Path(out_dir)
    name = file_name(setting, net.m)
    pt = d / name
    payload = {"format": FORMAT, "env": env, "setting": setting, "team_id": team_id, "m": net.m,
               "obs_sizes": list(net.obs_sizes), "hidden": net.actor[0].out_features,
               "critic_hidden": net.critic[0].out_features, "state": net.state_dict()}
    with atomic_path(pt) as tmp:
        torch.save(payload, tmp)
    man = read_manifest(d)
    man[name] = with_provenance({**entry, "format": FORMAT, "env": env, "setting": setting, "compromised": net.m,
                                 "team_id": team_id, "execution": execution, "sha256": sha256_file(pt)})
    write_json(d / "manifest.json", man, indent=2)
    return man[name]


def load(path: str | Path, env: str, setting: str, m: int, team_id: str,
         execution: str = DEFAULT_EXECUTION) -> AdversaryNet:
    """The adversarial policy for (env, setting, agent m) against team ``team_id``, trained under
    ``execution``, from a directory."""
    d = Path(path)
    name = file_name(setting, m)
    entry = read_manifest(d).get(name)
    pt = d / name
    if entry is None or not pt.is_file():
        raise AdversaryLoadError(f"no {setting}-box adversarial policy for agent {m} in {d} (train one with "
                                 f"`marlguard train-adversary --env {env} --setting {setting} --compromised {m} "
                                 f"--out DIR` and pass --adversary DIR)")
    if entry.get("team_id") != team_id:
        raise AdversaryLoadError(f"adversarial policy {pt} was trained against team "
                                 f"{str(entry.get('team_id'))[:16]}..., not team {team_id[:16]}...")
    check_made_for(made_for(entry), execution, pt, AdversaryLoadError)
    verify_sha256(pt, entry.get("sha256"), AdversaryLoadError)
    try:
        p = torch.load(pt, map_location="cpu", weights_only=True)
        if (p.get("env"), p.get("setting"), p.get("team_id"), int(p.get("m", -1))) != (env, setting, team_id, m):
            raise AdversaryLoadError(f"{pt}: env, setting, team or agent differ from its manifest entry")
        net = AdversaryNet(tuple(int(s) for s in p["obs_sizes"]), m, int(p["hidden"]), int(p["critic_hidden"]))
        net.load_state_dict(p["state"])
    except AdversaryLoadError:
        raise
    except Exception as e:  # noqa: BLE001 - any unpickling or shape failure is a bad checkpoint
        raise AdversaryLoadError(f"cannot read adversarial policy {pt}: {type(e).__name__}: {e}".replace("\n", " ")) from None
    net.eval()
    net.manifest = entry
    return net
