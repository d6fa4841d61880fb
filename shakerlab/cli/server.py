"""``shakerlab serve``, ``shakerlab monitor`` and ``shakerlab keys generate``: the rig server.

``serve --rig RIG --backend sim|can|serial [--bind tcp://127.0.0.1:5555]`` owns one
backend (through the safety supervisor) and serves it to clients: the ``remote``
backend (``shakerlab replicate --backend remote --connect tcp://HOST:5555``) and
``shakerlab monitor``. A bind to anything but loopback needs CURVE:
``--curve-secret SERVER.key_secret --allow CLIENTS_DIR_OR_KEY ...`` (keys from
``shakerlab keys generate NAME``).

``serve --json PATH`` writes, once the sockets are bound::

    {"endpoint": str, "telemetry_endpoint": str, "rig": str, "backend": str,
     "curve": bool, "pid": int}

``monitor --json PATH`` writes at exit::

    {"connect": str, "telemetry_endpoint": str, "messages": int, "duration": float,
     "rate": float (messages/s), "gaps": int (silences > 1 s), "first_seq": int | null,
     "last_seq": int | null, "states": [str, ...] (distinct, in order seen),
     "last": {telemetry header} | null}
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from typing import Any

from shakerlab.cli._common import add_rig_argument, write_json


def register(sub: Any) -> None:
    p = sub.add_parser(
        "serve", help="own a rig and serve it to remote clients over ZeroMQ",
        description="Own one rig backend (through the safety supervisor) and serve it: a command "
        "channel (one controlling client holding a heartbeat lease, others read-only) and "
        "a telemetry channel. Binds loopback unless CURVE is configured.",
    )
    add_rig_argument(p)
    p.add_argument("--backend", default="sim", metavar="sim|can|serial",
                   help="the rig backend to own (default sim; any registered backend but remote)")
    p.add_argument("--bind", default="tcp://127.0.0.1:5555",
                   help="command endpoint (default tcp://127.0.0.1:5555; PORT * picks a free one)")
    p.add_argument("--telemetry-bind", default=None,
                   help="telemetry endpoint (default: same host, command port + 1)")
    p.add_argument("--curve-secret", default=None, metavar="FILE",
                   help="the server's CURVE key pair (NAME.key_secret); needed for a non-loopback bind")
    p.add_argument("--allow", action="append", default=[], metavar="DIR_OR_FILE",
                   help="client public key file, or a directory of *.key files (repeatable)")
    p.add_argument("--seed", type=int, default=None, help="simulated rig (sim, --virtual): noise seed")
    p.add_argument("--payload", default=None,
                   help="simulated rig (sim, --virtual): payload model (e.g. cab-air-springs)")
    p.add_argument("--virtual", action="store_true",
                   help="can/serial: use virtual devices backed by the simulator")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra backend option (VALUE parsed as JSON if it can be; repeatable)")
    p.add_argument("--realtime", action="store_true",
                   help="pace plays to the wall clock (in-process models run as fast as they compute)")
    p.add_argument("--block-size", type=int, default=40, help="samples per streamed block (default 40)")
    p.add_argument("--telemetry-rate", type=float, default=25.0, help="telemetry messages per s (default 25)")
    p.add_argument("--max-drive-seconds", type=float, default=3600.0, help="longest drive accepted, s")
    p.add_argument("--json", metavar="PATH", help="write the bound endpoints as JSON once ready")
    p.add_argument("-v", "--verbose", action="store_true", help="log every lease event and warning")
    p.set_defaults(func=serve_command)

    m = sub.add_parser(
        "monitor", help="print a rig server's live telemetry",
        description="Subscribe to a rig server's telemetry and print state, lease, play progress, "
        "leg positions and channel peaks. Keeps waiting through a server restart. Ctrl-C (or SIGTERM) "
        "ends the watch like --duration, and the --json summary is still written.",
    )
    m.add_argument("--connect", default="tcp://127.0.0.1:5555", help="the server's command endpoint")
    _curve_client_args(m)
    m.add_argument("--interval", type=float, default=0.5, help="seconds between printed lines (default 0.5)")
    m.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    m.add_argument("--count", type=int, default=None, help="stop after this many telemetry messages")
    m.add_argument("--timeout", type=float, default=5.0, help="reply timeout for the first hello, s")
    m.add_argument("--json", metavar="PATH", help="write a summary as JSON at exit ('-' for stdout)")
    m.set_defaults(func=monitor_command)

    k = sub.add_parser("keys", help="CURVE key pairs for the rig server and its clients")
    ksub = k.add_subparsers(dest="keys_command", metavar="ACTION")
    g = ksub.add_parser("generate", help="write NAME.key (public) and NAME.key_secret (private)")
    g.add_argument("name", help="key name (file name without suffix)")
    g.add_argument("--dir", default=".", help="directory to write into (default .)")
    g.add_argument("--force", action="store_true", help="overwrite existing key files")
    g.add_argument("--json", metavar="PATH", help="write the paths and public key as JSON")
    g.set_defaults(func=keys_generate_command)
    k.set_defaults(func=lambda args: (k.print_help(), 2)[1])


def _curve_client_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--curve-server-key", default=None, metavar="FILE",
                   help="the server's public key (SERVER.key), for a CURVE server")
    p.add_argument("--curve-secret", default=None, metavar="FILE",
                   help="this client's key pair (NAME.key_secret), for a CURVE server")


def _parse_options(items: list[str]) -> dict[str, Any]:
    from shakerlab.drivers.protocol import ServerConfigError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip().isidentifier():
            raise ServerConfigError(f"--option {item!r}: expected KEY=VALUE with KEY a name")
        try:
            out[key.strip()] = json.loads(raw)
        except ValueError:
            out[key.strip()] = raw
    return out


def serve_command(args: argparse.Namespace) -> int:
    import logging
    import signal

    from shakerlab.drivers.server import serve_backend
    from shakerlab.rig import load

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s", stream=sys.stderr)
    rig = load(args.rig)
    config: dict[str, Any] = {}
    if args.virtual:
        config["virtual"] = True
    if args.seed is not None:
        config["seed"] = args.seed
    if args.payload is not None:
        config["payload"] = args.payload
    config.update(_parse_options(args.option))
    server = serve_backend(
        args.backend, rig, config=config, bind=args.bind, telemetry_bind=args.telemetry_bind,
        curve_secret=args.curve_secret, allow=args.allow, telemetry_rate=args.telemetry_rate,
        block_size=args.block_size, realtime=args.realtime, max_drive_seconds=args.max_drive_seconds,
    )
    server.start()
    try:
        signal.signal(signal.SIGTERM, lambda *_: server.request_stop())
        curve = server._curve is not None
        print(f"shakerlab serve: rig {rig.name}, backend {server.backend.name}; commands on "
              f"{server.endpoint}, telemetry on {server.telemetry_endpoint}; CURVE "
              f"{'on' if curve else 'off (loopback only)'}", flush=True,
              file=sys.stderr if args.json == "-" else sys.stdout)
        write_json(args.json, {"endpoint": server.endpoint, "telemetry_endpoint": server.telemetry_endpoint,
                               "rig": rig.name, "backend": server.backend.name, "curve": curve,
                               "pid": __import__("os").getpid()})
        server.serve_forever()
    finally:
        server.stop()
    return 0


def _fmt_line(h: dict[str, Any], peaks: list[float | None]) -> str:
    lease = h.get("lease") or {}
    lease_txt = (f"{lease.get('client')} ({lease.get('expires_in', 0):.1f} s)" if lease.get("held")
                 else "free")
    play = h.get("play") or {}
    play_txt = (f"{play.get('kind')} {play.get('state')} {play.get('done')}/{play.get('total') or '-'}"
                if play else "-")
    legs = " ".join("    nan" if v is None else f"{1e3 * v:+7.2f}" for v in h.get("leg_positions", []))
    chans = h.get("channels", [])
    pk = " ".join(f"{c} {'-' if p is None else f'{p:.3g}'}" for c, p in zip(chans, peaks, strict=False))
    alarms = ", ".join(h.get("alarms") or []) or "none"
    return (f"{time.strftime('%H:%M:%S', time.localtime(h.get('time', time.time())))} "
            f"#{h.get('seq')} {h.get('state', '?'):<8} lease: {lease_txt}  play: {play_txt}  "
            f"legs [mm]: {legs}  peak: {pk}  alarms: {alarms}")


def monitor_command(args: argparse.Namespace) -> int:
    from shakerlab.drivers.errors import RigTimeoutError
    from shakerlab.drivers.protocol import ProtocolError
    from shakerlab.drivers.remote import RigClient, TelemetrySubscriber

    curve = {"curve_server_key": args.curve_server_key, "curve_secret": args.curve_secret}
    client = RigClient(args.connect, timeout=args.timeout, **curve)
    hello = client.call("hello")
    endpoint = client.telemetry_endpoint(hello)
    sub = TelemetrySubscriber(endpoint, **curve)
    rig = hello.get("rig", {})
    print(f"shakerlab monitor: {hello.get('server')} rig {rig.get('name')} backend {hello.get('backend')}; "
          f"telemetry {endpoint} at {hello.get('telemetry', {}).get('rate')} Hz", flush=True)
    t0 = time.monotonic()
    last_print = 0.0
    last_msg = time.monotonic()
    silent = False
    n = 0
    gaps = 0
    first_seq = last_seq = None
    states: list[str] = []
    last: dict[str, Any] | None = None
    peaks: list[float | None] = []
    def _interrupted(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous_term = signal.signal(signal.SIGTERM, _interrupted)
    try:
        while True:
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            if args.count is not None and n >= args.count:
                break
            wait = 0.25 if args.duration is None else max(0.0, min(0.25, args.duration - (now - t0)))
            try:
                msg = sub.receive(wait)
            except ProtocolError as exc:
                print(f"monitor: ignored a malformed telemetry message: {exc}", file=sys.stderr)
                continue
            now = time.monotonic()
            if msg is None:
                if now - last_msg > 1.0 and not silent:
                    silent = True
                    gaps += 1
                    print(f"monitor: no telemetry for {now - last_msg:.1f} s (server down?); waiting",
                          flush=True)
                if silent and now - last_msg > 2.0:
                    # the server may have restarted on another telemetry port: ask again
                    try:
                        new = client.telemetry_endpoint(client.call("hello", timeout=0.5))
                    except (RigTimeoutError, ProtocolError):
                        new = endpoint
                    if new != endpoint:
                        sub.close()
                        endpoint, sub = new, TelemetrySubscriber(new, **curve)
                        print(f"monitor: telemetry moved to {endpoint}", flush=True)
                continue
            if silent:
                print(f"monitor: telemetry resumed after {now - last_msg:.1f} s", flush=True)
                silent = False
            last_msg = now
            h = msg.header
            n += 1
            first_seq = h.get("seq") if first_seq is None else first_seq
            last_seq = h.get("seq")
            if not states or states[-1] != h.get("state"):
                states.append(str(h.get("state")))
            last = h
            new_peaks = h.get("peak") or []
            if len(peaks) != len(new_peaks):
                peaks = [None] * len(new_peaks)
            peaks = [p if q is None else (q if p is None else max(p, q))
                     for p, q in zip(peaks, new_peaks, strict=True)]
            if now - last_print >= args.interval:
                print(_fmt_line(h, peaks), flush=True)
                last_print = now
                peaks = [None] * len(peaks)
    except KeyboardInterrupt:
        pass  # Ctrl-C or SIGTERM ends the watch like --duration: the summary is still written
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        sub.close()
        client.close()
    elapsed = time.monotonic() - t0
    write_json(args.json, {"connect": args.connect, "telemetry_endpoint": endpoint, "messages": n,
                           "duration": elapsed, "rate": n / elapsed if elapsed > 0 else 0.0,
                           "gaps": gaps, "first_seq": first_seq, "last_seq": last_seq,
                           "states": states, "last": last})
    return 0


def keys_generate_command(args: argparse.Namespace) -> int:
    from shakerlab.drivers.keys import generate_keypair, load_public_key

    public, secret = generate_keypair(args.dir, args.name, force=args.force)
    key = load_public_key(public).decode()
    if args.json != "-":
        print(f"public key  {public}  ({key})\nsecret key  {secret}  (keep private)")
    write_json(args.json, {"public": str(public), "secret": str(secret), "public_key": key})
    return 0
