"""`marlguard score-lane`: the detector's full lane as a process of its own (detector/live/score_lane.py)."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_stream_execution_flag
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("score-lane", help="score the full lane of a model set beside a detector (detect starts one)",
                       description="Subscribes to the episodes of --env on the shards of --worker, windows every "
                       "step as the detector does and scores it with every model of the set outside the fast lane "
                       "(the verdicts' primary and sequential model), publishing their scores records on the scores "
                       "keys; no verdicts. `marlguard detect` (with --lanes full, the default for a set with such "
                       "models) starts one beside itself with its own flags. Prints a status line every few seconds "
                       "(its lag, latency, a failure) and exits non-zero if its scoring fails.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--models", metavar="DIR", help="model set folder, or owner (default: the shipped set of --env and "
                   "--execution), as the detector's")
    p.add_argument("--only", default=None, help="comma-separated subset of the set's models, as the detector's")
    add_stream_execution_flag(p)
    p.add_argument("--worker", default="0/1", metavar="i/n", help="score the shards of detector worker i of n")
    p.add_argument("--shards", type=int, default=1, help="shard count S the generator uses (default 1)")
    p.add_argument("--instance", default=None, help="instance id on liveliness and diagnostics keys")
    p.add_argument("--leave-out", default="", metavar="NAMES",
                   help="comma-separated models not to score (those the detector's online lane scores)")
    p.add_argument("--allow-execution-mismatch", action="store_true",
                   help="score episodes whose begin names another execution mode, as the detector's flag")
    p.add_argument("--episode-timeout", type=float, default=30.0, metavar="S",
                   help="close an episode as incomplete after S seconds without a step (default 30)")
    p.add_argument("--status-every", type=float, default=5.0, metavar="S")
    p.add_argument("--parent", type=int, default=None, metavar="PID",
                   help="stop when process PID is no longer this one's parent (detect sets it)")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.detector.live.score_lane import ScoreLaneService
    from marlguard.detector.live.service import ServiceConfig
    from marlguard.streams.errors import UsageError
    from marlguard.streams.transport.session import session
    from marlguard.tools.commands.detect import load_models, parse_worker
    from marlguard.tools.commands.zenoh_flags import client_settings

    say = logging.getLogger("marlguard.score-lane").info  # status lines, timestamped by cli's log format
    try:
        worker, n_workers = parse_worker(args.worker)
    except ValueError as err:
        raise UsageError(str(err)) from None
    models = load_models(args)
    cfg = ServiceConfig(env=args.env, worker=worker, n_workers=n_workers, n_shards=args.shards,
                        instance=args.instance or f"full-w{worker}of{n_workers}", status_every_s=args.status_every,
                        episode_timeout_s=args.episode_timeout, allow_execution_mismatch=args.allow_execution_mismatch)
    stop = threading.Event()  # a signal asks for a stop; what was received is scored and published first
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    orphaned = (lambda: os.getppid() != args.parent) if args.parent is not None else (lambda: False)
    leave_out = tuple(n for n in args.leave_out.split(",") if n)
    with session(client_settings(args)) as sess:
        service = ScoreLaneService(sess, models, cfg, out=say, leave_out=leave_out)
        say(f"full lane of model set {models.id} ({', '.join(service.full.models)}), worker {worker}/{n_workers} "
            f"of {args.env}, ready")
        try:
            service.run(should_stop=lambda: stop.is_set() or orphaned() or service.failed())
        finally:
            service.close()
            say(service.status_line())
    return 1 if service.failed() else 0


def lane_models(args, models) -> list[str]:
    """The models a score-lane process beside this detector scores: the full lane (with ``--lanes`` full, the
    default for a set with models beyond its fast lane), less the online lane's with ``--learn-dir``."""
    from marlguard.detector.live.full_lane import scored_lanes
    from marlguard.detector.modelsets.online import learning_models

    full = scored_lanes(models, getattr(args, "lanes", None))[1]
    online = learning_models(models.models) if getattr(args, "learn_dir", None) else {}
    return [n for n in full if n not in online]


def lane_args(args, instance: str, leave_out: list[str]) -> list[str]:
    """The `marlguard score-lane` command line beside this detector: same connection, env, shards, model set."""
    from marlguard.tools.commands.zenoh_flags import client_flags

    out = ["--log-level", getattr(args, "log_level", "INFO"), "score-lane", *client_flags(args), "--env", args.env,
           "--execution", args.execution, "--worker", args.worker, "--shards", str(args.shards),
           "--instance", f"full-{instance}", "--episode-timeout", str(args.episode_timeout),
           "--status-every", str(args.status_every), "--parent", str(os.getpid())]
    out += ["--models", args.models] if args.models else []
    out += ["--only", args.only] if args.only else []
    out += ["--leave-out", ",".join(leave_out)] if leave_out else []
    return out + (["--allow-execution-mismatch"] if getattr(args, "allow_execution_mismatch", False) else [])


@contextlib.contextmanager
def score_lane_beside(args, sess, instance: str, models, say):
    """With the full lane on and ``--full-lane process``: `marlguard score-lane` as a child, subscribed before
    this detector announces itself, stopped after it (its last scores out first); yields (ChildWatch, its
    description or None when no child runs)."""
    from marlguard.detector.live.full_lane import lanes_of
    from marlguard.detector.live.score_lane import COMPONENT
    from marlguard.streams.transport import keys
    from marlguard.tools.lab.procs import ChildWatch, child, wait_for_token

    scored = lane_models(args, models)
    if not scored or getattr(args, "full_lane", "process") != "process":
        yield ChildWatch(None, "", say), None
        return
    leave_out = [n for n in lanes_of(models)[1] if n not in scored]  # the online lane's
    with child(*lane_args(args, instance, leave_out), stop_timeout_s=90.0, start_new_session=True) as proc:
        what = f"marlguard score-lane (pid {proc.pid})"
        wait_for_token(sess, keys.alive_key(COMPONENT, f"full-{instance}"), proc, what, timeout_s=120.0)
        yield ChildWatch(proc, f"the full lane ({what})", say, then="no more scores records; verdicts go on"), what

