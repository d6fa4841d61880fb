"""Virtual devices' physics, clocks and bus: six CiA 408 valve nodes on python-can's
virtual bus (:mod:`.virtual_valves`) and a serial DAQ on a pseudo-terminal
(:mod:`.virtual_daq`), both driven by the simulator's physics (:class:`VirtualPhysics`).

The host backends (:mod:`.canbus`, :mod:`.serialrig`) talk to these exactly as to the
hardware: CANopen frames through ``can.Bus(interface="virtual")`` and DAQ frames through
pyserial on the pty's slave path. Nothing here is reachable from the host except through
those bytes (fault injection hooks aside, which tests use).

Clocks
------
``lockstep``
    rig time advances one I/O sample per SYNC (CAN) or per setpoint the DAQ plays
    (serial); nothing happens between. Heartbeats and deadline monitoring count rig
    time. Fast and deterministic: a lockstep run steps :class:`Simulator` exactly as the
    in-process ``sim`` backend does.
``paced``
    the devices keep their own wall clock at the rig's rate and the physics runs on it:
    the DAQ samples and plays its FIFO on it (serial); the valves latch the bus
    setpoints on each SYNC and the DAQ samples on each SYNC (can), so a SYNC the host
    sends late holds the previous setpoint longer, as on a real rig. When the SYNC stops,
    the valves' deadline monitoring takes them to FAULT_HOLD and the stop trajectory
    brings the legs home.

Sampling convention: response ``k`` is the state at the end of the period setpoint ``k``
was applied in. Paced (and on hardware), the DAQ frame triggered by SYNC ``k + 1``
carries it; lockstep, where nothing happens between SYNCs, the frame of SYNC ``k``
already does (the sample is taken after the step).

Physics (:class:`VirtualPhysics`) is one :class:`~shakerlab.simulator.Simulator` stepped
one sample at a time (bit-identical to block stepping). Valve states map onto it as
follows: a node in HOLD, FAULT_HOLD or ACTIVE closes its position loop on its demand
value (the bus setpoint in ACTIVE, the stop trajectory then the hold setpoint in the
HOLD states); the spools are closed (``set_valves_active(False)``) when no node has a
closed loop; a DISABLED node among closed-loop ones keeps its last demand (the
simulator has one valve-enable for all six legs).
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from shakerlab.rig import Rig

FloatArray = NDArray[np.float64]

LOCKSTEP = "lockstep"
PACED = "paced"
CLOCKS = (LOCKSTEP, PACED)

#: s a device holds home after a ramp before it reports the ramp done
SETTLE_TIME = 0.3

#: periods a paced device may fall behind its clock before rig time pauses instead of catching up
STALL_RESYNC = 4

#: paced: SYNC-latched setpoints a valve keeps for its next clock periods (older ones are dropped)
LATCH_DEPTH = 4

#: transport resolution of the virtual DAQ's inputs relative to the rig's ADC (a 24-bit
#: converter for a 16-bit sensor chain: values on the ADC grid pass exactly)
DAQ_EXTRA_BITS = 8

#: the EDS (CiA 306) of the virtual valve node, shipped with the rigs
VALVE_EDS = Path(__file__).resolve().parent.parent / "rigs" / "valves" / "shakerlab-valve.eds"

#: COB-IDs a virtual node accepts an RPDO on (both profiles' setpoint frames, shared or per
#: node, and their control words); which of them a node uses is what the host configured
RPDO_COB_IDS = tuple(range(0x210, 0x217))


@functools.cache
def _can_bus_class() -> type:
    from can.interfaces.virtual import VirtualBus

    class _VirtualCanBus(VirtualBus):
        """python-can's virtual bus with a shallow per-receiver copy of each frame.

        python-can deep-copies every frame for every receiver (24 us here, 2.6 us for a
        new :class:`can.Message`); at 800 Hz with six cyclic frames per cycle, plus the
        TPDOs, the deep copies alone took a tenth of the one core (GIL) the whole virtual
        rig -- host, six valves, physics, DAQ -- runs on.
        """

        def send(self, msg: Any, timeout: float | None = None) -> None:
            import can

            self._check_if_open()
            timestamp = msg.timestamp if self.preserve_timestamps else time.time()
            data = bytes(msg.data)
            failed = False
            for q in self.channel:
                if q is self.queue and not self.receive_own_messages:
                    continue
                copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                                   is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                   is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=data,
                                   channel=self.channel_id, is_rx=q is not self.queue, check=False)
                try:
                    q.put(copy, block=True, timeout=timeout)
                except Exception:  # noqa: BLE001 - queue.Full
                    failed = True
            if failed:
                raise can.CanOperationError("Could not send message to one or more recipients")

    return _VirtualCanBus


def VirtualCanBus(**kwargs: Any) -> Any:  # noqa: N802 - a class factory, used like a class
    """A python-can virtual bus (``channel=...``) for the virtual devices and the host talking to them."""
    return _can_bus_class()(**kwargs)


def send_frame(network: Any, cob_id: int, data: bytes) -> None:
    """Put one CAN 2.0A data frame on a connected :class:`canopen.Network`'s bus.

    What ``network.send_message`` does for the cyclic frames, without its per-frame
    argument validation (the layout built the frame) and notifier check (the streams
    check the notifier themselves).
    """
    import can

    msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False, check=False)
    with network.send_lock:
        network.bus.send(msg)


def run_paced(stop: threading.Event, physics: VirtualPhysics, tick: Callable[[], None]) -> None:
    """A virtual device's own clock: ``tick()`` under ``physics.lock`` once per sample period
    of ``physics``, on absolute deadlines, until ``stop`` is set.

    Sleeps, never spins (a spinning thread holds the GIL from every other one). When the
    simulation falls more than :data:`STALL_RESYNC` periods behind (a real device would
    not), rig time pauses with it instead of bursting through the missed samples.
    """
    from shakerlab.drivers.streaming import realtime_priority

    realtime_priority(20)       # the devices' own clock: above the host's transmitter
    period = 1.0 / physics.sample_rate
    nxt = time.monotonic()
    while not stop.is_set():
        now = time.monotonic()
        if now < nxt:
            time.sleep(nxt - now)
            continue
        with physics.lock:
            tick()
        nxt += period
        if time.monotonic() - nxt > STALL_RESYNC * period:
            nxt = time.monotonic() + period


def check_clock(clock: str) -> str:
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
    return clock


def adc_lsb(rig: Rig) -> float:
    """m/s^2 per count of the rig's accelerometer chain (``2 range / 2**adc_bits``)."""
    return 2.0 * rig.sensors.range / 2.0 ** rig.sensors.adc_bits


class VirtualPhysics:
    """The simulated rig behind the virtual devices, one I/O sample at a time.

    Args:
        rig: rig definition.
        payload, seed: passed to :class:`~shakerlab.simulator.Simulator`.
        simulator: an existing simulator to drive instead (same duck type).

    Attributes:
        samples: rig time in samples since construction.
        peak_position, peak_velocity: ``(6,)`` running maxima of ``|leg position|`` (m)
            and ``|leg velocity|`` (m/s) at the sample instants, since :meth:`reset_peaks`.
        trace: when not None, a list that gets ``(leg positions (6,), velocities (6,))``
            after every sample.
    """

    def __init__(self, rig: Rig, *, payload: str | None = None, seed: int = 0,
                 simulator: Any | None = None) -> None:
        if simulator is None:
            from shakerlab.simulator import Simulator

            simulator = Simulator(rig, payload=payload, seed=seed)
        self.rig = rig
        self.sim = simulator
        self.lock = threading.RLock()
        self.sample_rate = float(rig.sample_rate)
        self.n_response = int(simulator.n_response)
        self.samples = 0
        self.peak_position = np.zeros(6)
        self.peak_velocity = np.zeros(6)
        self.trace: list[tuple[FloatArray, FloatArray]] | None = None
        self._valves_active = True
        self._pos = np.asarray(simulator.leg_positions, dtype=float)

    @property
    def time(self) -> float:
        """s of rig time."""
        return self.samples / self.sample_rate

    def reset(self) -> None:
        with self.lock:
            self.sim.reset()
            self.sim.set_valves_active(False)
            self._valves_active = False
            self._pos = np.asarray(self.sim.leg_positions, dtype=float)

    def set_valves_active(self, active: bool) -> None:
        if active != self._valves_active:
            self.sim.set_valves_active(active)
            self._valves_active = active

    def reset_peaks(self) -> None:
        self.peak_position[:] = 0.0
        self.peak_velocity[:] = 0.0

    def step(self, setpoints: FloatArray) -> FloatArray:
        """Apply ``(6,)`` setpoints (m) for one sample; returns the ``(n_response,)`` response."""
        out = self.sim.step(np.asarray(setpoints, dtype=float).reshape(1, 6))
        pos = self._pos = self.sim.leg_positions
        vel = self.sim.leg_velocities
        np.maximum(self.peak_position, np.abs(pos), out=self.peak_position)
        np.maximum(self.peak_velocity, np.abs(vel), out=self.peak_velocity)
        if self.trace is not None:
            self.trace.append((pos, vel))
        self.samples += 1
        return out[0, :self.n_response]

    @property
    def leg_positions(self) -> FloatArray:
        """``(6,)`` m, the legs at the last sample (kept from :meth:`step`: the kinematics once a sample)."""
        return np.array(self._pos, dtype=float)
