"""Online learning of a model set's ``learns_online`` models: per shard, at each episode's end, score then learn.

The rule (the live detector's, detector/live/online.py, and the offline replay's, tools/lab/online_replay.py):

- **Per shard.** Shard s = episode id mod the begin's shard count keeps its own copy M_s of every learning
  model, starting from the set's (or from a checkpoint). Its episodes are taken in the order their ends are
  processed: live, the order the detector closes them (the order of the end records on the shard's key, one
  ordered subscription per shard); offline, the dataset's episode order (a dataset written by ``generate``,
  episode after episode, holds a batch's episodes in the order their ends were published).
- **Score, then learn** (prequential). At episode e's end each learning model m scores e's windows (t order)
  with M_s as it is then: everything taught before e, in that order. Those are m's scores of e (live: its
  scores records, published at the episode's end rather than step by step).
- **What teaches.** e teaches m when e is *judged normal*: complete (every step 0..n-1 arrived), no episode
  alarm (the set's sequential detector), no flagged verdict (the primary's flag at every step false), and,
  with ``gate="own"``, none of m's own scores of e above m's calibrated threshold (``threshold_``, frozen at
  the set's value: learning moves the scores, never the threshold). Then m.learn_normal(e's windows, t order).
  An incomplete episode (a gap, or closed by the watchdog) is scored and never teaches.
- **An online model's episode false alarm**: a clean episode with any step scored above m's threshold.

``LearnConfig.lr`` sets the SGD step of online learning of the models that take one (online_linear:
``set_online_rate``); None keeps the fit's.

Checkpoint (a folder, never the shipped set's): ``state.json`` (format, model set id, gate, lr, per shard the
episodes ended and taught) pointing at ``ckpt-<n>/shard-<s>/<model>/`` (each model saved in its own safe
format); a new checkpoint is written whole under a fresh name, then ``state.json`` is replaced atomically.
A learner made from a checkpoint continues exactly as one that never stopped (the models' saved states are
exact: river's HST from its last window's rows, the linear regressions' weights).
"""

from __future__ import annotations

import copy
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from marlguard.detector.models.base import Detector, load_model, read_json
from marlguard.streams.artifacts import write_json
from marlguard.streams.errors import ArtifactError, UsageError

logger = logging.getLogger(__name__)

FORMAT = "marlguard-online-learning/1"
GATES = ("verdicts", "own")
"""``verdicts``: judged normal = complete, no alarm, no flagged verdict; ``own``: also no score of the model
itself above its threshold."""


@dataclass
class LearnConfig:
    gate: str = "verdicts"  # which episodes teach (GATES)
    checkpoint_every: int = 100  # episodes ended (all shards) between checkpoints; 0: only at close
    # the SGD step of online learning for models that take one (online_linear); None: the fit's (0.01 in the
    # shipped sets, which learns episodes in time order badly); 1e-4 was chosen on validation seeds
    # (detector/RESULTS.md, "Online learning (issue 15)")
    lr: float | None = 1e-4

    def __post_init__(self):
        if self.gate not in GATES:
            raise UsageError(f"unknown learning gate {self.gate!r}; known: {', '.join(GATES)}")
        if self.checkpoint_every < 0:
            raise UsageError(f"checkpoint_every must be >= 0, not {self.checkpoint_every}")
        if self.lr is not None and not self.lr > 0:
            raise UsageError(f"the online learning rate must be positive, not {self.lr}")


def learning_models(models: dict[str, Detector]) -> dict[str, Detector]:
    """The models of a set that learn online (their class's ``learns_online``), in the set's order."""
    return {name: m for name, m in models.items() if m.learns_online}


@dataclass
class Outcome:
    """What one episode's end did: each learning model's scores of its windows, and whether it taught it."""

    scores: dict[str, np.ndarray]
    taught: dict[str, bool]
    over: dict[str, bool]  # any step above the model's threshold (an episode false alarm if clean)


@dataclass
class ShardLearner:
    """The learning models of one shard and what they have seen."""

    models: dict[str, Detector]
    episodes: int = 0
    taught: dict[str, int] = field(default_factory=dict)

    def end(self, x: np.ndarray, mask: np.ndarray, judged_normal: bool, gate: str) -> Outcome:
        """Scores an ended episode's windows (t order) with every model as it is, then teaches those it may."""
        scores, taught, over = {}, {}, {}
        for name, model in self.models.items():
            s = model.score(x, mask)
            scores[name] = s
            over[name] = bool(len(s)) and bool((s > model.threshold_).any())
            taught[name] = judged_normal and len(s) > 0 and not (gate == "own" and over[name])
            if taught[name]:
                model.learn_normal(x)
                self.taught[name] = self.taught.get(name, 0) + 1
        self.episodes += 1
        return Outcome(scores, taught, over)


class OnlineLearning:
    """Every shard's learner, made on first use from copies of the set's learning models (or a checkpoint)."""

    def __init__(self, models: dict[str, Detector], model_set: str, cfg: LearnConfig | None = None):
        self.base = learning_models(models)
        if not self.base:
            raise UsageError(f"model set {model_set} has no model that learns online")
        self.model_set, self.cfg = model_set, cfg or LearnConfig()
        self.shards: dict[int, ShardLearner] = {}
        self.ended = 0

    def shard(self, s: int) -> ShardLearner:
        if s not in self.shards:
            self.shards[s] = ShardLearner({n: self._copy(m) for n, m in self.base.items()})
        return self.shards[s]

    def _copy(self, model: Detector) -> Detector:
        """A copy of a set's model to learn (the set's own is never taught), with the online step if set."""
        model = copy.deepcopy(model)
        if self.cfg.lr is not None:
            model.set_online_rate(self.cfg.lr)  # models without a step keep theirs
        return model

    def end(self, shard: int, x: np.ndarray, mask: np.ndarray, judged_normal: bool) -> Outcome:
        out = self.shard(shard).end(x, mask, judged_normal, self.cfg.gate)
        self.ended += 1
        return out

    def due(self) -> bool:
        """Whether a checkpoint is due after the episode just ended."""
        return bool(self.cfg.checkpoint_every) and self.ended % self.cfg.checkpoint_every == 0

    # -- checkpoints ------------------------------------------------------------------------------------
    def save(self, folder) -> Path:
        """A checkpoint of every shard's models under ``folder`` (see the module docstring)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        old = _read_state(folder)
        name = f"ckpt-{self.ended}"
        target = folder / name
        if old is not None and old.get("checkpoint") == name:  # nothing ended since (e.g. a save at close)
            return target
        tmp = folder / f".{name}.partial"
        shutil.rmtree(tmp, ignore_errors=True)
        for s, learner in self.shards.items():
            for m, model in learner.models.items():
                model.save(tmp / f"shard-{s}" / m)
        shutil.rmtree(target, ignore_errors=True)  # a leftover no state.json names
        tmp.rename(target)
        state = {"format": FORMAT, "model_set": self.model_set, "gate": self.cfg.gate, "lr": self.cfg.lr,
                 "checkpoint": name,
                 "ended": self.ended, "models": list(self.base),
                 "shards": {str(s): {"episodes": ln.episodes, "taught": ln.taught} for s, ln in self.shards.items()}}
        write_json(folder / "state.json", state, indent=1)
        if old is not None and old.get("checkpoint") not in (None, name):
            shutil.rmtree(folder / old["checkpoint"], ignore_errors=True)
        logger.info("online learning: checkpoint %s (%d episodes ended)", target, self.ended)
        return target

    def resume(self, folder) -> bool:
        """Takes every shard's models from the checkpoint in ``folder``; False when it holds none.
        ArtifactError for a checkpoint of another model set, gate or models."""
        folder = Path(folder)
        state = _read_state(folder)
        if state is None:
            return False
        wanted = {"model_set": self.model_set, "gate": self.cfg.gate, "lr": self.cfg.lr, "models": list(self.base)}
        for key, value in wanted.items():
            if state.get(key) != value:
                raise ArtifactError(f"{folder}/state.json: a checkpoint of {key} {state.get(key)!r}, not {value!r}")
        ckpt = folder / state["checkpoint"]
        for s, info in state["shards"].items():
            models = {m: load_model(ckpt / f"shard-{s}" / m) for m in self.base}
            self.shards[int(s)] = ShardLearner(models, int(info["episodes"]), dict(info["taught"]))
        self.ended = int(state["ended"])
        logger.info("online learning: resumed from %s (%d episodes ended)", ckpt, self.ended)
        return True


def check_learn_dir(learn_dir, set_folder) -> None:
    """UsageError when the checkpoint folder ``learn_dir`` is or lies inside the model set's folder (a set
    is never written over)."""
    learn, folder = Path(learn_dir).resolve(), Path(set_folder).resolve()
    if learn == folder or folder in learn.parents:
        raise UsageError(f"{learn_dir}: online learning checkpoints go outside the model set's folder {set_folder}")


def _read_state(folder: Path) -> dict | None:
    if not (folder / "state.json").is_file():
        return None
    state = read_json(folder, "state.json", "online-learning checkpoint")
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ArtifactError(f"{folder}/state.json: not a {FORMAT} checkpoint")
    return state
