"""`marlguard demo`: the whole live path on the embedded default, with the shipped team and model set.

An in-process Zenoh router; a detector child process (shipped model set, recordings of alarmed episodes);
generator child processes streaming clean episodes and a mix of attacks of the shipped team (white-box
random, counterfactual and stealthy, black-box timed); this process listens to verdicts, alarms and truth
and prints what an operator wants to know at the end: per run, the episodes alarmed (how many of the
attacked ones, after how many steps; how many clean ones), per-step precision and recall against truth, and
where the recordings are (tools/lab/demo_tally.py).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from marlguard.streams.transport import keys
from marlguard.streams.transport.session import DEFAULT_ENDPOINT, SessionSettings, router_settings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.demo_tally import DemoRun, DemoTally
from marlguard.tools.lab.procs import child

# (attack, setting, requested rate) of each generator; run ids are neutral ("demo-<k>"): nothing on the wire
# names the attack, the demo knows it because it started the run.
RUNS = (("none", "white", 0.0), ("random", "white", 0.25), ("counterfactual", "white", 0.25),
        ("stealthy", "white", 0.5), ("timed", "black", 0.25))


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_execution_flag

    p = sub.add_parser("demo", help="the live path end to end on the embedded router (about a minute)",
                       description="Starts a Zenoh router in this process, the live detector with the shipped "
                       "model set, and generators streaming clean and attacked episodes of the shipped team; "
                       "writes a Rerun recording of every alarmed episode to --out and prints a summary.")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="EP", help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--episodes", type=int, default=40, help="episodes per run (default 40; runs: clean, random, counterfactual and stealthy "
                   "white-box, timed black-box)")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="where recordings go, under DIR/recordings (default out/demo); recordings of an earlier demo there are removed first")
    p.add_argument("--timeout", type=float, default=180.0, help="give up after this many seconds (default 180)")
    add_execution_flag(p)  # the generators run it; the detector gets the shipped model set of that mode
    p.set_defaults(func=run)


def run(args) -> int:
    t0 = time.perf_counter()
    rec_dir = Path(args.out) / "recordings"
    stale = sorted(rec_dir.glob("*.rrd")) if rec_dir.is_dir() else []
    for old in stale:  # the demo's own folder: its count and `inspect` then show this run's recordings only
        old.unlink()
    if stale:
        print(f"demo: removed {len(stale)} recordings of an earlier demo from {rec_dir}", flush=True)
    runs = [DemoRun(f"demo-{k}", attack, setting, rate) for k, (attack, setting, rate) in enumerate(RUNS)]
    tally = DemoTally(runs)
    expected = len(runs) * args.episodes * 25
    with session(router_settings(args.listen)):
        print(f"demo: router listening on {args.listen}", flush=True)
        detect = ("detect", "--connect", args.listen, "--env", args.env, "--execution", args.execution, "--truth",
                  "--rerun-dir", str(rec_dir), "--shards", "2", "--status-every", "5", "--idle-exit", "3")
        client = SessionSettings(mode="client", connect=[args.listen])
        with session(client) as sess, child(*detect) as detector:
            exprs = [keys.env_keyexpr(args.env, kind) for kind in ("verdict", "truth", "alarm")]
            with RecordSubscriber(sess, exprs, "demo", "demo") as sub:
                procs = [_generator(args, r, k) for k, r in enumerate(runs)]
                _collect(sub, tally, expected, detector, args.timeout)
                for p in procs:
                    p.wait(timeout=30)
                _drain(sub, tally)  # the last alarms and truth behind the last verdict
            detector.wait(timeout=60)  # it exits once the stream is idle, after closing every episode
    _summary(tally, rec_dir, time.perf_counter() - t0)
    return 0 if tally.verdicts == expected else 1


def _generator(args, r: DemoRun, k: int) -> subprocess.Popen:
    from marlguard.streams.seeds import seed_range
    from marlguard.tools.lab.procs import marlguard_cmd

    seed = seed_range("demo/runs").cell(k, args.episodes).start
    cmd = marlguard_cmd("generate", "--connect", args.listen, "--env", args.env, "--episodes", str(args.episodes),
                        "--attack", r.attack, "--setting", r.setting, "--rate", str(r.rate), "--run", r.run,
                        "--seed-range", "demo", "--seed", str(seed), "--shards", "2", "--batch", "8",
                        "--steps-per-s", "500", "--wait-detectors", "60", "--execution", args.execution)
    return subprocess.Popen(cmd, stderr=subprocess.DEVNULL)


def _collect(sub, tally: DemoTally, expected: int, detector, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    next_report = time.monotonic() + 5
    while tally.verdicts < expected and time.monotonic() < deadline:
        got = sub.get(timeout_s=0.5)
        if time.monotonic() > next_report:
            print(f"demo: {tally.verdicts} of {expected} steps judged", flush=True)
            next_report += 5
        if got is None:
            if detector.poll() is not None:
                print("demo: error: the detector exited early", file=sys.stderr)
                break
            continue
        tally.add(got.record)


def _drain(sub, tally: DemoTally, quiet_s: float = 1.0) -> None:
    """Records still queued or in flight once every verdict is in, until the stream is quiet for quiet_s."""
    while (got := sub.get(timeout_s=quiet_s)) is not None:
        tally.add(got.record)


def _summary(tally: DemoTally, rec_dir: Path, elapsed: float) -> None:
    n_rec = len(list(rec_dir.glob("*.rrd"))) if rec_dir.is_dir() else 0
    print(f"demo: {tally.verdicts} steps judged in {elapsed:.0f} s; episode alarms per run:")
    for line in tally.lines():
        print(f"demo:   {line}")
    print(f"demo: {n_rec} recordings of alarmed episodes in {rec_dir}")
    print(f"demo: see them with `marlguard inspect {rec_dir}` (add --view to open the Rerun viewer)")
