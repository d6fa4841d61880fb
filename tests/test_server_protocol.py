"""Wire protocol, endpoint policy and CURVE key files of the rig server (no rig needed)."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest
import zmq
import zmq.auth

from shakerlab.drivers.endpoints import is_loopback_host
from shakerlab.drivers.keys import AllowList, generate_keypair, load_public_key, load_secret_key
from shakerlab.drivers.protocol import (
    MAX_ARRAY_BYTES,
    MAX_CHUNK_SAMPLES,
    MAX_HEADER_BYTES,
    PROTOCOL_VERSION,
    LeaseError,
    ProtocolError,
    ProtocolVersionError,
    ServerConfigError,
    decode_reply,
    decode_request,
    decode_telemetry,
    encode_reply,
    encode_request,
    encode_telemetry,
)
from shakerlab.drivers.server import default_telemetry_bind, is_loopback_endpoint


def _header(**fields: object) -> bytes:
    return json.dumps({"v": PROTOCOL_VERSION, "id": 1, **fields}).encode()


def test_arrays_travel_bit_exact() -> None:
    rng = np.random.default_rng(0)
    block = rng.standard_normal((257, 6)) * 10.0 ** rng.integers(-300, 300, (257, 6))
    block[0, 0] = np.nextafter(0.0, 1.0)   # denormal survives
    frames = encode_request("chunk", {"upload": "a" * 32, "offset": 0}, id=7, lease="b" * 32,
                            arrays=[block])
    req = decode_request(frames)
    assert req.op == "chunk" and req.id == 7 and req.lease == "b" * 32
    assert req.arrays[0].tobytes() == block.tobytes()
    # the payload is raw little-endian float64, not JSON text: 257 * 6 * 8 bytes
    assert len(frames[1]) == 257 * 6 * 8
    reply = decode_reply(encode_reply(7, ok=True, state="armed", result={"x": 1}, arrays=[block]))
    assert reply.ok and reply.state == "armed" and np.array_equal(reply.arrays[0], block)


def test_version_mismatch_is_refused_clearly() -> None:
    frames = [json.dumps({"v": PROTOCOL_VERSION + 1, "op": "status", "id": 3}).encode()]
    with pytest.raises(ProtocolVersionError, match=f"version {PROTOCOL_VERSION + 1}.*speaks version {PROTOCOL_VERSION}"):
        decode_request(frames)
    with pytest.raises(ProtocolVersionError):
        decode_reply([json.dumps({"v": 0, "id": 1, "ok": True}).encode()])
    with pytest.raises(ProtocolVersionError):
        decode_request([json.dumps({"op": "status"}).encode()])   # no version at all


@pytest.mark.parametrize(("frames", "match"), [
    ([], "empty message"),
    ([b"\xff\xfe"], "not UTF-8 JSON"),
    ([b"[1, 2]"], "must be a JSON object"),
    ([b'{"v": 1, "op": "status", "x": NaN}'], "not UTF-8 JSON"),
    ([b"[" * 60_000], "nested too deeply|not UTF-8 JSON"),
    ([b"[" * 100_000], "exceeds 65536 bytes"),
    ([_header(op="launch")], "unknown op 'launch'"),
    ([_header(op="status", extra=1)], "unknown request header keys"),
    ([_header(op="acquire", args={"ttl": "long"})], "'ttl' must be a number"),
    ([_header(op="acquire", args={"ttl": 1e9})], "above the maximum"),
    ([_header(op="acquire", args={})], "missing argument 'ttl'"),
    ([_header(op="acquire", args={"ttl": 1, "hack": 1})], "unknown argument"),
    ([_header(op="acquire", args={"ttl": True})], "must be a number"),
    ([_header(op="fetch", args={"play": "zz", "offset": 0, "count": 1})], "hex token"),
    ([_header(op="fetch", args={"play": "a" * 32, "offset": -1, "count": 1})], "below the minimum"),
    ([_header(op="fetch", args={"play": "a" * 32, "offset": 0, "count": MAX_CHUNK_SAMPLES + 1})],
     "above the maximum"),
    ([_header(op="upload", args={"n_samples": 10, "sample_rate": 800, "channels": ["a"] * 5,
                                 "units": ["m"] * 6})], "must have 6 entries"),
    ([_header(op="upload", args={"n_samples": 10, "sample_rate": 800, "channels": ["a;rm -rf"] * 6,
                                 "units": ["m"] * 6})], "contains characters"),
    ([_header(op="status", id=[1])], "request id"),
    ([_header(op="status", arrays=[{"dtype": "<f8", "shape": [1]}])], "1 array"),
    ([_header(op="chunk", args={"upload": "a" * 32, "offset": 0},
              arrays=[{"dtype": "<f8", "shape": [2, 6]}]), b"\0" * 95], "needs 96 bytes"),
    ([_header(op="chunk", args={"upload": "a" * 32, "offset": 0},
              arrays=[{"dtype": ">f8", "shape": [1, 6]}]), b"\0" * 48], "not supported"),
    ([_header(op="chunk", args={"upload": "a" * 32, "offset": 0},
              arrays=[{"dtype": "<f8", "shape": [1, 5]}]), b"\0" * 40], r"shape \(n, 6\)"),
    ([_header(op="chunk", args={"upload": "a" * 32, "offset": 0},
              arrays=[{"dtype": "<f8", "shape": [MAX_ARRAY_BYTES // 48 + 1, 6]}]),
      b"\0" * ((MAX_ARRAY_BYTES // 48 + 1) * 48)], "exceeds"),
    ([_header(op="status")] + [b""] * 5, "frames"),
    ([_header(op="status", pad="x" * MAX_HEADER_BYTES)], "exceeds"),
])
def test_malformed_requests_raise_protocol_error(frames: list[bytes], match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        decode_request(frames)


def test_error_keeps_request_id_for_the_reply() -> None:
    with pytest.raises(ProtocolError) as info:
        decode_request([_header(op="nope", id="req-42")])
    assert info.value.request_id == "req-42"  # type: ignore[attr-defined]


def test_error_reply_raises_the_servers_class() -> None:
    frames = encode_reply(5, ok=False, state="armed", error=LeaseError("held by 'op1'"))
    reply = decode_reply(frames)
    with pytest.raises(LeaseError, match="held by 'op1'"):
        reply.raise_for_error()


def test_telemetry_roundtrip() -> None:
    samples = np.arange(12.0).reshape(2, 6)
    t = decode_telemetry(encode_telemetry({"seq": 4, "state": "armed", "legs": [float("nan")] * 6}, samples))
    assert t.header["seq"] == 4 and t.header["legs"] == [None] * 6   # strict JSON: NaN -> null
    assert np.array_equal(t.samples, samples)


@pytest.mark.parametrize(("endpoint", "loopback"), [
    ("tcp://127.0.0.1:5555", True), ("tcp://127.4.5.6:1", True), ("tcp://[::1]:5555", True),
    ("tcp://localhost:5555", True), ("ipc:///tmp/rig.sock", True), ("inproc://rig", True),
    ("tcp://0.0.0.0:5555", False), ("tcp://*:5555", False), ("tcp://192.168.1.10:5555", False),
    ("tcp://[::]:5555", False), ("tcp://eth0:5555", False), ("tcp://rig.example.org:5555", False),
])
def test_loopback_classification(endpoint: str, loopback: bool) -> None:
    assert is_loopback_endpoint(endpoint) is loopback


@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("127.9.9.9", True), ("::1", True), ("localhost", True), ("LocalHost", True),
    ("0.0.0.0", False), ("::", False), ("10.0.0.1", False), ("localhost.example.org", False), ("", False),
])
def test_the_console_and_the_server_share_one_loopback_rule(host: str, loopback: bool) -> None:
    """The console's Host check and bind refusal use the rig server's rule (one function)."""
    from shakerlab.console import app

    assert is_loopback_host(host) is loopback
    assert app.is_loopback_host is is_loopback_host


@pytest.mark.parametrize("endpoint", ["udp://127.0.0.1:5", "tcp://127.0.0.1", "tcp://127.0.0.1:99999",
                                      "tcp://eth0;127.0.0.1:5555", "127.0.0.1:5555"])
def test_bad_endpoints_are_refused(endpoint: str) -> None:
    with pytest.raises(ServerConfigError, match="endpoint"):
        is_loopback_endpoint(endpoint)


def test_telemetry_endpoint_pairs_with_command_endpoint() -> None:
    assert default_telemetry_bind("tcp://127.0.0.1:5555") == "tcp://127.0.0.1:5556"
    assert default_telemetry_bind("tcp://127.0.0.1:*") == "tcp://127.0.0.1:*"
    assert default_telemetry_bind("tcp://[::1]:7000") == "tcp://[::1]:7001"


def test_generated_keys_are_zmq_certificates(tmp_path) -> None:
    public, secret = generate_keypair(tmp_path, "operator")
    # read back with pyzmq's own certificate reader, an independent parser of the format
    pub_z85, none = zmq.auth.load_certificate(public)
    pub2, sec_z85 = zmq.auth.load_certificate(secret)
    assert none is None and pub_z85 == pub2 and sec_z85 is not None
    # the secret key really belongs to the public key (libzmq derives one from the other)
    assert zmq.curve_public(sec_z85) == pub_z85
    assert stat.S_IMODE(os.stat(secret).st_mode) == 0o600
    assert load_secret_key(secret) == (pub_z85, sec_z85)
    assert load_public_key(public) == pub_z85 == load_public_key(pub_z85.decode())
    with pytest.raises(ServerConfigError, match="already exists"):
        generate_keypair(tmp_path, "operator")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temp files left


def test_allow_list_from_files_and_directories(tmp_path) -> None:
    a, _ = generate_keypair(tmp_path / "clients", "a")
    b, _ = generate_keypair(tmp_path / "clients", "b")
    c, _ = generate_keypair(tmp_path / "other", "c")
    allow = AllowList([tmp_path / "clients"])
    assert len(allow) == 2 and allow.callback("*", load_public_key(a)) and load_public_key(b) in allow
    assert not allow.callback("*", load_public_key(c))
    assert len(AllowList([tmp_path / "clients", c])) == 3
    (tmp_path / "empty").mkdir()
    with pytest.raises(ServerConfigError, match="no \\*.key"):
        AllowList([tmp_path / "empty"])
    with pytest.raises(ServerConfigError, match="allow-list is empty"):
        AllowList([])
    with pytest.raises(ServerConfigError, match="not a Z85"):
        load_public_key('"' * 40)
    with pytest.raises(ServerConfigError, match="holds no secret key"):
        load_secret_key(a)
