"""The rig server on the simulated rig, end to end through the ``remote`` backend."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zmq

from shakerlab.drivers import RigState, open_backend
from shakerlab.drivers.protocol import LeaseError
from shakerlab.drivers.remote import RigClient, TelemetrySubscriber
from shakerlab.drivers.server import RigServer, supervised
from shakerlab.signals import Channel, TimeHistory


def faded_sine(rig, seconds: float, amp: float = 0.01, freq: float = 2.0) -> TimeHistory:
    """Six phase-shifted leg sines under a sin^2 fade, starting and ending at home (m)."""
    fs = rig.sample_rate
    n = int(round(seconds * fs))
    t = np.arange(n) / fs
    fade = np.sin(np.pi * t / seconds) ** 2
    data = np.column_stack([amp * fade * np.sin(2 * np.pi * freq * t + k * np.pi / 3) for k in range(6)])
    return TimeHistory(data, fs, [Channel(name, "m") for name in rig.drive_names])


@contextlib.contextmanager
def serving(rig, *, seed: int = 7, **options) -> Iterator[RigServer]:
    backend = supervised(open_backend("sim", rig, seed=seed))
    with RigServer(backend, bind="tcp://127.0.0.1:*", **options) as server:
        yield server


def test_remote_play_is_bit_identical_to_in_process_sim(rig) -> None:
    drive = faded_sine(rig, 2.0, amp=0.02)
    local = supervised(open_backend("sim", rig, seed=11))
    with local:
        local.arm()
        expected = local.play(drive)
        blocks = [drive.data[i:i + 100] for i in range(0, drive.n_samples, 100)]
        expected_stream = np.vstack(list(local.stream(blocks)))
    with serving(rig, seed=11) as server, open_backend("remote", rig, connect=server.endpoint) as remote:
        assert remote.state is RigState.DISARMED
        remote.arm()
        got = remote.play(drive)
        got_stream = np.vstack(list(remote.stream(blocks)))
        assert remote.state is RigState.ARMED
        remote.disarm()
    assert got.names == expected.names and got.units == expected.units
    assert got.sample_rate == expected.sample_rate
    # the response is physics, not zeros: the drive moves the platform by g-fractions
    assert np.std(expected.data[:, 3]) > 0.1
    np.testing.assert_array_equal(got.data, expected.data)          # bit-identical
    np.testing.assert_array_equal(got_stream, expected_stream)


def test_second_client_cannot_command_while_first_holds_lease(rig) -> None:
    drive = faded_sine(rig, 0.5)
    with serving(rig) as server:
        first = open_backend("remote", rig, connect=server.endpoint, client_name="operator-A")
        with first:
            second = open_backend("remote", rig, connect=server.endpoint, client_name="operator-B")
            with pytest.raises(LeaseError, match="held by 'operator-A'"):
                second.open()
            viewer = open_backend("remote", rig, connect=server.endpoint, read_only=True)
            with viewer:
                assert viewer.status().health["lease"]["client"] == "operator-A"
                for command in (viewer.arm, viewer.disarm, viewer.abort):
                    with pytest.raises(LeaseError, match="operator-A"):
                        command()
                # a guessed token is no better than none
                with RigClient(server.endpoint) as raw, pytest.raises(LeaseError):
                    raw.call("arm", lease="0123456789abcdef" * 2)
                first.arm()
                with pytest.raises(LeaseError):
                    viewer.play(drive)
                assert viewer.status().state is RigState.ARMED
                first.play(drive)
                first.disarm()
        # the lease was released on close: now the other client may take it
        with open_backend("remote", rig, connect=server.endpoint, client_name="operator-B") as second:
            second.arm()
            assert second.status().health["lease"]["client"] == "operator-B"


def test_telemetry_rate_and_a_stalled_subscriber_never_block_control(rig) -> None:
    drive = faded_sine(rig, 3.0)
    with serving(rig, realtime=True, telemetry_rate=25.0) as server:
        ctx = zmq.Context.instance()
        stalled = ctx.socket(zmq.SUB)   # connected, subscribed, never read
        stalled.setsockopt(zmq.RCVHWM, 1)
        stalled.setsockopt(zmq.RCVBUF, 1024)
        stalled.setsockopt(zmq.SUBSCRIBE, b"")
        stalled.connect(server.telemetry_endpoint)
        with RigClient(server.endpoint) as ctl:
            lease = ctl.call("acquire", {"ttl": 5.0, "client": "t"})["lease"]
            ctl.call("arm", lease=lease)
            up = ctl.call("upload", {"n_samples": drive.n_samples, "sample_rate": drive.sample_rate,
                                     "channels": list(drive.names), "units": ["m"] * 6}, lease=lease)["upload"]
            ctl.call("chunk", {"upload": up, "offset": 0}, arrays=[drive.data], lease=lease)
            sub = TelemetrySubscriber(server.telemetry_endpoint)
            time.sleep(0.3)   # let the SUB connect
            ctl.call("play", {"upload": up}, lease=lease)
            while ctl.call("status")["state"] != "playing":   # the server checks the drive first
                time.sleep(0.01)
            latencies, seqs, times, live = [], [], [], 0
            t0 = time.monotonic()
            while time.monotonic() - t0 < 2.0:
                t1 = time.monotonic()
                status = ctl.call("status", timeout=1.0)
                latencies.append(time.monotonic() - t1)
                assert status["state"] == "playing"
                while (m := sub.receive(0.0)) is not None:
                    seqs.append(m.header["seq"])
                    times.append(m.header["time"])
                    live += m.samples.shape[0]
                    assert m.samples.shape[1] == 6
                time.sleep(0.01)
            sub.close()
        stalled.close()
    rate = (len(seqs) - 1) / (times[-1] - times[0])
    p99 = float(np.percentile(latencies, 99))
    print(f"\ntelemetry {len(seqs)} messages at {rate:.1f} Hz (none lost: "
          f"{seqs[-1] - seqs[0] + 1 == len(seqs)}), live samples {live}; status round trip "
          f"median {1e3 * np.median(latencies):.2f} ms p99 {1e3 * p99:.2f} ms over {len(latencies)}")
    assert rate >= 20.0 and len(seqs) >= 40
    assert live >= 0.8 * 2.0 * 100.0            # ~100 Hz decimated live channels
    assert p99 < 0.1


def test_restarted_server_clients_reconnect_and_resume(rig) -> None:
    # the kernel picks the two ports (a port probed free and bound later could be taken by a
    # test in the other xdist worker meanwhile); the restarted server binds the same two
    backend = open_backend("sim", rig, seed=1)
    server = RigServer(supervised(backend), bind="tcp://127.0.0.1:*").start()
    endpoint, telemetry = server.endpoint, server.telemetry_endpoint
    remote = open_backend("remote", rig, connect=endpoint, timeout=0.5, lease_ttl=0.5)
    remote.open()
    viewer = RigClient(endpoint, timeout=0.5)
    sub = TelemetrySubscriber(telemetry)
    try:
        assert sub.receive(2.0) is not None
        remote.arm()
        assert remote.status().state is RigState.ARMED
        server.stop()
        with pytest.raises(Exception, match="no reply"):
            viewer.call("status")
        while sub.receive(0.05) is not None:   # drain what was published before the stop
            pass
        assert sub.receive(0.3) is None
        server = RigServer(supervised(open_backend("sim", rig, seed=1)), bind=endpoint,
                           telemetry_bind=telemetry).start()
        t0 = time.monotonic()
        assert viewer.call("status")["state"] == "disarmed"       # a fresh rig, read again
        assert sub.receive(2.0) is not None                        # telemetry resumes by itself
        print(f"\nresumed reading {time.monotonic() - t0:.3f} s after the restart")
        assert remote.status().state is RigState.DISARMED          # the remote backend reads too
        time.sleep(0.4)   # the heartbeat finds its lease unknown to the new server
        with pytest.raises(LeaseError, match="lease"):
            remote.arm()
    finally:
        sub.close()
        viewer.close()
        remote.close()
        server.stop()


def test_short_replication_through_remote_matches_in_process(rig) -> None:
    import scipy.signal

    from shakerlab.twr import IdentificationOptions, Replication, StopCriteria

    fs = rig.sample_rate
    n = int(4 * fs)
    t = np.arange(n) / fs
    b, a = scipy.signal.butter(4, [3 / (fs / 2), 12 / (fs / 2)], btype="band")
    x = scipy.signal.filtfilt(b, a, np.random.default_rng(1).standard_normal((n, 6)), axis=0)
    x *= 1e-3 / np.std(x) * np.minimum(1, np.minimum(t, t[-1] - t) / 0.5)[:, None]
    with open_backend("sim", rig, seed=0) as s:   # a reachable target: the rig's own response
        s.arm()
        target = s.play(TimeHistory(x, fs, [Channel(c, "m") for c in rig.drive_names]))

    def replicate(backend):
        rep = Replication(rig, backend, target, space="sensor", band=(2.0, 20.0),
                          identification=IdentificationOptions(period=1024, n_periods=2, settle=0.5),
                          stop=StopCriteria(max_iterations=2))
        rep.identify()
        return list(rep.iterate())

    with supervised(open_backend("sim", rig, seed=4)) as local:
        expected = replicate(local)
    with serving(rig, seed=4) as server, open_backend("remote", rig, connect=server.endpoint) as remote:
        got = replicate(remote)
    assert len(got) == len(expected) == 2
    for e, g in zip(expected, got, strict=True):
        np.testing.assert_array_equal(g.drive.data, e.drive.data)
        np.testing.assert_array_equal(g.response.data, e.response.data)
        np.testing.assert_array_equal(g.indicators.rms_ratio, e.indicators.rms_ratio)
    print("\nreplication through remote, worst true RMS ratio per iteration:",
          [round(r.indicators.worst_rms_ratio, 4) for r in got], "(identical to in-process)")
