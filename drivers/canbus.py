"""The ``can`` backend: six CiA 408 valve nodes on CANopen, accelerometers from the serial DAQ.

Transport: python-can (``can.Bus``) and the ``canopen`` package for NMT, SDO, EMCY and
heartbeat reception; the cyclic PDOs are packed by :mod:`.cia408` (their layout is
documented there) and sent on the bus directly. Meaning: :mod:`.cia408`. The nodes'
EDS, SDO configuration, device checks and probe: :mod:`.canconfig`.

Bus settings follow python-can's configuration conventions: explicit ``interface``,
``channel``, ``bitrate`` arguments first, then python-can's own configuration
(``can.rc``, the ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` environment
variables, ``~/.canrc`` / ``~/.can`` / ``/etc/can.conf``), then the rig file's
``[hardware]`` values. The DAQ port is ``daq_port`` (a device path or pyserial URL) or
the rig file's ``hardware.daq_port``.

Sequence
--------
open
    read each node's EDS (rig file ``valve_eds``) and check it has the objects of the
    valve profile (``valve_profile``) with the types the host uses, and that the PDO
    layout this EDS allows fits the bus at the rig's rate (:func:`.cia408.max_rate`);
    connect; wait for each node's boot-up / heartbeat; SDO-check the device type (CiA
    408), the identity against the EDS and every needed object on the device itself
    (present, of the EDS's size); read the position scaling (unit, prefix) of the
    standard profile; SDO-configure heartbeat (0x1017), SYNC counter (0x1019), RPDO1
    (setpoint frame, dummy-mapped slot, synchronous, deadline = ``rpdo_timeout``, 40 ms),
    RPDO2 (broadcast control word), TPDO1 (status, actual every 2nd SYNC, staggered),
    device mode 1 (bus), control mode 9 (axis position), hold setpoint 0 (home), the
    stop-trajectory limits where the EDS has them; NMT start; control word DISABLED.
    Every refusal is one line naming the node, the object and the mismatch. The DAQ is
    asked for its channels and resolution.
arm
    control word HOLD, then ACTIVE (each checked by SDO reading 0x6041); DAQ START on
    the external (SYNC) trigger; paced: the cycle transmitter starts (SYNC + setpoints
    every period from now on, home while idle).
stream
    rows go through :class:`~shakerlab.drivers.streaming.CycleTransmitter`; response
    sample k is the DAQ frame triggered by the SYNC of the cycle that carried setpoint k.
    Checked continuously: EMCY, heartbeats (consumer time ``heartbeat_timeout``), TPDO
    status (fault states, limit bit), DAQ corrupt/lost frames (``daq_error_limit``),
    transmitter underrun. Any of them: the stream raises, the rig is ramped home.
abort / e-stop
    abort: a host ramp home (velocity and acceleration limited), then HOLD. E-stop: the
    broadcast control word HOLD at once; each valve runs its stop trajectory to its hold
    setpoint (home) itself.
watchdog
    if the host stops sending, each node's RPDO deadline (``rpdo_timeout``, 40 ms) takes
    it to FAULT_HOLD and its stop trajectory to home -- no host involvement.

Lockstep (virtual only): rig time advances one sample per cycle the host sends, so the
host's timeouts (heartbeat consumer, settle) count cycles, not seconds.
"""

from __future__ import annotations

import itertools
import struct
import threading
import time
import uuid
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers import canconfig
from shakerlab.drivers import cia408 as c4
from shakerlab.drivers.base import RigInterface, RigState
from shakerlab.drivers.canconfig import NodeView
from shakerlab.drivers.daq import Clock, DaqClient
from shakerlab.drivers.errors import (
    EmergencyStopError,
    RigFaultError,
    RigInterfaceError,
    RigTimeoutError,
)
from shakerlab.drivers.streaming import CycleTransmitter, thread_boost
from shakerlab.drivers.virtual import LOCKSTEP, PACED, check_clock, send_frame

if TYPE_CHECKING:
    from collections.abc import Iterator

    from shakerlab.rig import Rig

FloatArray = NDArray[np.float64]

EMCY_MEANING = {
    c4.EMCY_HEARTBEAT: "heartbeat / life-guard error",
    c4.EMCY_RPDO_TIMEOUT: "RPDO timeout (no setpoint in time)",
    c4.EMCY_FOLLOWING_ERROR: "following error (position control deviation)",
    0x8200: "PDO configuration error",
}
_channel_ids = itertools.count(1)


def bus_config(rig: Rig, *, interface: str | None = None, channel: Any = None,
               bitrate: int | None = None) -> dict[str, Any]:
    """python-can bus settings: arguments, then python-can's configuration, then the rig file."""
    import can

    given = {k: v for k, v in {"interface": interface, "channel": channel, "bitrate": bitrate}.items()
             if v is not None}
    hw = rig.hardware
    try:
        cfg = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as exc:
        if "interface" in given or '"None"' not in str(exc):
            raise RigInterfaceError(f"CAN configuration: {exc}") from None
        # no interface in the arguments, the environment or a config file: the rig file's
        try:
            cfg = dict(can.util.load_config(config={**given, "interface": hw.can_interface}))
        except can.CanInterfaceNotImplementedError as exc2:
            raise RigInterfaceError(f"{rig.source}: hardware.can_interface: {exc2}") from None
    if not cfg.get("interface"):
        cfg["interface"] = hw.can_interface
    if cfg.get("channel") is None:
        cfg["channel"] = hw.can_channel
    if not cfg.get("bitrate"):
        cfg["bitrate"] = hw.can_bitrate
    return cfg


class CanRig(RigInterface):
    """Valves on CANopen (CiA 408), accelerometers from the serial DAQ.

    Args:
        rig: rig definition; ``rig.hardware`` gives node ids, bus and DAQ defaults.
        interface, channel, bitrate: python-can bus settings (see :func:`bus_config`).
        daq_port, daq_baudrate: the DAQ's serial port (device or pyserial URL) and baud rate.
        virtual: run against :mod:`.virtual` devices on the simulator instead of hardware.
        clock: ``"lockstep"`` or ``"paced"`` (virtual only; hardware is always paced).
        payload, seed: simulator options (virtual only).
        buffer_ahead: s of setpoints queued before playing starts (paced).
        heartbeat_period, heartbeat_timeout: s, node heartbeat producer time and the host's
            consumer time.
        rpdo_timeout: s, the nodes' setpoint deadline (their watchdog).
        daq_error_limit: corrupt + lost + duplicated DAQ frames tolerated per stream.
        window: lockstep cycles in flight before waiting for responses.
        settle_time: s the rig is left to settle at home after a stop.
        valve_profile: ``"cia408"`` or ``"shakerlab16"`` (default: the rig file's).
        valve_eds: EDS path(s) of the nodes, one for all or six (default: the rig file's;
            virtual: the virtual valve's own when the rig file names none).
        sdo_timeout: s an SDO request may wait for its response (canopen's default is 0.3 s).
        valve_network: virtual only: the factory of the valve devices, called like
            :class:`~.virtual_valves.VirtualValveNetwork` (tests plug an independent emulation in).
    """

    name = "can"

    def __init__(self, rig: Rig, *, interface: str | None = None, channel: Any = None,
                 bitrate: int | None = None, daq_port: str | None = None, daq_baudrate: int | None = None,
                 virtual: bool = False, clock: str = LOCKSTEP, payload: str | None = None, seed: int = 0,
                 buffer_ahead: float = 0.25, heartbeat_period: float = 0.1, heartbeat_timeout: float = 0.35,
                 rpdo_timeout: float = 0.04, daq_error_limit: int = 10, window: int = 32,
                 settle_timeout: float = 10.0, settle_time: float = 0.3,
                 node_ids: list[int] | None = None, valve_profile: str | None = None,
                 valve_eds: Any = None, sdo_timeout: float = 1.0, valve_network: Any = None) -> None:
        super().__init__(rig)
        self.virtual = bool(virtual)
        self.clock = check_clock(clock) if self.virtual else PACED
        if not self.virtual and clock != LOCKSTEP and clock != PACED:
            check_clock(clock)
        self.payload = payload
        self.seed = int(seed)
        if self.virtual:
            self.bus_settings: dict[str, Any] = {"interface": "virtual", "channel": f"shakerlab-can-{next(_channel_ids)}-"
                                 f"{uuid.uuid4().hex[:8]}", "bitrate": int(bitrate or rig.hardware.can_bitrate)}
        else:
            self.bus_settings = bus_config(rig, interface=interface, channel=channel, bitrate=bitrate)
        self.daq_port = daq_port if daq_port is not None else rig.hardware.daq_port
        self.daq_baudrate = int(daq_baudrate or rig.hardware.daq_baudrate)
        self.node_ids = list(node_ids if node_ids is not None else rig.hardware.valve_node_ids)
        if len(self.node_ids) != 6:
            raise RigInterfaceError(f"need 6 valve node ids, got {self.node_ids}")
        self.buffer_ahead = float(buffer_ahead)
        self.heartbeat_period = float(heartbeat_period)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.rpdo_timeout = float(rpdo_timeout)
        if not 0 < self.rpdo_timeout <= 0.065:
            raise RigInterfaceError("rpdo_timeout must be in (0, 0.065] s")
        self.daq_error_limit = int(daq_error_limit)
        self.window = max(1, min(int(window), 100))
        self.settle_timeout = float(settle_timeout)
        self.settle_time = float(settle_time)
        name = valve_profile if valve_profile is not None else rig.hardware.valve_profile
        try:
            self.profile = c4.PROFILES[name]
        except KeyError:
            raise RigInterfaceError(f"valve profile {name!r} is not one of {', '.join(c4.PROFILES)}") from None
        self.eds_paths = canconfig.eds_paths(self, valve_eds)
        self.valve_network = valve_network
        self.sdo_timeout = float(sdo_timeout)
        self.fs = float(rig.sample_rate)
        self.layout = c4.PdoLayout(self.profile)
        #: per leg: counts <-> m of its setpoint and actual value (the device's scale, read at open)
        self.codecs = [c4.PositionCodec.for_rig(rig)] * 6
        env = rig.envelope
        self.transmitter = CycleTransmitter(self._send_cycle, sample_rate=self.fs,
                                            max_velocity=env.max_velocity, max_acceleration=env.max_acceleration)
        self.views = [NodeView(nid, leg, rig.drive_names[leg]) for leg, nid in enumerate(self.node_ids)]
        self._by_tpdo = {c4.TPDO1_BASE + v.id: v for v in self.views}
        self._bus: Any = None
        self._network: Any = None
        self._remote: dict[int, Any] = {}
        self.daq: DaqClient | None = None
        self.physics: Any = None
        self.valves: Any = None
        self.virtual_daq: Any = None
        # responses by cycle (ring)
        self._cap = 1 << 17
        self._resp = np.zeros((self._cap, len(rig.response_names)))
        self._have = np.zeros(self._cap, dtype=bool)
        self._daq_last = -1
        self._daq_wake = 0              #: the DAQ frame a waiting thread is woken for
        self._daq_cond = threading.Condition()
        self._in_lsb: FloatArray = np.ones(len(rig.response_names))
        self._estop = threading.Event()
        self._fault: BaseException | None = None
        self._frames_tx = 0
        self._frames_rx = 0
        self._bits_tx = 0
        self._bits_rx = 0
        self._stream_started = 0.0
        self._stream_health: dict[str, Any] = {}
        self._counter_lock = threading.Lock()
        self._cycles_at_reset = 0
        self._rx_realtime = False
        self.eds: list[Any] = []

    # ============================================================ probe
    def probe(self, *, listen: float = 0.3) -> list[dict[str, Any]]:
        """Every node's identity, profile, NMT and device state, and the EDS checks -- nothing moves.

        Opens the bus (and, virtual, the devices), listens ``listen`` s for heartbeats and
        reads by SDO only: 0x1000, 0x1017, 0x1018:1-4, 0x6041, 0x6042, 0x6043, then the
        live object check of :func:`.canconfig.check_device`. No NMT command, control word or PDO is
        sent. The backend must be closed; it is closed again afterwards.
        """
        return canconfig.probe(self, listen=listen)

    # ============================================================ clock
    def _now(self) -> float:
        """The host's clock: cycles sent (lockstep) or wall time (paced), s."""
        if self.clock == LOCKSTEP:
            return self.transmitter.cycle / self.fs
        return time.monotonic()

    @property
    def watchdog_timeout(self) -> float | None:
        """s until the valves act on their own when the host stops sending."""
        return self.rpdo_timeout

    @property
    def setpoint_step(self) -> FloatArray:
        """m per count of each leg's setpoint object (its codec: the device's scale once open)."""
        return np.array([c.lsb for c in self.codecs])

    # ============================================================ open / close
    def _open(self) -> None:
        try:
            canconfig.plan(self)
            if self.virtual:
                self._start_virtual()
            self._connect()
            self._broadcast_nmt(c4.NMT_RESET_COMMUNICATION)
            self._wait_heartbeats(5.0)
            for v in self.views:
                canconfig.configure(self, v)
            self._broadcast_nmt(c4.NMT_START)
            self._control(c4.DeviceState.DISABLED)
            canconfig.expect_state(self, c4.DeviceState.DISABLED, "after start")
            self.daq = DaqClient(self._daq_path(), self.daq_baudrate)
            info = self.daq.read_info()
            n = len(self.rig.response_names)
            if info.n_in != n:
                raise RigInterfaceError(f"DAQ on {self.daq.transport.port}: {info.n_in} input channels, "
                                        f"the rig has {n} response channels")
            if abs(info.sample_rate - self.fs) > 1e-9 * self.fs:
                raise RigInterfaceError(f"DAQ on {self.daq.transport.port}: samples at {info.sample_rate:g} Hz, "
                                        f"the rig at {self.fs:g} Hz")
            self._in_lsb = info.in_lsb.astype(float)
            self.daq.on_data = self._on_daq
            self.transmitter.jitter.reset()         # lateness statistics cover this connection
        except BaseException:
            self._close()
            raise

    def _connect(self) -> None:
        """Open the bus (python-can, the settings unchanged) and the CANopen network over it."""
        import can
        import canopen

        try:
            if self.virtual:
                from shakerlab.drivers.virtual import VirtualCanBus

                self._bus = VirtualCanBus(channel=self.bus_settings["channel"])
            else:
                self._bus = can.Bus(**self.bus_settings)
        except (can.CanError, ValueError, OSError) as exc:
            raise RigInterfaceError(f"CAN bus {self.bus_settings}: cannot open: {exc}") from None
        net = canopen.Network(self._bus)
        for v, od in zip(self.views, self.eds, strict=True):
            node = canopen.RemoteNode(v.id, od)
            node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout
            net.add_node(node)
            self._remote[v.id] = node
            node.emcy.add_callback(self._emcy_handler(v))
            net.subscribe(c4.HEARTBEAT_BASE + v.id, self._heartbeat_handler(v))
            net.subscribe(c4.TPDO1_BASE + v.id, self._on_tpdo)
        net.connect()
        self._network = net
        for v in self.views:
            v.heartbeat_time = None

    def _daq_path(self) -> str:
        if self.virtual:
            return self.virtual_daq.port
        return self.daq_port

    def _start_virtual(self) -> None:
        from shakerlab.drivers.virtual_daq import start_virtual_daq
        from shakerlab.drivers.virtual_valves import VirtualValveNetwork

        self.physics, self.virtual_daq = start_virtual_daq(self.rig, payload=self.payload, seed=self.seed,
                                                           clock=self.clock, outputs=False)
        factory = self.valve_network or VirtualValveNetwork
        self.valves = factory(self.rig, self.physics, channel=self.bus_settings["channel"], clock=self.clock,
                              node_ids=self.node_ids, daq=self.virtual_daq).start()

    def _close(self) -> None:
        self.transmitter.stop()
        if self._network is not None:
            try:
                self._control(c4.DeviceState.HOLD)
            except Exception:  # noqa: BLE001 - closing must not raise
                pass
        self._disconnect()

    def _disconnect(self) -> None:
        """Close the network and the bus, the DAQ client and the virtual devices (sends nothing)."""
        if self._network is not None:
            try:
                self._network.disconnect()
            except Exception:  # noqa: BLE001 - closing must not raise
                pass
            self._network = None
            self._bus = None
        elif self._bus is not None:
            try:
                self._bus.shutdown()
            except Exception:  # noqa: BLE001
                pass
            self._bus = None
        if self.daq is not None:
            try:
                self.daq.close()
            except Exception:  # noqa: BLE001
                pass
            self.daq = None
        if self.valves is not None:
            self.valves.stop()
            self.valves = None
        if self.virtual_daq is not None:
            self.virtual_daq.stop()
            self.virtual_daq = None

    def _wait_heartbeats(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(v.heartbeat_time is not None for v in self.views):
                return
            time.sleep(0.002)
        missing = [v.label() for v in self.views if v.heartbeat_time is None]
        raise RigTimeoutError(f"no boot-up or heartbeat from {', '.join(missing)} within {timeout:g} s")

    # ============================================================ SDO configuration

    def _broadcast_nmt(self, command: int) -> None:
        self._send(c4.NMT_COB_ID, bytes([command, 0]))

    def _control(self, target: c4.DeviceState, *, reset: bool = False) -> None:
        self._send(self.profile.control_cob_id, struct.pack("<H", c4.control_word(target, reset=reset)))

    # ============================================================ frames
    def _send(self, cob_id: int, data: bytes) -> None:
        send_frame(self._network, cob_id, data)
        with self._counter_lock:
            self._frames_tx += 1
            self._bits_tx += c4.frame_bits_worst(len(data))

    def _encode(self, row: FloatArray) -> list[int]:
        return [codec.encode_one(float(x)) for codec, x in zip(self.codecs, row, strict=True)]

    def _send_cycle(self, cycle: int, row: FloatArray) -> None:
        counts = self._encode(row)
        for cob, data in self.layout.pack_setpoints(counts):
            self._send(cob, data)
        self._send(c4.SYNC_COB_ID, bytes([cycle % c4.SYNC_COUNTER_MAX + 1]))

    def _count_rx(self, n_bytes: int) -> None:
        with self._counter_lock:
            self._frames_rx += 1
            self._bits_rx += c4.frame_bits_worst(n_bytes)

    def _on_tpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self._rx_realtime:
            # canopen's notifier thread is the host's receive path: prompt, like the transmitter
            from shakerlab.drivers.streaming import realtime_priority

            self._rx_realtime = realtime_priority() or True
        v = self._by_tpdo.get(can_id)
        if v is None:
            return
        self._count_rx(len(data))
        try:
            v.status, v.actual = self.layout.unpack_tpdo(bytes(data))
        except ValueError:
            return
        v.tpdo_time = self._now()
        v.tpdos += 1

    def _heartbeat_handler(self, v: NodeView) -> Any:
        def handler(can_id: int, data: bytearray, timestamp: float) -> None:
            self._count_rx(len(data))
            v.heartbeat_time = self._now()
            v.nmt_state = data[0] & 0x7F if data else -1
        return handler

    def _emcy_handler(self, v: NodeView) -> Any:
        def handler(entry: Any) -> None:
            self._count_rx(8)
            v.emcy.append((self._now(), int(entry.code)))
            if entry.code != c4.EMCY_RESET and self._fault is None and self.state in (RigState.ARMED,
                                                                                     RigState.PLAYING):
                meaning = EMCY_MEANING.get(int(entry.code), "device fault")
                self._fault = RigFaultError(f"{v.label()}: EMCY 0x{entry.code:04X} ({meaning})")
        return handler

    def _on_daq(self, seq: int, ts: int, status: int, fifo: int, index: int, ins: Any, outs: Any) -> None:
        i = seq % self._cap
        self._resp[i] = ins * self._in_lsb
        self._have[i] = True
        self._daq_last = seq
        if seq >= self._daq_wake:
            # only the frame a waiter asked for wakes it (not every one at 800 Hz)
            with self._daq_cond:
                self._daq_cond.notify_all()

    # ============================================================ health checks
    def _check(self) -> None:
        """Raise if anything on the bus or the DAQ says the stream must stop."""
        if self._fault is not None:
            raise self._fault
        if self.transmitter.error is not None:
            raise RigInterfaceError(f"cycle transmitter failed: {self.transmitter.error}")
        if self._estop.is_set():
            raise EmergencyStopError("emergency stop: valves in HOLD, stop trajectories to home")
        now = self._now()
        for v in self.views:
            if v.heartbeat_time is not None and now - v.heartbeat_time > self.heartbeat_timeout:
                raise RigTimeoutError(f"{v.label()}: heartbeat lost (none for {now - v.heartbeat_time:.3f} s, "
                                      f"consumer time {self.heartbeat_timeout:g} s)")
            if v.tpdos:
                try:
                    st: c4.DeviceState | None = c4.decode_status_word(v.status)
                except ValueError:
                    st = None
                if st is not None and st.is_fault:
                    raise RigFaultError(f"{v.label()}: device in {st.value} (status 0x{v.status:04X})")
                if v.status & c4.SW_LIMIT_TOUCHED:
                    raise RigFaultError(f"{v.label()}: stroke limit touched (actual "
                                        f"{v.actual * self.codecs[v.leg].lsb * 1e3:.1f} mm)")
        daq = self.daq
        if daq is not None:
            daq.check()
            bad = daq.bad_frames() - self._stream_health.get("daq_bad_at_start", 0)
            if bad > self.daq_error_limit:
                counts = daq.stats()
                raise RigFaultError(
                    f"DAQ on {daq.transport.port}: {bad} bad frames this stream (corrupt "
                    f"{counts['corrupt_frames']}, lost {counts['lost_samples']}, "
                    f"duplicated {counts['duplicate_frames']}) "
                    f"> limit {self.daq_error_limit}")
        und = self.transmitter.underrun
        if und is not None:
            raise RigFaultError(f"setpoint underrun at stream sample {und.row} (cycle {und.cycle}): the host did "
                                f"not keep {self.buffer_ahead:g} s ahead; rig ramped home")

    # ============================================================ arm / disarm
    def _arm(self) -> None:
        self._fault = None
        self._estop.clear()
        self.transmitter.hold_home()
        # a fault latched in a valve (deadline, following error, ...) is reset on the rising
        # edge of the reset bit; arming is the operator's acknowledgement
        self._control(c4.DeviceState.HOLD, reset=True)
        self._control(c4.DeviceState.HOLD)
        self._settle_hold("arming")
        canconfig.expect_state(self, c4.DeviceState.HOLD, "when arming")
        home = self._encode(np.zeros(6))
        for cob, data in self.layout.pack_setpoints(home):
            self._send(cob, data)
        assert self.daq is not None
        self._have[:] = False
        self._daq_last = -1
        self.daq.start(Clock.EXTERNAL, outputs=False)     # sample index 0 = the next SYNC
        self.transmitter.cycle = 0
        for v in self.views:
            v.heartbeat_time = self._now() if v.heartbeat_time is not None else None
            v.emcy.clear()
        if self.clock == PACED:
            # SYNC and home setpoints flow before any valve is ACTIVE (whose deadline runs then)
            self.transmitter.start()
        try:
            self._control(c4.DeviceState.ACTIVE)
            canconfig.expect_state(self, c4.DeviceState.ACTIVE, "when arming")
        except BaseException:
            self._control(c4.DeviceState.HOLD)
            self.transmitter.stop()
            raise

    def _disarm(self) -> None:
        try:
            if self.transmitter.running:
                self._wait_transmitter_idle(self.settle_timeout)
            self._control(c4.DeviceState.HOLD)
            self._settle_hold("disarming")
        finally:
            self.transmitter.stop()
            self._control(c4.DeviceState.HOLD)
            if self.daq is not None:
                self.daq.halt_on_the_way_out()
            self._estop.clear()
            self._fault = None

    def _settle_hold(self, when: str) -> None:
        """Wait until no valve runs a stop trajectory (lockstep: clock cycles for it)."""
        end = self._now() + self.settle_timeout
        wall_end = time.monotonic() + self.settle_timeout * 5
        while True:
            busy = []
            for v in self.views:
                sw = canconfig.sdo_read(self, v, c4.STATUS_WORD, 0, "<H")
                v.status = sw
                if sw & c4.SW_RAMP_RUNNING:
                    busy.append(v)
            if not busy:
                return
            if self._now() > end or time.monotonic() > wall_end:
                raise RigTimeoutError(f"{when}: {', '.join(v.label() for v in busy)} still ramping after "
                                      f"{self.settle_timeout:g} s")
            if self.clock == LOCKSTEP:
                for _ in range(32):
                    self.transmitter.step()
                self._wait_daq(self.transmitter.cycle - 1)
            else:
                if not self.transmitter.running:
                    # paced without our SYNC: the valves run on their own clock
                    pass
                time.sleep(0.01)

    def _wait_transmitter_idle(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while self.transmitter.busy:
            if time.monotonic() > end:
                raise RigTimeoutError(f"cycle transmitter still busy after {timeout:g} s")
            time.sleep(0.002)

    # ============================================================ streaming
    def _wait_daq(self, cycle: int, timeout: float = 5.0) -> None:
        """Wait until the DAQ frame of ``cycle`` (or a later one) arrived."""
        end = time.monotonic() + timeout
        self._daq_wake = cycle
        with self._daq_cond:
            while self._daq_last < cycle:
                left = end - time.monotonic()
                if left <= 0:
                    daq = self.daq
                    port = daq.transport.port if daq else "?"
                    raise RigTimeoutError(f"DAQ on {port}: no frame for cycle {cycle} within {timeout:g} s "
                                          f"(last {self._daq_last})")
                self._daq_cond.wait(min(left, 0.05))

    def _collect(self, first_cycle: int, n: int) -> FloatArray:
        """Responses of cycles ``first_cycle .. first_cycle + n - 1``; lost ones interpolated."""
        idx = (np.arange(first_cycle, first_cycle + n)) % self._cap
        have = self._have[idx]
        out = self._resp[idx].copy()
        if not have.all():
            missing = np.flatnonzero(~have)
            self._stream_health["interpolated_samples"] = self._stream_health.get("interpolated_samples", 0) + \
                int(missing.size)
            good = np.flatnonzero(have)
            if good.size == 0:
                raise RigFaultError(f"DAQ delivered none of cycles {first_cycle}..{first_cycle + n - 1}")
            for j in range(out.shape[1]):
                out[missing, j] = np.interp(missing, good, out[good, j])
        self._have[idx] = False
        return out

    def _stream_blocks(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        daq = self.daq
        assert daq is not None
        self._stream_health = {"daq_bad_at_start": daq.bad_frames(), "interpolated_samples": 0}
        self._stream_started = time.monotonic()
        self._reset_bus_counters()
        try:
            if self.clock == LOCKSTEP:
                yield from self._stream_lockstep(blocks)
            else:
                with thread_boost():
                    yield from self._stream_paced(blocks)
        except EmergencyStopError:
            # the valves run their stop trajectories; return only once they are home
            self._settle_after_stop()
            raise
        finally:
            self._stream_health["duration"] = time.monotonic() - self._stream_started

    def _stream_lockstep(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        tx = self.transmitter
        tx.begin_stream(0)
        for block in blocks:
            self._check()
            tx.push(block)
            n = block.shape[0]
            first = tx.cycle
            for k in range(n):
                tx.step()
                if (k + 1) % self.window == 0:
                    self._wait_daq(tx.cycle - self.window)
                    self._check()
            self._wait_daq(tx.cycle - 1)
            self._check()
            yield self._collect(first, n)
        tx.end_stream()

    def _stream_paced(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        tx = self.transmitter
        prefill = int(round(self.buffer_ahead * self.fs))
        tx.begin_stream(prefill)
        pending: list[tuple[int, int]] = []     # (first stream row, n)
        pushed = 0
        it = iter(blocks)
        exhausted = False

        def fill() -> None:
            nonlocal pushed, exhausted
            while not exhausted and pushed - tx.rows_played < max(prefill, 1):
                try:
                    block = next(it)
                except StopIteration:
                    exhausted = True
                    tx.end_stream()
                    return
                tx.push(block)
                pending.append((pushed, block.shape[0]))
                pushed += block.shape[0]

        fill()
        while pending:
            row0, n = pending[0]
            # wait until its last row played and its DAQ frame arrived
            while True:
                self._check()
                fill()
                first = tx.first_cycle
                # the sample closing the period of row k comes with the SYNC of cycle k + 1
                if first is not None and tx.rows_played >= row0 + n and self._daq_last >= first + row0 + n:
                    break
                self._daq_wake = first + row0 + n if first is not None else 1 << 62
                with self._daq_cond:
                    self._daq_cond.wait(0.005)
            pending.pop(0)
            yield self._collect(first + row0 + 1, n)
        tx.end_stream()

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        return np.vstack(list(self._stream_blocks(iter([setpoints]))))

    # ============================================================ stop
    def _stop(self, emergency: bool) -> None:
        tx = self.transmitter
        if emergency:
            self._estop.set()
            if self._network is not None:
                self._control(c4.DeviceState.HOLD)
            tx.hold_home()
            if self.state is not RigState.PLAYING:
                # (while playing, the streaming thread settles: it owns the SDO channel then)
                self._settle_after_stop()
            return
        if self._estop.is_set():
            self._settle_after_stop()
            return
        if self._network is None:
            return
        tx.abort()
        if self.clock == LOCKSTEP:
            while tx.busy:
                tx.step()
            if tx.cycle:
                self._wait_daq(tx.cycle - 1)
        else:
            self._wait_transmitter_idle(self.settle_timeout)
        self._control(c4.DeviceState.HOLD)
        self._settle_after_stop()

    def _settle_after_stop(self) -> None:
        """Wait for the valves' stop trajectories, then let the legs settle at home."""
        self._settle_hold("stopping")
        n = int(round(self.settle_time * self.fs))
        if self.clock == LOCKSTEP:
            # rig time only runs on our SYNC: clock the settling period
            for _ in range(n):
                self.transmitter.step()
            self._wait_daq(self.transmitter.cycle - 1)
        else:
            time.sleep(self.settle_time)

    # ============================================================ status
    def _leg_positions(self) -> FloatArray:
        if not any(v.tpdos for v in self.views):
            return np.full(6, np.nan)
        return np.array([v.actual * self.codecs[v.leg].lsb if v.tpdos else np.nan for v in self.views])

    def _reset_bus_counters(self) -> None:
        with self._counter_lock:
            self._frames_tx = self._frames_rx = self._bits_tx = self._bits_rx = 0
            self._cycles_at_reset = self.transmitter.cycle

    def bus_load(self) -> dict[str, float]:
        """Measured bus load of the last stream: frames exchanged x worst-case frame bits / time.

        ``load``: lockstep over rig time (cycles / rate), paced over the stream's wall time;
        ``load_at_rate``: over the cycles sent at the rig's rate -- the load of those frames
        had every cycle gone out on time (paced and late, ``load`` is lower by the lateness).
        """
        with self._counter_lock:
            bits = self._bits_tx + self._bits_rx
            frames = self._frames_tx + self._frames_rx
            cycles = max(self.transmitter.cycle - self._cycles_at_reset, 1)
        duration = self._stream_health.get("duration") or (time.monotonic() - self._stream_started)
        if self.clock == LOCKSTEP:
            duration = max(self.transmitter.cycle, 1) / self.fs
        rate = float(self.bus_settings.get("bitrate") or 1_000_000)
        return {"frames": frames, "bits": bits, "duration_s": duration, "bitrate": rate, "cycles": cycles,
                "load": bits / duration / rate if duration > 0 else 0.0,
                "load_at_rate": bits / (cycles / self.fs) / rate}

    def _health(self) -> dict[str, Any]:
        h: dict[str, Any] = {
            "clock": self.clock, "virtual": self.virtual, "bus": dict(self.bus_settings),
            "cycles": self.transmitter.cycle, "underruns": self.transmitter.underruns,
            "design_bus_load": c4.bus_load(self.layout, rate=self.fs,
                                           bitrate=float(self.bus_settings.get("bitrate") or 1e6))["load"],
        }
        if self.clock == PACED:
            h["jitter"] = self.transmitter.jitter.summary()
        if self.daq is not None:
            h["daq"] = self.daq.stats()
        h["stream"] = dict(self._stream_health)
        now = self._now()
        h["nodes"] = {v.id: {"status": f"0x{v.status:04X}", "tpdos": v.tpdos,
                             "heartbeat_age": None if v.heartbeat_time is None else now - v.heartbeat_time,
                             "emcy": [f"0x{c:04X}" for _, c in v.emcy]} for v in self.views}
        return h
