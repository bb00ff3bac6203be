"""A trained MADDPG team: its actors, how their output is executed, and safe loading of shipped checkpoints.

Policy of agent i (group g(i), temperature T, one-hot id e_i only for actors trained with ids):
    pi(a | o_i) = softmax(mu_g([o_i, e_i]) / T)        over (no-op, -x, +x, -y, +y)
How pi is executed is a property of the run (``marlguard.generator.rollout.execution``, ``--execution``):

- sampled: agent i executes the one-hot e_K, K ~ Categorical(pi(.|o_i)), at the temperature T above (no
  sharpening), from its own seeded stream; what an observer of one action learns is one draw of pi.
- soft: agent i executes the team's own vector, ``act``. This is the degenerate case where every action
  reveals pi: the executed vector is a deterministic, invertible function of it
  (``marlguard.generator.blackbox.actions``), so whoever sees the actions sees the policy.

The team's own vector (the checkpoint's ``execution``, its soft format): "soft", the probability vector
itself is the continuous action a_i in [0, 1]^5, which mpe2 turns into the force u = 5 (a2 - a1, a4 - a3),
so ``act`` = ``probs`` cast to float32, deterministic; "gain" (action gain k > 1): a_i = min(1, k pi(.|o_i))
elementwise. Since pi sums to one, "soft" can push at most |u_x| + |u_y| <= 5; with k = 2 two primitives at
probability 0.5 each push at full force (a diagonal at 5 sqrt 2). The recorded action is always the executed
vector.

On disk a team is a directory with ``team.pt`` (a plain dict of tensors, ints, floats and strings, read with
``torch.load(weights_only=True)``, so nothing executable) and ``manifest.json`` (provenance, metrics and the
sha256 of team.pt, which is the team id).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from marlguard.generator.maddpg.nets import Actor
from marlguard.streams.artifacts import (
    atomic_path,
    read_json,
    sha256_file,
    verify_sha256,
    with_provenance,
    write_json,
)
from marlguard.streams.envspec import env_spec
from marlguard.streams.errors import ArtifactError

FORMAT = "marlguard-team/1"
EXECUTIONS = ("soft", "gain")


class TeamLoadError(ArtifactError):
    """A team checkpoint that cannot be used; the message says what does not match."""


class Team:
    """Actors of every agent of ``env``; ``groups`` = [(members, actor)], one actor per parameter group."""

    def __init__(self, env: str, groups: list[tuple[tuple[int, ...], Actor]], temperature: float = 1.0,
                 execution: str | None = None, team_id: str = "", manifest: dict | None = None,
                 action_gain: float = 1.0):
        execution = execution or ("soft" if action_gain == 1.0 else "gain")
        if execution not in EXECUTIONS or (execution == "soft") != (action_gain == 1.0):
            raise ValueError(f"execution {execution!r} with action gain {action_gain} is not one of "
                             f"{', '.join(EXECUTIONS)} (soft = gain 1)")
        self.action_gain = float(action_gain)
        self.env = env
        self.spec = env_spec(env)
        self.groups = groups
        self.temperature = float(temperature)
        self.execution = execution
        self.team_id = team_id
        self.manifest = manifest or {}
        self.n_agents = self.spec.n_agents
        self.obs_sizes = self.spec.obs_sizes
        covered = sorted(i for m, _ in groups for i in m)
        if covered != list(range(self.n_agents)):
            raise ValueError(f"groups cover agents {covered}, {env} has {self.n_agents}")
        for members, actor in groups:
            actor.eval()
            for i in members:
                if actor.obs_size != self.obs_sizes[i]:
                    raise ValueError(f"actor of agent {i} takes {actor.obs_size} observations, "
                                     f"{env} gives {self.obs_sizes[i]}")

    @torch.no_grad()
    def logits(self, obs_list) -> np.ndarray:
        """(B, N, 5) float32 logits z_i = mu_g(o_i) for per-agent observations ``obs_list[i]`` (B, obs_i)."""
        if len(obs_list) != self.n_agents:
            raise ValueError(f"{self.env} has {self.n_agents} agents, got {len(obs_list)} observations")
        b = np.shape(obs_list[0])[0]
        out = np.empty((b, self.n_agents, 5), dtype=np.float32)
        for members, actor in self.groups:
            xs = []
            for k, i in enumerate(members):
                o = np.asarray(obs_list[i], dtype=np.float32).reshape(b, -1)
                if o.shape[1] != self.obs_sizes[i]:
                    raise ValueError(f"agent {i} observation has {o.shape[1]} values, expected {self.obs_sizes[i]}")
                if actor.n_ids:
                    o = np.concatenate([o, np.broadcast_to(np.eye(actor.n_ids, dtype=np.float32)[k], (b, actor.n_ids))], 1)
                xs.append(o)
            z = actor(torch.from_numpy(np.concatenate(xs))).numpy().reshape(len(members), b, 5)
            out[:, list(members)] = z.transpose(1, 0, 2)
        return out

    def _softmax(self, z: np.ndarray) -> np.ndarray:
        z = z.astype(np.float64) / self.temperature
        z -= z.max(axis=-1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=-1, keepdims=True)

    def _execute(self, p: np.ndarray) -> np.ndarray:
        if self.action_gain != 1.0:
            p = np.minimum(1.0, self.action_gain * p)
        return np.clip(p.astype(np.float32), 0.0, 1.0)

    def probs(self, obs_list) -> np.ndarray:
        """(B, N, 5) float64: pi(a | o_i) = softmax(z_i / T) of every agent."""
        return self._softmax(self.logits(obs_list))

    def act(self, obs_list) -> np.ndarray:
        """(B, N, 5) float32 executed actions in [0, 1]: min(1, k pi) (k = 1, "soft": pi itself)."""
        return self._execute(self.probs(obs_list))

    def policy(self, obs_list) -> tuple[np.ndarray, np.ndarray]:
        """(pi(a|o), executed action) from one forward pass: what a rollout needs every step."""
        p = self.probs(obs_list)
        return p, self._execute(p)

    @torch.no_grad()
    def agent_probs(self, i: int, obs_i) -> np.ndarray:
        """Agent i's pi(.|o) (1, 5) for one observation: the per-agent batch-1 call of a plain loop."""
        members, actor = next((m, a) for m, a in self.groups if i in m)
        o = np.asarray(obs_i, dtype=np.float32).reshape(1, -1)
        if actor.n_ids:
            o = np.concatenate([o, np.eye(actor.n_ids, dtype=np.float32)[members.index(i)][None]], axis=1)
        return self._softmax(actor(torch.from_numpy(o)).numpy())

    def agent_act(self, i: int, obs_i) -> np.ndarray:
        """Agent i's executed action (5,) under soft execution for one observation (batch-1, as ``agent_probs``)."""
        return self._execute(self.agent_probs(i, obs_i))[0]

    def __call__(self, obs_list) -> np.ndarray:
        return self.act(obs_list)

    # -- persistence ----------------------------------------------------------------------------------
    def payload(self) -> dict:
        """The checkpoint dict written to team.pt."""
        return {
            "format": FORMAT, "env": self.env, "execution": self.execution, "temperature": self.temperature,
            "action_gain": self.action_gain,
            "obs_sizes": list(self.obs_sizes),
            "groups": [{"members": list(m), "obs_size": a.obs_size, "n_ids": a.n_ids, "hidden": a.hidden,
                        "state_dict": {k: v.detach().clone() for k, v in a.state_dict().items()}}
                       for m, a in self.groups],
        }

    def save(self, out_dir: str | Path, manifest: dict | None = None) -> Path:
        """Write team.pt and manifest.json (with its sha256 = the team id, and provenance) into ``out_dir``,
        each whole or not at all."""
        out = Path(out_dir)
        pt = out / "team.pt"
        with atomic_path(pt) as tmp:
            torch.save(self.payload(), tmp)
        self.team_id = sha256_file(pt)
        man = dict(manifest or {})
        man.update(env=self.env, execution=self.execution, temperature=self.temperature, action_gain=self.action_gain,
                   obs_sizes=list(self.obs_sizes), sha256=self.team_id, team_id=self.team_id, file="team.pt")
        man = with_provenance(man)
        write_json(out / "manifest.json", man, indent=2)
        self.manifest = man
        return pt


def team_from_payload(p: dict, team_id: str = "", manifest: dict | None = None) -> Team:
    """Rebuild a Team from a checkpoint dict (checked field by field)."""
    if not isinstance(p, dict) or p.get("format") != FORMAT:
        raise TeamLoadError(f"not a marlguard team checkpoint (format {p.get('format') if isinstance(p, dict) else type(p).__name__!r}, expected {FORMAT!r})")
    env = p["env"]
    spec = env_spec(env)
    if tuple(p["obs_sizes"]) != spec.obs_sizes:
        raise TeamLoadError(f"team observation sizes {tuple(p['obs_sizes'])} do not match {env}'s {spec.obs_sizes}")
    groups = []
    for g in p["groups"]:
        a = Actor(int(g["obs_size"]), int(g["n_ids"]), int(g["hidden"]))
        a.load_state_dict(g["state_dict"])
        groups.append((tuple(int(i) for i in g["members"]), a))
    try:
        return Team(env, groups, float(p["temperature"]), str(p["execution"]), team_id, manifest,
                    float(p.get("action_gain", 1.0)))
    except ValueError as e:
        raise TeamLoadError(str(e)) from None


def load_team(path: str | Path, env: str | None = None) -> Team:
    """Load a shipped team from its directory (or its team.pt), verifying it against its manifest.

    Checks: both files exist; sha256(team.pt) equals the manifest's; the checkpoint's env equals the
    manifest's (and ``env`` when given); observation sizes equal ``marlguard.streams.envspec``'s.
    Raises TeamLoadError (a ValueError) with a one-line message otherwise.
    """
    p = Path(path)
    pt = p / "team.pt" if p.is_dir() or p.suffix != ".pt" else p
    man_path = pt.parent / "manifest.json"
    if not pt.is_file():
        raise TeamLoadError(f"team checkpoint not found: {pt}")
    manifest = read_json(man_path, "team manifest", TeamLoadError)
    if not isinstance(manifest, dict):
        raise TeamLoadError(f"team manifest {man_path} is not a JSON object")
    digest = verify_sha256(pt, manifest.get("sha256"), TeamLoadError)
    if env is not None and manifest.get("env") != env:
        raise TeamLoadError(f"team at {pt.parent} is for env {manifest.get('env')!r}, not {env!r}")
    try:
        payload = torch.load(pt, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad checkpoint
        raise TeamLoadError(f"cannot read team checkpoint {pt}: {type(e).__name__}: {e}".replace("\n", " ")) from None
    if payload.get("env") != manifest.get("env"):
        raise TeamLoadError(f"checkpoint env {payload.get('env')!r} differs from the manifest's {manifest.get('env')!r}")
    try:
        env_spec(payload["env"])
    except ValueError as e:
        raise TeamLoadError(str(e)) from None
    if tuple(manifest.get("obs_sizes", ())) != tuple(payload["obs_sizes"]):
        raise TeamLoadError(f"manifest observation sizes {manifest.get('obs_sizes')} differ from the checkpoint's "
                            f"{payload['obs_sizes']}")
    return team_from_payload(payload, digest, manifest)


def shipped_team_dir(env: str) -> Path:
    """Where the shipped team of ``env`` lives: generator/teams/<env>/."""
    return Path(__file__).resolve().parent.parent / "teams" / env_spec(env).name


def load_shipped(env: str) -> Team:
    """The team shipped with marlguard for ``env``."""
    return load_team(shipped_team_dir(env), env=env)
