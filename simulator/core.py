"""The simulated rig as a stateful object: :class:`Simulator` and the one-call :func:`simulate`.

A :class:`Simulator` holds the model state between calls of :meth:`Simulator.step`, so a
drive can be fed in blocks of any size (the result does not depend on the block sizes).
The same drive and seed give bit-identical responses.

Output channels (:attr:`Simulator.output_names`, in this order):

* the rig file's response channels (accelerometers, rig-file units, gravity included);
* the suspended payload's accelerometers, if any (``cab_x cab_y1 ...``, m/s^2);
* auxiliary channels: ``legN_position`` (m from mid-stroke, the controllers' quantised
  feedback), ``legN_pressure_a`` / ``legN_pressure_b`` (Pa, piston / rod side),
  ``legN_spool`` (fraction of full opening) for N = 1..6, and ``supply_pressure`` (Pa).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError
from shakerlab.simulator import integrate as ig
from shakerlab.simulator import model as md
from shakerlab.simulator.equilibrium import controller_command, static_state
from shakerlab.simulator.params import Arrays, build
from shakerlab.simulator.payloads import SuspendedPayload, build_payload

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import Channel, TimeHistory

FloatArray = NDArray[np.float64]

AUX_KINDS: tuple[tuple[str, str, str], ...] = (
    ("position", "m", "cylinder extension from mid-stroke (controller feedback)"),
    ("pressure_a", "Pa", "piston-side chamber pressure"),
    ("pressure_b", "Pa", "rod-side chamber pressure"),
    ("spool", "", "servo-valve spool position, fraction of full opening"),
)


class Simulator:
    """The simulated hexapod: model, inner loops, sensors; stateful and deterministic.

    Args:
        rig: the rig definition (every physical parameter comes from it).
        payload: None (or ``"rigid"``) for the rig file's rigid payload, or the name of a
            registered suspended payload (``"cab-air-springs"``, see
            :mod:`shakerlab.simulator.payloads`).
        seed: seed of the sensor noise.
        substeps: RK4 steps per controller tick (integration rate = controller rate x substeps).

    Attributes:
        sample_rate: Hz, the I/O rate (the rig's).
        output_names: channel names of :meth:`step`'s columns.
        n_response: number of the rig file's response channels (the first columns).
    """

    _compiled: bool = False     # the numba kernels have run once in this process

    def __init__(self, rig: Rig, *, payload: str | None = None, seed: int = 0, substeps: int = 1) -> None:
        self.rig = rig
        self.payload_name = payload
        self.payload: SuspendedPayload | None = build_payload(rig, payload)
        self.seed = int(seed)
        self._arr: Arrays = build(rig, self.payload, substeps=int(substeps))
        self.sample_rate: float = float(rig.sample_rate)
        self.n_response: int = len(rig.response_names)
        payload_names = tuple(s.name for s in self.payload.sensors) if self.payload else ()
        clash = set(payload_names) & (set(rig.response_names) | set(rig.drive_names))
        if clash:
            raise SignalError(f"payload {payload!r} sensor names {sorted(clash)} clash with the rig's channels")
        self.payload_sensor_names: tuple[str, ...] = payload_names
        aux = [f"leg{k + 1}_{kind}" for kind, _, _ in AUX_KINDS for k in range(6)] + ["supply_pressure"]
        self.auxiliary_names: tuple[str, ...] = tuple(aux)
        self.output_names: tuple[str, ...] = tuple(rig.response_names) + payload_names + self.auxiliary_names
        self._n_sens = self.n_response + len(payload_names)
        self._y_home = static_state(self._arr, rig)
        self._valves_active = True
        self.reset()
        if not Simulator._compiled:
            # Compile the numba kernels now (seconds on a machine without a cache), not at
            # the first sample of a paced or lockstep device, where a stall is a missed
            # deadline. One compilation serves every rig and payload (same array types).
            self.step(np.zeros((1, 6)))
            self.reset()
            Simulator._compiled = True

    # ----------------------------------------------------------------- properties
    @property
    def integration_rate(self) -> float:
        """Hz, the RK4 step rate."""
        return self._arr.integration_rate

    @property
    def controller_rate(self) -> float:
        return float(self.rig.controller.rate)

    @property
    def noise_density(self) -> float:
        """g/sqrt(Hz), the simulated accelerometer noise density."""
        return self._arr.sensors.noise_density

    @property
    def state(self) -> FloatArray:
        """A copy of the model state vector (layout in :mod:`shakerlab.simulator.model`)."""
        return self._y.copy()

    @property
    def home_state(self) -> FloatArray:
        """A copy of the static-equilibrium state (what :meth:`reset` returns to)."""
        return self._y_home.copy()

    @property
    def leg_positions(self) -> FloatArray:
        """``(6,)`` m, current cylinder extensions from mid-stroke (true values)."""
        ext, _ = self._legs()
        return ext

    @property
    def leg_velocities(self) -> FloatArray:
        """``(6,)`` m/s, current cylinder extension rates."""
        _, vel = self._legs()
        return vel

    @property
    def pose(self) -> FloatArray:
        """``(6,)`` current platform pose [x y z roll pitch yaw] relative to home, m and rad."""
        p = self._y[md.S_T:md.S_T + 6].copy()
        p[2] -= self.rig.home_height
        return p

    @property
    def valves_active(self) -> bool:
        """True when the valves follow the inner loops; False when the spools are held closed."""
        return self._valves_active

    def output_channels(self, *, auxiliary: bool = True) -> list[Channel]:
        """:class:`~shakerlab.signals.Channel` per output column (response, payload, auxiliary)."""
        from shakerlab.signals import Channel

        chans = [Channel(c.name, c.unit, c.description) for c in self.rig.response_channels]
        if self.payload is not None:
            chans += [Channel(s.name, "m/s^2", s.description) for s in self.payload.sensors]
        if auxiliary:
            for kind, unit, desc in AUX_KINDS:
                chans += [Channel(f"leg{k + 1}_{kind}", unit, f"leg {k + 1} {desc}") for k in range(6)]
            chans.append(Channel("supply_pressure", "Pa", "supply pressure at the valves"))
        return chans

    def _legs(self) -> tuple[FloatArray, FloatArray]:
        ext = np.empty(6)
        vel = np.empty(6)
        a = self._arr
        md.leg_state(self._y, a.P, a.base, a.plat, ext, vel)
        return ext, vel

    # ----------------------------------------------------------------- control
    def reset(self) -> None:
        """Back to rest at home (static equilibrium under gravity), noise re-seeded, valves active."""
        a = self._arr
        self._y = self._y_home.copy()
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        u0 = controller_command(self._y, a)
        self._cmd_buf = np.tile(u0, (a.delay + 1, 1))
        ext, _ = self._legs()
        fb = np.floor(np.clip(ext, -a.C[ig.C_FBMAX], a.C[ig.C_FBMAX]) / a.C[ig.C_FBLSB] + 0.5) * a.C[ig.C_FBLSB]
        ks = np.zeros(ig.N_KSTATE)
        ks[ig.K_PREVFB:ig.K_PREVFB + 6] = fb
        pl = (self._y[md.S_PA:md.S_PA + 6] * a.C[ig.C_AP] - self._y[md.S_PB:md.S_PB + 6] * a.C[ig.C_AR]) / a.C[ig.C_AP]
        ks[ig.K_PLPREV:ig.K_PLPREV + 6] = pl
        ks[ig.K_HP:ig.K_HP + 6] = pl if a.C[ig.C_HPA] >= 1.0 else 0.0
        self._ks = ks
        readings = self.static_readings()
        self._zf = a.sensors.initial_state(readings)
        self._valves_active = True
        a.C[ig.C_ACTIVE] = 1.0

    def static_readings(self) -> FloatArray:
        """``(n_sensors,)`` m/s^2 the accelerometers read at rest at home (gravity only)."""
        a = self._arr
        out = np.empty(self._n_sens)
        rr = np.empty(9)
        md.rotation_of(self._y_home, rr)
        md.sensor_readings(self._y_home, rr, np.zeros_like(self._y_home), a.P, a.spos, a.sdir, a.sphi,
                           a.cpos, a.cdir, out)
        return out

    def derivatives(self) -> FloatArray:
        """The model's state derivative at the current state with the spool commands now held."""
        a = self._arr
        rr = np.empty(9)
        md.rotation_of(self._y, rr)
        minv = np.empty((6, 6))
        md.mass_inverse(rr, a.minv_body, minv)
        dy = np.zeros_like(self._y)
        u = self._cmd_buf[(int(self._ks[ig.K_PTR]) - 1) % self._cmd_buf.shape[0]] if self._valves_active \
            else np.zeros(6)
        md.rhs(self._y, np.ascontiguousarray(u), a.P, a.base, a.plat, a.mounts, a.cab_minv, minv, dy,
               np.zeros(md.N_WORK))
        return dy

    def set_state(self, state: ArrayLike) -> None:
        """Replace the model state (layout of :mod:`shakerlab.simulator.model`), e.g. to start a
        free-decay test from a displaced payload; controller and sensor filters are kept."""
        y = np.array(state, dtype=np.float64)
        if y.shape != self._y.shape or not np.all(np.isfinite(y)):
            raise SignalError(f"state must be {self._y.shape[0]} finite numbers, got shape {y.shape}")
        self._y = y

    def set_valves_active(self, active: bool) -> None:
        """Valves follow the controllers (True) or hold their spools closed (False, CiA 408 HOLD)."""
        self._valves_active = bool(active)
        self._arr.C[ig.C_ACTIVE] = 1.0 if active else 0.0

    def check_setpoints(self, setpoints: ArrayLike) -> FloatArray:
        """``(n, 6)`` float64 C-contiguous copy of ``setpoints``, or :class:`SignalError`."""
        try:
            sp = np.array(setpoints, dtype=np.float64, order="C", copy=True)
        except (TypeError, ValueError) as exc:
            raise SignalError(f"setpoints are not numeric: {exc}") from None
        if sp.ndim != 2 or sp.shape[1] != 6:
            raise SignalError(f"setpoints must have shape (n, 6) [m of leg extension], got {sp.shape}")
        bad = ~np.isfinite(sp)
        if bad.any():
            row, col = (int(v) for v in np.argwhere(bad)[0])
            raise SignalError(f"setpoint for {self.rig.drive_names[col]} is {sp[row, col]!r} at sample {row}")
        return sp

    def step(self, setpoints: ArrayLike) -> FloatArray:
        """Advance ``n`` I/O samples under ``(n, 6)`` leg-extension setpoints (m from mid-stroke).

        Returns:
            ``(n, len(output_names))`` float64: response k was acquired at the end of the
            period in which setpoint k was applied.

        Raises:
            SignalError: wrong shape, NaN or inf (nothing is integrated then).
        """
        sp = self.check_setpoints(setpoints)
        a = self._arr
        n = sp.shape[0]
        out = np.empty((n, self._n_sens + 25))
        if n == 0:
            return out
        steps = n * a.ticks_per_sample * a.substeps
        noise = self._rng.standard_normal((steps, self._n_sens))
        ig.run_block(sp, noise, out, self._y, self._ks, self._cmd_buf, a.C, a.P, a.base, a.plat,
                     a.mounts, a.cab_minv, a.minv_body, a.spos, a.sdir, a.sphi, a.cpos, a.cdir, a.sensors.sos,
                     self._zf, a.sensors.unit_scale)
        if not np.all(np.isfinite(self._y)):
            raise FloatingPointError("the simulation diverged (non-finite state)")
        return out


def simulate(rig: Rig, drive: TimeHistory, *, payload: str | None = None, seed: int = 0,
             auxiliary: bool = False) -> TimeHistory:
    """Play ``drive`` on a fresh simulated rig (at rest at home) and return the response.

    The drive is validated like any rig interface does (channels, rate, units, empty,
    NaN/inf, envelope) before anything is integrated. The response holds the rig's
    response channels, the payload's sensors and, with ``auxiliary``, the auxiliary
    channels, at the rig's sample rate.

    Raises:
        DriveRejectedError: the drive does not fit the rig.
    """
    from shakerlab.drivecheck import playable_setpoints
    from shakerlab.drivers.errors import DriveRejectedError
    from shakerlab.errors import ShakerlabError
    from shakerlab.signals import TimeHistory

    try:
        setpoints = playable_setpoints(rig, drive)
    except ShakerlabError as exc:
        raise DriveRejectedError(str(exc)) from None
    sim = Simulator(rig, payload=payload, seed=seed)
    out = sim.step(setpoints)
    chans = sim.output_channels(auxiliary=auxiliary)
    md_ = dict(drive.metadata)
    md_.update({"simulator.seed": str(seed), "simulator.payload": payload or "rigid", "rig": rig.name})
    return TimeHistory(out[:, :len(chans)], rig.sample_rate, chans, metadata=md_)
