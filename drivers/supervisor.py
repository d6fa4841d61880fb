"""The safety supervisor: a :class:`RigInterface` in front of any other one.

:func:`shakerlab.drivers.open_backend` returns every backend wrapped in a
:class:`SupervisedRig` (``supervised=False`` gives the bare backend); the rig server
owns its backend through one. What the supervisor adds to the backend's own checks
(channels, rate, units, NaN, envelope -- :meth:`RigInterface.validate_drive`):

header
    a drive whose header names another rig, or the same rig name with another rig file
    (``rig`` and ``rig_sha256`` of :mod:`shakerlab.io.header`, which every drive file
    shakerlab writes carries), is refused in one line naming both rigs
    (:func:`check_drive_header`, RPC Pro's header re-check); ``shakerlab play`` applies it
    on every backend before the backend is opened. A drive without a rig header (made
    by another tool) is played on the strength of the other checks.
envelope margin
    velocity and acceleration limits are scaled by ``envelope_margin`` (<= 1).
prediction
    before anything is sent, the whole sequence (lead-in, drive, lead-out) is run on a
    digital twin -- a :class:`~shakerlab.simulator.Simulator` of the same rig file and
    payload, at rest at home -- and refused if the predicted *legs* (not the setpoints)
    leave the stroke (``envelope.half_stroke``) or ``velocity_margin`` x the velocity
    limit. Drives inside the setpoint envelope can still excite the rig's closed-loop
    resonances (the simulated rig amplifies anti-phase leg motion near 4 Hz threefold at
    20 mm), which a setpoint check cannot see. ``stream`` predicts block by block.
    Cost: one extra simulation of the drive (about 70 us per sample); ``predict=False``
    switches it off.
fade
    ``"lead"`` (default): a drive that does not start (end) at rest at home gets a
    lead-in from home (lead-out to home) matching position and velocity
    (:func:`~shakerlab.drivers.ramps.ramp_from_home`); the response returned covers the
    drive's samples only, so the drive/response relation TWR relies on is untouched.
    ``"taper"``: the first and last ``fade_time`` s are multiplied by a half-cosine.
    ``"none"``: the drive must start and end at home itself.
stops
    abort ramps home (the backend's ramp) and then disarms the backend (valves HOLD);
    an exception anywhere in a stream does the same, so no exception leaves a valve
    ACTIVE; e-stop goes to the backend at once (valves HOLD / spools closed) and stays
    latched until :meth:`disarm`.
watchdog
    arming refuses a backend whose rig acts on its own only after more than
    ``max_watchdog`` (50 ms) of host silence (``RigInterface.watchdog_timeout``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivecheck import drive_setpoints
from shakerlab.drivers.base import RigInterface, RigState, RigWrapper
from shakerlab.drivers.errors import DriveRejectedError, RigInterfaceError
from shakerlab.drivers.ramps import ramp_from_home, ramp_home, taper_window
from shakerlab.errors import ShakerlabError

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

FloatArray = NDArray[np.float64]

FADES = ("lead", "taper", "none")
#: |x| (m) and |v| (m/s) below which a drive counts as starting / ending at rest at home
AT_HOME = 1e-6
AT_REST = 1e-4
#: samples per twin step call (about 2 ms of integration)
PREDICT_CHUNK = 32


class SupervisedRig(RigWrapper):
    """Safety supervisor around ``inner`` (see the module docstring).

    Args:
        inner: the backend (not yet opened, or open).
        fade: ``"lead"``, ``"taper"`` or ``"none"``.
        fade_time: s, shortest lead-in/out and the taper length.
        envelope_margin: factor (0, 1] on the velocity and acceleration limits.
        predict: run every drive on a digital twin first.
        velocity_margin: factor (0, 1] on the velocity limit of the predicted legs.
        max_watchdog: s, the longest device watchdog accepted when arming.
        payload: the twin's payload (default: the backend's ``payload`` attribute).
    """

    def __init__(self, inner: RigInterface, *, fade: str = "lead", fade_time: float = 0.25,
                 envelope_margin: float = 1.0, predict: bool = True, velocity_margin: float = 0.98,
                 max_watchdog: float = 0.05, payload: str | None = None) -> None:
        super().__init__(inner)
        if fade not in FADES:
            raise RigInterfaceError(f"fade must be one of {FADES}, got {fade!r}")
        if not 0.0 < envelope_margin <= 1.0 or not 0.0 < velocity_margin <= 1.0:
            raise RigInterfaceError("envelope_margin and velocity_margin must be in (0, 1]")
        self.fade = fade
        self.fade_time = float(fade_time)
        self.envelope_margin = float(envelope_margin)
        self.predict = bool(predict)
        self.velocity_margin = float(velocity_margin)
        self.max_watchdog = float(max_watchdog)
        self.payload = payload if payload is not None else _backend_payload(inner)
        self._last_legs: FloatArray = np.zeros((1, 6))
        self._estop_requested = False
        self.last_prediction: dict[str, Any] = {}
        # wrapping an open backend: take over its state
        st = inner.state
        self._state = st if st in (RigState.CLOSED, RigState.DISARMED, RigState.ARMED) else RigState.FAULT

    # ============================================================ primitives
    def _open(self) -> None:
        self.inner.open()

    def _close(self) -> None:
        try:
            self.inner.close()
        except Exception:  # noqa: BLE001 - _close must not raise
            pass

    def _arm(self) -> None:
        wd = self.inner.watchdog_timeout
        if wd is not None and wd > self.max_watchdog:
            raise RigInterfaceError(f"backend {self.inner.name!r}: the rig goes to HOLD only {wd:g} s after the "
                                    f"host stops; the supervisor requires <= {self.max_watchdog:g} s")
        if self.inner.state in (RigState.FAULT, RigState.ESTOP):
            self.inner.disarm()
        self.inner.arm()

    def _disarm(self) -> None:
        self.inner.disarm()
        self._estop_requested = False

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        return np.vstack(list(self.inner.stream([setpoints])))

    def _stop(self, emergency: bool) -> None:
        inner = self.inner
        if emergency:
            # an e-stop wins over whatever the playing thread does meanwhile (see _fail)
            self._estop_requested = True
            inner.estop()
            return
        if self._estop_requested:
            return
        self._secure()

    def _secure(self) -> None:
        """Ramp home if the backend still plays or is armed, then disarm it (valves HOLD)."""
        inner = self.inner
        try:
            if inner.state in (RigState.ARMED, RigState.PLAYING):
                inner.abort()
        finally:
            if inner.state in (RigState.ARMED, RigState.PLAYING, RigState.FAULT):
                inner.disarm()

    def _leg_positions(self) -> FloatArray:
        return self.inner.status().leg_positions

    def _health(self) -> dict[str, Any]:
        st = self.inner.status()
        h = dict(st.health)
        h["backend_state"] = st.state.value
        h["backend_alarms"] = list(st.alarms)
        if self.last_prediction:
            h["prediction"] = dict(self.last_prediction)
        return h

    # ============================================================ checks
    def check_header(self, drive: TimeHistory) -> None:
        """Refuse a drive whose header names another rig or rig file (:func:`check_drive_header`)."""
        check_drive_header(self.rig, drive)

    def _limits(self) -> dict[str, Any]:
        env = self.rig.envelope
        m = self.envelope_margin
        return {"sample_rate": self.rig.sample_rate, "max_velocity": m * np.asarray(env.max_velocity),
                "max_acceleration": m * env.max_acceleration}

    def with_fades(self, setpoints: FloatArray) -> tuple[FloatArray, int, int]:
        """``(sequence, n_lead_in, n_lead_out)``: the setpoints as they will be played."""
        fs = self.rig.sample_rate
        sp = np.asarray(setpoints, dtype=float)
        if self.fade == "taper":
            sp = sp * taper_window(sp.shape[0], int(round(self.fade_time * fs)))[:, None]
        if self.fade != "lead":
            return sp, 0, 0
        v0 = (sp[1] - sp[0]) * fs if sp.shape[0] > 1 else np.zeros(6)
        v1 = (sp[-1] - sp[-2]) * fs if sp.shape[0] > 1 else np.zeros(6)
        lim = self._limits()
        lead_in = np.zeros((0, 6))
        lead_out = np.zeros((0, 6))
        if np.any(np.abs(sp[0]) > AT_HOME) or np.any(np.abs(v0) > AT_REST):
            lead_in = ramp_from_home(sp[0], v0, min_duration=self.fade_time, **lim)
        if np.any(np.abs(sp[-1]) > AT_HOME) or np.any(np.abs(v1) > AT_REST):
            lead_out = ramp_home(sp[-1], v1, min_duration=self.fade_time, **lim)
        return np.vstack([lead_in, sp, lead_out]), lead_in.shape[0], lead_out.shape[0]

    # ============================================================ prediction
    def _new_twin(self) -> Any:
        from shakerlab.simulator import Simulator

        return Simulator(self.rig, payload=self.payload, seed=0)

    def predict_legs(self, setpoints: FloatArray, twin: Any | None = None) -> tuple[FloatArray, Any]:
        """Predicted ``(n, 6)`` leg extensions (m) for ``setpoints`` from rest at home (or ``twin``'s state).

        Returns the positions and the twin after the run.
        """
        sim = self._new_twin() if twin is None else twin
        # in short calls: the simulator holds the GIL while it integrates, and a paced
        # backend's transmitter thread must not wait for long
        out = np.vstack([sim.step(setpoints[i:i + PREDICT_CHUNK])
                         for i in range(0, max(setpoints.shape[0], 1), PREDICT_CHUNK)])
        names = list(sim.output_names)
        cols = [names.index(f"leg{k + 1}_position") for k in range(6)]
        return out[:, cols], sim

    def check_prediction(self, setpoints: FloatArray, what: str = "drive", *, twin: Any | None = None,
                         previous: FloatArray | None = None) -> Any:
        """Run ``setpoints`` on the twin; :class:`DriveRejectedError` if the legs would leave the limits."""
        legs, sim = self.predict_legs(setpoints, twin)
        fs = self.rig.sample_rate
        seq = legs if previous is None else np.vstack([previous, legs])
        vel = np.gradient(seq, 1.0 / fs, axis=0) if seq.shape[0] > 1 else np.zeros_like(seq)
        if previous is not None:
            vel = vel[previous.shape[0]:]
        env = self.rig.envelope
        vlim = self.velocity_margin * np.asarray(env.max_velocity)
        peak_x = np.max(np.abs(legs), axis=0)
        peak_v = np.max(np.abs(vel), axis=0)
        self.last_prediction = {"peak_leg_position": peak_x.tolist(), "peak_leg_velocity": peak_v.tolist(),
                                "samples": int(setpoints.shape[0])}
        bad = []
        for k in range(6):
            if peak_x[k] > env.half_stroke:
                i = int(np.argmax(np.abs(legs[:, k])))
                bad.append(f"leg {k + 1} would reach {legs[i, k] * 1e3:+.1f} mm at sample {i} "
                           f"(stroke limit {env.half_stroke * 1e3:.1f} mm)")
            if peak_v[k] > vlim[k]:
                i = int(np.argmax(np.abs(vel[:, k])))
                bad.append(f"leg {k + 1} would move at {vel[i, k]:+.3f} m/s at sample {i} "
                           f"(limit {vlim[k]:.3f} m/s)")
        if bad:
            raise DriveRejectedError(f"{what}: the rig model predicts the legs leave their limits: "
                                     + "; ".join(bad))
        self._last_legs = legs[-1:]
        return sim

    # ============================================================ playing
    def prepare(self, drive: TimeHistory) -> tuple[FloatArray, int, int]:
        """The checks and fades of :meth:`play`, before anything moves.

        Refuses a drive whose header names another rig, that does not fit the rig
        (channels, rate, units), leaves the envelope (as given, with its fades, and from
        rest at home when it is not faded in) or, with ``predict``, whose predicted legs
        leave their limits; requires the rig armed.

        Returns:
            ``(setpoints, n_lead_in, n_lead_out)``: the ``(n, 6)`` sequence as it will be
            streamed (lead-in, drive, lead-out), m.
        """
        self.check_header(drive)
        try:
            setpoints = drive_setpoints(self.rig, drive)
        except ShakerlabError as exc:
            raise DriveRejectedError(str(exc)) from None
        self.check_envelope(setpoints)
        self._require(RigState.ARMED, action="play")
        full, n_in, n_out = self.with_fades(setpoints)
        if n_in or n_out or self.fade == "taper":
            self.check_envelope(full, what="drive with its fades")
        if n_in == 0:
            self.check_envelope(np.vstack([np.zeros((1, 6)), full]), what="drive (from rest at home)")
        if self.predict:
            self.check_prediction(full)
        return full, n_in, n_out

    def play(self, drive: TimeHistory, *, block_size: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> TimeHistory:
        """Check and fade ``drive`` (:meth:`prepare`), then play it on the backend; the
        response covers the drive only."""
        from shakerlab.signals import TimeHistory

        full, n_in, _ = self.prepare(drive)
        full_drive = TimeHistory(full, drive.sample_rate, list(drive.channels), metadata=drive.metadata)
        kwargs: dict[str, Any] = {"block_size": block_size}
        if progress is not None and "progress" in inspect.signature(self.inner.play).parameters:
            total = drive.n_samples

            def relay(done: int, _n: int) -> None:
                progress(min(max(done - n_in, 0), total), total)

            kwargs["progress"] = relay
        self._state = RigState.PLAYING
        try:
            response = self.inner.play(full_drive, **kwargs)
        except BaseException:
            self._fail("play interrupted")
            raise
        self._state = RigState.ARMED
        n = drive.n_samples
        data = response.data[n_in:n_in + n]
        return TimeHistory(data, response.sample_rate, list(response.channels), metadata=response.metadata)

    def _fail(self, alarm: str) -> None:
        if self._estop_requested:
            # the backend is stopping itself (e-stop, latched); leave it to that
            self._state = RigState.ESTOP
            return
        if self._state is RigState.PLAYING:
            try:
                self._secure()
            finally:
                self._state = RigState.FAULT
                self._alarms.append(alarm)

    def _stream_blocks(self, blocks: Iterator[FloatArray]) -> Iterator[FloatArray]:
        """Blocks through the backend's stream, predicted one by one, with a lead-out home at the end."""
        fs = self.rig.sample_rate
        flags: list[bool] = []          # True: the response of this block is the lead-out's
        twin: Any = self._new_twin() if self.predict else None
        tail = np.zeros((2, 6))         # the last two setpoints sent
        legs: FloatArray | None = None  # the twin's last predicted leg positions

        def checked() -> Iterator[FloatArray]:
            nonlocal twin, tail, legs
            for sp in blocks:
                if self.predict:
                    twin = self.check_prediction(sp, "setpoint block", twin=twin, previous=legs)
                    legs = self._last_legs
                flags.append(False)
                tail = np.vstack([tail, sp])[-2:]
                yield sp
            last, prev = tail[-1], tail[-2]
            vel = (last - prev) * fs
            if self.fade == "lead" and (np.any(np.abs(last) > AT_HOME) or np.any(np.abs(vel) > AT_REST)):
                flags.append(True)
                yield ramp_home(last, vel, min_duration=self.fade_time, **self._limits())

        try:
            for i, resp in enumerate(self.inner.stream(checked())):
                if not flags[i]:
                    yield resp
        except BaseException:
            if not self._estop_requested:
                self._secure()
            raise


def check_drive_header(rig: Rig, drive: TimeHistory, name: str = "drive") -> None:
    """Refuse ``drive`` when its header names another rig or another rig file than ``rig``'s.

    The header's ``rig`` (the rig's name) and ``rig_sha256`` (the fingerprint of its rig
    file, :func:`shakerlab.io.header.rig_fingerprint`) must both match where present.

    Raises:
        DriveRejectedError: one line naming the drive (``name``), the rig it was made for
            and this rig (name, rig-file fingerprint, file).
    """
    from shakerlab.io.header import rig_fingerprint

    md = drive.metadata
    made_name, made_hash = md.get("rig", ""), md.get("rig_sha256", "")
    if not made_name and not made_hash:
        return
    mine = rig_fingerprint(rig)
    if (made_name and made_name != rig.name) or (made_hash and made_hash != mine):
        made = f"rig {made_name or '(unnamed)'!r}" + (f" (rig file sha256 {made_hash[:12]})" if made_hash else "")
        raise DriveRejectedError(
            f"{name} was made for {made}, not for this rig {rig.name!r} (rig file sha256 {mine[:12]}, "
            f"{rig.source}); replicate the target on this rig to get a drive for it")


def _backend_payload(inner: RigInterface) -> str | None:
    p = getattr(inner, "payload", None)
    if isinstance(p, str) or p is None:
        sim = getattr(inner, "simulator", None)
        if p is None and sim is not None:
            return getattr(sim, "payload_name", None)
        return p
    return None


def supervise(backend: RigInterface, **options: Any) -> SupervisedRig:
    """``backend`` behind a :class:`SupervisedRig` (returned as is when it already is one)."""
    if isinstance(backend, SupervisedRig):
        return backend
    return SupervisedRig(backend, **options)
