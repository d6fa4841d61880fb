"""A linear test plant: the backend ``"model"``.

:class:`LinearPlant` is a :class:`~shakerlab.drivers.base.RigInterface` whose response
is a known linear function of the drives, for offline drive generation against an
identified model and for testing the TWR engine against a plant whose FRF is known
exactly. Two realisations:

* ``frf=None`` (default): a **structural model** of the rig as a bank of IIR filters.
  Each leg follows its setpoint through the servo loop, a first-order lag of
  bandwidth ``servo_bandwidth`` (default: the rig's position gain times the valve's
  rated flow over the piston area, ``Kp Q_rated / A_p``) after ``delay`` samples,
  discretised exactly (zero-order hold); the platform pose is ``J^-1`` times the leg
  extensions (linearised kinematics at home); the accelerations are the second
  difference of the pose, ``(p[n] - 2 p[n-1] + p[n-2]) fs^2``, with the platform's
  first mode (rig file: frequency, damping) as a second-order resonance on the
  vertical acceleration; the accelerometers read ``S`` (the sensor matrix) times the
  DOF accelerations plus gravity as an accelerometer sees it, linearised:
  ``g (-pitch, roll, 1)`` projected on each sensing direction.
* ``frf=FRF``: the drives pass through the FIR filters of a given FRF (interpolated
  onto a uniform grid of ``fir_length // 2 + 1`` lines from 0 to Nyquist, zero outside
  the FRF's lines, inverse DFT): e.g. an FRF identified on the simulator or hardware.

Optional white Gaussian sensor noise (``noise``, m/s^2 RMS per sample), seeded, a new
realisation on every play. :meth:`LinearPlant.frf` returns the plant's exact FRF.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.fft
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from shakerlab.drivers.base import RigInterface
from shakerlab.errors import SignalError
from shakerlab.kinematics import jacobian
from shakerlab.sensors import sensor_matrix
from shakerlab.units import STANDARD_GRAVITY

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.twr.frf import FRF

__all__ = ["LinearPlant"]

FloatArray = NDArray[np.float64]


class LinearPlant(RigInterface):
    """A rig whose response is a known linear filter bank of the drives (module docstring).

    Args:
        rig: the rig definition (drive and response channels, rate, envelope, geometry).
        frf: play through this FRF (outputs = the rig's response channels in order,
            inputs = the drive channels) instead of the structural model.
        noise: sensor noise, m/s^2 RMS per sample.
        seed: noise seed.
        servo_bandwidth: servo-loop bandwidth, Hz (structural model).
        delay: transport delay of the servo loop, I/O samples (structural model).
        mode: include the platform's first mode (structural model).
        fir_length: FIR length for ``frf`` (even), samples.
    """

    name = "model"

    def __init__(
        self,
        rig: Rig,
        *,
        frf: FRF | None = None,
        noise: float = 0.0,
        seed: int = 0,
        servo_bandwidth: float | None = None,
        delay: int = 1,
        mode: bool = True,
        fir_length: int = 8192,
    ) -> None:
        super().__init__(rig)
        if noise < 0 or not np.isfinite(noise):
            raise SignalError(f"noise must be finite and >= 0, got {noise!r}")
        if delay < 0:
            raise SignalError(f"delay must be >= 0 samples, got {delay!r}")
        self.fs = float(rig.sample_rate)
        self.noise = float(noise)
        self.seed = int(seed)
        self._rng = np.random.default_rng(seed)
        self.delay = int(delay)
        self.mode = bool(mode)
        if servo_bandwidth is None:
            servo_bandwidth = (rig.controller.position_gain * rig.valve.rated_flow
                               / rig.cylinder.piston_area / (2.0 * np.pi))
        if not servo_bandwidth > 0:
            raise SignalError(f"servo bandwidth must be > 0 Hz, got {servo_bandwidth!r}")
        self.servo_bandwidth = float(servo_bandwidth)
        self._sensors = sensor_matrix(rig)                          # (n_s, 6)
        self._jinv = np.linalg.inv(jacobian(rig, np.zeros(6)))      # pose = Jinv @ legs
        dirs = np.array([c.direction for c in rig.response_channels])
        g = STANDARD_GRAVITY
        # gravity as an accelerometer on the tilted platform reads it, linearised
        self._tilt = np.zeros((len(dirs), 6))
        self._tilt[:, 3] = g * dirs[:, 1]
        self._tilt[:, 4] = -g * dirs[:, 0]
        self._static = g * dirs[:, 2]
        self._frf_source = frf
        self._fir: FloatArray | None = None
        if frf is not None:
            self._fir = self._design_fir(frf, int(fir_length))
        self._filters()
        self._reset_state()

    # ----------------------------------------------------------------- design
    def _filters(self) -> None:
        a = np.exp(-2.0 * np.pi * self.servo_bandwidth / self.fs)
        # ZOH first-order lag y[n] = a y[n-1] + (1-a) u[n-1], plus `delay` samples
        self._servo_b = np.concatenate([np.zeros(1 + self.delay), [1.0 - a]])
        self._servo_a = np.array([1.0, -a])
        self._dd_b = np.array([1.0, -2.0, 1.0]) * self.fs**2
        fn = self.rig.platform.first_mode_frequency
        zeta = self.rig.platform.first_mode_damping
        if self.mode and 0 < fn < self.fs / 2:
            wn = 2.0 * np.pi * fn
            # bilinear transform, prewarped so that the digital resonance sits at fn
            warp = 2.0 * self.fs * np.tan(wn / (2.0 * self.fs))
            b, a2 = scipy.signal.bilinear([warp * warp], [1.0, 2.0 * zeta * warp, warp * warp], self.fs)
            self._mode_b, self._mode_a = b, a2
        else:
            self._mode_b, self._mode_a = np.array([1.0]), np.array([1.0])

    def _design_fir(self, frf: FRF, n: int) -> FloatArray:
        if n < 8 or n % 2:
            raise SignalError(f"fir_length must be an even number >= 8, got {n}")
        if frf.output_names != self.rig.response_names or frf.input_names != self.rig.drive_names:
            raise SignalError(
                f"FRF channels (outputs {list(frf.output_names)}, inputs {list(frf.input_names)}) "
                f"are not the rig's (outputs {list(self.rig.response_names)}, inputs "
                f"{list(self.rig.drive_names)})"
            )
        f = np.fft.rfftfreq(n, 1.0 / self.fs)
        h = frf.interpolate(f)
        outside = (f < frf.frequencies[0]) | (f > frf.frequencies[-1])
        h[outside] = 0.0
        return np.fft.irfft(h, n, axis=0)           # (n, n_out, n_in)

    # ----------------------------------------------------------------- exact FRF
    def frf(self, frequencies: ArrayLike) -> FRF:
        """The plant's exact FRF at ``frequencies`` (Hz), drives (m) -> sensors (m/s^2)."""
        from shakerlab.twr.frf import FRF

        f = np.asarray(frequencies, dtype=float).reshape(-1)
        names_in, names_out = self.rig.drive_names, self.rig.response_names
        units_in = ["m"] * len(names_in)
        units_out = [c.unit for c in self.rig.response_channels]
        if self._fir is not None:
            n = self._fir.shape[0]
            w = 2.0 * np.pi * f / self.fs
            kernel = np.exp(-1j * np.outer(w, np.arange(n)))        # (n_f, n)
            h = np.einsum("fn,noi->foi", kernel, self._fir)
            return FRF(h, f, names_in, names_out, input_units=units_in, output_units=units_out,
                       metadata={"source": "LinearPlant FIR"})
        w = 2.0 * np.pi * f / self.fs
        _, servo = scipy.signal.freqz(self._servo_b, self._servo_a, worN=w)
        _, dd = scipy.signal.freqz(self._dd_b, [1.0], worN=w)
        _, md = scipy.signal.freqz(self._mode_b, self._mode_a, worN=w)
        acc = np.zeros((f.size, 6, 6), dtype=np.complex128)
        for k in range(6):
            acc[:, k, k] = dd
        acc[:, 2, 2] = dd * md
        # sensors = S @ acc(pose) + tilt @ pose, pose = Jinv @ servo(legs)
        h = (np.einsum("sk,fkj->fsj", self._sensors, acc) + self._tilt[None]) @ self._jinv
        h = h * servo[:, None, None]
        return FRF(h, f, names_in, names_out, input_units=units_in, output_units=units_out,
                   metadata={"source": "LinearPlant structural model"})

    # ----------------------------------------------------------------- streaming
    def _reset_state(self) -> None:
        n_s = len(self.rig.response_names)
        self._zi_servo = np.zeros((max(len(self._servo_a), len(self._servo_b)) - 1, 6))
        self._zi_dd = np.zeros((2, 6))
        self._zi_mode = np.zeros((max(len(self._mode_a), len(self._mode_b)) - 1,))
        self._tail = np.zeros((0, n_s))
        self._legs = np.zeros(6)

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        u = np.asarray(setpoints, dtype=float)
        if self._fir is not None:
            y = self._exchange_fir(u)
        else:
            legs, self._zi_servo = scipy.signal.lfilter(
                self._servo_b, self._servo_a, u, axis=0, zi=self._zi_servo)
            self._legs = legs[-1].copy()
            pose = legs @ self._jinv.T
            acc, self._zi_dd = scipy.signal.lfilter(self._dd_b, [1.0], pose, axis=0, zi=self._zi_dd)
            acc[:, 2], self._zi_mode = scipy.signal.lfilter(
                self._mode_b, self._mode_a, acc[:, 2], zi=self._zi_mode)
            y = acc @ self._sensors.T + pose @ self._tilt.T + self._static
        if self.noise > 0:
            y = y + self.noise * self._rng.standard_normal(y.shape)
        return y

    def _exchange_fir(self, u: FloatArray) -> FloatArray:
        assert self._fir is not None
        n, taps = u.shape[0], self._fir.shape[0]
        nfft = scipy.fft.next_fast_len(n + taps - 1, real=True)
        spec_h = np.fft.rfft(self._fir, nfft, axis=0)                    # (nf, o, i)
        full = np.fft.irfft(np.einsum("foi,fi->fo", spec_h, np.fft.rfft(u, nfft, axis=0)),
                            nfft, axis=0)[: n + taps - 1]
        full[: self._tail.shape[0]] += self._tail
        self._tail = full[n:].copy()
        self._legs = u[-1].copy()
        return full[:n] + self._static

    def _start_stream(self) -> None:
        """Every play starts from rest: the plant has settled at home since the last one
        (the noise generator runs on, so every play gets a new noise realisation)."""
        self._reset_state()

    # ----------------------------------------------------------------- lifecycle
    def _open(self) -> None:
        self._reset_state()

    def _close(self) -> None:
        self._reset_state()

    def _arm(self) -> None:
        self._reset_state()

    def _disarm(self) -> None:
        self._reset_state()

    def _stop(self, emergency: bool) -> None:
        self._reset_state()

    def _leg_positions(self) -> FloatArray:
        return self._legs.copy()

    def _health(self) -> dict[str, Any]:
        return {"model": "FIR" if self._fir is not None else "structural", "noise": self.noise}

