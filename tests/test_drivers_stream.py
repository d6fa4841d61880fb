"""A long block-wise stream through the CAN stack (lockstep): zero loss, exact, bus load.

The paced 10-minute run is ``shakerlab bench`` (:func:`shakerlab.drivers.bench.bench_drivers`);
this is its lockstep equivalent at a test's length.
"""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.drivers import cia408 as c4
from shakerlab.drivers import open_backend
from shakerlab.drivers.bench import random_drive_blocks


def test_long_lockstep_stream_is_exact_and_lossless(rig) -> None:  # type: ignore[no-untyped-def]
    seconds = 10.0
    # on the simulated controllers' setpoint grid, which the CiA 408 INT32 nm setpoints carry exactly
    lsb = rig.cylinder.stroke / 2.0 ** rig.controller.setpoint_bits
    blocks = [np.round(b / lsb) * lsb for b in random_drive_blocks(rig, seconds, block=0.1, seed=3)]
    with open_backend("sim", rig, seed=4, supervised=True) as s:
        s.arm()
        ref = np.vstack(list(s.stream(blocks)))
    with open_backend("can", rig, virtual=True, seed=4) as r:
        r.arm()
        got = np.vstack(list(r.stream(blocks)))
        health = r.status().health
        load = r.inner.bus_load()
        r.disarm()
    n = int(seconds * rig.sample_rate)
    assert got.shape == ref.shape == (n, len(rig.response_names))
    np.testing.assert_array_equal(got, ref)
    assert health["daq"]["lost_samples"] == 0 and health["daq"]["corrupt_frames"] == 0
    assert health["daq"]["duplicate_frames"] == 0 and health["stream"]["interpolated_samples"] == 0
    assert health["underruns"] == 0
    design = c4.bus_load(c4.PdoLayout(c4.CIA408), rate=rig.sample_rate, bitrate=1e6)
    # every cyclic frame exchanged, counted at its worst-case length: the design figure
    assert load["load"] <= 0.70
    assert load["load"] == pytest.approx(design["load"], rel=0.02)
    print(f"\n{n} samples lockstep over virtual CAN: 0 lost, identical to sim; bus load measured "
          f"{load['load']:.1%} ({load['frames']} frames), design {design['load']:.1%}")
