"""Loopback figures of the rig server (``shakerlab bench --only server``)."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from shakerlab.drivers.server import RigServer, supervised


def bench_server(*, quick: bool = True) -> dict[str, Any]:
    """Loopback figures of a ``sim``-backed server: request latency, transfer, telemetry rate.

    Returns bench rows (:mod:`shakerlab.cli.bench`): ``drive_seconds``; ``remote_play_s`` /
    ``local_play_s`` (wall time of one unpaced play of that drive through ``remote`` and in
    process) and ``remote_overhead`` (their ratio); ``transfer_mb_s`` (drive upload plus
    response fetch, MB of float64 payload per s of the remote play);
    ``status_rtt_median_ms`` / ``status_rtt_p99_ms`` (round trips of ``status`` while a
    paced play runs) and ``telemetry_rate_hz`` (messages received per s meanwhile, against
    the server's configured rate).
    """
    from shakerlab.drivers import open_backend
    from shakerlab.drivers.remote import RemoteBackend, RigClient, TelemetrySubscriber
    from shakerlab.rig import load
    from shakerlab.signals import Channel, TimeHistory

    rig = load()
    fs = rig.sample_rate

    def faded(seconds: float) -> TimeHistory:
        t = np.arange(int(seconds * fs)) / fs
        x = 0.005 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(2 * np.pi * 1.5 * t)
        return TimeHistory(np.tile(x[:, None], 6), fs, [Channel(n, "m") for n in rig.drive_names])

    seconds = 20.0 if quick else 120.0
    drive = faded(seconds)
    with supervised(open_backend("sim", rig, seed=0)) as local:
        local.arm()
        local.play(faded(0.5))  # compile / load the model's kernels first
        t0 = time.perf_counter()
        local.play(drive)
        local_s = time.perf_counter() - t0
    out: dict[str, Any] = {"drive_seconds": seconds, "local_play_s": local_s}
    with RigServer(supervised(open_backend("sim", rig, seed=0)), bind="tcp://127.0.0.1:*") as server, \
            RemoteBackend(rig, connect=server.endpoint) as remote:
        remote.arm()
        remote.play(faded(0.5))  # the same warm-up as the local play's
        t0 = time.perf_counter()
        remote.play(drive)
        out["remote_play_s"] = time.perf_counter() - t0
        payload = drive.data.nbytes + drive.n_samples * server.n_response * 8
        out["transfer_mb_s"] = payload / 1e6 / out["remote_play_s"]
    paced = faded(3.0)
    with RigServer(supervised(open_backend("sim", rig, seed=0)), bind="tcp://127.0.0.1:*",
                   realtime=True) as server, RemoteBackend(rig, connect=server.endpoint) as remote, \
            RigClient(server.endpoint) as probe, TelemetrySubscriber(server.telemetry_endpoint) as sub:
        remote.arm()
        done = threading.Event()

        def play() -> None:
            try:
                remote.play(paced)
            finally:
                done.set()

        worker = threading.Thread(target=play)
        worker.start()
        rtt: list[float] = []
        count = 0
        time.sleep(0.3)
        while sub.receive(0.0) is not None:  # what queued before the measurement
            pass
        t0 = time.perf_counter()
        while not done.is_set():
            t1 = time.perf_counter()
            probe.call("status")
            rtt.append(time.perf_counter() - t1)
            while sub.receive(0.0) is not None:
                count += 1
            time.sleep(0.005)
        elapsed = time.perf_counter() - t0
        worker.join()
        rate = server.telemetry_rate
    rate_seen = count / elapsed
    return {
        "drive_seconds": {"value": seconds, "unit": "s"},
        "local_play_s": {"value": out["local_play_s"], "unit": "s"},
        "remote_play_s": {"value": out["remote_play_s"], "unit": "s"},
        "remote_overhead": {"value": out["remote_play_s"] / out["local_play_s"], "unit": "x"},
        "transfer_mb_s": {"value": out["transfer_mb_s"], "unit": "MB/s"},
        "status_rtt_median_ms": {"value": 1e3 * float(np.median(rtt)), "unit": "ms"},
        "status_rtt_p99_ms": {"value": 1e3 * float(np.percentile(rtt, 99)), "unit": "ms"},
        "telemetry_rate_hz": {"value": rate_seen, "unit": "Hz", "goal": f">= 0.9 x {rate:g}",
                              "ok": rate_seen >= 0.9 * rate},
    }
