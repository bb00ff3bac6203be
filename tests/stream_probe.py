"""A subscriber process for transport tests: records arrival order, prints a JSON summary, exits.

Usage: python -m tests.stream_probe ENDPOINT KEYEXPR EPISODES TIMEOUT_S
It exits by itself once EPISODES end records arrived (or the timeout passed).
"""

from __future__ import annotations

import json
import sys
import time

from marlguard.streams.records import Begin, End, Step, Truth
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber


def main() -> int:
    endpoint, keyexpr, episodes, timeout = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    arrivals: dict[str, list] = {}
    ends = begins = truths = 0
    with session(SessionSettings(connect=[endpoint])) as sess, RecordSubscriber(sess, [keyexpr], "probe", "p") as sub:
        print("ready", flush=True)
        deadline = time.monotonic() + timeout
        while ends < episodes and time.monotonic() < deadline:
            got = sub.get(timeout_s=0.1)
            if got is None:
                continue
            rec = got.record
            if isinstance(rec, Step):
                arrivals.setdefault(str(rec.episode), []).append(rec.t)
            ends += isinstance(rec, End)
            begins += isinstance(rec, Begin)
            truths += isinstance(rec, Truth)
        # Give stragglers (duplicates would show up here) a moment before summarising.
        time.sleep(0.2)
        while (got := sub.get(timeout_s=0.0)) is not None:
            if isinstance(got.record, Step):
                arrivals.setdefault(str(got.record.episode), []).append(got.record.t)
        summary = {"steps": arrivals, "ends": ends, "begins": begins, "truths": truths, "rejects": dict(sub.rejects)}
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
