"""A short TWR replication run on two backends with one identified model: the comparison the
driver tests make between a protocol stack and the in-process simulator."""

from __future__ import annotations

from typing import Any

import numpy as np

from shakerlab.signals import Channel, TimeHistory


def reachable_target(rig: Any, seed: int, seconds: float = 2.0) -> TimeHistory:
    """The simulated rig's own response to 3-12 Hz band-limited leg motion (1 mm RMS, faded)."""
    import scipy.signal

    from shakerlab.drivers import open_backend

    fs = rig.sample_rate
    n = int(seconds * fs)
    t = np.arange(n) / fs
    b, a = scipy.signal.butter(4, [3 / (fs / 2), 12 / (fs / 2)], btype="band")
    x = scipy.signal.filtfilt(b, a, np.random.default_rng(seed).standard_normal((n, 6)), axis=0)
    x *= 1e-3 / np.std(x) * np.minimum(1, np.minimum(t, t[-1] - t) / 0.3)[:, None]
    with open_backend("sim", rig, seed=0) as s:
        s.arm()
        return s.play(TimeHistory(x, fs, [Channel(c, "m") for c in rig.drive_names]))


def short_replication(rig: Any, backend: Any, target: TimeHistory) -> Any:
    """Sensor-space TWR, 2-20 Hz, a short identification, two iterations."""
    from shakerlab.twr import IdentificationOptions, Replication, StopCriteria

    return Replication(rig, backend, target, space="sensor", band=(2.0, 20.0), pad=1.6, fade=0.3,
                       identification=IdentificationOptions(period=1024, n_periods=2, settle=0.25, fade=0.25),
                       stop=StopCriteria(max_iterations=2))


def on_sim_and(rig: Any, target: TimeHistory, backend: Any) -> tuple[list[Any], list[Any], dict[str, Any]]:
    """Iterations on the simulator (which identifies the model) and on the open ``backend``
    (which uses that model): ``(expected, got, backend health)``."""
    from shakerlab.drivers import open_backend

    with open_backend("sim", rig, seed=4, supervised=True) as local:
        rep = short_replication(rig, local, target)
        ident = rep.identify()
        expected = list(rep.iterate())
    rep = short_replication(rig, backend, target)
    rep.use_model(ident)
    got = list(rep.iterate())
    return expected, got, backend.status().health
