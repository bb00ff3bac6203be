"""`marlguard detect`: the live detector service."""

from __future__ import annotations

import logging


def add_parser(sub) -> None:
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("detect", help="run the live detector against streamed episodes",
                       description="Subscribes to the episodes of --env on the shards it owns (--worker i/n), "
                       "scores every step with the model set and publishes one verdict per step. Prints a status "
                       "line every few seconds; Ctrl-C stops it after the verdicts in flight are out.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--models", metavar="DIR", help="model set folder (default: the shipped set of --env)")
    p.add_argument("--only", default=None, help="comma-separated subset of the set's models")
    p.add_argument("--worker", default="0/1", metavar="i/n", help="this worker's index of n (default 0/1)")
    p.add_argument("--shards", type=int, default=1, help="shard count S the generator uses (default 1)")
    p.add_argument("--instance", default=None, help="instance id on liveliness and diagnostics keys")
    p.add_argument("--truth", action="store_true", help="also subscribe to truth; report live precision / recall")
    p.add_argument("--rerun-dir", metavar="DIR", help="write a Rerun recording of every flagged episode here")
    p.add_argument("--max-recordings", type=int, default=60, metavar="N",
                   help="at most N recordings a minute; flagged episodes beyond it are counted, not written (default 60)")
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


def run(args) -> int:
    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.streams.errors import MarlguardError, UsageError
    from marlguard.streams.transport.session import session
    from marlguard.tools.commands.zenoh_flags import client_settings

    say = logging.getLogger("marlguard.detect").info  # status lines, timestamped by cli's log format

    try:
        worker, n_workers = parse_worker(args.worker)
        folder = args.models or shipped_model_set_dir(args.env)
        models = load_model_set(folder, args.only.split(",") if args.only else None)
        if models.env != args.env:  # refused before connecting, not after
            raise ValueError(f"{folder}: model set {models.id} is for {models.env}, not --env {args.env}")
    except MarlguardError:
        raise
    except ValueError as err:
        raise UsageError(str(err)) from None
    cfg = ServiceConfig(env=args.env, worker=worker, n_workers=n_workers, n_shards=args.shards,
                        instance=args.instance or f"w{worker}of{n_workers}", status_every_s=args.status_every,
                        episode_timeout_s=args.episode_timeout,
                        truth=args.truth)
    recorder = None
    if args.rerun_dir:
        from marlguard.detector.recording.recorder import Recorder

        recorder = Recorder(args.rerun_dir, per_minute=args.max_recordings, background=True)
    with session(client_settings(args)) as sess:
        service = DetectorService(sess, models, cfg, recorder, out=say)
        say(f"worker {worker}/{n_workers} of {args.env} with model set {models.id} "
            f"({', '.join(models.models)}), ready")
        try:
            service.run(idle_exit_s=args.idle_exit)
        except KeyboardInterrupt:
            say("stopping")
        finally:
            service.close()
            say(service.status_line())
    return 0
