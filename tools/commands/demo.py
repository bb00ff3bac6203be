"""`marlguard demo`: the whole live path on the embedded default, with the shipped team and model set.

An in-process Zenoh router; a detector child process (shipped model set, recordings of alarmed episodes);
generator child processes streaming clean and attacked episodes of the shipped team; this process listens
to verdicts and truth and prints what a user wants to know at the end: episodes, flagged, precision and
recall against truth, and where the recordings are.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from marlguard.streams.records import Truth, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import DEFAULT_ENDPOINT, SessionSettings, router_settings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.procs import child

RUNS = (("none", 0.0), ("random", 0.25), ("random", 0.5))


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_execution_flag

    p = sub.add_parser("demo", help="the live path end to end on the embedded router (about a minute)",
                       description="Starts a Zenoh router in this process, the live detector with the shipped "
                       "model set, and generators streaming clean and attacked episodes of the shipped team; "
                       "writes a Rerun recording of every alarmed episode to --out and prints a summary.")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="EP", help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--episodes", type=int, default=40, help="episodes per run (clean, random 25 %%, random 50 %%)")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="where recordings go (default out/demo)")
    p.add_argument("--timeout", type=float, default=180.0, help="give up after this many seconds (default 180)")
    add_execution_flag(p)  # the generators run it; the detector gets the shipped model set of that mode
    p.set_defaults(func=run)


def run(args) -> int:
    t0 = time.perf_counter()
    rec_dir = Path(args.out) / "recordings"
    with session(router_settings(args.listen)):
        print(f"demo: router listening on {args.listen}", flush=True)
        detect = ("detect", "--connect", args.listen, "--env", args.env, "--execution", args.execution, "--truth",
                  "--rerun-dir", str(rec_dir), "--shards", "2", "--status-every", "5", "--idle-exit", "3")
        client = SessionSettings(mode="client", connect=[args.listen])
        with session(client) as sess, child(*detect) as detector:
            exprs = [keys.env_keyexpr(args.env, "verdict"), keys.env_keyexpr(args.env, "truth")]
            with RecordSubscriber(sess, exprs, "demo", "demo") as sub:
                procs = [_generator(args, attack, rate, k) for k, (attack, rate) in enumerate(RUNS)]
                tally = _collect(sub, len(RUNS) * args.episodes * 25, procs, detector, args.timeout)
                for p in procs:
                    p.wait(timeout=30)
            detector.wait(timeout=60)  # it exits once the stream is idle, after closing every episode
    _summary(tally, rec_dir, time.perf_counter() - t0)
    return 0 if tally["verdicts"] == len(RUNS) * args.episodes * 25 else 1


def _generator(args, attack: str, rate: float, k: int) -> subprocess.Popen:
    from marlguard.streams.seeds import seed_range
    from marlguard.tools.lab.procs import marlguard_cmd

    seed = seed_range("demo/runs").cell(k, args.episodes).start
    cmd = marlguard_cmd("generate", "--connect", args.listen, "--env", args.env, "--episodes", str(args.episodes),
                        "--attack", attack, "--rate", str(rate), "--seed-range", "demo", "--seed",
                        str(seed), "--shards", "2", "--batch", "8", "--steps-per-s", "500",
                        "--wait-detectors", "60", "--execution", args.execution)
    return subprocess.Popen(cmd, stderr=subprocess.DEVNULL)


def _collect(sub, expected: int, procs, detector, timeout: float) -> dict:
    flags, labels = {}, {}
    tally = {"verdicts": 0, "flagged_episodes": set(), "attacked_episodes": set(), "episodes": set()}
    deadline = time.monotonic() + timeout
    next_report = time.monotonic() + 5
    while tally["verdicts"] < expected and time.monotonic() < deadline:
        got = sub.get(timeout_s=0.5)
        if time.monotonic() > next_report:
            print(f"demo: {tally['verdicts']} of {expected} steps judged", flush=True)
            next_report += 5
        if got is None:
            if detector.poll() is not None:
                print("demo: error: the detector exited early", file=sys.stderr)
                break
            continue
        rec = got.record
        key = (rec.run, rec.episode)
        if isinstance(rec, Verdict):
            tally["verdicts"] += 1
            flags[(*key, rec.t)] = rec.flag
            tally["episodes"].add(key)
            if rec.flag:
                tally["flagged_episodes"].add(key)
        elif isinstance(rec, Truth):
            labels[(*key, rec.t)] = rec.overridden
            if rec.overridden:
                tally["attacked_episodes"].add(key)
    both = [k for k in flags if k in labels]
    tally["tp"] = sum(flags[k] and labels[k] for k in both)
    tally["fp"] = sum(flags[k] and not labels[k] for k in both)
    tally["fn"] = sum(labels[k] and not flags[k] for k in both)
    return tally


def _summary(t: dict, rec_dir: Path, elapsed: float) -> None:
    prec = t["tp"] / (t["tp"] + t["fp"]) if t["tp"] + t["fp"] else float("nan")
    rec = t["tp"] / (t["tp"] + t["fn"]) if t["tp"] + t["fn"] else float("nan")
    caught = len(t["attacked_episodes"] & t["flagged_episodes"])
    clean_flagged = len(t["flagged_episodes"] - t["attacked_episodes"])
    n_rec = len(list(rec_dir.glob("*.rrd"))) if rec_dir.is_dir() else 0
    print(f"demo: {len(t['episodes'])} episodes, {t['verdicts']} steps judged in {elapsed:.0f} s")
    print(f"demo: {len(t['attacked_episodes'])} attacked episodes, {caught} of them flagged; "
          f"{clean_flagged} episodes without an override flagged")
    print(f"demo: per step against truth: precision {prec:.1%}, recall {rec:.1%}")
    print(f"demo: {n_rec} recordings of alarmed episodes in {rec_dir}")
    print(f"demo: see them with `marlguard inspect {rec_dir}` (add --view to open the Rerun viewer)")
