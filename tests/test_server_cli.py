"""``shakerlab serve`` and ``shakerlab monitor`` as separate processes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from shakerlab.drivers import open_backend
from shakerlab.rig import load
from shakerlab.signals import Channel, TimeHistory


def test_serve_monitor_and_remote_play(tmp_path) -> None:
    info_path = tmp_path / "serve.json"
    serve = subprocess.Popen(
        [sys.executable, "-m", "shakerlab", "serve", "--backend", "sim", "--seed", "2", "--realtime",
         "--bind", "tcp://127.0.0.1:*", "--json", str(info_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    monitor: subprocess.Popen[str] | None = None
    try:
        deadline = time.monotonic() + 60
        while not info_path.exists():
            assert serve.poll() is None, serve.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        info = json.loads(info_path.read_text())
        assert info["backend"] == "sim" and info["curve"] is False
        monitor = subprocess.Popen(
            [sys.executable, "-m", "shakerlab", "monitor", "--connect", info["endpoint"],
             "--interval", "0.2", "--json", str(tmp_path / "monitor.json")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # play only once the monitor prints telemetry (its start-up time varies with the machine's load)
        watchdog = threading.Timer(60, monitor.kill)
        watchdog.start()
        assert monitor.stdout is not None
        head = [monitor.stdout.readline() for _ in range(2)]
        watchdog.cancel()
        assert head[0].startswith("shakerlab monitor:") and " #" in head[1], head
        rig = load()
        fs = rig.sample_rate
        t = np.arange(int(1.5 * fs)) / fs
        x = 0.01 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(2 * np.pi * 2 * t)
        drive = TimeHistory(np.tile(x[:, None], 6), fs, [Channel(n, "m") for n in rig.drive_names])
        with open_backend("remote", rig, connect=info["endpoint"], client_name="cli-test") as r:
            t_arm = time.monotonic()
            r.arm()
            t_play = time.monotonic()
            response = r.play(drive)
            t_end = time.monotonic()
            r.disarm()
        # SIGTERM, not SIGINT: a shell without job control starts background commands with SIGINT
        # ignored, and Python then installs no Ctrl-C handler (the watch would not end)
        monitor.send_signal(signal.SIGTERM)   # ends the watch; the summary is written
        out, err = monitor.communicate(timeout=30)
        print(f"\narm {t_play - t_arm:.2f} s, play {t_end - t_play:.2f} s\n{out}")
        assert monitor.returncode == 0, err
        summary = json.loads((tmp_path / "monitor.json").read_text())
        serve.send_signal(signal.SIGTERM)
        s_out, s_err = serve.communicate(timeout=30)
    finally:
        serve.kill()
        if monitor is not None:
            monitor.kill()      # a failed test leaves no monitor behind
    assert serve.returncode == 0, s_err
    assert "commands on tcp://127.0.0.1:" in s_out
    assert response.n_samples == drive.n_samples and np.std(response.column("z1")) > 0.1
    print(f"\nmonitor: {summary['messages']} messages at {summary['rate']:.1f} Hz, states {summary['states']}")
    assert summary["rate"] >= 20.0
    assert "playing" in summary["states"] and summary["gaps"] == 0
    assert "lease: cli-test" in out and "playing" in out
    lines = [ln for ln in out.splitlines() if " legs [mm]: " in ln]
    assert len(lines) >= 5


def test_monitor_without_server_fails_in_one_line() -> None:
    r = subprocess.run([sys.executable, "-m", "shakerlab", "monitor", "--connect", "tcp://127.0.0.1:9",
                        "--timeout", "0.5"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "no reply to 'hello' within 0.5 s" in r.stderr


def test_open_backend_remote_unknown_server_is_a_timeout() -> None:
    rig = load()
    import pytest

    from shakerlab.drivers import RigTimeoutError

    with pytest.raises(RigTimeoutError, match="is the server running"):
        open_backend("remote", rig, connect="tcp://127.0.0.1:9", timeout=0.3).open()
