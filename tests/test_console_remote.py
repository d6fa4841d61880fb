"""``shakerlab console --backend remote``: the console as a client of a rig server, which keeps
owning and supervising the rig (its telemetry, its lease, its e-stop); and the console on the
virtual CAN rig, whose health it shows. Console and rig server are served from threads of the
test process (the same classes as ``shakerlab console`` and ``shakerlab serve``), talking over
loopback TCP."""

from __future__ import annotations

import contextlib
import json
import time

import numpy as np
from test_console_browser import HOLD_MM, _hold_drive

from shakerlab.console.browser import ConsoleThread
from shakerlab.drivers.remote import RigClient


def _next(ws, predicate, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = json.loads(ws.recv(timeout))
        if predicate(m):
            return m
    raise AssertionError("timed out waiting for a console message")


def _console(folder, *options: str) -> ConsoleThread:
    """A console with these ``shakerlab console`` backend options, served from a thread here."""
    from shakerlab import rig as rigmod
    from shakerlab.cli import build_parser
    from shakerlab.cli._common import backend_config

    args = build_parser().parse_args(["console", *options])
    return ConsoleThread(rigmod.load(args.rig), folder / "runs", backend=args.backend, config=backend_config(args))


def test_console_on_a_rig_server_shows_its_legs_and_estops_it(tmp_path):
    from websockets.sync.client import connect

    from shakerlab import rig as rigmod
    from shakerlab.drivers import open_backend
    from shakerlab.drivers.server import RigServer, supervised

    (tmp_path / "runs" / "drives").mkdir(parents=True)
    _hold_drive(tmp_path / "runs" / "drives" / "hold.h5")
    # the rig server (as ``shakerlab serve --realtime``) owns the simulated rig, in its own threads
    server = RigServer(supervised(open_backend("sim", rigmod.load(), seed=0)), bind="tcp://127.0.0.1:*",
                       realtime=True).start()
    try:
        endpoint = server.endpoint
        console = _console(tmp_path, "--backend", "remote", "--connect", endpoint)
        try:
            url = console.url
            ws_url = url.replace("http://", "ws://") + "ws"
            # the pages' messages are buffered without limit: a page that stops reading would
            # otherwise not read the console's close frame either (the client's flow control)
            with contextlib.ExitStack() as stack, RigClient(endpoint) as probe:
                a = stack.enter_context(connect(ws_url + "?name=operator", origin=url.rstrip("/"), max_queue=None))
                b = stack.enter_context(connect(ws_url + "?name=visitor", origin=url.rstrip("/"), max_queue=None))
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
            console.stop()
    finally:
        server.stop()


def test_console_on_the_can_backend_shows_bus_and_daq_health(tmp_path):
    """Virtual CiA 408 valves and the serial DAQ: the page's health is the bus's and the DAQ's."""
    from websockets.sync.client import connect

    from shakerlab import rig as rigmod

    hardware = rigmod.load().hardware
    with _console(tmp_path, "--backend", "can", "--virtual") as console, \
            connect(console.url.replace("http://", "ws://") + "ws", origin=console.url.rstrip("/")) as ws:
        welcome = json.loads(ws.recv(10))
        assert welcome["rig"]["backend"] == "can"
        health = _next(ws, lambda m: m["type"] == "telemetry")["health"]
    assert health["bus.bitrate"] == hardware.can_bitrate == 1_000_000    # the rig file's bit rate
    assert health["bus.interface"] == "virtual"
    assert health["daq.lost_samples"] == 0 and health["daq.corrupt_frames"] == 0
    assert 0.0 < health["design_bus_load"] < 0.7
