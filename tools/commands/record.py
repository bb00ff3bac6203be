"""`marlguard record`: Rerun recordings of alarmed episodes, written by a subscriber of its own."""

from __future__ import annotations

import logging
import os
import signal
import threading


def add_recording_flags(p) -> None:
    """What is recorded and how much: the flags `record` takes and `detect --rerun-dir` passes on to it."""
    p.add_argument("--record-flagged", action="store_true",
                   help="record every episode with a flagged step in some verdict, not only the alarmed ones")
    p.add_argument("--max-recordings", type=int, default=60, metavar="N",
                   help="at most N recordings a minute; episodes beyond it are counted, not written (default 60)")
    p.add_argument("--max-disk", type=float, default=1000.0, metavar="MB",
                   help="disk budget of the recordings in --rerun-dir; once reached, writing stops (default 1000)")


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_stream_execution_flag
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("record", help="write a Rerun recording of every alarmed episode (beside a detector)",
                       description="Subscribes to the episodes of --env (begin, steps, end; truth with --truth) and "
                       "to the detector's verdicts and episode alarms on them, assembles each episode and writes a "
                       "Rerun recording of every episode the detector alarmed (with --record-flagged: every episode "
                       "a verdict flagged) to --rerun-dir, whole or not at all, at most --max-recordings "
                       "a minute and within --max-disk. `marlguard detect --rerun-dir` starts one beside itself. "
                       "Prints a status line every few seconds and a summary on exit; Ctrl-C stops it after the "
                       "episodes already ended are written.")
    add_zenoh_flags(p)
    p.add_argument("--rerun-dir", metavar="DIR", required=True, help="where the recordings go")
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--models", metavar="DIR", help="the detector's model set folder (or owner), for the thresholds "
                   "the recordings show (default: the shipped set of --env and --execution)")
    p.add_argument("--only", default=None, help="comma-separated subset of the set's models (as the detector's)")
    add_stream_execution_flag(p)
    p.add_argument("--worker", default="0/1", metavar="i/n", help="record the shards of detector worker i of n")
    p.add_argument("--shards", type=int, default=1, help="shard count S the generator uses (default 1)")
    p.add_argument("--instance", default=None, help="instance id on liveliness and diagnostics keys")
    p.add_argument("--truth", action="store_true", help="also subscribe to truth: mark the compromised agent")
    p.add_argument("--lanes", choices=["fast", "full"], default=None,
                   help="the detector's --lanes: with full (the default when the set has models beyond the "
                   "verdict's), its scores records are recorded too, one more series per model")
    add_recording_flags(p)
    p.add_argument("--episode-timeout", type=float, default=30.0, metavar="S",
                   help="close an episode as incomplete after S seconds without a record (default 30)")
    p.add_argument("--status-every", type=float, default=5.0, metavar="S")
    p.add_argument("--parent", type=int, default=None, metavar="PID",
                   help="stop when process PID is no longer this one's parent (detect --rerun-dir sets it)")
    p.set_defaults(func=run)


def check_limits(args) -> None:
    from marlguard.streams.errors import UsageError

    if args.max_recordings < 0 or args.max_disk < 0:
        raise UsageError("--max-recordings and --max-disk must be >= 0")


def run(args) -> int:
    from dataclasses import replace

    from marlguard.detector.live.full_lane import scored_lanes
    from marlguard.detector.recording.recorder import RecordingInfo
    from marlguard.detector.recording.service import RecorderConfig, RecorderService
    from marlguard.streams.errors import UsageError
    from marlguard.streams.transport.session import session
    from marlguard.tools.commands.detect import load_models, parse_worker
    from marlguard.tools.commands.zenoh_flags import client_settings

    say = logging.getLogger("marlguard.record").info  # status lines, timestamped by cli's log format
    check_limits(args)
    try:
        worker, n_workers = parse_worker(args.worker)
    except ValueError as err:
        raise UsageError(str(err)) from None
    models = load_models(args)
    try:
        fast, full = scored_lanes(models, args.lanes)
    except ValueError as err:
        raise UsageError(str(err)) from None
    info = RecordingInfo.of(models)  # the models the detector scores: the fast lane's, and the full lane's if on
    info = replace(info, thresholds={n: v for n, v in info.thresholds.items() if n in fast or n in full})
    cfg = RecorderConfig(folder=args.rerun_dir, env=args.env, worker=worker, n_workers=n_workers,
                         n_shards=args.shards, instance=args.instance or f"r{worker}of{n_workers}", truth=args.truth,
                         per_minute=args.max_recordings, max_disk_mb=args.max_disk,
                         status_every_s=args.status_every, episode_timeout_s=args.episode_timeout,
                         rule="flagged" if args.record_flagged else "alarmed", full_lane=tuple(full))
    stop = threading.Event()  # a signal asks for a stop; the loop finishes what has ended, then returns
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    orphaned = (lambda: os.getppid() != args.parent) if args.parent is not None else (lambda: False)
    with session(client_settings(args)) as sess:
        service = RecorderService(sess, info, cfg, out=say)
        say(f"recording {cfg.rule} episodes of {args.env} (worker {worker}/{n_workers}, model set {info.id}) to "
            f"{args.rerun_dir}, ready")
        try:
            service.run(should_stop=lambda: stop.is_set() or orphaned())
        finally:
            service.close()
            say(service.status_line())
            say(service.summary())
    return 0
