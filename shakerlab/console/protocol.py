"""The console's WebSocket protocol: what a page may send, checked before anything acts.

A page sends UTF-8 JSON text messages ``{"op": str, "id": int | str (optional), "args":
{...}}`` of at most :data:`MAX_MESSAGE_BYTES`; the console answers every one with
``{"type": "reply", "id": ..., "ok": true, "result": {...}}`` or ``{"type": "reply",
"id": ..., "ok": false, "error": {"type": str, "message": str}}``. :func:`decode`
checks a message against :data:`OPERATIONS` (known op, known argument names, JSON
types, ranges, string lengths) and raises :class:`ConsoleProtocolError` for anything
else, so a malformed or hostile message never reaches the rig.

Operations (``control``: only the browser holding control may send it, from the
console's own origin; ``estop`` any page may send):

=============  ==========  ======================================================
op             control     arguments
=============  ==========  ======================================================
``ping``                   none; renews the sender's control (the page sends it every s)
``control``                ``take`` (bool): take control (free, same origin) or give it back
``estop``                  none: emergency stop, latched until ``reset``
``abort``      yes         none: stop the job, ramp the rig home
``reset``      yes         none: disarm (clears a fault or a latched e-stop)
``replicate``  yes         ``target``; optional ``tolerance``, ``max_iterations``, ``band``
                           [lo, hi] Hz, ``seed``, ``period``, ``realisations``, ``steps``
``identify``   yes         ``target``; optional ``band``, ``seed``, ``period``,
                           ``realisations``, ``steps``
``iterate``    yes         ``run``; optional ``tolerance``, ``max_iterations``
``play``       yes         ``drive``
``runs``                   none: the runs folder's listing
=============  ==========  ======================================================

Messages from the console to the pages: ``welcome`` (on connect: the page's client id,
the rig, the current job with its iteration rows, events, runs), ``telemetry`` (at the
telemetry rate: ``seq``, ``time`` (unix s at which the rig's state was read), ``state``,
``legs`` (m), ``alarms``, ``health``, ``control``, ``job``, ``trace``), ``job``,
``iteration``, ``event``, ``runs``, ``reply``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from shakerlab.drivers.protocol import MAX_ID_LENGTH, is_message_id, named_operation
from shakerlab.errors import ShakerlabError

#: a message larger than this (bytes of UTF-8 JSON) is refused (the server also caps frames)
MAX_MESSAGE_BYTES = 16 * 1024
MAX_NAME_LENGTH = 240


class ConsoleProtocolError(ShakerlabError, ValueError):
    """A page's message does not follow the console protocol."""

    #: the id of the refused message, when it could be read
    message_id: Any = None


class ControlError(ShakerlabError, PermissionError):
    """The message needs control of the rig, which this page does not hold (or may not take)."""


@dataclass(frozen=True)
class Arg:
    """One argument: JSON type (``bool``, ``int``, ``float``, ``name``, ``band``), required, bounds."""

    kind: str
    required: bool = False
    minimum: float | None = None
    maximum: float | None = None

    def check(self, op: str, name: str, value: Any) -> Any:
        where = f"{op}: argument {name!r}"
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ConsoleProtocolError(f"{where} must be true or false, got {_kind(value)}")
            return value
        if self.kind in ("int", "float"):
            # the rig server's number checks (type, finiteness, bounds), in the console's error
            from shakerlab.drivers.protocol import Field, ProtocolError

            try:
                return Field(self.kind, minimum=self.minimum, maximum=self.maximum).check(op, name, value)
            except ProtocolError as exc:
                raise ConsoleProtocolError(str(exc)) from None
        if self.kind == "name":
            if not isinstance(value, str) or not value:
                raise ConsoleProtocolError(f"{where} must be a non-empty string, got {_kind(value)}")
            if len(value) > MAX_NAME_LENGTH:
                raise ConsoleProtocolError(f"{where} is longer than {MAX_NAME_LENGTH} characters")
            return value
        if self.kind == "band":
            if (not isinstance(value, list) or len(value) != 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                               for v in value)):
                raise ConsoleProtocolError(f"{where} must be [low, high] in Hz")
            lo, hi = float(value[0]), float(value[1])
            if not 0.0 < lo < hi <= 400.0:
                raise ConsoleProtocolError(f"{where} = [{lo:g}, {hi:g}]: need 0 < low < high <= 400 Hz")
            return [lo, hi]
        raise AssertionError(self.kind)  # pragma: no cover - the table is fixed


@dataclass(frozen=True)
class Operation:
    name: str
    control: bool = False
    args: Mapping[str, Arg] = field(default_factory=dict)


_IDENT = {"band": Arg("band"), "seed": Arg("int", minimum=0, maximum=2**31 - 1),
          "period": Arg("int", minimum=256, maximum=65536),
          "realisations": Arg("int", minimum=1, maximum=16), "steps": Arg("int", minimum=1, maximum=4)}
_STOP = {"tolerance": Arg("float", minimum=1e-4, maximum=1.0),
         "max_iterations": Arg("int", minimum=1, maximum=50)}

#: every message a page may send
OPERATIONS: dict[str, Operation] = {o.name: o for o in (
    Operation("ping"),
    Operation("runs"),
    Operation("control", args={"take": Arg("bool", required=True)}),
    Operation("estop"),
    Operation("abort", control=True),
    Operation("reset", control=True),
    Operation("replicate", control=True, args={"target": Arg("name", required=True), **_STOP, **_IDENT}),
    Operation("identify", control=True, args={"target": Arg("name", required=True), **_IDENT}),
    Operation("iterate", control=True, args={"run": Arg("name", required=True), **_STOP}),
    Operation("play", control=True, args={"drive": Arg("name", required=True)}),
)}


@dataclass
class Message:
    op: str
    id: int | str | None
    args: dict[str, Any]

    @property
    def control(self) -> bool:
        return OPERATIONS[self.op].control


def decode(raw: str | bytes) -> Message:
    """Parse and check one message from a page.

    Raises:
        ConsoleProtocolError: not UTF-8 JSON text of the schema (``exc.message_id`` holds
            the id when it could be read, so the page can match the error reply).
    """
    if isinstance(raw, bytes):
        raise ConsoleProtocolError("binary messages are not part of the console protocol (send JSON text)")
    if len(raw) > MAX_MESSAGE_BYTES or len(raw.encode("utf-8", "surrogatepass")) > MAX_MESSAGE_BYTES:
        raise ConsoleProtocolError(f"message larger than {MAX_MESSAGE_BYTES} bytes")
    try:
        data = json.loads(raw, parse_constant=_reject_constant)
    except RecursionError:
        raise ConsoleProtocolError("message JSON is nested too deeply") from None
    except ValueError as exc:
        raise ConsoleProtocolError(f"message is not JSON: {str(exc)[:120]}") from None
    if not isinstance(data, dict):
        raise ConsoleProtocolError(f"message must be a JSON object, got {_kind(data)}")
    mid = data.get("id")
    if not is_message_id(mid):
        raise ConsoleProtocolError(f"'id' must be an integer or a string of at most {MAX_ID_LENGTH} characters")
    try:
        op = named_operation(data, OPERATIONS, allowed=("op", "id", "args"), what="message",
                             error=ConsoleProtocolError)
        args = data.get("args", {})
        if not isinstance(args, dict):
            raise ConsoleProtocolError(f"{op.name}: 'args' must be an object, got {_kind(args)}")
        unknown = sorted(str(k)[:40] for k in args if k not in op.args)
        if unknown:
            raise ConsoleProtocolError(f"{op.name}: unknown argument(s) {unknown[:5]} "
                                       f"(allowed: {', '.join(op.args) or 'none'})")
        checked: dict[str, Any] = {}
        for name, spec in op.args.items():
            if name in args:
                checked[name] = spec.check(op.name, name, args[name])
            elif spec.required:
                raise ConsoleProtocolError(f"{op.name}: missing argument {name!r}")
        return Message(op.name, mid, checked)
    except ConsoleProtocolError as exc:
        exc.message_id = mid
        raise


def reply(mid: Any, *, result: Mapping[str, Any] | None = None, error: BaseException | None = None) -> str:
    """The JSON text of a reply (an error as ``{"type": class name, "message": one line}``)."""
    msg: dict[str, Any] = {"type": "reply", "id": mid, "ok": error is None}
    if error is None:
        msg["result"] = dict(result or {})
    else:
        msg["error"] = {"type": type(error).__name__, "message": " ".join(str(error).split())[:2000]}
    return encode(msg)


def encode(message: Mapping[str, Any]) -> str:
    """JSON text of a console message (NaN and inf as null, numpy numbers as numbers)."""
    try:   # the telemetry's common case: plain finite values, encoded without a copy
        return json.dumps(message, separators=(",", ":"), allow_nan=False)
    except (ValueError, TypeError):
        from shakerlab.drivers.protocol import json_safe

        return json.dumps(json_safe(message), separators=(",", ":"), allow_nan=False, default=str)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def _kind(value: Any) -> str:
    return "null" if value is None else type(value).__name__
