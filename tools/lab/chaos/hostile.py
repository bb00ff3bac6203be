"""Hostile payloads and spoofed records during a chaos soak, put on the generators' own step keys.

``rate`` a second, in turn: random bytes (a codec reject: ``magic``), a valid step frame with one body byte
flipped (``crc``), and a valid step of a real episode, (run, e, t) of the latest verdict, put by this
process's session, another source than the episode's generator (``spoofed`` while the episode is open,
``no_begin`` once it closed). None of them may change a verdict: a spoof taken for the real step would make
the real one a ``duplicate`` or ``out_of_order`` reject. The spoofed steps' own rejects name the real steps,
so the ledger leaves them out of the account (a real step lost there still counts as lost).
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter

import numpy as np

from marlguard.streams.codec.frame import encode
from marlguard.streams.transport import keys
from marlguard.tools.lab.chaos.ledger import Ledger
from marlguard.tools.lab.synthetic import synthetic_episode

KINDS = ("garbage", "crc", "spoofed")


class Injector:
    def __init__(self, session, env: str, n_shards: int, rate: float, ledger: Ledger, seed: int = 0):
        self.session, self.env, self.n_shards, self.ledger = session, env, n_shards, ledger
        self.period = 1.0 / rate if rate > 0 else None
        self.rng = np.random.default_rng([seed, 15])
        self.injected: Counter[str] = Counter()
        self._template = synthetic_episode(env, "chaos-template", 0, seed=seed, steps=1)[1][0][0]
        self._next = time.monotonic()
        self._turn = 0

    def tick(self) -> None:
        """Puts the payloads that are due (one ``period`` apart)."""
        if self.period is None or self.ledger.last is None:
            return
        while time.monotonic() >= self._next:
            self._next += self.period
            kind = KINDS[self._turn % len(KINDS)]
            self._turn += 1
            self._put(kind)

    def _put(self, kind: str) -> None:
        run, e, t = self.ledger.last
        step = dataclasses.replace(self._template, run=run, episode=e, t=t)
        payload = encode(step)
        if kind == "garbage":
            payload = self.rng.bytes(64)
        elif kind == "crc":
            raw = bytearray(payload)
            raw[len(raw) // 2] ^= 0xFF
            payload = bytes(raw)
        else:
            self.ledger.ignore.add((run, e, t))
        self.session.put(keys.stream_key(self.env, keys.shard_of(e, self.n_shards), run, "step"), payload)
        self.injected[kind] += 1
