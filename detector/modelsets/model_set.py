"""A model set: the models a detector runs together, their thresholds, and what they were made for.

On disk: ``manifest.json`` (format, env, team id, window, false-positive rate, model names, the primary
model, the datasets they learnt from, and the set's id = sha256 over every file) and one folder per model. Loading verifies
the checksums and names what does not match; a set made for another team or environment is refused by the
caller's check (:meth:`ModelSet.check_stream`), never silently used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from marlguard.detector.models.agent_sequential import AgentCusum, sequential_from_state
from marlguard.detector.models.base import Detector, ModelLoadError, load_model, read_json
from marlguard.detector.models.sequential import Cusum
from marlguard.streams.artifacts import (
    PROVENANCE_KEYS,
    is_pending,
    sha256_bytes,
    sha256_file,
    with_provenance,
    write_json,
)

FORMAT = "marlguard-model-set/1"


def _digest(folder: Path) -> dict[str, str]:
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "manifest.json"
                   and not is_pending(p.relative_to(folder)))  # a write a crash left unfinished
    return {str(p.relative_to(folder)): sha256_file(p) for p in files}


def set_id(files: dict[str, str]) -> str:
    return sha256_bytes(json.dumps(files, sort_keys=True).encode())[:16]


def highest_rank(models: dict[str, Detector], rank: str) -> str:
    """The name of the model whose class has the highest ``rank`` attribute, the first among equals."""
    return max(models, key=lambda name: getattr(models[name], rank))


def fitted_execution(manifest: dict) -> str:
    """The execution mode a set's manifest (or info) records for its data: sets that record none are soft."""
    return manifest.get("execution") or "soft"


class Scores(dict):
    """Every model's (R,) scores by name; ``agents``: the (R, agents) per-agent scores of the set's
    ``agents_base`` (the input of a per-agent sequential detector), None when the set needs none."""

    agents: np.ndarray | None = None

    def updated(self, more: dict) -> Scores:
        """A copy with ``more`` models' scores added or replaced, the per-agent scores kept."""
        out = Scores({**self, **more})
        out.agents = self.agents
        return out


@dataclass
class ModelSet:
    env: str
    team_id: str
    models: dict[str, Detector]
    fpr: float
    window: int = 4
    info: dict = field(default_factory=dict)
    id: str = ""
    sequential: Cusum | AgentCusum | None = None  # the episode-level detector over one model's scores
    primary: str = ""  # the model whose flag is the verdict's flag; "" (or one not in the set): by rank

    def __post_init__(self):
        if self.primary not in self.models:
            self.primary = highest_rank(self.models, "primary_rank")

    @property
    def steps_read(self) -> int:
        """How many of a window's last steps its models read at most (offline scoring builds no more)."""
        return max([m.steps_read for m in self.models.values()], default=self.window)

    def scores(self, x: np.ndarray, mask: np.ndarray) -> dict[str, np.ndarray]:
        return self.score_all(x, mask)[0]

    def score_all(self, x: np.ndarray, mask: np.ndarray) -> tuple[Scores, np.ndarray | None]:
        """Every model's scores (with the per-agent scores of :attr:`agents_base` as ``agents``), and the
        primary model's blamed agent per window (None if it names none), each model run once."""
        out, blamed = Scores(), None
        for name, model in self.models.items():
            if name == self.agents_base:
                out[name], mine, out.agents = model.score_agents(x, mask)
                blamed = mine if name == self.primary else blamed
            elif name == self.primary and model.attributes_agent:
                out[name], blamed = model.score_and_attribute(x, mask)
            else:
                out[name] = model.score(x, mask)
        return out, blamed

    @property
    def agents_base(self) -> str | None:
        """The model whose per-agent scores the sequential detector runs over (None: it needs none)."""
        seq = self.sequential
        return seq.base if seq is not None and seq.per_agent and seq.base in self.models else None

    def flags(self, scores: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {name: scores[name] > self.models[name].threshold_ for name in scores}

    @property
    def execution(self) -> str:
        """The execution mode of the data the set was fitted on ("soft" or "sampled"; sets that record none
        were fitted on soft data)."""
        return fitted_execution(self.info)

    def check_stream(self, env: str, team_id: str, execution: str = "soft") -> list[str]:
        """Problems with scoring ``env`` episodes of ``team_id`` executed ``execution`` with this set (empty =
        none)."""
        problems = []
        if execution != self.execution:
            problems.append(f"model set {self.id} was fitted on {self.execution} execution, the data is "
                            f"{execution}")
        if env != self.env:
            problems.append(f"model set {self.id} is for {self.env}, the data is {env}")
        if team_id != self.team_id:
            problems.append(f"model set {self.id} was made for team {self.team_id[:12]}, the data comes from "
                            f"team {team_id[:12]}")
        return problems

    def save(self, folder) -> Path:
        """Every model's folder, then manifest.json (checksums, the set's id, provenance) written whole."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name, model in self.models.items():
            model.save(folder / name)
        files = _digest(folder)
        self.id = set_id(files)
        info = {k: v for k, v in self.info.items() if k not in PROVENANCE_KEYS}  # a loaded set's are stale
        manifest = {"format": FORMAT, "id": self.id, "env": self.env, "team_id": self.team_id, "window": self.window,
                    "fpr": self.fpr, "models": list(self.models), "primary": self.primary, "files": files,
                    "sequential": self.sequential.state() if self.sequential else None, **info}
        write_json(folder / "manifest.json", with_provenance(manifest), indent=1)
        return folder


MANIFEST_KEYS = ("id", "env", "team_id", "window", "fpr", "models", "files")


def fast_lane_names(folder) -> list[str] | None:
    """The models a fast-lane-only detector scores, from the set's manifest alone (nothing loaded): its named
    primary, then its sequential statistic's base when that is another model; None for a set whose manifest
    names no primary of its own (its primary is chosen by rank, which needs every model loaded)."""
    manifest = read_json(Path(folder), "manifest.json", "model set")
    if not isinstance(manifest, dict) or manifest.get("primary") not in (manifest.get("models") or []):
        return None
    names = [manifest["primary"]]
    seq = manifest.get("sequential")
    if isinstance(seq, dict) and seq.get("base") in manifest["models"] and seq["base"] not in names:
        names.append(seq["base"])
    return names


def load_model_set(folder, models: list[str] | None = None) -> ModelSet:
    """Loads (a subset of) a model set, verifying every file's checksum."""
    folder = Path(folder)
    manifest = read_json(folder, "manifest.json", "model set")
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else type(manifest).__name__
        raise ModelLoadError(f"{folder}/manifest.json: format {found!r}, expected {FORMAT!r}")
    lacking = [k for k in MANIFEST_KEYS if k not in manifest]
    if lacking or not isinstance(manifest["files"], dict) or not isinstance(manifest["models"], list):
        raise ModelLoadError(f"{folder}/manifest.json: malformed model set manifest (missing or mistyped: "
                             f"{', '.join(lacking) or 'files/models'})")
    actual = _digest(folder)
    for name, digest in manifest["files"].items():
        if actual.get(name) != digest:
            raise ModelLoadError(f"{folder / name}: checksum does not match the model set's manifest")
    wanted = models or manifest["models"]
    missing = [m for m in wanted if m not in manifest["models"]]
    if missing:
        raise ModelLoadError(f"{folder}: has no model {', '.join(missing)} (it has {', '.join(manifest['models'])})")
    loaded = {name: load_model(folder / name) for name in wanted}
    for name, model in loaded.items():
        if not model.calibrated:
            raise ModelLoadError(f"{folder / name}: model has no calibrated threshold")
        if model.env != manifest["env"]:
            raise ModelLoadError(f"{folder / name}: model is for {model.env}, the set for {manifest['env']}")
    own = ("format", "id", "env", "team_id", "window", "fpr", "models", "primary", "files", "sequential")
    info = {k: v for k, v in manifest.items() if k not in own}
    seq = manifest.get("sequential")
    sequential = sequential_from_state(seq) if seq and seq["base"] in loaded else None
    # sets saved before the manifest named its primary: chosen by rank, as it was then
    return ModelSet(manifest["env"], manifest["team_id"], loaded, manifest["fpr"], manifest["window"], info,
                    manifest["id"], sequential, primary=primary if isinstance(primary := manifest.get("primary"), str) else "")
