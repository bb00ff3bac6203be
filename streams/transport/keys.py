"""The Zenoh key layout (ARCHITECTURE.md, "Contracts"; the streams contract is SCHEMA.md), with shards as functions.

::

    marlguard/v1/<env>/<shard>/<run>/begin|step|end|truth|verdict|alarm|scores
    marlguard/v1/diag/<component>/<id>
    marlguard/v1/alive/<component>/<id>[/<env>/<n_shards>/<shard>.<shard>...]

The episode id travels in the payload; ``shard = episode mod n_shards``. Worker i of n owns the shards
s with ``s mod n == i``, so n workers partition any shard count and a replacement worker i takes over
exactly the shards of the one it replaces.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from marlguard.streams.envspec import ENVS

ROOT = "marlguard/v1"
STREAM_KINDS = ("begin", "step", "end", "truth", "verdict", "alarm", "scores")
DETECTOR_KINDS = ("verdict", "alarm", "scores")
"""What a detector puts: a verdict per step, an alarm per alarmed episode, its full lane's scores blocks (each
on a key of its own)."""
GENERATOR_KINDS = ("begin", "step", "end", "truth")
_CHUNK = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True)
class StreamKey:
    env: str
    shard: int
    run: str
    kind: str


def _check_chunk(value: str, what: str) -> str:
    if not _CHUNK.match(value):
        raise ValueError(f"{what} {value!r} is not 1-64 characters of [A-Za-z0-9_.-]")
    return value


def shard_of(episode: int, n_shards: int) -> int:
    """The shard of an episode: ``episode mod n_shards``."""
    if n_shards < 1:
        raise ValueError(f"n_shards must be >= 1, got {n_shards}")
    return episode % n_shards


def stream_key(env: str, shard: int, run: str, kind: str) -> str:
    """The key a generator (or, for verdicts, alarms and scores, a detector) publishes one kind of record on."""
    if env not in ENVS:
        raise ValueError(f"unknown environment {env!r}; known: {', '.join(ENVS)}")
    if kind not in STREAM_KINDS:
        raise ValueError(f"unknown stream kind {kind!r}; known: {', '.join(STREAM_KINDS)}")
    if shard < 0:
        raise ValueError(f"shard must be >= 0, got {shard}")
    return f"{ROOT}/{env}/{shard}/{_check_chunk(run, 'run id')}/{kind}"


def parse_stream_key(key: str) -> StreamKey:
    """The parts of a stream key; ValueError naming the key when it is not one."""
    parts = str(key).split("/")
    if len(parts) != 6 or "/".join(parts[:2]) != ROOT:
        raise ValueError(f"key {key!r} is not of the form {ROOT}/<env>/<shard>/<run>/<kind>")
    env, shard, run, kind = parts[2:]
    if env not in ENVS or kind not in STREAM_KINDS or not shard.isdigit() or not _CHUNK.match(run):
        raise ValueError(f"key {key!r} has an unknown env, shard, run or kind")
    return StreamKey(env, int(shard), run, kind)


def shards_of_worker(worker: int, n_workers: int, n_shards: int) -> list[int]:
    """The shards worker ``worker`` of ``n_workers`` owns: those with ``s mod n_workers == worker``."""
    if not 0 <= worker < n_workers:
        raise ValueError(f"worker {worker} is not in 0..{n_workers - 1}")
    return [s for s in range(n_shards) if s % n_workers == worker]


def worker_keyexprs(env: str, worker: int, n_workers: int, n_shards: int, kind: str = "*") -> list[str]:
    """Key expressions a detector worker subscribes to: one per owned shard, any run, one kind or all.

    All kinds under one expression per shard keep an episode's records in their order (see subscribe.py).
    """
    if env not in ENVS:
        raise ValueError(f"unknown environment {env!r}; known: {', '.join(ENVS)}")
    return [f"{ROOT}/{env}/{s}/*/{kind}" for s in shards_of_worker(worker, n_workers, n_shards)]


def env_keyexpr(env: str = "*", kind: str = "*") -> str:
    """Every stream of an environment (or of all with ``*``), one kind or all."""
    return f"{ROOT}/{env}/*/*/{kind}"


def diag_key(component: str, instance: str) -> str:
    return f"{ROOT}/diag/{_check_chunk(component, 'component')}/{_check_chunk(instance, 'instance id')}"


DIAG_ALL = f"{ROOT}/diag/**"


def alive_key(component: str, instance: str) -> str:
    return f"{ROOT}/alive/{_check_chunk(component, 'component')}/{_check_chunk(instance, 'instance id')}"


def detector_alive_key(instance: str, env: str, n_shards: int, shards: list[int]) -> str:
    """A detector's liveliness token names the shards it covers, so a generator can wait for all of them."""
    listed = ".".join(str(s) for s in sorted(shards)) or "none"
    return f"{alive_key('detector', instance)}/{env}/{n_shards}/{listed}"


def parse_detector_alive(key: str) -> tuple[str, int, set[int]] | None:
    """(env, n_shards, shards) of a detector liveliness key, or None for any other key."""
    parts = str(key).split("/")
    if len(parts) != 8 or "/".join(parts[:3]) != f"{ROOT}/alive" or parts[3] != "detector":
        return None
    env, n_shards, listed = parts[5:]
    if not n_shards.isdigit():
        return None
    try:
        shards = set() if listed == "none" else {int(s) for s in listed.split(".")}
    except ValueError:
        return None
    return env, int(n_shards), shards


ALIVE_DETECTORS = f"{ROOT}/alive/detector/**"
ALIVE_GENERATORS = f"{ROOT}/alive/generator/*"
"""A generator's token is alive/generator/<run>: detectors close the run's open episodes when it goes."""
ALIVE_ALL = f"{ROOT}/alive/**"
