"""`marlguard router`: a Zenoh router in this process, on loopback unless told otherwise."""

from __future__ import annotations

import sys
import time

from marlguard.streams.transport.session import DEFAULT_ENDPOINT, SessionSettings, session


def add_parser(sub) -> None:
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("router", help="run the embedded Zenoh router (Ctrl-C stops it)",
                       description="Runs a Zenoh router in this process. It listens on loopback by default; "
                       "pass --listen tcp/0.0.0.0:7447 to serve other machines, and --config for TLS, "
                       "user/password authentication and access control.")
    add_zenoh_flags(p, connect=False, listen=True)
    p.add_argument("--peer-router", metavar="EP", action="append", default=[],
                   help="another router to connect to (routers connected this way span machines)")
    p.set_defaults(func=run)


def router_session_settings(args) -> SessionSettings:
    listen = args.listen or ([] if args.config else [DEFAULT_ENDPOINT])
    from marlguard.tools.commands.zenoh_flags import apply_security

    settings = SessionSettings(mode="router", connect=list(args.peer_router), listen=listen, config_file=args.config)
    return apply_security(settings, args)


def run(args) -> int:
    settings = router_session_settings(args)
    with session(settings) as sess:
        where = ", ".join(settings.listen) or "the endpoints of " + str(args.config)
        print(f"marlguard router {sess.zid()} listening on {where} (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(0.5)
        except KeyboardInterrupt:
            print("marlguard router: stopped", file=sys.stderr, flush=True)
    return 0
