"""`marlguard soak --faults`: the chaos soak (tools/lab/chaos): flags -> ChaosConfig -> run_chaos -> the counts.

Prints progress, then the counts by class and reason (judged, reported:<reason>, lost), the same per fault,
and one summary JSON line (also to ``--json FILE``). Exit 1 when a step was lost or judged twice.
"""

from __future__ import annotations

import json
from pathlib import Path

from marlguard.streams.errors import UsageError


def config_of(args):
    from marlguard.tools.lab.chaos.run import ChaosConfig

    if args.workers < 1 or args.generators < 1 or args.shards < args.workers:
        raise UsageError("--faults needs --workers >= 1, --generators >= 1 and --shards >= --workers")
    if args.rate <= 0 or args.fault_every <= 0:
        raise UsageError("--rate and --fault-every must be positive")
    return ChaosConfig(listen=args.listen, duration_s=args.duration, rate=args.rate, workers=args.workers,
                       generators=args.generators, shards=args.shards, fault_every_s=args.fault_every,
                       pause_s=args.fault_pause, seed=args.seed, hostile_rate=args.hostile, report_every_s=args.report_every, logs=args.logs)


def run_faults(args) -> int:
    from marlguard.tools.lab.chaos.run import run_chaos

    summary = run_chaos(config_of(args), say=lambda line: print(line, flush=True))
    for line in table(summary):
        print(line, flush=True)
    print("soak: " + json.dumps(summary), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    return 0 if summary["lost"] == 0 and summary["duplicates"] == 0 else 1


def _counts(c: dict) -> str:
    reported = {k.split(":", 1)[1]: v for k, v in c.items() if k.startswith("reported:")}
    text = f"{c.get('judged', 0)} judged, {sum(reported.values())} reported"
    if reported:
        text += " (" + ", ".join(f"{k} {v}" for k, v in sorted(reported.items())) + ")"
    return text + f", {c.get('lost', 0)} lost"


def table(s: dict) -> list[str]:
    """The counts in words: overall, before the first fault, and per fault."""
    lines = [f"soak: {s['sent']} steps sent ({s['sustained_rate']:g}/s sustained of {s['asked_rate']:g}/s asked), "
             f"{s['judged']} judged, {sum(s['reported'].values())} reported, {s['lost']} lost, "
             f"{s['duplicates']} judged twice, recovered {s['recovered'] if s['recovered'] is not None else 'n/a'}"]
    if s["reported"]:
        lines.append("soak: reported by reason: " + ", ".join(f"{k} {v}" for k, v in s["reported"].items()))
    lines.append(f"soak: before the first fault: {_counts(s['before_faults'])}")
    for i, f in enumerate(s["faults"], 1):
        back = "not back" if f["back_after_s"] is None else f"back after {f['back_after_s']:g} s"
        lines.append(f"soak: fault {i} at {f['at_s']:g} s, {f['target']} killed, {back}: {_counts(f['steps'])}")
    if s.get("injected"):
        lines.append("soak: injected " + ", ".join(f"{k} {v}" for k, v in s["injected"].items())
                     + "; diagnostics by reason: " + ", ".join(f"{k} {v}" for k, v in s["diagnostics"].items()))
    if s["lost_examples"]:
        lines.append("soak: lost (first): " + "; ".join(s["lost_examples"]))
    return lines
