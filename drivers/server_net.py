"""The rig server's network thread: the sockets, request validation and dispatch, status
and telemetry; it never touches the backend (the rig thread does)."""

from __future__ import annotations

import math
import queue
import secrets
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import zmq

from shakerlab.drivers.base import RigState
from shakerlab.drivers.errors import RigStateError
from shakerlab.drivers.protocol import (
    MAX_CHUNK_SAMPLES,
    OPERATIONS,
    PROTOCOL_VERSION,
    ProtocolError,
    Request,
    decode_request,
    encode_reply,
    encode_telemetry,
)
from shakerlab.drivers.server_state import _Play, _ServerBase, _Stream, log
from shakerlab.errors import ShakerlabError


class _NetworkThread(_ServerBase):
    """The network side of :class:`~shakerlab.drivers.server.RigServer`."""

    _handlers: dict[str, Any]

    def _net_main(self) -> None:
        router, pub, pull = self._router, self._pub, self._pull
        assert router is not None and pub is not None and pull is not None
        poller = zmq.Poller()
        poller.register(router, zmq.POLLIN)
        poller.register(pull, zmq.POLLIN)
        period = 1.0 / self.telemetry_rate
        next_tick = time.monotonic()
        try:
            while not self._stop.is_set():
                before = time.monotonic()
                wait = max(0.0, min(next_tick - before, 0.05))
                events = dict(poller.poll(int(math.ceil(wait * 1000.0))))
                stall = time.monotonic() - before - wait
                if stall > 0.05 and self._lease is not None:
                    # this process was not scheduled: heartbeats may still sit unread in the
                    # transport, so the stall is not held against the lease holder
                    self._lease.expires += stall
                if pull in events:
                    for _ in range(1000):
                        try:
                            msg = pull.recv_multipart(zmq.NOBLOCK)
                        except zmq.Again:
                            break
                        n_env = int(msg[0])
                        self._send(router, msg[1:1 + n_env], msg[1 + n_env:])
                if router in events:
                    # bounded so that a flood cannot starve telemetry or the watchdog
                    for _ in range(500):
                        try:
                            frames = router.recv_multipart(zmq.NOBLOCK, copy=False)
                        except zmq.Again:
                            break
                        self._handle(router, frames)
                now = time.monotonic()
                self._watchdog(now)
                if now >= next_tick:
                    self._publish(pub, now)
                    next_tick = next_tick + period if now - next_tick < period else now + period
        except Exception:  # pragma: no cover - a bug here must still stop the rig safely
            log.exception("network thread failed; stopping the rig")
            self._stop.set()
            self._post_urgent(("shutdown", None, None))

    def _send(self, router: zmq.Socket[Any], envelope: Sequence[bytes], frames: Sequence[bytes]) -> None:
        try:
            router.send_multipart([*envelope, *frames], zmq.NOBLOCK)
        except zmq.ZMQError as exc:  # unroutable or HWM: the client loses this reply
            self.counters["replies_dropped"] += 1
            log.debug("reply dropped: %s", exc)

    def _handle(self, router: zmq.Socket[Any], frames: list[zmq.Frame]) -> None:
        self.counters["requests"] += 1
        envelope = [frames[0].bytes]
        body = frames[1:]
        if body and len(body[0]) == 0:  # a REQ client's empty delimiter
            envelope.append(b"")
            body = body[1:]
        user = ""
        if self._curve is not None and body:
            try:
                user = str(body[0].get("User-Id"))
            except zmq.ZMQError:
                user = ""
        rid: Any = None
        state = self._snapshot["state"]
        try:
            req = decode_request([f.bytes for f in body])
            rid = req.id
            if OPERATIONS[req.op].needs_lease:
                self._check_lease(req.lease)
            if self._lease is not None and req.lease == self._lease.token:
                # every request of the holder is a sign of life, not only 'renew'
                self._lease.expires = time.monotonic() + self._lease.ttl
            out = self._handlers[req.op](req, envelope, user)
            if out is None:  # the rig thread replies
                return
            result, arrays = out
            reply = encode_reply(rid, ok=True, state=self._snapshot["state"], result=result, arrays=arrays)
        except (ShakerlabError, ValueError) as exc:
            self.counters["errors"] += 1
            if isinstance(exc, ProtocolError) and exc.request_id is not None:
                rid = exc.request_id      # the request did not parse: the id it carried
            reply = encode_reply(rid, ok=False, state=state, error=exc)
        except Exception as exc:  # a bug must not take the server down
            self.counters["errors"] += 1
            self.counters["internal_errors"] += 1
            log.exception("internal error handling a request")
            reply = encode_reply(rid, ok=False, state=state, error_type="RigInterfaceError",
                                 error=RuntimeError(f"internal server error: {type(exc).__name__}: {exc}"))
        self._send(router, envelope, reply)

    def _status(self) -> dict[str, Any]:
        now = time.monotonic()
        snap = dict(self._snapshot)
        snap["lease"] = self._lease.info(now) if self._lease else {"held": False}
        rec = self._active or self._last
        snap["play"] = rec.info() if rec is not None else None
        snap["events"] = list(self._events)[-10:]
        snap["peak_leg_excursion"] = self._peak_leg
        snap["counters"] = dict(self.counters)
        return snap

    def _publish(self, pub: zmq.Socket[Any], now: float) -> None:
        blocks = []
        while True:
            try:
                blocks.append(self._live.popleft())
            except IndexError:
                break
        n_resp = self.n_response
        if blocks:
            data = np.vstack(blocks)
            first = (-self._live_index) % self.decimation
            samples = data[first::self.decimation]
            peak = np.max(np.abs(data), axis=0).tolist()
            self._live_index += data.shape[0]
        else:
            samples = np.zeros((0, n_resp))
            peak = [None] * n_resp
        self._seq += 1
        rec = self._active or self._last
        header = {
            "seq": self._seq, "time": time.time(), "rig": self.rig.name,
            "backend": self._snapshot["backend"], "state": self._snapshot["state"],
            "leg_positions": self._snapshot["leg_positions"], "alarms": self._snapshot["alarms"],
            "lease": self._lease.info(now) if self._lease else {"held": False},
            "play": rec.info() if rec is not None else None,
            "events": [e["message"] for e in list(self._events)[-3:]],
            "channels": [c["name"] for c in self.channels],
            "live_rate": self.rig.sample_rate / self.decimation, "peak": peak,
        }
        try:
            pub.send_multipart(encode_telemetry(header, samples), zmq.NOBLOCK)
        except zmq.Again:
            self.counters["telemetry_dropped"] += 1

    def _rig_summary(self) -> dict[str, Any]:
        env = self.rig.envelope
        return {"name": self.rig.name, "sample_rate": self.rig.sample_rate,
                "drive_names": list(self.rig.drive_names),
                "response_names": list(self.rig.response_names),
                "response_channels": self.channels,
                "half_stroke": env.half_stroke, "max_velocity": [float(v) for v in env.max_velocity],
                "max_acceleration": env.max_acceleration, "setpoint_step": self._setpoint_step()}

    def _setpoint_step(self) -> list[float] | None:
        """The backend's setpoint grid, m per count for each leg (None: unrounded)."""
        step = self.backend.setpoint_step
        if step is None:
            return None
        return [float(v) for v in np.broadcast_to(np.asarray(step, dtype=float), (len(self.rig.drive_names),))]

    def _op_hello(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        from shakerlab import __version__

        port = None
        if self.telemetry_endpoint.startswith("tcp://"):
            port = int(self.telemetry_endpoint.rsplit(":", 1)[1])
        return {"protocol": PROTOCOL_VERSION, "server": f"shakerlab {__version__}",
                "rig": self._rig_summary(), "backend": self._snapshot["backend"],
                "telemetry": {"endpoint": self.telemetry_endpoint, "port": port,
                              "rate": self.telemetry_rate},
                "curve": self._curve is not None, "you": user or None,
                "limits": {"max_chunk_samples": MAX_CHUNK_SAMPLES,
                           "max_drive_samples": self.max_drive_samples,
                           "block_size": self.block_size}}, []

    def _op_status(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        return self._status(), []

    def _require_idle(self, what: str) -> None:
        if self._active is not None:
            raise RigStateError(f"cannot {what}: a {self._active.info()['kind']} is running (abort it first)")

    def _op_arm(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._require_idle("arm")
        self._cmds.put(("arm", envelope, req.id))
        return None

    def _op_disarm(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._require_idle("disarm")
        self._cmds.put(("disarm", envelope, req.id))
        return None

    def _op_abort(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._post_urgent(("abort", envelope, req.id))
        return None

    def _op_estop(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._event(f"emergency stop requested by {user or 'a client'}")
        self._post_urgent(("estop", envelope, req.id))
        return None

    def _op_play(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        up = self._upload
        if up is None or up.token != req.args["upload"]:
            raise ProtocolError("play: unknown upload (superseded by a newer upload, or never begun)")
        if up.received != up.data.shape[0]:
            raise ProtocolError(f"play: upload incomplete ({up.received} of {up.data.shape[0]} samples)")
        self._require_idle("play")
        if self._snapshot["state"] != RigState.ARMED.value:
            raise RigStateError(f"cannot play: rig is {self._snapshot['state']} (must be armed)")
        rec = _Play(secrets.token_hex(16), up.data.shape[0],
                    np.zeros((up.data.shape[0], self.n_response)),
                    int(req.args.get("block_size", self.block_size)))
        self._active = rec
        self._upload = None
        # answered now: the checks (the supervisor runs the whole drive on its rig model)
        # take long for long drives; the client follows the play's state in status
        self._cmds.put(("play", None, req.id, rec, up))
        return {"play": rec.token, "n_samples": rec.n_samples, "block_size": rec.block_size}, []

    def _op_fetch(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        rec = self._active if self._active is not None else self._last
        if not isinstance(rec, _Play) or rec.token != req.args["play"]:
            raise ProtocolError("fetch: unknown play (only the latest play's response is kept)")
        off, count = req.args["offset"], req.args["count"]
        if off + count > rec.done:
            raise ProtocolError(f"fetch: samples {off}..{off + count} requested, "
                                f"{rec.done} of {rec.n_samples} available")
        return {"offset": off, "count": count, "state": rec.state}, [rec.response[off:off + count]]

    def _op_stream_begin(self, req: Request, envelope: list[bytes], user: str) -> None:
        self._require_idle("stream")
        if self._snapshot["state"] != RigState.ARMED.value:
            raise RigStateError(f"cannot stream: rig is {self._snapshot['state']} (must be armed)")
        st = _Stream(secrets.token_hex(16), queue.Queue(maxsize=8))
        self._active = st
        self._cmds.put(("stream", envelope, req.id, st))
        return None

    def _stream_for(self, token: str, op: str) -> _Stream:
        st = self._active
        if not isinstance(st, _Stream) or st.token != token:
            last = self._last
            if isinstance(last, _Stream) and last.token == token:
                why = (last.error or {}).get("message", last.state)
                raise RigStateError(f"{op}: the stream has ended ({why})")
            raise ProtocolError(f"{op}: unknown stream")
        return st

    def _op_stream_block(self, req: Request, envelope: list[bytes], user: str) -> None:
        st = self._stream_for(req.args["stream"], "stream_block")
        try:
            st.blocks.put_nowait((envelope, req.id, np.array(req.arrays[0])))
        except queue.Full:
            raise RigStateError("stream_block: the stream queue is full; wait for replies") from None
        return None

    def _op_stream_end(self, req: Request, envelope: list[bytes], user: str) -> None:
        st = self._stream_for(req.args["stream"], "stream_end")
        try:
            st.blocks.put_nowait((envelope, req.id, None))
        except queue.Full:
            raise RigStateError("stream_end: the stream queue is full; wait for replies") from None
        return None
