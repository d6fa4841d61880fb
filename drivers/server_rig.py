"""The rig server's rig thread: the only thread that touches the backend. It opens it, runs
arm/disarm, checks and plays drives block by block (so that an abort, e-stop or lease loss
takes effect at the next block boundary) and refreshes the status snapshot."""

from __future__ import annotations

import collections
import logging
import queue
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import zmq

from shakerlab.drivers.base import RigState
from shakerlab.drivers.errors import RigStateError, RigTimeoutError
from shakerlab.drivers.protocol import FloatArray, encode_reply, json_safe
from shakerlab.drivers.server_state import (
    _error_dict,
    _Play,
    _ServerBase,
    _Stopped,
    _Stream,
    _Upload,
    log,
)
from shakerlab.errors import ShakerlabError


class _RigThread(_ServerBase):
    """The rig side of :class:`~shakerlab.drivers.server.RigServer`."""

    def _rig_main(self) -> None:
        assert self._ctx is not None
        self._push = self._ctx.socket(zmq.PUSH)
        self._push.linger = 0
        self._push.connect(self._inproc)
        try:
            try:
                self.backend.open()
            except BaseException as exc:  # reported by start()
                self._open_error = exc
                return
            finally:
                self._refresh()
                self._opened.set()
            self._warm_up()
            while not self._stop.is_set() or not self._urgent.empty():
                if self._service_urgent(idle=True):
                    continue
                try:
                    cmd = self._cmds.get(timeout=0.01)
                except queue.Empty:
                    self._refresh()
                    continue
                self._run(cmd)
                self._refresh()
        finally:
            self._shutdown_backend()
            self._push.close(linger=0)

    def _warm_up(self) -> None:
        """Run the supervisor's rig model once at rest, so that compiling its kernels (a
        first call can take seconds) happens now and not in the middle of a client's play."""
        if not self.backend.predict:
            return
        try:
            self.backend.predict_legs(np.zeros((2, 6)))
        except Exception as exc:
            log.warning("warming up the supervisor's rig model failed: %s", exc)

    def _shutdown_backend(self) -> None:
        try:
            if self.backend.state in (RigState.PLAYING, RigState.ARMED):
                self.backend.abort()
        except Exception:
            log.exception("abort at shutdown failed")
        try:
            self.backend.close()
        except Exception:
            log.exception("closing the backend failed")
        self._refresh()

    def _reply(self, envelope: list[bytes] | None, rid: Any, *, ok: bool = True,
               result: dict[str, Any] | None = None, error: BaseException | None = None,
               arrays: Sequence[FloatArray] = ()) -> None:
        self._refresh()  # a status request right after this reply must see its effect
        if envelope is None:
            return
        frames = encode_reply(rid, ok=ok, state=self.backend.state.value, result=result, error=error,
                              arrays=arrays)
        try:
            self._push.send_multipart([str(len(envelope)).encode(), *envelope, *frames], zmq.NOBLOCK)
        except zmq.Again:  # the network thread has stopped reading (shutdown): drop, never block
            self.counters["replies_dropped"] += 1

    def _refresh(self) -> None:
        try:
            st = self.backend.status()
            legs = np.asarray(st.leg_positions, dtype=float)
            finite = legs[np.isfinite(legs)]
            if finite.size:
                self._peak_leg = max(self._peak_leg, float(np.max(np.abs(finite))))
            state = st.state.value
            active = self._active
            if active is not None and active.state == "playing" and st.state is RigState.ARMED:
                state = RigState.PLAYING.value  # between the play's start reply and its first block
            self._snapshot = json_safe({"state": state, "backend": st.backend,
                                        "leg_positions": legs, "alarms": list(st.alarms),
                                        "health": dict(st.health), "time": time.time()})
        except Exception as exc:
            log.debug("status refresh failed: %s", exc)
            self._snapshot = {**self._snapshot, "state": self.backend.state.value}

    def _service_urgent(self, *, idle: bool) -> bool:
        """Handle queued abort/e-stop/lease events while no play runs. True when one was handled."""
        item = self._next_urgent()
        if item is None:
            return False
        kind, envelope, rid = item
        try:
            if kind == "estop":
                self.backend.estop()
            elif kind == "abort":
                self.backend.abort()
            elif kind in ("expire", "release", "shutdown"):
                if self.backend.state is RigState.ARMED:
                    self.backend.disarm()
            self._reply(envelope, rid, result={})
        except Exception as exc:
            self._note_unexpected(exc)
            self._event(f"{kind} failed: {exc}", logging.ERROR)
            self._reply(envelope, rid, ok=False, error=exc)
        self._refresh()
        return True

    def _check_urgent(self) -> None:
        """Inside a play/stream, between blocks: act on abort, e-stop, lease loss, shutdown."""
        item = self._next_urgent()
        if item is None:
            return
        kind, envelope, rid = item
        self._stop_request = (kind, envelope, rid)
        if kind == "estop":
            self.backend.estop()
        else:
            self.backend.abort()
        raise _Stopped(kind)

    def _run(self, cmd: tuple[Any, ...]) -> None:
        kind, envelope, rid = cmd[:3]
        try:
            if kind == "arm":
                self.backend.arm()
                self._reply(envelope, rid, result={})
            elif kind == "disarm":
                self.backend.disarm()
                self._reply(envelope, rid, result={})
            elif kind == "play":
                self._play(envelope, rid, cmd[3], cmd[4])
            elif kind == "stream":
                self._stream(envelope, rid, cmd[3])
        except Exception as exc:
            self._note_unexpected(exc)
            self._reply(envelope, rid, ok=False, error=exc)

    def _note_unexpected(self, exc: BaseException) -> None:
        if not isinstance(exc, (ShakerlabError, ValueError)):
            self.counters["internal_errors"] += 1
            log.error("rig thread: unexpected %s: %s", type(exc).__name__, exc, exc_info=exc)

    def _finish(self, rec: _Play | _Stream, exc: BaseException | None) -> None:
        """Record how a play/stream ended and answer the abort/e-stop that ended it."""
        rec.finished = time.time()
        stop, self._stop_request = self._stop_request, None
        if exc is None:
            rec.state = "done"
        elif isinstance(exc, _Stopped):
            rec.state = {"estop": "estopped"}.get(exc.kind, "aborted")
            why = {"estop": "emergency stop", "abort": "aborted by the client",
                   "expire": "control lease expired (client gone?)", "release": "lease released",
                   "shutdown": "server shutting down"}[exc.kind]
            rec.error = {"type": "EmergencyStopError" if exc.kind == "estop" else "RigFaultError",
                         "message": f"{rec.info()['kind']} stopped at sample {rec.done}: {why}"}
        else:
            rec.state = "failed"
            rec.error = _error_dict(exc)
            self._event(f"{rec.info()['kind']} failed at sample {rec.done}: {rec.error['message']}")
        self._last = rec
        self._active = None
        if stop is not None:
            kind, envelope, rid = stop
            if kind in ("expire", "release") and self.backend.state is not RigState.ESTOP:
                try:
                    self.backend.disarm()
                except Exception as e:
                    self._event(f"disarm after {kind} failed: {e}", logging.ERROR)
            self._reply(envelope, rid, result={})

    def _pace(self, t0: float, sample: int) -> None:
        """Wait until ``sample`` is due on the wall clock (``realtime``); an urgent event cuts it short."""
        if self.realtime:
            delay = t0 + sample / self.rig.sample_rate - time.monotonic()
            if delay > 0:
                self._urgent_wake.wait(delay)

    def _play(self, envelope: list[bytes], rid: Any, rec: _Play, up: _Upload) -> None:
        """Check and fade the drive as the supervisor's ``play`` does
        (:meth:`SupervisedRig.prepare <shakerlab.drivers.supervisor.SupervisedRig.prepare>`),
        then stream it block-wise, so that the rig thread keeps control between blocks;
        the response kept is the drive's samples only, as ``play`` returns it."""
        from shakerlab.signals import Channel, TimeHistory

        rec.state = "validating"
        try:
            drive = TimeHistory(up.data, up.sample_rate,
                                [Channel(n, u) for n, u in zip(up.channels, up.units, strict=True)])
            full, n_in, n_out = self.backend.prepare(drive)
        except Exception as exc:
            rec.state, rec.error, rec.finished = "rejected", _error_dict(exc), time.time()
            self._last, self._active = rec, None
            self._reply(envelope, rid, ok=False, error=exc)
            return
        n, bs, total = rec.n_samples, rec.block_size, full.shape[0]
        t0 = time.monotonic()

        def blocks() -> Iterator[FloatArray]:
            for start in range(0, total, bs):
                self._pace(t0, start)
                self._check_urgent()
                yield full[start:start + bs]

        rec.lead = (n_in, n_out)
        rec.state = "playing"
        self._refresh()
        error: BaseException | None = None
        streamed = 0
        try:
            # responses come in block order; a buffer-ahead backend may already have pulled
            # later blocks, so positions are counted from the responses, not the blocks
            for resp in self.backend.stream(blocks()):
                k = resp.shape[0]
                lo, hi = max(streamed, n_in), min(streamed + k, n_in + n)
                if hi > lo:
                    rec.response[lo - n_in:hi - n_in] = resp[lo - streamed:hi - streamed]
                streamed += k
                rec.done = min(max(streamed - n_in, 0), n)
                self._live.append(resp)
                self._refresh()
        except Exception as exc:
            if not isinstance(exc, _Stopped):
                self._note_unexpected(exc)
            error = exc
        self._finish(rec, error)

    def _stream(self, envelope: list[bytes], rid: Any, st: _Stream) -> None:
        if self.backend.state is not RigState.ARMED:
            exc = RigStateError(f"cannot stream: rig is {self.backend.state.value} (must be armed)")
            st.state, st.error, st.finished = "rejected", _error_dict(exc), time.time()
            self._last, self._active = st, None
            self._reply(envelope, rid, ok=False, error=exc)
            return
        waiting: collections.deque[tuple[list[bytes], Any]] = collections.deque()  # sent, not answered
        end: list[Any] = []

        def blocks() -> Iterator[FloatArray]:
            last = time.monotonic()
            while True:
                self._check_urgent()
                try:
                    env, r, block = st.blocks.get(timeout=0.005)
                except queue.Empty:
                    if time.monotonic() - last > self.stream_timeout:
                        raise RigTimeoutError(
                            f"stream underrun: no setpoint block for {self.stream_timeout:g} s; "
                            "rig ramped home") from None
                    continue
                if block is None:
                    end.extend([env, r])
                    return
                waiting.append((env, r))
                last = time.monotonic()
                yield block

        st.state = "playing"
        self._reply(envelope, rid, result={"stream": st.token})
        error: BaseException | None = None
        try:
            for resp in self.backend.stream(blocks()):
                st.done += resp.shape[0]
                self._live.append(resp)
                env, r = waiting.popleft()
                self._reply(env, r, result={"done": st.done}, arrays=[resp])
        except Exception as exc:
            if not isinstance(exc, _Stopped):
                self._note_unexpected(exc)
            error = exc
        while waiting and error is not None:
            env, r = waiting.popleft()
            self._reply(env, r, ok=False, error=error)
        self._finish(st, error)
        if end:
            self._reply(end[0], end[1], result={"done": st.done})
        # blocks still queued after an abort get a clear error instead of silence
        while True:
            try:
                env, r, _ = st.blocks.get_nowait()
            except queue.Empty:
                break
            self._reply(env, r, ok=False, error=RigStateError(
                f"the stream has ended ({(st.error or {}).get('message', st.state)})"))
