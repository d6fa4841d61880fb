"""Where the rig server listens, and when it may: endpoint parsing and the CURVE policy
(a bind beyond loopback needs CURVE with an allow-list of client keys)."""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from shakerlab.drivers.protocol import ServerConfigError

if TYPE_CHECKING:
    from shakerlab.drivers.keys import AllowList

DEFAULT_BIND = "tcp://127.0.0.1:5555"
ZAP_DOMAIN = "shakerlab"

_TCP_RE = re.compile(r"^tcp://(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/\[\];]+):(?P<port>\d{1,5}|\*)$")


def parse_tcp_endpoint(endpoint: str) -> tuple[str, str]:
    """``(host, port)`` of ``tcp://HOST:PORT`` (``port`` may be ``*``); ServerConfigError otherwise."""
    m = _TCP_RE.match(endpoint)
    if not m:
        raise ServerConfigError(
            f"endpoint {endpoint!r}: expected tcp://HOST:PORT (PORT a number or *), ipc://PATH or inproc://NAME")
    port = m["port"]
    if port != "*" and not 0 <= int(port) <= 65535:
        raise ServerConfigError(f"endpoint {endpoint!r}: port {port} out of range")
    return m["host"].strip("[]"), ("*" if port in ("*", "0") else port)


def is_loopback_host(host: str) -> bool:
    """True for a loopback IP literal (127.0.0.0/8, ::1) or ``localhost`` (any case); no name
    is resolved (that could reach DNS)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def is_loopback_endpoint(endpoint: str) -> bool:
    """True when binding ``endpoint`` exposes nothing beyond this host.

    ``ipc://`` and ``inproc://`` are local. For ``tcp://`` the host must be a loopback IP
    literal (127.0.0.0/8, ::1) or ``localhost``; ``*``, ``0.0.0.0``, interface names and
    other host names count as non-loopback (no name is resolved: that could reach DNS).
    """
    if endpoint.startswith(("ipc://", "inproc://")):
        return True
    host, _ = parse_tcp_endpoint(endpoint)
    return is_loopback_host(host)


def default_telemetry_bind(bind: str) -> str:
    """The telemetry endpoint paired with a command endpoint: same host, port + 1 (or ``*``)."""
    if bind.startswith("ipc://"):
        return bind + ".telemetry"
    if bind.startswith("inproc://"):
        return bind + "-telemetry"
    host, port = parse_tcp_endpoint(bind)
    h = f"[{host}]" if ":" in host else host
    return f"tcp://{h}:{'*' if port == '*' else int(port) + 1}"


def curve_policy(binds: Sequence[str], curve_secret: str | Path | None,
                 allow: Sequence[str | Path]) -> tuple[tuple[bytes, bytes] | None, AllowList | None]:
    """The server's CURVE key pair and client allow-list, checked before anything is bound.

    Raises:
        ServerConfigError: a key pair without an allow-list (or the reverse), or a bind
            beyond loopback without CURVE.
    """
    curve: tuple[bytes, bytes] | None = None
    allow_list: AllowList | None = None
    if curve_secret is not None or allow:
        from shakerlab.drivers.keys import AllowList, load_secret_key

        if curve_secret is None:
            raise ServerConfigError("--allow needs --curve-secret (the server's key pair)")
        if not allow:
            raise ServerConfigError(
                "--curve-secret needs --allow: the public keys of the clients that may connect")
        curve = load_secret_key(curve_secret)
        allow_list = AllowList(allow)
    for ep in binds:
        if not is_loopback_endpoint(ep) and curve is None:
            raise ServerConfigError(
                f"refusing to bind {ep}: it is not a loopback address and CURVE is not configured; "
                "bind tcp://127.0.0.1:PORT, or give --curve-secret SERVER.key_secret and "
                "--allow CLIENT_KEYS (see `shakerlab keys generate`)")
    return curve, allow_list
