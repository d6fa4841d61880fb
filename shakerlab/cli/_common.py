"""Helpers shared by the command modules."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from shakerlab.jsonio import json_default


def write_json(path: str | None, payload: Any) -> None:
    """Write ``payload`` as JSON to ``path`` ('-' = stdout), atomically for files."""
    if path is None:
        return
    text = json.dumps(payload, indent=2, default=json_default) + "\n"
    if path == "-":
        sys.stdout.write(text)
        return
    from shakerlab.atomic import atomic_write_text

    atomic_write_text(Path(path), text, make_parents=True)


def add_rig_argument(parser: Any, *, required: bool = False) -> None:
    parser.add_argument(
        "--rig", default=None, required=required,
        help="rig definition file or bundled rig name (default: leuven-hexapod)",
    )


def add_backend_arguments(parser: Any, *, payload: bool = True) -> None:
    """The backend options shared by every command that drives a rig (``payload=False``:
    the command names the simulated payload itself)."""
    parser.add_argument("--backend", default="sim",
                        help="rig backend: sim (default), can, serial, remote, model")
    parser.add_argument("--seed", type=int, default=0,
                        help="random seed: the simulated rig's sensor noise (sim, model and virtual devices) "
                             "and, for replicate/identify, the multisine phases of the identification")
    if payload:
        parser.add_argument("--payload", default=None,
                            help="simulated payload (default: the rig file's rigid payload; e.g. cab-air-springs)")
    parser.add_argument("--virtual", action="store_true",
                        help="can/serial: virtual devices backed by the simulator instead of hardware")
    parser.add_argument("--paced", action="store_true",
                        help="virtual devices paced to the wall clock (default: lockstep, as fast as possible)")
    add_bus_arguments(parser)
    parser.add_argument("--connect", default=None, help="remote: server endpoint, e.g. tcp://127.0.0.1:5555")
    parser.add_argument("--curve-server-key", default=None, help="remote: the server's CURVE public key file")
    parser.add_argument("--curve-secret", default=None, help="remote: this client's CURVE secret key file")


def add_bus_arguments(parser: Any) -> None:
    """can: the python-can bus settings (default: python-can's configuration, then the rig file's)."""
    parser.add_argument("--interface", default=None,
                        help="can: python-can interface, e.g. socketcan, pcan, kvaser, ixxat, vector")
    parser.add_argument("--channel", default=None, help="can: python-can channel, e.g. can0, PCAN_USBBUS1, 0")
    parser.add_argument("--bitrate", type=int, default=None, help="can: bit rate in bit/s, e.g. 1000000")


def bus_config(args: Any) -> dict[str, Any]:
    """The ``--interface``, ``--channel``, ``--bitrate`` given, as :class:`~shakerlab.drivers.canbus.CanRig`
    keyword arguments (passed to python-can unchanged)."""
    from shakerlab.errors import ShakerlabError

    cfg = {k: getattr(args, k, None) for k in ("interface", "channel", "bitrate")}
    cfg = {k: v for k, v in cfg.items() if v is not None}
    if getattr(args, "virtual", False) and ("interface" in cfg or "channel" in cfg):
        raise ShakerlabError("--interface/--channel name a real CAN bus; --virtual runs on its own virtual bus")
    if cfg and getattr(args, "backend", "can") != "can":
        raise ShakerlabError(f"--interface/--channel/--bitrate apply to --backend can, not {args.backend!r}")
    return cfg


def backend_config(args: Any) -> dict[str, Any]:
    """Backend keyword arguments from the parsed options, per backend."""
    name = args.backend
    payload = getattr(args, "payload", None)          # absent: the command sets the payload itself
    payload = None if payload == "rigid" else payload
    if name == "sim":
        return {"seed": args.seed, "payload": payload}
    bus = bus_config(args)
    if name in ("can", "serial"):
        cfg: dict[str, Any] = {"virtual": args.virtual, "seed": args.seed, "payload": payload, **bus}
        if args.virtual:
            cfg["clock"] = "paced" if args.paced else "lockstep"
        return cfg
    if payload is not None:
        from shakerlab.errors import ShakerlabError

        raise ShakerlabError(f"--payload applies to the simulator (sim, or can/serial --virtual), not to {name!r}")
    if name == "remote":
        cfg = {"curve_server_key": args.curve_server_key, "curve_secret": args.curve_secret}
        if args.connect:
            cfg["connect"] = args.connect
        return cfg
    return {}


def open_backend_from_args(args: Any, rig: Any) -> Any:
    """The backend named on the command line for ``rig`` (not yet opened)."""
    from shakerlab.drivers import open_backend

    return open_backend(args.backend, rig, **backend_config(args))


def twin_trust_type(text: str) -> float:
    """argparse ``type`` of ``--twin-trust``: a share in (0, the twin's largest trust]."""
    from shakerlab.twr.options import TWIN_TRUST_MAX  # here: the CLI's import stays numpy-free

    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--twin-trust takes a number, not {text!r}") from None
    if not 0 < x <= TWIN_TRUST_MAX:
        raise argparse.ArgumentTypeError(f"--twin-trust must lie in (0, {TWIN_TRUST_MAX:g}], got {text}")
    return x


def count_type(option: str, what: str, *, minimum: int = 1) -> Callable[[str], int]:
    """argparse ``type``: a whole number >= ``minimum``, its errors in the option's words."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} takes a whole number of {what}, not {text!r}") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(f"{option} must be at least {minimum}, got {n}")
        return n
    return parse
