"""``shakerlab console``: the operator console, the rig and the replication live in the browser.

``shakerlab console [--rig RIG] [--backend sim|can|serial|remote ...] [--http HOST:PORT]
[--runs DIR] [--token-file F] [--realtime] [--json PATH]`` serves one page (default
http://127.0.0.1:8080/). With ``--backend remote --connect tcp://HOST:5555`` it is a
client of a rig server (which keeps owning and supervising the rig); otherwise it owns
the backend through the safety supervisor, as ``shakerlab serve`` does. A bind beyond
loopback is refused unless ``--token-file`` is given (see :mod:`shakerlab.console.app`).

``--json PATH`` writes, once the port listens::

    {"url": str, "pid": int}
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from shakerlab.cli._common import add_backend_arguments, add_rig_argument, write_json


def register(sub: Any) -> None:
    p = sub.add_parser(
        "console", help="the operator console: rig and replication live in the browser",
        description="Serve the operator console: live rig state, legs, traces, identification and "
        "iteration progress; replicate, identify, iterate, play, abort and e-stop from the page.")
    add_rig_argument(p)
    add_backend_arguments(p)
    p.add_argument("--http", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="address to serve the page on (default 127.0.0.1:8080; port 0 picks a free one)")
    p.add_argument("--runs", default="shakerlab-runs", metavar="DIR",
                   help="folder of targets, drives and runs (default ./shakerlab-runs)")
    p.add_argument("--token-file", default=None, metavar="F",
                   help="file whose first line is the access token; needed to bind beyond loopback")
    p.add_argument("--realtime", action="store_true",
                   help="pace the simulated rig's plays to the wall clock (hardware paces itself)")
    p.add_argument("--telemetry-rate", type=float, default=25.0, help="live updates per second (default 25)")
    p.add_argument("--json", metavar="PATH", help="write {url, pid} as JSON once the page is served")
    p.set_defaults(func=console_command)


def console_command(args: argparse.Namespace) -> int:
    import logging
    import signal

    from shakerlab import rig as rigmod
    from shakerlab.cli._common import backend_config
    from shakerlab.console.app import ConsoleServer, check_bind, parse_http, read_token
    from shakerlab.console.session import ConsoleSession
    from shakerlab.drivers import backend_class

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s: %(message)s",
                        stream=sys.stderr)
    token = read_token(args.token_file) if args.token_file else None
    host, _port = parse_http(args.http)
    check_bind(host, token)               # refused before anything is opened
    backend_class(args.backend)
    rig = rigmod.load(args.rig)
    session = ConsoleSession(rig, backend=args.backend, config=backend_config(args), runs=args.runs,
                             realtime=args.realtime, telemetry_rate=args.telemetry_rate)

    def ready(url: str) -> None:
        print(f"shakerlab console: rig {rig.name}, backend {args.backend}; open {url}", flush=True,
              file=sys.stderr if args.json == "-" else sys.stdout)
        write_json(args.json, {"url": url, "pid": os.getpid()})

    server = ConsoleServer(session, http=args.http, token=token, on_ready=ready)
    signal.signal(signal.SIGTERM, lambda *_: server.request_stop())
    server.serve()
    return 0
