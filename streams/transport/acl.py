"""The access-control list that fits the streams contract: who may put what, as Zenoh's ``access_control``.

Rule (default deny, checked by the router on every message it routes):

* everyone listed (generators, detectors, readers) may subscribe, query and hold liveliness tokens under
  ``marlguard/**`` and under zenoh.ext's side keys ``marlguard/**/@adv/**`` (a ``**`` never matches the
  verbatim chunk ``@adv``, so they are named apart), may receive puts and replies (egress) there and may put
  diagnostics (``marlguard/v1/diag/**``);
* only generators may put ``begin``, ``step``, ``end`` and ``truth``, and the heartbeats of their advanced
  publishers (``<data key>/@adv/**``);
* only generators may declare queryables and reply, and only on those keys and their ``@adv`` side keys: their
  publishers' caches answer the history and recovery queries of advanced subscribers (advanced.py). A reader
  or a detector that declares a queryable to answer with forged history is denied at the router;
* only detectors may put ``verdict``, ``alarm`` and ``scores``.

A user not listed, or one without credentials, gets nothing through. Zenoh delivers a put to subscribers of
the *same* session without asking the router, so a denied put is invisible only to other processes.
"""

from __future__ import annotations

from marlguard.streams.errors import ConfigError
from marlguard.streams.transport.keys import DETECTOR_KINDS, GENERATOR_KINDS, ROOT

READ_MESSAGES = ("declare_subscriber", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
                 "query")
ANSWER_MESSAGES = ("declare_queryable", "reply")
"""What a publisher's cache needs (zenoh.ext): only generators send them into the router (ingress)."""
SIDE_KEYS = f"{ROOT}/**/@adv/**"
"""zenoh.ext's liveliness tokens, heartbeats and cache queryables: a data key, then ``@adv/pub|sub/...``."""


def _stream_keys(kinds) -> list[str]:
    return [f"{ROOT}/*/*/*/{kind}" for kind in kinds]


def _side_keys(kinds) -> list[str]:
    return [f"{ROOT}/*/*/*/{kind}/@adv/**" for kind in kinds]


def marlguard_acl(generators: list[str], detectors: list[str], readers: list[str] = ()) -> dict:
    """Zenoh's ``access_control`` object for these user names (see the module docstring for the rule)."""
    if not generators or not detectors:
        raise ConfigError("the access-control list needs at least one generator and one detector user")
    everyone = sorted(set(generators) | set(detectors) | set(readers))
    rule = _rule
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            rule("read", ["ingress", "egress"], list(READ_MESSAGES), [f"{ROOT}/**", SIDE_KEYS]),
            rule("deliver", ["egress"], ["put", *ANSWER_MESSAGES], [f"{ROOT}/**", SIDE_KEYS]),
            rule("diagnose", ["ingress"], ["put"], [f"{ROOT}/diag/**"]),
            rule("generate", ["ingress"], ["put"], _stream_keys(GENERATOR_KINDS) + _side_keys(GENERATOR_KINDS)),
            rule("cache", ["ingress"], list(ANSWER_MESSAGES),
                 _stream_keys(GENERATOR_KINDS) + _side_keys(GENERATOR_KINDS)),
            rule("judge", ["ingress"], ["put"], _stream_keys(DETECTOR_KINDS)),
        ],
        "subjects": [
            {"id": "everyone", "usernames": everyone},
            {"id": "generators", "usernames": sorted(set(generators))},
            {"id": "detectors", "usernames": sorted(set(detectors))},
        ],
        "policies": [
            {"id": "everyone", "rules": ["read", "deliver", "diagnose"], "subjects": ["everyone"]},
            {"id": "generators", "rules": ["generate", "cache"], "subjects": ["generators"]},
            {"id": "detectors", "rules": ["judge"], "subjects": ["detectors"]},
        ],
    }


def _rule(rid: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def parse_roles(text: str) -> dict[str, list[str]]:
    """``generator=alice,bob;detector=carol;reader=dan`` -> {role: users}; ConfigError naming a bad part."""
    roles: dict[str, list[str]] = {"generator": [], "detector": [], "reader": []}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        role, sep, users = part.partition("=")
        if not sep or role.strip() not in roles or not users.strip():
            raise ConfigError(f"--acl {text!r}: {part!r} is not generator=U,..., detector=U,... or reader=U,...")
        roles[role.strip()] += [u.strip() for u in users.split(",") if u.strip()]
    return roles
