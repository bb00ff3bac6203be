"""`marlguard bench-publish` (internal): the publishing process of `marlguard bench`'s streams row."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("bench-publish", help="(internal) the publishing process of `marlguard bench`", description="benchmark helper: the publishing process")
    p.add_argument("endpoint")
    p.add_argument("mode", choices=["raw", "records", "batched", "recovered", "recovered-batched"])
    p.add_argument("n", type=int)
    p.set_defaults(func=lambda a: _publish(a.endpoint, a.mode, a.n))


def _publish(endpoint: str, mode: str, n: int):
    from marlguard.tools.lab.bench.streams import publish_main

    return publish_main(endpoint, mode, n)
