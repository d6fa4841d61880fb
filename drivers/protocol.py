"""The rig-server wire protocol: versioned, schema-validated, size-limited messages.

Transport (pymeasure's split: this module is the protocol, :mod:`.server` and
:mod:`.remote` own the sockets). Every message is a ZeroMQ multipart message whose
first frame is a UTF-8 JSON object (the *header*) and whose further frames are raw
little-endian float64 arrays described, in order, by the header's ``arrays`` list
(``[{"dtype": "<f8", "shape": [n, 6]}, ...]``). Numbers never travel as JSON text
when they are sample data, so a drive uploaded and a response fetched are bit-exact.

Command channel (client DEALER or REQ -> server ROUTER)::

    request  {"v": 1, "op": "play", "id": 17, "lease": "<token>", "args": {...}, "arrays": [...]}
    reply    {"v": 1, "id": 17, "ok": true,  "state": "playing", "result": {...}, "arrays": [...]}
             {"v": 1, "id": 17, "ok": false, "state": "armed",
              "error": {"type": "DriveRejectedError", "message": "..."}}

Telemetry channel (server PUB -> client SUB), topic frame :data:`TELEMETRY_TOPIC` then a
header and one ``(k, n_response)`` array of the live response samples since the previous
message, decimated to ``live_rate`` Hz by keeping every n-th sample (no anti-alias
filter: it is a monitor; ``peak`` holds each channel's max |value| over *all* samples of
the interval, so that no shock is missed). ``k`` is 0 while nothing plays::

    {"v": 1, "kind": "telemetry", "seq": int, "time": float (unix s), "rig": str,
     "backend": str, "state": str, "leg_positions": [6 x float|null] (m), "alarms": [str],
     "lease": {"held": bool, "client"?: str, "ttl"?: float, "expires_in"?: float},
     "play": {"id", "kind": "play"|"stream", "state", "done", "total", "error", ...} | null,
     "events": [str], "channels": [str], "live_rate": float (Hz),
     "peak": [float|null per channel], "arrays": [{"dtype": "<f8", "shape": [k, n]}]}

Operations and their arguments are listed in :data:`OPERATIONS`; every reply's ``state``
is the rig state after the request. Requests that act on the rig (arm, disarm, abort,
e-stop, play, stream blocks) are answered by the rig thread once done, others at once.

Every request is checked against :data:`OPERATIONS` (known op, known argument names,
types, ranges, string lengths, the number and shape of arrays) before the server acts
on it; :func:`decode_request` raises :class:`ProtocolError` for anything else. A
request in another protocol version is refused with :class:`ProtocolVersionError`.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers import errors as _errors
from shakerlab.drivers.errors import RigInterfaceError

FloatArray = NDArray[np.float64]

#: protocol version carried as ``"v"`` by every message; a mismatch is refused
PROTOCOL_VERSION = 1
#: topic frame of telemetry messages on the PUB socket
TELEMETRY_TOPIC = b"shakerlab.telemetry"
#: the only array encoding on the wire: little-endian IEEE float64
WIRE_DTYPE = "<f8"

#: a header larger than this (bytes of JSON) is refused
MAX_HEADER_BYTES = 64 * 1024
#: at most this many array frames per message
MAX_ARRAYS = 2
#: one array frame holds at most this many samples (rows) ...
MAX_CHUNK_SAMPLES = 16_384
#: ... and at most this many bytes (16 k rows x 8 channels of float64 = 1 MiB)
MAX_ARRAY_BYTES = MAX_CHUNK_SAMPLES * 8 * 8
#: libzmq drops (and disconnects the peer) on any single frame larger than this, unparsed
MAX_FRAME_BYTES = max(MAX_HEADER_BYTES, MAX_ARRAY_BYTES) + 4096
#: request ids are ints in this range or short strings
MAX_ID_LENGTH = 64
#: tokens (lease, upload, play, stream) are this many hex digits
TOKEN_HEX_DIGITS = 32


class ProtocolError(RigInterfaceError, ValueError):
    """A message does not follow the protocol (malformed, oversized, unknown op, bad argument)."""

    #: the id of the request that failed to parse, when it could be read (else None)
    request_id: int | str | None = None


class ProtocolVersionError(ProtocolError):
    """The peer speaks another protocol version."""


class LeaseError(RigInterfaceError, PermissionError):
    """The request needs the control lease and the client does not hold it (or lost it)."""


class AuthenticationError(RigInterfaceError, PermissionError):
    """The server refused the connection (CURVE handshake or allow-list)."""


class ServerConfigError(RigInterfaceError, ValueError):
    """The server refuses a configuration (e.g. a non-loopback bind without CURVE)."""


#: error ``type`` names a reply may carry -> the class the client raises
ERROR_TYPES: dict[str, type[RigInterfaceError]] = {
    cls.__name__: cls
    for cls in (
        RigInterfaceError, _errors.RigStateError, _errors.DriveRejectedError, _errors.RigTimeoutError,
        _errors.RigFaultError, _errors.EmergencyStopError, ProtocolError, ProtocolVersionError,
        LeaseError, AuthenticationError,
        ServerConfigError,
    )
}


# --------------------------------------------------------------------------- schema
_NAME_RE = re.compile(r"^[\w.+\-/^* ]*$")
_TOKEN_RE = re.compile(rf"^[0-9a-f]{{{TOKEN_HEX_DIGITS}}}$")


@dataclass(frozen=True)
class Field:
    """One request argument: its JSON type, whether it is required, and its bounds.

    ``kind`` is one of ``"int"``, ``"float"``, ``"str"``, ``"token"``, ``"names"``
    (a list of ``length`` short strings). Numeric bounds are inclusive.
    """

    kind: str
    required: bool = True
    minimum: float | None = None
    maximum: float | None = None
    max_length: int = 64
    length: int | None = None

    def check(self, op: str, name: str, value: Any) -> Any:
        where = f"{op}: argument {name!r}"
        if self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ProtocolError(f"{where} must be an integer, got {_kind(value)}")
            self._bounds(where, value)
            return value
        if self.kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ProtocolError(f"{where} must be a number, got {_kind(value)}")
            v = float(value)
            if not math.isfinite(v):
                raise ProtocolError(f"{where} must be finite")
            self._bounds(where, v)
            return v
        if self.kind == "str":
            return _short_str(where, value, self.max_length)
        if self.kind == "token":
            if not isinstance(value, str) or not _TOKEN_RE.match(value):
                raise ProtocolError(f"{where} must be a {TOKEN_HEX_DIGITS}-digit hex token")
            return value
        if self.kind == "names":
            if not isinstance(value, list):
                raise ProtocolError(f"{where} must be a list of strings, got {_kind(value)}")
            if self.length is not None and len(value) != self.length:
                raise ProtocolError(f"{where} must have {self.length} entries, got {len(value)}")
            return [_short_str(f"{where}[{i}]", v, self.max_length) for i, v in enumerate(value)]
        raise AssertionError(self.kind)  # pragma: no cover - schema table is fixed

    def _bounds(self, where: str, v: float) -> None:
        if self.minimum is not None and v < self.minimum:
            raise ProtocolError(f"{where} = {v!r} is below the minimum {self.minimum:g}")
        if self.maximum is not None and v > self.maximum:
            raise ProtocolError(f"{where} = {v!r} is above the maximum {self.maximum:g}")


@dataclass(frozen=True)
class Operation:
    """Schema of one request ``op``: its arguments, array frames and whether it needs the lease.

    ``array_columns`` is the required column count of each array (``None``: the server
    checks it against the rig).
    """

    name: str
    args: Mapping[str, Field] = field(default_factory=dict)
    n_arrays: int = 0
    array_columns: int | None = None
    needs_lease: bool = False
    doc: str = ""



def is_message_id(value: object) -> bool:
    """A request id a client may send: absent, an integer JSON carries exactly (|id| < 2^53),
    or a string of at most :data:`MAX_ID_LENGTH` characters (the rig server's and the
    console's rule)."""
    return (value is None or (isinstance(value, int) and not isinstance(value, bool) and abs(value) < 2**53)
            or (isinstance(value, str) and len(value) <= MAX_ID_LENGTH))


_Op = TypeVar("_Op")


def named_operation(message: Mapping[str, Any], operations: Mapping[str, _Op], *, allowed: Sequence[str],
                    what: str, error: type[Exception]) -> _Op:
    """The operation a request names, after checking that it has only the ``allowed`` keys
    and a string ``op`` that ``operations`` knows (the rig server's and the console's rule).

    ``what`` names the request in the messages ("request header", "message"); ``error``
    is the interface's exception class, raised with one line that names the key or op.
    """
    extra = sorted(str(k)[:40] for k in message if k not in allowed)
    if extra:
        raise error(f"unknown {what} keys {extra[:5]} (allowed: {', '.join(allowed)})")
    op_name = message.get("op")
    if not isinstance(op_name, str):
        raise error(f"{what} needs 'op' (a string)")
    op = operations.get(op_name)
    if op is None:
        shown = op_name[:40] + ("..." if len(op_name) > 40 else "")
        raise error(f"unknown op {shown!r} (known: {', '.join(operations)})")
    return op


def _op(name: str, doc: str, *, lease: bool = False, arrays: int = 0, columns: int | None = None,
        **args: Field) -> Operation:
    return Operation(name, args, arrays, columns, lease, doc)


#: every request the server understands
OPERATIONS: dict[str, Operation] = {o.name: o for o in (
    _op("hello", "protocol and server identity, rig summary, telemetry endpoint, limits"),
    _op("status", "rig state, leg positions, alarms, health, lease and play progress"),
    _op("acquire", "take the control lease for ttl s (renew before it expires)",
        ttl=Field("float", minimum=0.05, maximum=60.0), client=Field("str", required=False)),
    _op("renew", "extend the control lease by its ttl (the heartbeat)", lease=True),
    _op("release", "give the lease back (an armed rig is disarmed, a play aborted)", lease=True),
    _op("arm", "valves follow the setpoints, holding home", lease=True),
    _op("disarm", "valves to HOLD; clears a fault or e-stop", lease=True),
    _op("abort", "ramp the rig home and stop", lease=True),
    _op("estop", "emergency stop, latched until disarm (any connected client may send it)"),
    _op("upload", "announce a drive of n_samples x 6 setpoints; chunks follow",
        lease=True, n_samples=Field("int", minimum=1, maximum=2**31),
        sample_rate=Field("float", minimum=1e-3, maximum=1e6),
        channels=Field("names", length=6), units=Field("names", length=6, max_length=16)),
    _op("chunk", "setpoints [offset, offset + n) of an upload, in order", lease=True, arrays=1,
        columns=6, upload=Field("token"), offset=Field("int", minimum=0, maximum=2**31)),
    _op("play", "validate a complete upload against the envelope and play it", lease=True,
        upload=Field("token"),
        block_size=Field("int", required=False, minimum=1, maximum=MAX_CHUNK_SAMPLES)),
    _op("fetch", "response samples [offset, offset + count) of a play", play=Field("token"),
        offset=Field("int", minimum=0, maximum=2**31),
        count=Field("int", minimum=1, maximum=MAX_CHUNK_SAMPLES)),
    _op("stream_begin", "start a block-wise stream (setpoint blocks sent one by one)", lease=True),
    _op("stream_block", "play one block of a stream; the reply carries its response", lease=True,
        arrays=1, columns=6, stream=Field("token")),
    _op("stream_end", "finish a stream; the rig returns to armed", lease=True,
        stream=Field("token")),
)}


# --------------------------------------------------------------------------- messages
@dataclass
class Request:
    """A decoded, schema-checked request. ``arrays`` are read-only float64 views of the frames."""

    op: str
    id: int | str | None
    args: dict[str, Any]
    lease: str | None = None
    arrays: list[FloatArray] = field(default_factory=list)


@dataclass
class Reply:
    """A decoded reply; ``error`` is ``{"type", "message"}`` when ``ok`` is False."""

    id: int | str | None
    ok: bool
    state: str | None
    result: dict[str, Any]
    error: dict[str, str] | None = None
    arrays: list[FloatArray] = field(default_factory=list)

    def raise_for_error(self) -> None:
        """Raise the error the server reported, as its class from :data:`ERROR_TYPES`."""
        if self.ok:
            return
        err = self.error or {}
        cls = ERROR_TYPES.get(str(err.get("type")), RigInterfaceError)
        raise cls(f"rig server: {err.get('message', 'request failed')}")


@dataclass
class Telemetry:
    """One decoded telemetry message: the header dict and the ``(k, n_channels)`` live samples."""

    header: dict[str, Any]
    samples: FloatArray


def encode_request(op: str, args: Mapping[str, Any] | None = None, *, id: int | str | None = None,
                   lease: str | None = None, arrays: Sequence[FloatArray] = ()) -> list[bytes]:
    """Frames of a request (no validation here; the server validates)."""
    header: dict[str, Any] = {"v": PROTOCOL_VERSION, "op": op, "id": id, "args": dict(args or {})}
    if lease is not None:
        header["lease"] = lease
    return _encode(header, arrays)


def encode_reply(id: int | str | None, *, ok: bool, state: str | None,
                 result: Mapping[str, Any] | None = None, error: BaseException | None = None,
                 error_type: str | None = None, arrays: Sequence[FloatArray] = ()) -> list[bytes]:
    """Frames of a reply. An ``error`` becomes ``{"type": <class name>, "message": str(error)}``."""
    header: dict[str, Any] = {"v": PROTOCOL_VERSION, "id": id, "ok": ok, "state": state}
    if ok:
        header["result"] = dict(result or {})
    else:
        name = error_type or (_error_type(error) if error is not None else "RigInterfaceError")
        msg = " ".join(str(error).split()) if error is not None else "request failed"
        header["error"] = {"type": name, "message": msg[:2000]}
    return _encode(header, arrays)


def encode_telemetry(header: Mapping[str, Any], samples: FloatArray) -> list[bytes]:
    """Frames of a telemetry message (topic, header, one samples array)."""
    h = {"v": PROTOCOL_VERSION, "kind": "telemetry", **header}
    return [TELEMETRY_TOPIC, *_encode(h, [samples])]


def decode_request(frames: Sequence[bytes]) -> Request:
    """Parse and validate request frames (the routing envelope already removed).

    Raises:
        ProtocolVersionError: ``v`` is not :data:`PROTOCOL_VERSION`.
        ProtocolError: anything malformed; ``exc.request_id`` holds the request id when it
            could be read, so the error reply can still be matched by the client.
    """
    header = _decode_header(frames)
    rid = header.get("id")
    if not is_message_id(rid):
        raise ProtocolError(f"request id must be an integer or a string of at most {MAX_ID_LENGTH} characters")
    try:
        _check_version(header)
        op = named_operation(header, OPERATIONS, allowed=("v", "op", "id", "args", "lease", "arrays"),
                             what="request header", error=ProtocolError)
        args = _check_args(op, header.get("args", {}))
        lease = header.get("lease")
        if lease is not None and (not isinstance(lease, str) or not _TOKEN_RE.match(lease)):
            raise ProtocolError(f"{op.name}: 'lease' must be a {TOKEN_HEX_DIGITS}-digit hex token")
        arrays = _decode_arrays(header, frames[1:])
        if len(arrays) != op.n_arrays:
            raise ProtocolError(f"{op.name} takes {op.n_arrays} array frame(s), got {len(arrays)}")
        for a in arrays:
            if a.ndim != 2 or (op.array_columns is not None and a.shape[1] != op.array_columns):
                raise ProtocolError(
                    f"{op.name}: array must have shape (n, {op.array_columns}), got {list(a.shape)}")
            if a.shape[0] == 0:
                raise ProtocolError(f"{op.name}: array is empty")
        return Request(op.name, rid, args, lease, arrays)
    except ProtocolError as exc:
        exc.request_id = rid
        raise


def decode_reply(frames: Sequence[bytes]) -> Reply:
    """Parse reply frames (the client side); raises :class:`ProtocolError` when malformed."""
    header = _decode_header(frames)
    _check_version(header)
    ok = header.get("ok")
    if not isinstance(ok, bool):
        raise ProtocolError("reply header needs 'ok' (true or false)")
    result = header.get("result", {})
    if not isinstance(result, dict):
        raise ProtocolError("reply 'result' must be an object")
    error = header.get("error")
    if not ok and not (isinstance(error, dict) and isinstance(error.get("message"), str)):
        raise ProtocolError("error reply needs 'error': {'type', 'message'}")
    state = header.get("state")
    return Reply(header.get("id"), ok, state if isinstance(state, str) else None, result,
                 error, _decode_arrays(header, frames[1:]))


def decode_telemetry(frames: Sequence[bytes]) -> Telemetry:
    """Parse a telemetry message (topic frame included)."""
    if not frames or frames[0] != TELEMETRY_TOPIC:
        raise ProtocolError("not a telemetry message (wrong topic frame)")
    header = _decode_header(frames[1:])
    _check_version(header)
    arrays = _decode_arrays(header, frames[2:])
    if len(arrays) != 1:
        raise ProtocolError(f"telemetry carries one samples array, got {len(arrays)}")
    return Telemetry(header, arrays[0])


def json_safe(value: Any) -> Any:
    """``value`` with NaN/inf floats replaced by ``None`` (strict JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    return value


# --------------------------------------------------------------------------- internals
def _encode(header: dict[str, Any], arrays: Sequence[FloatArray]) -> list[bytes]:
    frames: list[bytes] = []
    descr = []
    for a in arrays:
        arr = np.ascontiguousarray(a, dtype=WIRE_DTYPE)
        descr.append({"dtype": WIRE_DTYPE, "shape": list(arr.shape)})
        frames.append(arr.tobytes())
    header["arrays"] = descr
    text = json.dumps(json_safe(header), separators=(",", ":"), allow_nan=False, default=str)
    return [text.encode("utf-8"), *frames]


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def _decode_header(frames: Sequence[bytes]) -> dict[str, Any]:
    if len(frames) == 0:
        raise ProtocolError("empty message (no header frame)")
    if len(frames) > 1 + MAX_ARRAYS:
        raise ProtocolError(f"message has {len(frames)} frames; at most {1 + MAX_ARRAYS} allowed")
    raw = frames[0]
    if len(raw) > MAX_HEADER_BYTES:
        raise ProtocolError(f"header of {len(raw)} bytes exceeds {MAX_HEADER_BYTES} bytes")
    try:
        header = json.loads(bytes(raw).decode("utf-8"), parse_constant=_reject_constant)
    except RecursionError:
        raise ProtocolError("header JSON is nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProtocolError(f"header is not UTF-8 JSON: {str(exc)[:120]}") from None
    if not isinstance(header, dict):
        raise ProtocolError(f"header must be a JSON object, got {_kind(header)}")
    return header


def _check_version(header: Mapping[str, Any]) -> None:
    v = header.get("v")
    if type(v) is not int or v != PROTOCOL_VERSION:
        raise ProtocolVersionError(
            f"protocol version {v!r} is not supported: this side speaks version {PROTOCOL_VERSION} "
            "(update shakerlab on the client or the server so that both match)"
        )


def _check_args(op: Operation, args: Any) -> dict[str, Any]:
    if not isinstance(args, dict):
        raise ProtocolError(f"{op.name}: 'args' must be an object, got {_kind(args)}")
    unknown = sorted(str(k)[:40] for k in args if k not in op.args)
    if unknown:
        raise ProtocolError(
            f"{op.name}: unknown argument(s) {unknown[:5]} (allowed: {sorted(op.args) or 'none'})")
    out: dict[str, Any] = {}
    for name, spec in op.args.items():
        if name not in args:
            if spec.required:
                raise ProtocolError(f"{op.name}: missing argument {name!r}")
            continue
        out[name] = spec.check(op.name, name, args[name])
    return out


def _decode_arrays(header: Mapping[str, Any], frames: Sequence[bytes]) -> list[FloatArray]:
    descr = header.get("arrays", [])
    if not isinstance(descr, list):
        raise ProtocolError("'arrays' must be a list of {dtype, shape}")
    if len(descr) != len(frames):
        raise ProtocolError(f"header describes {len(descr)} array(s) but {len(frames)} frame(s) follow")
    out: list[FloatArray] = []
    for i, (d, frame) in enumerate(zip(descr, frames, strict=True)):
        if not isinstance(d, dict) or set(d) != {"dtype", "shape"}:
            raise ProtocolError(f"array {i}: descriptor must be {{'dtype', 'shape'}}")
        if d["dtype"] != WIRE_DTYPE:
            raise ProtocolError(f"array {i}: dtype {str(d['dtype'])[:20]!r} not supported (only {WIRE_DTYPE!r})")
        shape = d["shape"]
        if (not isinstance(shape, list) or not 1 <= len(shape) <= 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_ARRAY_BYTES
                           for s in shape)):
            raise ProtocolError(f"array {i}: shape must be 1 or 2 non-negative integers")
        if len(frame) > MAX_ARRAY_BYTES:
            raise ProtocolError(f"array {i}: {len(frame)} bytes exceeds the {MAX_ARRAY_BYTES}-byte limit")
        n_items = math.prod(shape)
        if n_items * 8 != len(frame):
            raise ProtocolError(f"array {i}: shape {shape} needs {n_items * 8} bytes, frame has {len(frame)}")
        if len(shape) == 2 and shape[0] > MAX_CHUNK_SAMPLES:
            raise ProtocolError(f"array {i}: {shape[0]} rows exceed the {MAX_CHUNK_SAMPLES}-row limit")
        out.append(np.frombuffer(frame, dtype=WIRE_DTYPE).reshape(shape).astype(np.float64, copy=False))
    return out


def _error_type(error: BaseException) -> str:
    for cls in type(error).__mro__:
        if cls.__name__ in ERROR_TYPES:
            return cls.__name__
    return "RigInterfaceError"


def _short_str(where: str, value: Any, max_length: int) -> str:
    if not isinstance(value, str):
        raise ProtocolError(f"{where} must be a string, got {_kind(value)}")
    if len(value) > max_length:
        raise ProtocolError(f"{where} is longer than {max_length} characters")
    if not _NAME_RE.match(value):
        raise ProtocolError(f"{where} contains characters other than letters, digits and . + - / ^ * _ space")
    return value


def _kind(value: Any) -> str:
    return "null" if value is None else type(value).__name__
