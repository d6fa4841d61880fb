"""``bench_drivers``: paced streaming through the real protocol stacks against virtual devices.

A band-limited random drive (1-15 Hz, 1 mm RMS per leg, generated block by block so
a 10-minute stream needs no 10-minute array) is streamed at the rig's 800 Hz through
the supervised ``can --virtual`` backend on the wall clock (paced) with the rig file's
valve profile (the CiA 408 standard objects, INT32), more briefly with the 16-bit
``shakerlab16`` profile, and through ``serial --virtual``. Reported: samples streamed,
lost / interpolated samples and underruns (goal 0), cycle-transmitter lateness (jitter;
p50, p99, max), the DAQ's device-clock jitter, the CAN bus load of each profile measured
from the frames exchanged (goal <= 70 %) next to the design figure of
:func:`shakerlab.drivers.cia408.bus_load`, and the lockstep throughput (samples per
second of wall time) that the tests rely on.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def random_drive_blocks(rig: Any, seconds: float, *, block: float = 0.1, rms: float = 1e-3,
                        band: tuple[float, float] = (1.0, 15.0), seed: int = 0,
                        fade: float = 1.0) -> Iterator[FloatArray]:
    """Blocks ``(k, 6)`` (m) of band-limited Gaussian leg motion, faded in and out, ``seconds`` long."""
    import scipy.signal

    fs = float(rig.sample_rate)
    n_total = int(round(seconds * fs))
    k = max(1, int(round(block * fs)))
    sos = scipy.signal.butter(4, band, btype="band", fs=fs, output="sos")
    zi = np.zeros((sos.shape[0], 2, 6))
    rng = np.random.default_rng(seed)
    # the filter's output RMS for unit white input, to scale to `rms`
    _, h = scipy.signal.sosfreqz(sos, worN=4096, fs=fs)
    gain = float(np.sqrt(np.mean(np.abs(h) ** 2)))
    n_fade = int(round(fade * fs))
    done = 0
    while done < n_total:
        m = min(k, n_total - done)
        y, zi = scipy.signal.sosfilt(sos, rng.standard_normal((m, 6)), axis=0, zi=zi)
        idx = np.arange(done, done + m)
        w = np.clip(np.minimum(idx, n_total - 1 - idx) / max(n_fade, 1), 0.0, 1.0)
        w = 0.5 - 0.5 * np.cos(np.pi * w)
        yield y * (rms / gain) * w[:, None]
        done += m


def _stream(backend: Any, rig: Any, seconds: float) -> dict[str, Any]:
    """Stream ``seconds`` of drive. A fault (e.g. a host stall beyond the valves' deadline)
    is recorded, the rig re-armed and the rest streamed, so that every fault is counted."""
    from shakerlab.drivers import RigInterfaceError

    fs = float(rig.sample_rate)
    n = 0
    faults: list[str] = []
    t0 = time.monotonic()
    left = seconds
    while left > 0.5 and len(faults) < 20:
        done = 0
        try:
            for resp in backend.stream(random_drive_blocks(rig, left, seed=len(faults))):
                done += resp.shape[0]
            n += done
            break
        except RigInterfaceError as exc:
            n += done
            left -= done / fs
            faults.append(f"after {n} samples: {exc}")
            backend.disarm()
            backend.arm()
    return {"samples": n, "wall": time.monotonic() - t0, "faults": faults}


def bench_drivers(*, quick: bool = False) -> dict[str, Any]:
    """Paced 800 Hz streams through virtual CAN (10 min; 20 s with ``quick``) and virtual serial."""
    from shakerlab.drivers import cia408 as c4
    from shakerlab.drivers import open_backend
    from shakerlab.drivers.canbus import CanRig
    from shakerlab.drivers.supervisor import SupervisedRig
    from shakerlab.rig import load

    rig = load()
    fs = float(rig.sample_rate)
    can_seconds = 20.0 if quick else 600.0
    can16_seconds = 10.0 if quick else 60.0
    serial_seconds = 10.0 if quick else 60.0
    out: dict[str, Any] = {}
    out["can_valve_profile"] = {"value": rig.hardware.valve_profile}

    with open_backend("can", rig, virtual=True, clock="paced", seed=0) as r:
        r.arm()
        s = _stream(r, rig, can_seconds)
        h = r.status().health
        assert isinstance(r, SupervisedRig) and isinstance(r.inner, CanRig)  # open_backend's "can"
        bus = r.inner.bus_load()
        jit = h.get("jitter", {})
        stream = h.get("stream", {})
        daq = h.get("daq", {})
        r.disarm()
    expected = int(round(can_seconds * fs))
    out["can_stream_seconds"] = {"value": can_seconds, "unit": "s"}
    out["can_samples"] = {"value": s["samples"], "goal": expected, "ok": s["samples"] == expected}
    out["can_deadline_faults"] = {"value": len(s["faults"]), "goal": 0, "ok": not s["faults"],
                                  "detail": s["faults"][:3]}
    lost = int(daq.get("lost_samples", 0)) + int(stream.get("interpolated_samples", 0))
    out["can_lost_samples"] = {"value": lost, "goal": 0, "ok": lost == 0}
    out["can_corrupt_frames"] = {"value": int(daq.get("corrupt_frames", 0)), "goal": 0,
                                 "ok": daq.get("corrupt_frames", 0) == 0}
    out["can_underruns"] = {"value": int(h.get("underruns", 0)), "goal": 0, "ok": h.get("underruns", 0) == 0}
    out["can_realtime_factor"] = {"value": s["wall"] / can_seconds, "unit": "wall s / rig s", "goal": "~1"}
    for key in ("p50_us", "p99_us", "p999_us", "max_us"):
        if key in jit:
            out[f"can_tx_jitter_{key[:-3]}"] = {"value": jit[key], "unit": "us"}
    out["can_late_cycles"] = {"value": int(jit.get("late_cycles", 0)), "unit": "cycles > 1 period late"}
    out["can_bus_load_measured"] = {"value": bus["load"], "unit": "of 1 Mbit/s (wall time)", "goal": "<= 0.70",
                                    "ok": bus["load"] <= 0.70}
    out["can_bus_load_measured_at_rate"] = {"value": bus["load_at_rate"], "unit": "of 1 Mbit/s (cycles / 800 Hz)",
                                            "goal": "<= 0.70", "ok": bus["load_at_rate"] <= 0.70}
    layout = c4.PdoLayout(c4.PROFILES[rig.hardware.valve_profile])
    design = c4.bus_load(layout, rate=fs, bitrate=1e6)
    nominal = c4.bus_load(layout, rate=fs, bitrate=1e6, worst_case=False)
    out["can_bus_load_design_worst"] = {"value": design["load"], "goal": "<= 0.70", "ok": design["load"] <= 0.70}
    out["can_bus_load_design_nominal"] = {"value": nominal["load"]}

    # the 16-bit manufacturer-specific interface, beside it
    with open_backend("can", rig, virtual=True, clock="paced", seed=0, valve_profile="shakerlab16") as r:
        r.arm()
        s = _stream(r, rig, can16_seconds)
        h = r.status().health
        assert isinstance(r, SupervisedRig) and isinstance(r.inner, CanRig)
        bus = r.inner.bus_load()
        r.disarm()
    lost = int(h.get("daq", {}).get("lost_samples", 0)) + int(h.get("stream", {}).get("interpolated_samples", 0))
    expected16 = int(round(can16_seconds * fs))
    out["can16_samples"] = {"value": s["samples"], "goal": expected16, "ok": s["samples"] == expected16}
    out["can16_lost_samples"] = {"value": lost, "goal": 0, "ok": lost == 0}
    out["can16_bus_load_measured"] = {"value": bus["load"], "unit": "of 1 Mbit/s (wall time)", "goal": "<= 0.70",
                                      "ok": bus["load"] <= 0.70}
    out["can16_bus_load_measured_at_rate"] = {"value": bus["load_at_rate"], "unit": "of 1 Mbit/s (cycles / 800 Hz)",
                                              "goal": "<= 0.70", "ok": bus["load_at_rate"] <= 0.70}
    out["can16_realtime_factor"] = {"value": s["wall"] / can16_seconds, "unit": "wall s / rig s", "goal": "~1"}
    out["can16_bus_load_design_worst"] = {"value": c4.bus_load(c4.PdoLayout(c4.SHAKERLAB16), rate=fs,
                                                               bitrate=1e6)["load"]}

    with open_backend("serial", rig, virtual=True, clock="paced", seed=0) as r:
        r.arm()
        s = _stream(r, rig, serial_seconds)
        h = r.status().health
        r.disarm()
    expected = int(round(serial_seconds * fs))
    daq = h.get("daq", {})
    lost = int(daq.get("lost_samples", 0)) + int(h.get("stream", {}).get("interpolated_samples", 0))
    out["serial_stream_seconds"] = {"value": serial_seconds, "unit": "s"}
    out["serial_samples"] = {"value": s["samples"], "goal": expected, "ok": s["samples"] == expected}
    out["serial_faults"] = {"value": len(s["faults"]), "goal": 0, "ok": not s["faults"], "detail": s["faults"][:3]}
    out["serial_lost_samples"] = {"value": lost, "goal": 0, "ok": lost == 0}
    dj = h.get("device_clock_jitter", {})
    for key in ("p50_us", "p99_us", "max_us"):
        if key in dj:
            out[f"serial_device_clock_jitter_{key[:-3]}"] = {"value": dj[key], "unit": "us"}

    # lockstep throughput (what the tests run at)
    with open_backend("can", rig, virtual=True, clock="lockstep", seed=0) as r:
        r.arm()
        s = _stream(r, rig, 4.0)
        r.disarm()
    out["can_lockstep_rate"] = {"value": s["samples"] / s["wall"], "unit": "samples/s"}
    return out
