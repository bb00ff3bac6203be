"""Starting a training run from a trained team (``TrainConfig.init``, ``marlguard train --init TEAM_DIR``).

What a team directory holds decides how far the learner starts from it:

- the actors (team.pt, always): every group's actor mu_g and its target mu'_g <- mu_g;
- the critics (critics.pt, written beside team.pt by ``train`` since fine-tuning exists; the shipped teams
  predate it and have none): Q_g and Q'_g, checked against the manifest's ``critics_sha256``. Without it the
  critics start fresh and are warmed up first: ``critic_warmup_updates`` critic-only updates
  (``Maddpg.actors_frozen_until``) on rows the frozen actors collected, before any actor moves.

critics.pt is a plain dict of tensors, ints and strings (``torch.load(weights_only=True)``), like team.pt.
"""

from __future__ import annotations

from pathlib import Path

import torch

from marlguard.generator.maddpg.learner import Maddpg
from marlguard.generator.maddpg.team import TeamLoadError, load_team
from marlguard.streams.artifacts import atomic_path, sha256_file, verify_sha256

CRITICS_FORMAT = "marlguard-critics/1"
CRITICS_FILE = "critics.pt"


def save_critics(learner: Maddpg, out_dir: str | Path) -> str:
    """Write every group's critic and target critic to out_dir/critics.pt (whole or not at all); its sha256."""
    path = Path(out_dir) / CRITICS_FILE
    payload = {"format": CRITICS_FORMAT,
               "groups": [{"members": list(g.members), "critic": g.critic.state_dict(),
                           "critic_t": g.critic_t.state_dict()} for g in learner.groups]}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return sha256_file(path)


def _load_actors(learner: Maddpg, team) -> None:
    by_members = {tuple(m): a for m, a in team.groups}
    for g in learner.groups:
        actor = by_members.get(tuple(g.members))
        if actor is None:
            raise TeamLoadError(f"init team {team.team_id[:12]} groups agents as {sorted(by_members)}, this run as "
                                f"{[g.members for g in learner.groups]} (share / agent_id must match)")
        if (actor.n_ids, actor.hidden) != (g.n_ids, g.actor.hidden):
            raise TeamLoadError(f"init team {team.team_id[:12]} actor of {g.members} has {actor.n_ids} ids and "
                                f"{actor.hidden} hidden units, this run {g.n_ids} and {g.actor.hidden}")
        g.actor.load_state_dict(actor.state_dict())
        g.actor_t.load_state_dict(actor.state_dict())


def _load_critics(learner: Maddpg, path: Path, manifest: dict) -> None:
    verify_sha256(path, manifest.get("critics_sha256"), TeamLoadError)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        if payload.get("format") != CRITICS_FORMAT:
            raise TeamLoadError(f"{path}: not a critics checkpoint ({payload.get('format')!r})")
        by_members = {tuple(c["members"]): c for c in payload["groups"]}
        for g in learner.groups:
            c = by_members[tuple(g.members)]
            g.critic.load_state_dict(c["critic"])
            g.critic_t.load_state_dict(c["critic_t"])
    except (KeyError, RuntimeError) as e:  # a group or a shape that does not match this run
        raise TeamLoadError(f"critics {path} do not fit this run: {type(e).__name__}: {e}".replace("\n", " ")) from None


def init_learner(learner: Maddpg, team_dir: str | Path, env: str, action_gain: float) -> dict:
    """Load the team at ``team_dir`` into ``learner``; returns what the manifest records of it:
    {init_team_id, init_team_dir, critics: "loaded" | "warm-up"}. Refuses (TeamLoadError, one line) a team of
    another env, action gain or grouping."""
    team_dir = Path(team_dir).parent if Path(team_dir).suffix == ".pt" else Path(team_dir)
    team = load_team(team_dir, env=env)
    if team.action_gain != float(action_gain):
        raise TeamLoadError(f"init team {team.team_id[:12]} executes with action gain {team.action_gain:g}, "
                            f"this run with {action_gain:g}")
    _load_actors(learner, team)
    critics = Path(team_dir) / CRITICS_FILE
    if critics.is_file():
        _load_critics(learner, critics, team.manifest)
    return {"init_team_id": team.team_id, "init_team_dir": str(team_dir),
            "critics": "loaded" if critics.is_file() else "warm-up"}
