"""Liveliness: who is up, and which shards the running detectors cover."""

from __future__ import annotations

import time

import zenoh

from . import keys


def declare_detector(session: zenoh.Session, instance: str, env: str, n_shards: int, shards: list[int]):
    """The token a detector holds while it serves ``shards``; undeclared on close or loss of the process."""
    return session.liveliness().declare_token(keys.detector_alive_key(instance, env, n_shards, shards))


def declare_component(session: zenoh.Session, component: str, instance: str):
    return session.liveliness().declare_token(keys.alive_key(component, instance))


def alive_keys(session: zenoh.Session, keyexpr: str = keys.ALIVE_ALL, timeout_s: float = 2.0) -> list[str]:
    """The liveliness tokens alive now under ``keyexpr``."""
    found = []
    for reply in session.liveliness().get(keyexpr, timeout=timeout_s):
        if reply.ok is not None:
            found.append(str(reply.ok.key_expr))
    return found


def covered_shards(session: zenoh.Session, env: str, n_shards: int) -> set[int]:
    """Shards of ``env`` (sharded ``n_shards`` ways) that some live detector serves."""
    covered: set[int] = set()
    for key in alive_keys(session, keys.ALIVE_DETECTORS):
        parsed = keys.parse_detector_alive(key)
        if parsed and parsed[0] == env and parsed[1] == n_shards:
            covered |= parsed[2]
    return covered


def wait_for_detectors(session: zenoh.Session, env: str, n_shards: int, timeout_s: float) -> set[int]:
    """Waits until live detectors cover every shard; returns the shards still uncovered (empty = all)."""
    deadline = time.monotonic() + timeout_s
    while True:
        missing = set(range(n_shards)) - covered_shards(session, env, n_shards)
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(0.05)
