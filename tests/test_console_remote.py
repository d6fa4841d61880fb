"""``shakerlab console --backend remote``: the console as a client of a rig server, which keeps
owning and supervising the rig (its telemetry, its lease, its e-stop)."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time

import numpy as np
from shakerlab.drivers.remote import RigClient
from test_console_browser import HOLD_MM, _hold_drive

from shakerlab.console.browser import ConsoleProcess, wait_for


def _next(ws, predicate, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = json.loads(ws.recv(timeout))
        if predicate(m):
            return m
    raise AssertionError("timed out waiting for a console message")


def test_console_on_a_rig_server_shows_its_legs_and_estops_it(tmp_path):
    from websockets.sync.client import connect

    (tmp_path / "runs" / "drives").mkdir(parents=True)
    _hold_drive(tmp_path / "runs" / "drives" / "hold.h5")
    server = subprocess.Popen([sys.executable, "-m", "shakerlab", "serve", "--bind", "tcp://127.0.0.1:0",
                               "--realtime", "--json", str(tmp_path / "server.json")], cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        wait_for(lambda: (tmp_path / "server.json").exists() or server.poll() is not None, 60, "the rig server")
        endpoint = json.loads((tmp_path / "server.json").read_text())["endpoint"]
        console = ConsoleProcess(tmp_path, "--runs", "runs", "--backend", "remote", "--connect", endpoint)
        try:
            url = console.url
            ws_url = url.replace("http://", "ws://") + "ws"
            with contextlib.ExitStack() as stack, RigClient(endpoint) as probe:
                a = stack.enter_context(connect(ws_url + "?name=operator", origin=url.rstrip("/")))
                b = stack.enter_context(connect(ws_url + "?name=visitor", origin=url.rstrip("/")))
                assert json.loads(a.recv(10))["rig"]["backend"] == "remote"
                m = _next(a, lambda m: m["type"] == "telemetry")
                assert m["state"] == "disarmed" and max(abs(v) for v in m["legs"]) < 1e-4
                a.send(json.dumps({"op": "control", "id": 1, "args": {"take": True}}))
                a.send(json.dumps({"op": "play", "id": 2, "args": {"drive": "drives/hold.h5"}}))
                assert _next(a, lambda m: m["type"] == "reply" and m["id"] == 2)["ok"]
                # the server's legs at the drive's 5 mm hold, through the console
                m = _next(a, lambda m: m["type"] == "telemetry" and min(m["legs"]) > (HOLD_MM - 0.2) * 1e-3)
                assert np.allclose(np.array(m["legs"]) * 1e3, HOLD_MM, atol=0.2) and m["state"] == "playing"
                assert probe.call("status")["lease"]["client"] == "shakerlab console"
                b.send(json.dumps({"op": "estop", "id": 3}))          # b is view-only: e-stop still works
                assert _next(b, lambda m: m["type"] == "reply" and m["id"] == 3)["ok"]
                _next(b, lambda m: m["type"] == "telemetry" and m["state"] == "estop")
                job = _next(a, lambda m: m["type"] == "job" and m["job"]["state"] not in ("queued", "running"))
                assert job["job"]["state"] == "estopped"
                time.sleep(1.0)
                assert probe.call("status")["state"] == "estop"             # latched on the server
                a.send(json.dumps({"op": "reset", "id": 4}))
                assert _next(a, lambda m: m["type"] == "reply" and m["id"] == 4)["ok"]
                assert probe.call("status")["state"] == "disarmed"
        finally:
            assert console.stop() == 0, (tmp_path / "console.log").read_text()
    finally:
        server.terminate()
        server.wait(30)


def test_console_on_the_can_backend_shows_bus_and_daq_health(tmp_path):
    """Virtual CiA 408 valves and the serial DAQ (the options ``shakerlab console --backend can
    --virtual`` gives): the telemetry's health is the bus's and the DAQ's."""
    from shakerlab import rig as rigmod
    from shakerlab.cli import build_parser
    from shakerlab.cli._common import backend_config
    from shakerlab.console.session import ConsoleSession

    args = build_parser().parse_args(["console", "--backend", "can", "--virtual"])
    rig = rigmod.load()
    with ConsoleSession(rig, backend="can", config=backend_config(args), runs=tmp_path / "runs") as session:
        wait_for(lambda: session.telemetry()["state"] == "disarmed", 30, "the valves disarmed")
        health = session.telemetry()["health"]
    assert health["bus.bitrate"] == rig.hardware.can_bitrate == 1_000_000    # the rig file's bit rate
    assert health["bus.interface"] == "virtual"
    assert health["daq.lost_samples"] == 0 and health["daq.corrupt_frames"] == 0
    assert 0.0 < health["design_bus_load"] < 0.7
