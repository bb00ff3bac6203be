"""Generating episodes: a team (under an attack) run over many episodes, to a Parquet dataset and/or Zenoh.

What `marlguard generate` does, as a library call: ``generate_dataset(GenerateConfig(...))``. Episode k uses
seed ``first seed + k`` (generator/rollout/loop.py), so a run is reproducible record for record. Every
refusal (no such team, an attack that refuses the setting, a rate its calibration table cannot reach, a
missing adversarial policy) is a UsageError with the generator's own one-line reason, raised before any
episode runs.
"""

from __future__ import annotations

import logging
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, DEFAULT_SECRET, neutral_run_id
from marlguard.streams.errors import MarlguardError, UsageError
from marlguard.streams.progress import Progress, as_progress
from marlguard.streams.seeds import range_of, seed_range

if TYPE_CHECKING:
    from marlguard.streams.transport.session import SessionSettings

logger = logging.getLogger(__name__)


@dataclass
class GenerateConfig:
    """One generation run. ``team`` None: the shipped team of ``env``; ``blackbox`` / ``adversary`` None: the
    shipped black-box models / adversarial policies; ``compromised`` None: the attack's default agent;
    ``seed`` None: the start of ``seed_range``; ``run`` None: a neutral id, ``run-`` and 16 hex digits keyed
    by the run secret from the run's settings (``execution.neutral_run_id``: reproducible, names no attack);
    ``publish`` the Zenoh session to publish on live (None: no publishing); ``created_by`` what the
    dataset's metadata names as its maker (None: the equivalent `marlguard generate` command);
    ``execution`` soft or sampled (generator/rollout/execution.py; recorded in the dataset's metadata);
    ``secret`` the run secret keying the sampled draws, the attack's random streams and the default run id
    (held here only: never written or published; None: the documented lab secret)."""

    env: str = "spread"
    attack: str = "none"
    rate: float = 0.0
    setting: str = "white"
    team: str | None = None
    blackbox: str | None = None
    adversary: str | None = None
    compromised: int | None = None
    episodes: int = 100
    seed_range: str = "demo"
    seed: int | None = None
    episode_len: int = 25
    batch: int = 512  # worlds stepped together
    backend: str = "twin"
    out: str | Path | None = None
    run: str | None = None
    shards: int = 1
    publish: SessionSettings | None = None
    steps_per_s: float = 0.0  # pace live publishing; 0 = as fast as possible
    wait_detectors: float = 0.0  # seconds to wait for detectors covering every shard
    created_by: str | None = None
    execution: str = DEFAULT_EXECUTION
    secret: int | None = field(default=None, repr=False)  # None: the documented default secret

    def first_seed(self) -> int:
        return seed_range(self.seed_range).start if self.seed is None else self.seed

    def run_id(self) -> str:
        if self.run is not None:
            return self.run
        described = shlex.join(self._flags())
        return neutral_run_id(self.first_seed(), described, DEFAULT_SECRET if self.secret is None else self.secret)

    def _flags(self) -> list[str]:
        """Every setting that makes the run what it is, as `marlguard generate` flags (the run id aside)."""
        flags = ["--env", self.env, "--attack", self.attack, "--setting", self.setting, "--rate", f"{self.rate:g}",
                 "--episodes", str(self.episodes), "--seed", str(self.first_seed()), "--execution", self.execution]
        for name in ("team", "blackbox", "adversary", "compromised"):
            if getattr(self, name) is not None:
                flags += [f"--{name}", str(getattr(self, name))]
        if self.episode_len != 25:
            flags += ["--episode-len", str(self.episode_len)]
        return flags

    def command(self) -> str:
        """The `marlguard generate` command that makes the same dataset (with the same --secret-file, when
        the run had one: the command names no secret)."""
        flags = self._flags() + ["--run", self.run_id()] + (["--out", str(self.out)] if self.out is not None else [])
        return "marlguard generate " + shlex.join(flags)


@dataclass
class Generated:
    """What a run produced: the dataset (None when only published), its size and wall time."""

    path: Path | None
    run: str
    episodes: int
    steps: int
    seconds: float


def generate_dataset(cfg: GenerateConfig, progress: Progress | bool | None = False) -> Generated:
    """Runs ``cfg``; finished episodes are reported to ``progress`` (a Progress, True: a ``progress_bar``;
    False, the default for the many small runs of evaluations: nowhere). UsageError: refused as given."""
    from marlguard.generator.rollout.loop import RolloutConfig, rollout

    if cfg.out is None and cfg.publish is None:
        raise UsageError("nothing to do; give --out FILE and/or --connect EP")
    team, attack = prepare(cfg)
    if cfg.out is not None:
        from marlguard.streams.datasets.dataset import check_writable

        check_writable(cfg.out)
    rc = RolloutConfig(episodes=cfg.episodes, seed=cfg.first_seed(), episode_len=cfg.episode_len, batch=cfg.batch,
                       run=cfg.run_id(), n_shards=cfg.shards, backend=cfg.backend, execution=cfg.execution,
                       secret=DEFAULT_SECRET if cfg.secret is None else cfg.secret)
    sinks = _open_sinks(cfg, team)
    bar, own_bar = as_progress(progress, cfg.episodes, "generate", "ep")
    t0 = time.perf_counter()
    try:
        for batch in rollout(team, attack, rc):
            for sink in sinks:
                sink.add(batch)
            bar.update(batch.size)
    except BaseException:
        for sink in sinks:
            sink.abort()
        raise
    finally:
        if own_bar:
            bar.close()
    for sink in sinks:
        sink.close()
    return Generated(Path(cfg.out) if cfg.out is not None else None, rc.run, cfg.episodes,
                     cfg.episodes * cfg.episode_len, time.perf_counter() - t0)


def prepare(cfg: GenerateConfig):
    """(team, attack) ready to run: the attack's black-box models, calibration or policy loaded."""
    from marlguard.generator.attacks import attack_options, make_attack
    from marlguard.generator.blackbox import load_for_team
    from marlguard.generator.maddpg.team import load_shipped, load_team
    from marlguard.generator.rollout.execution import check_execution

    try:
        check_execution(cfg.execution)
        team = load_team(cfg.team) if cfg.team else load_shipped(cfg.env)
        if team.env != cfg.env:
            raise ValueError(f"{cfg.team}: a {team.env} team cannot play {cfg.env}")
        attack = make_attack(cfg.attack, cfg.rate, cfg.setting, cfg.compromised,
                             **attack_options(cfg.adversary).get(cfg.attack, {}))
        if attack.setting == "black":
            attack.use_replica(load_for_team(team, cfg.blackbox, cfg.compromised, cfg.execution))
        attack.ready(team, cfg.execution)
    except MarlguardError:
        raise
    except ValueError as err:  # the generator's refusals: one line, a user error
        raise UsageError(str(err)) from None
    return team, attack


def _open_sinks(cfg: GenerateConfig, team) -> list:
    from marlguard.streams.datasets.dataset import EXECUTION_KEY, DatasetWriter

    sinks = []
    if cfg.out is not None:
        seeds = range_of(cfg.first_seed())
        sinks.append(DatasetSink(DatasetWriter(cfg.out, cfg.env, team.team_id, seeds.name if seeds else "unknown",
                                               extra={"created_by": cfg.created_by or cfg.command(),
                                                      EXECUTION_KEY: cfg.execution})))
    if cfg.publish is not None:
        from marlguard.generator.rollout.publish import PublishConfig, ZenohSink

        sinks.append(ZenohSink(PublishConfig(cfg.publish, cfg.env, cfg.run_id(), cfg.shards, cfg.steps_per_s,
                                             cfg.wait_detectors)))
    return sinks


class DatasetSink:
    """Episode batches into a DatasetWriter: steps column-wise, then each episode's summary."""

    def __init__(self, writer):
        self.writer = writer

    def add(self, batch) -> None:
        self.writer.add_columns(batch.columns())
        for info in batch.episode_infos():
            self.writer.add_episode(info)

    def close(self) -> None:
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()
