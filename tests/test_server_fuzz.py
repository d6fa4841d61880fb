"""Fuzz: 10 000 random and malformed messages at a sim-backed rig server.

The server must answer every one (an error reply for anything not valid), stay up and
keep answering status, and the simulated legs must never leave the envelope, also
while out-of-envelope drives, streams and chunks are thrown at it between the batches.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import zmq

from shakerlab.drivers import open_backend
from shakerlab.drivers.errors import DriveRejectedError, RigStateError
from shakerlab.drivers.protocol import (
    ERROR_TYPES,
    MAX_ARRAY_BYTES,
    MAX_HEADER_BYTES,
    OPERATIONS,
    PROTOCOL_VERSION,
    LeaseError,
    ProtocolError,
)
from shakerlab.drivers.remote import RigClient
from shakerlab.drivers.server import RigServer, supervised
from shakerlab.rig import load

N_MESSAGES = 10_000
N_BATCHES = 10
WINDOW = 64          # requests in flight (replies are read while sending)


def _value(rng: np.random.Generator, depth: int = 0):
    k = int(rng.integers(12 if depth < 3 else 8))
    if k == 0:
        return int(rng.integers(-2**62, 2**62))
    if k == 1:
        return float(rng.choice([0.0, -1.0, 1e-320, 1e308, -1e308, 0.05, 59.9, 800.0, 2**31]))
    if k == 2:
        return "".join(chr(int(c)) for c in rng.integers(1, 0x2FF, int(rng.integers(0, 40))))
    if k == 3:
        return bool(rng.integers(2))
    if k == 4:
        return None
    if k == 5:
        return f"{int(rng.integers(0, 2**63)):032x}"
    if k == 6:
        return int(rng.choice([0, 1, 6, 40, 800, 16_384, 16_385, 2**31, 2**31 + 1, -1]))
    if k == 7:
        return ["leg1", "leg2", "leg3", "leg4", "leg5", "leg6"][: int(rng.integers(0, 8))]
    if k in (8, 9):
        return [_value(rng, depth + 1) for _ in range(int(rng.integers(0, 4)))]
    return {str(_value(rng, depth + 1)): _value(rng, depth + 1) for _ in range(int(rng.integers(0, 4)))}


def _args(rng: np.random.Generator, op: str) -> dict:
    fields = list(OPERATIONS[op].args)
    out = {}
    for name in fields:
        if rng.random() < 0.8:
            out[name] = _value(rng)
    if rng.random() < 0.2:
        out[str(_value(rng))] = _value(rng)
    return out


def _message(rng: np.random.Generator, lease: str, i: int) -> list[bytes]:
    """One random or malformed request (never a valid acquire or release of the test's lease)."""
    ops = [o for o in OPERATIONS if o not in ("acquire", "release")]
    kind = int(rng.integers(16))
    header: dict = {"v": PROTOCOL_VERSION, "id": i, "op": str(rng.choice(ops)), "args": {}}
    header["args"] = _args(rng, header["op"])
    if rng.random() < 0.7:
        header["lease"] = lease
    elif rng.random() < 0.5:
        header["lease"] = _value(rng)
    if kind == 0:
        return [rng.bytes(int(rng.integers(0, 300))) for _ in range(int(rng.integers(1, 5)))]
    if kind == 1:   # a valid-looking request cut short or with flipped bytes
        raw = bytearray(json.dumps(header).encode())
        if rng.random() < 0.5:
            raw = raw[: int(rng.integers(0, len(raw)))]
        else:
            for j in rng.integers(0, len(raw), 3):
                raw[j] = int(rng.integers(256))
        return [bytes(raw)]
    if kind == 2:
        return [json.dumps(_value(rng)).encode()]
    if kind == 3:
        header["v"] = rng.choice([0, 2, "1", 1.0, True, None, -1, 2**70])
        header["v"] = header["v"].item() if hasattr(header["v"], "item") else header["v"]
        return [json.dumps(header).encode()]
    if kind == 4:   # array frames with lying or hostile descriptors
        header["op"] = str(rng.choice(["chunk", "stream_block"]))
        rows = int(rng.integers(0, 40))
        cols = int(rng.choice([6, 6, 5, 7, 0]))
        shapes = [[rows, cols], [rows, cols], [rows], [-1, 6], [rows, cols, 1], "x", [rows + 1, cols]]
        descr = {"dtype": str(rng.choice(["<f8", "<f8", ">f8", "<f4", "|u1", "object"])),
                 "shape": shapes[int(rng.integers(len(shapes)))]}
        header["arrays"] = [descr]
        data = rng.standard_normal(rows * max(cols, 1)) * float(rng.choice([1e-6, 1e-2, 1.0, 1e300]))
        if data.size and rng.random() < 0.2:
            data[int(rng.integers(0, data.size))] = rng.choice([np.nan, np.inf, -np.inf])
        payload = data.astype("<f8").tobytes()
        if rng.random() < 0.3:
            payload = payload[: int(rng.integers(0, len(payload) + 1))]
        return [json.dumps(header).encode(), payload]
    if kind == 5:
        return [json.dumps({**header, "pad": "x" * (MAX_HEADER_BYTES + 10)}).encode()]
    if kind == 6:
        return [b"[" * int(rng.integers(1000, MAX_HEADER_BYTES))]
    if kind == 7:
        return [b'{"v": 1, "op": "status", "id": 1, "args": {"x": NaN}}',
                b'{"v": Infinity}', b'{"v": 1, "op": "status", "id": 1' + b"9" * 5000 + b"}"][
            int(rng.integers(3)):][:1]
    if kind == 8:
        return [json.dumps(header).encode()] + [b""] * int(rng.integers(3, 10))
    if kind == 9:
        return [b"", json.dumps(header).encode()]     # a REQ-style envelope
    if kind == 10 and i % 97 == 0:                   # rare: an array frame just over the app limit
        header["op"], header["args"] = "chunk", {"upload": "0" * 32, "offset": 0}
        n = MAX_ARRAY_BYTES // 48 + 1
        header["arrays"] = [{"dtype": "<f8", "shape": [n, 6]}]
        return [json.dumps(header).encode(), b"\0" * (n * 48)]
    if kind == 11:
        header["id"] = _value(rng)
        return [json.dumps(header).encode()]
    if kind in (12, 13):   # well-formed commands with the real lease and random state effects
        header["op"] = str(rng.choice(["arm", "disarm", "abort", "estop", "renew", "status", "hello",
                                       "upload", "fetch", "play", "stream_begin", "stream_end"]))
        header["lease"] = lease
        if header["op"] == "upload":
            header["args"] = {"n_samples": int(rng.integers(1, 5000)), "sample_rate": 800.0,
                              "channels": [f"leg{k}" for k in rng.permutation(6) + 1], "units": ["m"] * 6}
        elif header["op"] in ("fetch", "play", "stream_end"):
            key = {"fetch": "play", "play": "upload", "stream_end": "stream"}[header["op"]]
            header["args"] = {key: f"{int(rng.integers(0, 2**63)):032x}"}
            if header["op"] == "fetch":
                header["args"].update(offset=int(rng.integers(0, 100)), count=int(rng.integers(1, 100)))
        else:
            header["args"] = {}
        return [json.dumps(header).encode()]
    return [json.dumps(header, default=str).encode()]


def _flood(sock: zmq.Socket, messages: list[list[bytes]], timeout: float = 20.0) -> int:
    """Send all messages with at most WINDOW unanswered; return the number of replies."""
    sent = received = 0
    deadline = time.monotonic() + timeout
    while received < len(messages) and time.monotonic() < deadline:
        while sent < len(messages) and sent - received < WINDOW:
            sock.send_multipart(messages[sent])
            sent += 1
        if sock.poll(100):
            while True:
                try:
                    sock.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                received += 1
    return received


def _drive(rig, data: np.ndarray) -> dict:
    return {"n_samples": data.shape[0], "sample_rate": rig.sample_rate,
            "channels": list(rig.drive_names), "units": ["m"] * 6}


def _scenarios(rig):
    """Out-of-envelope and out-of-order requests, each with the error it must get."""
    fs = rig.sample_rate
    t = np.arange(int(fs)) / fs
    fade = np.sin(np.pi * t / t[-1]) ** 2
    legs = lambda x: np.tile(x[:, None], 6)  # noqa: E731
    stroke = legs(0.2 * fade)                                          # 0.2 m > 0.148 m half stroke
    speed = legs(0.1 * fade * np.sin(2 * np.pi * 8 * t))              # 5 m/s peak
    accel = legs(np.where(t > 0.5, 2e-3, 0.0))                         # a 2 mm step
    gentle = legs(0.004 * fade * np.sin(2 * np.pi * 3 * t))
    jump = np.full((20, 6), 0.01)                                      # 0 -> 10 mm in one sample

    def play(c, lease, data):
        """Upload and play; the play's final info, or the error the server recorded for it."""
        up = c.call("upload", _drive(rig, data), lease=lease)["upload"]
        c.call("chunk", {"upload": up, "offset": 0}, arrays=[data], lease=lease)
        token = c.call("play", {"upload": up}, lease=lease)["play"]
        while (info := c.call("status")["play"])["state"] in ("starting", "validating", "playing"):
            assert info["id"] == token
            time.sleep(0.01)
        if info["state"] != "done":
            raise ERROR_TYPES[info["error"]["type"]](info["error"]["message"])
        return info

    def stream(c, lease, *blocks):
        tok = c.call("stream_begin", lease=lease)["stream"]
        for b in blocks:
            c.call("stream_block", {"stream": tok}, arrays=[b], lease=lease)

    def gentle_play(c, lease):
        token = play(c, lease, gentle)["id"]
        got = c.request("fetch", {"play": token, "offset": 0, "count": gentle.shape[0]}).arrays[0]
        assert got.shape == (gentle.shape[0], 6) and np.all(np.isfinite(got)) and np.std(got[:, 3]) > 0.01
        with pytest.raises(ProtocolError, match="available"):
            c.call("fetch", {"play": token, "offset": 1, "count": gentle.shape[0]})

    def nan_chunk(c, lease):
        bad = gentle.copy()
        bad[17, 2] = np.nan
        up = c.call("upload", _drive(rig, bad), lease=lease)["upload"]
        c.call("chunk", {"upload": up, "offset": 0}, arrays=[bad], lease=lease)

    def disarmed_play(c, lease):
        c.call("disarm", lease=lease)
        play(c, lease, gentle)

    def wrong_rate(c, lease):
        c.call("upload", {**_drive(rig, gentle), "sample_rate": 1000.0}, lease=lease)

    return [
        (lambda c, lease: play(c, lease, stroke), DriveRejectedError, "stroke"),
        (lambda c, lease: play(c, lease, speed), DriveRejectedError, "velocity"),
        (lambda c, lease: play(c, lease, accel), DriveRejectedError, "acceleration"),
        (gentle_play, None, ""),
        (lambda c, lease: stream(c, lease, gentle[:100], gentle[100:200] + 0.01), DriveRejectedError, "envelope"),
        (nan_chunk, ProtocolError, "NaN"),
        (disarmed_play, RigStateError, "must be armed"),
        (lambda c, lease: stream(c, lease, jump), DriveRejectedError, "velocity"),
        (wrong_rate, ProtocolError, "sample rate"),
        (lambda c, lease: c.call("chunk", {"upload": "f" * 32, "offset": 0}, arrays=[gentle], lease=lease),
         ProtocolError, "unknown upload"),
    ]


def test_fuzz_10000_messages_server_stays_up_rig_stays_in_envelope() -> None:
    rig = load()
    rng = np.random.default_rng(20240608)
    half_stroke = rig.envelope.half_stroke
    backend = supervised(open_backend("sim", rig, seed=5))
    with RigServer(backend, bind="tcp://127.0.0.1:*", block_size=8, stream_timeout=0.3,
                   max_drive_seconds=10.0) as server, RigClient(server.endpoint, timeout=2.0) as ctl:
        ctx = zmq.Context.instance()
        fuzz = ctx.socket(zmq.DEALER)
        fuzz.linger = 0
        fuzz.setsockopt(zmq.RCVHWM, 100_000)
        fuzz.connect(server.endpoint)
        scenarios = _scenarios(rig)
        replies = 0
        worst_status = 0.0
        t_start = time.monotonic()
        per = N_MESSAGES // N_BATCHES
        for b in range(N_BATCHES):
            lease = _take_lease(ctl)
            batch = [_message(rng, lease, b * per + i) for i in range(per)]
            got = _flood(fuzz, batch)
            assert got == per, f"batch {b}: {got} replies to {per} messages"
            replies += got
            # the server still answers, quickly, and the legs are inside the envelope
            t0 = time.monotonic()
            st = ctl.call("status", timeout=1.0)
            worst_status = max(worst_status, time.monotonic() - t0)
            assert server.running
            assert np.max(np.abs(np.array(st["leg_positions"]))) < half_stroke
            # then one out-of-envelope / out-of-order request sequence with the real lease
            action, error, match = scenarios[b]
            lease = _take_lease(ctl)
            ctl.call("abort", lease=lease)      # a stream or play the flood began
            ctl.call("disarm", lease=lease)
            ctl.call("arm", lease=lease)
            if error is None:
                action(ctl, lease)
            else:
                with pytest.raises(error, match=match):
                    action(ctl, lease)
            st = ctl.call("status", timeout=1.0)
            assert np.max(np.abs(np.array(st["leg_positions"]))) < half_stroke
        elapsed = time.monotonic() - t_start
        fuzz.close()
        st = ctl.call("status")
        counters = st["counters"]
    print(f"\nfuzz: {replies} replies to {N_MESSAGES} messages in {elapsed:.2f} s "
          f"({counters.get('errors', 0)} error replies, {counters.get('internal_errors', 0)} internal "
          f"errors); slowest status after a batch {1e3 * worst_status:.1f} ms; peak leg excursion "
          f"{1e3 * st['peak_leg_excursion']:.2f} mm (half stroke {1e3 * half_stroke:.0f} mm)")
    assert replies == N_MESSAGES
    assert counters.get("internal_errors", 0) == 0
    assert counters["errors"] >= 0.8 * N_MESSAGES       # nearly everything was refused
    assert st["peak_leg_excursion"] < half_stroke
    assert worst_status < 1.0


def _take_lease(ctl: RigClient) -> str:
    """(Re-)acquire the lease; the fuzz may have e-stopped, faulted or expired it."""
    if not hasattr(ctl, "_lease"):
        ctl._lease = None  # type: ignore[attr-defined]
    deadline = time.monotonic() + 5.0
    while True:
        try:
            ctl._lease = ctl.call("acquire", {"ttl": 60.0, "client": "fuzz"}, lease=ctl._lease)["lease"]
            return ctl._lease
        except LeaseError:
            assert time.monotonic() < deadline
            time.sleep(0.05)
