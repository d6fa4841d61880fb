"""Security of the rig server: loopback by default, CURVE with an allow-list otherwise.

Traffic only ever goes to 127.0.0.1: the CURVE server binds all interfaces
(``tcp://0.0.0.0:*``, a non-loopback bind) and the clients connect through loopback.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
import zmq

from shakerlab.drivers import open_backend
from shakerlab.drivers.keys import generate_keypair
from shakerlab.drivers.protocol import AuthenticationError, ServerConfigError
from shakerlab.drivers.remote import RigClient, TelemetrySubscriber
from shakerlab.drivers.server import RigServer, supervised


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    server = generate_keypair(d / "server", "rig")
    allowed = generate_keypair(d / "clients", "operator")
    intruder = generate_keypair(d / "elsewhere", "intruder")
    return {"server": server, "allowed": allowed, "intruder": intruder, "clients": d / "clients"}


@pytest.mark.parametrize("bind", ["tcp://0.0.0.0:{port}", "tcp://*:{port}", "tcp://[::]:{port}"])
def test_non_loopback_bind_without_curve_is_refused(rig, bind: str, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # every socket bind is recorded: a refused configuration binds nothing at all (a check
    # that the port is still free afterwards could race another test binding it)
    bound: list[str] = []
    real_bind = zmq.Socket.bind

    def recording_bind(self, addr):  # type: ignore[no-untyped-def]
        bound.append(addr)
        return real_bind(self, addr)

    monkeypatch.setattr(zmq.Socket, "bind", recording_bind)
    port = 5599
    with pytest.raises(ServerConfigError, match="not a loopback address and CURVE is not configured"):
        RigServer(supervised(open_backend("sim", rig)), bind=bind.format(port=port))
    assert bound == []
    # the recorder sees the binds a started server makes (so the empty list above means something)
    with RigServer(supervised(open_backend("sim", rig)), bind="tcp://127.0.0.1:*"):
        assert "tcp://127.0.0.1:*" in bound
    # a loopback command socket with an exposed telemetry socket is refused as well
    with pytest.raises(ServerConfigError, match="refusing to bind tcp://0.0.0.0"):
        RigServer(supervised(open_backend("sim", rig)), bind="tcp://127.0.0.1:*",
                  telemetry_bind=f"tcp://0.0.0.0:{port}")


def test_curve_needs_an_allow_list(rig, keys) -> None:
    with pytest.raises(ServerConfigError, match="needs --allow"):
        RigServer(supervised(open_backend("sim", rig)), bind="tcp://0.0.0.0:*",
                  curve_secret=keys["server"][1])
    with pytest.raises(ServerConfigError, match="needs --curve-secret"):
        RigServer(supervised(open_backend("sim", rig)), bind="tcp://0.0.0.0:*", allow=[keys["clients"]])


def test_curve_server_admits_only_allow_listed_clients(rig, keys) -> None:
    server_pub, server_secret = keys["server"]
    server = RigServer(supervised(open_backend("sim", rig)), bind="tcp://0.0.0.0:*",
                       curve_secret=server_secret, allow=[keys["clients"]])
    with server:
        assert server.endpoint.startswith("tcp://0.0.0.0:")
        port = server.endpoint.rsplit(":", 1)[1]
        tport = server.telemetry_endpoint.rsplit(":", 1)[1]
        local = f"tcp://127.0.0.1:{port}"
        allowed = {"curve_server_key": server_pub, "curve_secret": keys["allowed"][1]}
        intruder = {"curve_server_key": server_pub, "curve_secret": keys["intruder"][1]}
        before = server.counters["requests"]

        # no CURVE at all: the handshake fails, nothing reaches the request handlers
        with RigClient(local, timeout=2.0) as c, pytest.raises(AuthenticationError, match="requires CURVE"):
            c.call("status")
        # CURVE with a key that is not on the allow-list: refused by the ZAP handler
        t0 = time.monotonic()
        with RigClient(local, timeout=2.0, **intruder) as c, \
                pytest.raises(AuthenticationError, match="not on the server's allow-list"):
            c.call("status")
        refused_in = time.monotonic() - t0
        # the wrong server key (a man in the middle would have one): no session either
        with RigClient(local, timeout=2.0, curve_server_key=keys["intruder"][0],
                       curve_secret=keys["allowed"][1]) as c, \
                pytest.raises(AuthenticationError, match="not the server's key"):
            c.call("status")
        assert server.counters["requests"] == before

        # telemetry is behind the same gate
        with TelemetrySubscriber(f"tcp://127.0.0.1:{tport}", **intruder) as sub:
            assert sub.receive(1.0) is None
        with TelemetrySubscriber(f"tcp://127.0.0.1:{tport}", **allowed) as sub:
            assert sub.receive(2.0) is not None

        # the allow-listed client gets in, sees its key as its identity, and can command the rig
        with RigClient(local, timeout=2.0, **allowed) as c:
            hello = c.call("hello")
            assert hello["curve"] is True
            assert hello["you"] == zmq.auth.load_certificate(keys["allowed"][0])[0].decode()
        with open_backend("remote", rig, connect=local, **allowed) as r:
            r.arm()
            assert r.status().state.value == "armed"
            assert r.status().health["lease"]["client"].endswith(f"[{hello['you'][:8]}]")
    print(f"\nintruder refused in {1e3 * refused_in:.1f} ms")


def _cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "shakerlab", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cli_serve_refuses_exposed_bind_and_keys_generate(tmp_path) -> None:
    r = _cli("serve", "--backend", "sim", "--bind", "tcp://0.0.0.0:5599")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "refusing to bind tcp://0.0.0.0:5599" in r.stderr
    assert "Traceback" not in r.stderr
    r = _cli("keys", "generate", "op", "--dir", str(tmp_path), "--json", "-")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert zmq.auth.load_certificate(info["public"])[0].decode() == info["public_key"]
    r = _cli("keys", "generate", "op", "--dir", str(tmp_path))
    assert r.returncode == 2 and "already exists" in r.stderr
