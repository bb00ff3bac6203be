"""`marlguard detect`: the live detector service."""

from __future__ import annotations

import contextlib
import logging


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_stream_execution_flag
    from marlguard.tools.commands.record import add_recording_flags
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("detect", help="run the live detector against streamed episodes",
                       description="Subscribes to the episodes of --env on the shards it owns (--worker i/n), "
                       "scores every step with the model set and publishes one verdict per step. Prints a status "
                       "line every few seconds; Ctrl-C stops it after the verdicts in flight are out.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--models", metavar="DIR", help="model set folder, or owner: the shipped owner's set (policy_check) "
                   "(default: the shipped set of --env and --execution)")
    p.add_argument("--only", default=None, help="comma-separated subset of the set's models")
    add_stream_execution_flag(p)
    p.add_argument("--worker", default="0/1", metavar="i/n", help="this worker's index of n (default 0/1)")
    p.add_argument("--shards", type=int, default=1, help="shard count S the generator uses (default 1)")
    p.add_argument("--instance", default=None, help="instance id on liveliness and diagnostics keys")
    p.add_argument("--truth", action="store_true", help="also subscribe to truth; report live precision / recall")
    p.add_argument("--lanes", choices=["fast", "full"], default=None,
                   help="fast: verdicts only, from the set's primary and its sequential statistic's model (the "
                   "other models are not scored); full: also every other model of the set, scored apart "
                   "(--full-lane) and published as scores records on the scores keys (default: full when the set "
                   "has other models)")
    p.add_argument("--full-lane", choices=["process", "thread"], default="thread",
                   help="where the full lane scores: thread, a thread of this process; process, a `marlguard "
                   "score-lane` child started beside this detector (same connection flags, shards and model set; "
                   "it subscribes to the steps itself, so the verdicts' process neither decodes nor scores for it, "
                   "and a failing model stays out of it). Default thread: on 2 cores the process measured slower "
                   "(both decode every message; detector/RESULTS.md, two lanes)")
    p.add_argument("--learn-dir", metavar="DIR", default=None,
                   help="online learning: the set's learns_online models (online_hst, online_linear) score each "
                   "episode at its end and learn it when it was judged normal (complete, no alarm, no flagged "
                   "verdict), per shard in the order episodes end; their state is checkpointed here (never over "
                   "the model set) and resumed from here at the next start (default: they stay frozen)")
    p.add_argument("--learn-gate", choices=["verdicts", "own"], default="verdicts",
                   help="which episodes teach with --learn-dir: verdicts, those judged normal; own, also none of "
                   "the learning model's own scores above its threshold (default verdicts)")
    p.add_argument("--learn-rate", type=float, default=1e-4, metavar="LR",
                   help="with --learn-dir: the SGD step online_linear learns with online (default 1e-4, chosen on validation "
                   "seeds; 0: its fit's)")
    p.add_argument("--checkpoint-every", type=int, default=100, metavar="N",
                   help="with --learn-dir: a checkpoint every N ended episodes, and one at exit (default 100)")
    p.add_argument("--allow-execution-mismatch", action="store_true",
                   help="score episodes whose begin names another execution mode than the model set's instead "
                   "of rejecting them (execution_mismatch); every verdict of such an episode carries the named "
                   "value execution_mismatch = 1")
    p.add_argument("--rerun-dir", metavar="DIR", help="write a Rerun recording of every alarmed episode here "
                   "(by a `marlguard record` process started beside this one, with the same connection flags)")
    add_recording_flags(p)  # passed on to the recorder of --rerun-dir
    p.add_argument("--idle-exit", type=float, default=None, metavar="S", help="exit after S seconds without data")
    p.add_argument("--episode-timeout", type=float, default=30.0, metavar="S",
                   help="close an episode as incomplete after S seconds without a step (default 30); one whose "
                   "generator's liveliness token disappears is closed at once")
    p.add_argument("--status-every", type=float, default=5.0, metavar="S")
    p.set_defaults(func=run)


def parse_worker(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--worker {text!r} is not of the form i/n") from None
    if not 0 <= i < n:
        raise ValueError(f"--worker {text!r}: i must be in 0..n-1")
    return i, n


def load_models(args):
    """The model set of ``--models``/``--only`` (default: the shipped set of ``--env`` and ``--execution``);
    UsageError (before connecting) when it does not fit the env or the execution mode."""
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import check_set_execution, model_set_dir
    from marlguard.streams.errors import MarlguardError, UsageError

    try:
        folder = model_set_dir(args.models, args.env, args.execution)
        models = load_model_set(folder, _wanted(args, folder))
        if models.env != args.env:
            raise ValueError(f"{folder}: model set {models.id} is for {models.env}, not --env {args.env}")
        check_set_execution(models, folder, args.execution)
    except MarlguardError:
        raise
    except ValueError as err:
        raise UsageError(str(err)) from None
    return models


def _wanted(args, folder) -> list[str] | None:
    """``--only``'s models; with ``--lanes fast`` just the fast lane's (the others would never be scored, and
    loading them is most of a detector's start-up); else None, every model of the set."""
    from marlguard.detector.modelsets.model_set import fast_lane_names

    if args.only:
        return args.only.split(",")
    return fast_lane_names(folder) if getattr(args, "lanes", None) == "fast" else None


def recorder_args(args, instance: str) -> list[str]:
    """The `marlguard record` command line of a recorder beside this detector: same connection, env, shards,
    model set, truth and limits."""
    import os

    from marlguard.tools.commands.zenoh_flags import client_flags

    out = ["--log-level", getattr(args, "log_level", "INFO"), "record", *client_flags(args), "--rerun-dir", args.rerun_dir,
           "--env", args.env, "--execution", args.execution, "--worker", args.worker, "--shards", str(args.shards),
           "--instance", f"rec-{instance}",
           "--max-recordings", str(args.max_recordings), "--max-disk", str(args.max_disk),
           "--episode-timeout", str(args.episode_timeout), "--status-every", str(args.status_every),
           "--parent", str(os.getpid())]
    out += ["--models", args.models] if args.models else []
    out += ["--only", args.only] if args.only else []
    out += ["--record-flagged"] if getattr(args, "record_flagged", False) else []
    out += ["--lanes", args.lanes] if getattr(args, "lanes", None) else []
    return out + (["--truth"] if args.truth else [])


@contextlib.contextmanager
def recorder_beside(args, sess, instance: str, say):
    """With --rerun-dir: `marlguard record` as a child, ready (subscribed) before this detector announces
    itself, stopped after it (so it sees the last verdicts); yields a ChildWatch (its exit is reported)."""
    from marlguard.detector.recording.service import COMPONENT
    from marlguard.streams.transport import keys
    from marlguard.tools.lab.procs import ChildWatch, child, wait_for_token

    if not args.rerun_dir:
        yield ChildWatch(None, "", say)
        return
    # its own session: a Ctrl-C at the terminal reaches the detector only, which stops the recorder in order
    with child(*recorder_args(args, instance), stop_timeout_s=30.0, start_new_session=True) as proc:
        what = f"the recorder (marlguard record, pid {proc.pid})"
        wait_for_token(sess, keys.alive_key(COMPONENT, f"rec-{instance}"), proc, what)
        chosen = "flagged" if getattr(args, "record_flagged", False) else "alarmed"
        say(f"recordings of {chosen} episodes go to {args.rerun_dir}, written by {what}")
        yield ChildWatch(proc, what, say, then=f"no more recordings of {chosen} episodes; verdicts go on")


def _learn_rate(args) -> float | None:
    """--learn-rate, 0 meaning the fit's own step (None)."""
    rate = getattr(args, "learn_rate", 1e-4)
    return rate or None


def _lanes_text(service, lane: tuple[list[str], str] | None = None) -> str:
    """The lanes of the ready line; ``lane``: (models, who scores them) of a score-lane process beside it."""
    fast = ", ".join(service.fast.models)
    online = "" if service.online is None else f"; online lane {', '.join(service.online.models)}"
    if lane is not None:
        return f"fast lane {fast}; full lane {', '.join(lane[0])}, scored by {lane[1]}{online}"
    if service.full is None:
        return fast + online
    return f"fast lane {fast}; full lane {', '.join(service.full.models)}{online}"


def run(args) -> int:
    from marlguard.detector.live.gil import apply_switch_interval
    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.detector.modelsets.online import LearnConfig
    from marlguard.streams.errors import UsageError
    from marlguard.streams.transport.session import session
    from marlguard.tools.commands.score_lane import lane_models, score_lane_beside
    from marlguard.tools.commands.zenoh_flags import client_settings

    say = logging.getLogger("marlguard.detect").info  # status lines, timestamped by cli's log format
    apply_switch_interval()  # MARLGUARD_SWITCH_INTERVAL_MS (detector/live/gil.py)

    try:
        worker, n_workers = parse_worker(args.worker)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.rerun_dir:
        from marlguard.tools.commands.record import check_limits

        check_limits(args)  # here, not only in the recorder: one error line, before anything starts
    models = load_models(args)
    if getattr(args, "learn_dir", None):
        from marlguard.detector.modelsets.online import check_learn_dir
        from marlguard.detector.modelsets.shipped import model_set_dir

        check_learn_dir(args.learn_dir, model_set_dir(args.models, args.env, args.execution))
    instance = args.instance or f"w{worker}of{n_workers}"
    cfg = ServiceConfig(env=args.env, worker=worker, n_workers=n_workers, n_shards=args.shards, instance=instance,
                        status_every_s=args.status_every, episode_timeout_s=args.episode_timeout, truth=args.truth,
                        lanes=getattr(args, "lanes", None), learn_dir=getattr(args, "learn_dir", None),
                        learn=LearnConfig(getattr(args, "learn_gate", "verdicts"), getattr(args, "checkpoint_every", 100),
                                          _learn_rate(args)),
                        allow_execution_mismatch=getattr(args, "allow_execution_mismatch", False))
    with session(client_settings(args)) as sess, recorder_beside(args, sess, instance, say) as recorder, \
            score_lane_beside(args, sess, instance, models, say) as (lane, lane_what):
        if lane_what is not None:
            cfg.full_lane = "process"
        service = DetectorService(sess, models, cfg, out=say)
        lane_text = _lanes_text(service, None if lane_what is None else (lane_models(args, models), lane_what))
        say(f"worker {worker}/{n_workers} of {args.env} with model set {models.id} ({lane_text}), ready")

        def should_stop() -> bool:
            recorder.check()  # a recorder that exits is reported; the detector goes on without it
            lane.check()  # likewise the full lane's process: its scores stop, the verdicts go on
            return False

        try:
            service.run(should_stop=should_stop, idle_exit_s=args.idle_exit)
        except KeyboardInterrupt:
            say("stopping")
        finally:
            service.close()
            say(service.status_line())
            if lane_what is not None and lane.exited:
                say(f"the full lane ({lane_what}) had exited with code {lane.proc.returncode}: its scores stopped then")
    return 0
