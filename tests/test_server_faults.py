"""Faults around the rig server: dead clients, e-stop, underruns, oversized frames."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zmq

from shakerlab.drivers import EmergencyStopError, RigState, RigStateError, open_backend
from shakerlab.drivers.protocol import MAX_FRAME_BYTES, encode_request
from shakerlab.drivers.remote import RigClient
from shakerlab.drivers.server import RigServer, supervised
from shakerlab.signals import Channel, TimeHistory


def faded_sine(rig, seconds: float, amp: float, freq: float) -> TimeHistory:
    fs = rig.sample_rate
    t = np.arange(int(round(seconds * fs))) / fs
    fade = np.sin(np.pi * t / seconds) ** 2
    data = np.column_stack([amp * fade * np.sin(2 * np.pi * freq * t + k * np.pi / 3) for k in range(6)])
    return TimeHistory(data, fs, [Channel(n, "m") for n in rig.drive_names])


@contextlib.contextmanager
def serving(rig, **options) -> Iterator[RigServer]:
    with RigServer(supervised(open_backend("sim", rig, seed=3)), bind="tcp://127.0.0.1:*",
                   **options) as server:
        yield server


def rest_positions(rig) -> np.ndarray:
    """Where the simulated legs rest at home (static equilibrium under gravity), m."""
    with open_backend("sim", rig, seed=3) as b:
        return np.asarray(b.status().leg_positions, dtype=float)


#: m; "at home": within 1 mm of the rest pose (a complete play that returns home ends
#: within a few hundredths of a mm of it, see home_accuracy; the drive moves the legs by
#: more than 10 mm at the moment of the kill)
HOME_TOL = 1e-3


def home_accuracy(rig) -> float:
    """How far from rest the legs end after a complete play of the CLIENT drive, m."""
    drive = faded_sine(rig, 6.0, 0.03, 1.0)
    with open_backend("sim", rig, seed=3) as b:
        rest = np.asarray(b.status().leg_positions, dtype=float)
        b.arm()
        b.play(drive)
        return float(np.max(np.abs(np.asarray(b.status().leg_positions) - rest)))


CLIENT = textwrap.dedent("""
    import sys
    import numpy as np
    from shakerlab.drivers import open_backend
    from shakerlab.rig import load
    from shakerlab.signals import Channel, TimeHistory
    rig = load()
    fs = rig.sample_rate
    t = np.arange(int(6 * fs)) / fs
    fade = np.sin(np.pi * t / 6) ** 2
    data = np.column_stack([0.03 * fade * np.sin(2 * np.pi * 1.0 * t + k * np.pi / 3) for k in range(6)])
    drive = TimeHistory(data, fs, [Channel(n, "m") for n in rig.drive_names])
    r = open_backend("remote", rig, connect=sys.argv[1], client_name="doomed")
    r.open()
    r.arm()
    print("playing", flush=True)
    r.play(drive)
    print("finished", flush=True)
""")


def test_killed_client_mid_play_rig_home_within_1s(rig) -> None:
    home = rest_positions(rig)
    with serving(rig, realtime=True) as server, RigClient(server.endpoint, timeout=1.0) as watch:
        proc = subprocess.Popen([sys.executable, "-c", CLIENT, server.endpoint], stdout=subprocess.PIPE,
                                text=True)
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "playing"
            # wait until the rig is well into the drive (legs displaced by tens of mm)
            deadline = time.monotonic() + 10.0
            while True:
                st = watch.call("status")
                if st["play"] and st["play"]["done"] >= int(1.5 * rig.sample_rate):
                    break
                assert time.monotonic() < deadline, st
                time.sleep(0.005)
            legs_at_kill = np.array(st["leg_positions"])
            samples_at_kill = st["health"]["samples"]
            os.kill(proc.pid, signal.SIGKILL)
            t_kill = time.monotonic()
            proc.wait(5)
            trace = []
            while time.monotonic() - t_kill < 3.0:
                st = watch.call("status")
                trace.append((time.monotonic() - t_kill, st["state"], np.array(st["leg_positions"])))
                time.sleep(0.005)
        finally:
            proc.kill()
    # "home" = within HOME_TOL of the rest pose, not moving (two reads 1 mm apart at most)
    at_home = [t1 for (t0, s0, l0), (t1, s1, l1) in zip(trace, trace[1:], strict=False)
               if s1 in ("disarmed", "fault") and np.max(np.abs(l1 - home)) < HOME_TOL
               and np.max(np.abs(l1 - l0)) < 1e-3]
    assert at_home, trace[-1]
    t_home = at_home[0]
    final = trace[-1]
    ramp = (st["health"]["samples"] - samples_at_kill) / rig.sample_rate
    reference = home_accuracy(rig)
    print(f"\nlegs at kill {1e3 * np.max(np.abs(legs_at_kill - home)):.1f} mm from rest; at home "
          f"(< {1e3 * HOME_TOL:g} mm) {t_home:.3f} s after SIGKILL; final state {final[1]}, "
          f"|legs - rest| {1e3 * np.max(np.abs(final[2] - home)):.2f} mm (a complete play of the "
          f"same drive ends {1e3 * reference:.2f} mm from rest); rig time simulated after the kill "
          f"{ramp:.3f} s")
    assert np.max(np.abs(legs_at_kill - home)) > 0.01   # it was really moving
    assert t_home < 1.0
    assert final[1] == "disarmed"                       # ramped home, then valves to HOLD
    assert np.max(np.abs(final[2] - home)) < HOME_TOL   # and it stays there
    events = " ".join(e["message"] for e in st["events"])
    assert "expired" in events and "doomed" in events


def test_estop_mid_play_from_a_read_only_client(rig) -> None:
    drive = faded_sine(rig, 4.0, 0.02, 1.0)
    with serving(rig, realtime=True) as server:
        with open_backend("remote", rig, connect=server.endpoint, client_name="op") as op, \
                open_backend("remote", rig, connect=server.endpoint, read_only=True) as panel:
            op.arm()
            import threading

            outcome: list[BaseException] = []

            def play() -> None:
                try:
                    op.play(drive)
                except BaseException as exc:
                    outcome.append(exc)

            worker = threading.Thread(target=play)
            worker.start()
            while (panel.status().health["play"] or {}).get("done", 0) < 800:
                time.sleep(0.01)
            t0 = time.monotonic()
            panel.estop()                            # any connected client may hit the red button
            st = panel.status()
            dt = time.monotonic() - t0
            worker.join(5)
            assert st.state is RigState.ESTOP
            play = st.health["play"]
            assert play["state"] == "estopped" and play["done"] < play["total"]
            assert outcome and isinstance(outcome[0], EmergencyStopError), outcome
            assert "emergency stop" in str(outcome[0])
            with pytest.raises(RigStateError, match="estop"):
                op.arm()                             # latched until disarm
            op.disarm()
            assert op.status().state is RigState.DISARMED
    print(f"\ne-stop acknowledged {1e3 * dt:.1f} ms after the request, at sample {play['done']}")
    assert dt < 0.2


def test_stream_underrun_ramps_home(rig) -> None:
    home = rest_positions(rig)
    fs = rig.sample_rate
    t = np.arange(200) / fs
    ramp_up = 0.01 * (1 - np.cos(np.pi * t / t[-1])) / 2    # to 10 mm, then the client stalls
    with serving(rig, stream_timeout=0.3) as server, RigClient(server.endpoint) as c:
        lease = c.call("acquire", {"ttl": 10.0})["lease"]
        c.call("arm", lease=lease)
        token = c.call("stream_begin", lease=lease)["stream"]
        resp = c.request("stream_block", {"stream": token}, arrays=[np.tile(ramp_up[:, None], 6)], lease=lease)
        assert resp.arrays[0].shape == (200, 6)
        moved = np.array(c.call("status")["leg_positions"])
        time.sleep(0.6)
        st = c.call("status")
        assert st["state"] == "fault" and st["play"]["state"] == "failed"
        assert "underrun" in st["play"]["error"]["message"]
        with pytest.raises(RigStateError, match="stream has ended.*underrun"):
            c.call("stream_block", {"stream": token}, arrays=[np.zeros((10, 6))], lease=lease)
        legs = np.array(st["leg_positions"])
    print(f"\nlegs {1e3 * np.max(moved - home):.1f} mm out when the stream stalled, "
          f"{1e3 * np.max(np.abs(legs - home)):.2f} mm from rest after the underrun abort")
    assert np.max(moved - home) > 5e-3
    assert np.max(np.abs(legs - home)) < HOME_TOL


def test_frame_beyond_transport_limit_drops_only_that_peer(rig) -> None:
    with serving(rig) as server, RigClient(server.endpoint, timeout=2.0) as good:
        ctx = zmq.Context.instance()
        bad = ctx.socket(zmq.DEALER)
        bad.linger = 0
        bad.connect(server.endpoint)
        frames = encode_request("chunk", {"upload": "a" * 32, "offset": 0})
        bad.send_multipart([frames[0], b"\0" * (MAX_FRAME_BYTES + 8)])
        assert bad.poll(500) == 0                 # libzmq disconnected it before parsing
        bad.close()
        assert good.call("status")["state"] == "disarmed"
