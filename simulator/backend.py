"""The simulated rig behind the common rig interface (backend name ``"sim"``).

:class:`SimulatorBackend` implements the primitives of
:class:`~shakerlab.drivers.base.RigInterface` on a :class:`~shakerlab.simulator.core.Simulator`:
arming lets the valves follow the inner loops, disarming holds the spools closed (the
platform stays where it is on its locked oil columns), abort ramps the setpoints home,
e-stop closes the valves at once. Responses are the rig file's response channels followed
by the suspended payload's accelerometers, if any (:attr:`SimulatorBackend.response_names`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.drivers.base import RigInterface
from shakerlab.errors import SignalError
from shakerlab.simulator.core import Simulator
from shakerlab.simulator.model import S_PS

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import Channel

FloatArray = NDArray[np.float64]

#: s, shortest abort ramp (a raised cosine from the last setpoints to home)
ABORT_RAMP_MIN = 0.5


class SimulatorBackend(RigInterface):
    """The simulated rig as a rig interface.

    Args:
        rig: the rig definition.
        payload: None for the rig file's rigid payload, or a registered suspended payload.
        seed: sensor-noise seed.
        substeps: RK4 steps per controller tick (see :class:`Simulator`).
        noise: ``"repeat"`` (every play starts with the noise seeded by ``seed``, so a
            drive always gives the same response: replays of drive files are exact) or
            ``"fresh"`` (every play has a new noise realisation, seeded by ``seed`` and the
            play's number, as on a real rig: what an engine measures its floor with).
    """

    name = "sim"

    def __init__(self, rig: Rig, *, payload: str | None = None, seed: int = 0, substeps: int = 1,
                 noise: str = "repeat") -> None:
        super().__init__(rig)
        if noise not in ("repeat", "fresh"):
            raise SignalError(f"simulator noise {noise!r} is not 'repeat' or 'fresh'")
        self.simulator = Simulator(rig, payload=payload, seed=seed, substeps=substeps)
        self.noise = noise
        self.seed = int(seed)
        self.plays = 0
        self._last = np.zeros(6)
        self._samples = 0

    @property
    def setpoint_step(self) -> float:
        """m: the simulated controllers round setpoints to ``controller.setpoint_bits`` over the
        stroke (:mod:`.integrate`), the grid of the rig file's 16-bit valve profile."""
        return self.rig.setpoint_step

    @property
    def response_names(self) -> tuple[str, ...]:
        """Names of :meth:`_exchange`'s columns: rig response channels, then payload sensors."""
        return tuple(self.rig.response_names) + self.simulator.payload_sensor_names

    # ------------------------------------------------------------- primitives
    def _open(self) -> None:
        self.simulator.reset()
        self.simulator.set_valves_active(False)
        self._last = np.zeros(6)

    def _close(self) -> None:
        self.simulator.set_valves_active(False)

    def _arm(self) -> None:
        self.simulator.set_valves_active(True)
        self._last = np.zeros(6)

    def _disarm(self) -> None:
        self.simulator.set_valves_active(False)

    def _exchange(self, setpoints: FloatArray) -> FloatArray:
        out = self.simulator.step(setpoints)
        self._last = np.array(setpoints[-1], dtype=float)
        self._samples += setpoints.shape[0]
        return out[:, :len(self.response_names)]

    def _stop(self, emergency: bool) -> None:
        sim = self.simulator
        if emergency:
            sim.set_valves_active(False)
            return
        start = self._last
        vmax = float(np.min(self.rig.envelope.max_velocity))
        # raised cosine: peak rate pi/2 * amplitude / T must stay below half the velocity limit
        t = max(ABORT_RAMP_MIN, float(np.max(np.abs(start))) * np.pi / vmax)
        n = int(np.ceil(t * self.rig.sample_rate))
        s = 0.5 * (1.0 + np.cos(np.pi * np.arange(1, n + 1) / n))
        sim.step(start[None, :] * s[:, None])
        self._last = np.zeros(6)
        self._samples += n

    def _leg_positions(self) -> FloatArray:
        return self.simulator.leg_positions

    def _health(self) -> dict[str, Any]:
        sim = self.simulator
        return {"samples": self._samples, "sim_time": self._samples / self.rig.sample_rate,
                "supply_pressure": float(sim.state[S_PS]), "valves_active": sim.valves_active,
                "payload": sim.payload_name or "rigid"}

    # ------------------------------------------------------------- playing
    def _start_stream(self) -> None:
        """Every play starts from home at rest with the noise re-seeded: by ``seed`` alone
        (``noise="repeat"``: a drive played with the same seed gives the same response
        whatever was played before) or by ``seed`` and the play's number (``"fresh"``)."""
        self.plays += 1
        if self.noise == "fresh":
            self.simulator.seed = int(np.random.SeedSequence([self.seed, self.plays]).generate_state(1)[0])
        self.simulator.reset()
        self.simulator.set_valves_active(True)

    def response_channels(self) -> list[Channel]:
        """The rig's response channels, then the suspended payload's accelerometers."""
        return self.simulator.output_channels(auxiliary=False)

