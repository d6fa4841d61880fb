"""Synthetic field targets: six-DOF accelerations at the base of a combine-harvester cab.

The thesis (Deprez 2009, ch. 3.2) measured the base of the cab suspension of a New
Holland CX820 under the eighteen conditions of its Table 3.1 and published the comfort
values of five of them (Table 3.2) and of a harvesting condition replicated on the
shaker (Table 7.2). The recordings are not public; this module synthesises
representative records from a physical source model of what the thesis saw in their
spectra:

* **tyre modes** near 1 Hz (bounce, pitch, roll of the machine on its tyres: the
  machine has no axle suspension), driven when moving by the **unevenness** of soil or
  road (band 0.5-2.5 Hz, acceleration spectrum rising with frequency as for an ISO 8608
  profile of waviness 2, power growing linearly with speed) and when stationary by the
  machine's own forces;
* **lug lines** at speed / lug spacing (front tyres 0.27 m, rear 0.20 m) with their
  harmonics, with speed and amplitude jitter (slip, soil);
* the **machine's lines** when the separation section runs: threshing drum at rpm/60
  with harmonics (imbalance, force ~ rpm^2), cleaning fan (720 rpm = 12 Hz),
  Roto-Threshers (12.8 Hz), cleaning shoe (5.1 Hz, first and second order), straw
  walkers (3.7 Hz) and, with the header engaged, the knife (9.5 Hz, reciprocating,
  mainly lateral and yaw) and the auger (5.9 Hz);
* a **broadband floor** (1-40 Hz, flat acceleration);
* **shocks**: Poisson bumps on the rough patches (rate per metre travelled, Rayleigh
  amplitudes), each a smooth displacement pulse (the tyre envelops an obstacle over its
  contact length) filtered by each DOF's tyre mode and a structural mode; the
  acceleration is the second derivative of the body's displacement, so a bump leaves
  no net velocity or displacement. They give the crest factors above 6 of the
  transport conditions;
* **rough patches** along the track (bursts of load when stationary): alternating
  rough and smooth stretches that modulate the tonal and random contributions.

Each DOF is a sum of these shared sources through fixed participation factors
(:data:`LINE_PARTICIPATION`, :data:`MODE_PARTICIPATION`; e.g. lateral and yaw carry the
roll mode and the knife, longitudinal the pitch mode and the cleaning shoe), so the DOFs
are coherent as on a rigid machine. Five path gains and two patch contrasts per DOF
and condition (:data:`shakerlab.synth_conditions.CALIBRATION`) were calibrated offline
by ``tools/calibrate_synth.py`` so that, with the default seed, duration and rate, the
weighted RMS, 5-minute VDV and crest factor of every DOF match the thesis within a few
per cent. Weightings assumed (ISO 2631-1, as thesis eq. 2.5 with its 1.4 factors
implies): Wd for x and y, Wk for z, We for roll, pitch and yaw.

The record is band-limited to 0.3-40 Hz (the thesis low-passed its recordings at 40 Hz
and removed the mean), and faded in and out over one second so that a weighting filter
or a shaker starting from rest sees no step.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.synth_conditions import CALIBRATION, CONDITIONS, Condition, DofLevels

if TYPE_CHECKING:
    from shakerlab.signals import TimeHistory

FloatArray = NDArray[np.float64]

__all__ = [
    "BUNDLED_CONDITIONS",
    "DEFAULT_DURATION",
    "DEFAULT_RATE",
    "DEFAULT_SEED",
    "DOF_NAMES",
    "DOF_UNITS",
    "DOF_WEIGHTINGS",
    "Line",
    "SourceSet",
    "assemble",
    "assemble_dof",
    "band_limit",
    "bundled_target",
    "combine",
    "condition",
    "levels_for",
    "lines_for",
    "modulate",
    "patch_envelope",
    "physical_sources",
    "principal_lines",
    "synthesize",
    "synthesize_array",
]

DOF_UNITS: tuple[str, ...] = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")
#: ISO 2631-1 frequency weighting assumed per DOF for the calibration against the thesis
DOF_WEIGHTINGS: dict[str, str] = {
    "x": "Wd", "y": "Wd", "z": "Wk", "roll": "We", "pitch": "We", "yaw": "We",
}
DEFAULT_SEED = 2009
DEFAULT_RATE = 800.0
#: 65536 samples at 800 Hz
DEFAULT_DURATION = 81.92
#: the conditions shipped as package data (``shakerlab/data/targets/<numeral>.rsp``)
BUNDLED_CONDITIONS: tuple[str, ...] = ("IX", "XIV", "XVIII")

FRONT_LUG_SPACING = 0.27  # m, thesis ch. 3.2.2
REAR_LUG_SPACING = 0.20  # m
BAND_LOW = 0.3  # Hz, high-pass corner of the output (ramp 0.15-0.3 Hz)
BAND_HIGH = 40.0  # Hz, the thesis' anti-alias low-pass (ramp 40-42 Hz)
FADE = 1.0  # s, raised-cosine fade-in and fade-out

# --- tyre modes: machine on its tyres, no axle suspension (thesis: "natural frequency
# of the tires" near 1 Hz); name -> (frequency Hz, damping ratio)
TYRE_MODES: dict[str, tuple[float, float]] = {
    "bounce": (1.0, 0.12),
    "pitch": (0.85, 0.12),
    "roll": (1.2, 0.10),
}
#: unevenness band seen in the thesis' spectra when moving (0.5-2.5 Hz)
UNEVENNESS_BAND = (0.5, 2.5)
# mode -> DOF participation; cab base above the roll and pitch axes couples roll into
# lateral and yaw, pitch into longitudinal
MODE_PARTICIPATION: dict[str, tuple[float, ...]] = {
    #          x    y    z    roll pitch yaw
    "bounce": (0.1, 0.0, 1.0, 0.0, 0.1, 0.0),
    "pitch": (0.6, 0.0, 0.3, 0.0, 1.0, 0.0),
    "roll": (0.0, 0.7, 0.1, 1.0, 0.0, 0.3),
}
# rough patches along the track: mean length (m) and fraction of the track; when
# stationary, bursts of load of a mean duration (s)
ROUGH_PATCH = {"field": 4.0, "unpaved": 6.0, "paved": 15.0}
ROUGH_PATCH_TIME = 2.5
ROUGH_FRACTION = {"none": 0.4, "field": 0.4, "unpaved": 0.3, "paved": 0.4}
PATCH_TRANSITION = 0.5  # s
# shocks per metre travelled (stones, ruts, potholes, joints); per second stationary
SHOCK_DENSITY = {"field": 0.08, "unpaved": 0.15, "paved": 0.02}
STATIONARY_SHOCK_RATE = 0.1
# structural mode each DOF's shocks ring through (Hz), besides the DOF's tyre mode
SHOCK_MODE = {"x": 6.0, "y": 4.5, "z": 7.0, "roll": 3.5, "pitch": 5.0, "yaw": 4.0}
SHOCK_TYRE_MODE = {"x": "pitch", "y": "roll", "z": "bounce", "roll": "roll",
                   "pitch": "pitch", "yaw": "roll"}
SHOCK_DAMPING = 0.15
SHOCK_TYRE_SHARE = 0.26  # share of a bump's response energy in the tyre mode (0.6^2/1.36)
# a tyre rolls over an obstacle shorter than its contact patch as over a smooth bump of
# about the patch length (enveloping): the bump's passage time is this length over the
# speed, within the limits below (stationary: machine load shocks of SHOCK_PULSE_MIN)
TYRE_CONTACT_LENGTH = 0.5  # m
SHOCK_PULSE_MIN = 0.1  # s
SHOCK_PULSE_MAX = 0.25  # s


@dataclass(frozen=True)
class Line:
    """A tonal source: fundamental, harmonic amplitudes and jitter.

    Attributes:
        name: source name.
        frequency: fundamental, Hz.
        level: source strength (relative units; the path gains carry the unit).
        harmonics: amplitude of harmonic 1, 2, ... relative to the source level.
        speed_jitter: standard deviation of the relative speed fluctuation.
        amplitude_jitter: standard deviation of the log amplitude.
        time_scale: correlation time of both fluctuations, s.
    """

    name: str
    frequency: float
    level: float
    harmonics: tuple[float, ...]
    speed_jitter: float
    amplitude_jitter: float
    time_scale: float


# source -> DOF participation (relative amplitude at each DOF), from what the thesis
# saw: the cleaning shoe the largest vertical peak (70 dB above the floor), the knife
# 60 dB above the lateral level; the sieves oscillate fore-aft (x, pitch), the walker
# cranks are phased across the width (roll), the knife acts at the front (yaw). The
# sign of the shoe's pitch (not given by the thesis) puts the front of the cab base
# (the rig's z2 at x = +0.6 m) off a node of the shoe's rocking: its vertical and pitch
# parts add there instead of cancelling, as a sensor's record would not vanish
LINE_PARTICIPATION: dict[str, tuple[float, ...]] = {
    #                  x     y     z     roll  pitch yaw
    "drum": (0.20, 0.05, 0.25, 0.10, 0.20, 0.05),
    "fan": (0.10, 0.05, 0.15, 0.10, 0.10, 0.05),
    "roto-thresher": (0.05, 0.05, 0.10, 0.10, 0.05, 0.05),
    "cleaning shoe": (1.00, 0.10, 1.00, 0.20, -1.00, 0.10),
    "straw walkers": (0.20, 0.10, 0.25, 1.00, 0.25, 0.10),
    "knife": (0.10, 1.00, 0.05, 0.15, 0.05, 1.00),
    "auger": (0.05, 0.10, 0.10, 0.10, 0.10, 0.10),
    "front lugs": (0.40, 0.15, 1.00, 0.30, 0.70, 0.15),
    "rear lugs": (0.40, 0.15, 0.80, 0.40, 0.60, 0.15),
}
# each DOF's principal tonal source: the first running one of these; its participation
# is calibrated separately from the rest of the lines
PRINCIPAL_LINE: dict[str, tuple[str, ...]] = {
    "x": ("cleaning shoe", "front lugs"),
    "y": ("knife", "straw walkers", "front lugs"),
    "z": ("cleaning shoe", "front lugs"),
    "roll": ("straw walkers", "rear lugs"),
    "pitch": ("cleaning shoe", "front lugs"),
    "yaw": ("knife", "straw walkers", "front lugs"),
}
_REFERENCE_DRUM_RPM = 850.0
_REFERENCE_LUG_SPEED = 6.0 / 3.6  # m/s, lug level 0.25 at the harvesting speed of X


def condition(numeral: str) -> Condition:
    """The Table 3.1 condition named by ``numeral`` (case-insensitive).

    Raises:
        SignalError: unknown numeral (the message lists the known ones).
    """
    key = numeral.strip().upper()
    if key not in CONDITIONS:
        raise SignalError(
            f"unknown condition {numeral!r}; thesis Table 3.1 has {', '.join(CONDITIONS)}"
        )
    return CONDITIONS[key]


def lines_for(cond: Condition) -> list[Line]:
    """The tonal sources running in ``cond``, with their physical levels."""
    lines: list[Line] = []
    if cond.separation_running:
        drum_level = (cond.drum_rpm / _REFERENCE_DRUM_RPM) ** 2  # imbalance force ~ rpm^2
        lines += [
            Line("drum", cond.drum_rpm / 60.0, drum_level, (1.0, 0.4, 0.2), 0.003, 0.05, 5.0),
            Line("fan", cond.fan_rpm / 60.0, 1.0, (1.0, 0.3), 0.003, 0.05, 5.0),
            Line("roto-thresher", 12.8, 1.0, (1.0,), 0.003, 0.05, 5.0),
            Line("cleaning shoe", 5.1, 1.0, (1.0, 0.6), 0.003, 0.05, 5.0),
            Line("straw walkers", 3.7, 1.0, (1.0, 0.3), 0.003, 0.05, 5.0),
        ]
    if cond.header:
        # a reciprocating knife has odd harmonics
        lines += [
            Line("knife", 9.5, 1.0, (1.0, 0.0, 0.2), 0.003, 0.05, 5.0),
            Line("auger", 5.9, 1.0, (1.0,), 0.003, 0.05, 5.0),
        ]
    v = cond.speed
    if v > 0.0:
        level = 0.25 * v / _REFERENCE_LUG_SPEED  # impact rate and force grow with speed
        lines += [
            Line("front lugs", v / FRONT_LUG_SPACING, level, (1.0, 0.5, 0.25), 0.03, 0.2, 2.0),
            Line("rear lugs", v / REAR_LUG_SPACING, level, (1.0, 0.5, 0.25), 0.03, 0.2, 2.0),
        ]
    return lines


@dataclass(frozen=True)
class SourceSet:
    """The physical sources of one record, before the path gains.

    Attributes:
        sample_rate: Hz.
        principal: ``(6, n)`` each DOF's principal tonal source (participation applied).
        lines: ``(6, n)`` the other tonal sources at each DOF.
        random: ``(6, n)`` the tyre modes at each DOF (random, unevenness-driven).
        floor: ``(6, n)`` the broadband floor at each DOF (random, independent).
        shocks: ``(6, n)`` shock train at each DOF.
        patches: ``(n,)`` the rough-patch indicator in [0, 1] (1 = rough).
    """

    sample_rate: float
    principal: FloatArray
    lines: FloatArray
    random: FloatArray
    floor: FloatArray
    shocks: FloatArray
    patches: FloatArray


def _rng(seed: int, cond: Condition, source: str) -> np.random.Generator:
    # one independent stream per (condition, source): a source's realisation does not
    # depend on which other sources run
    key = zlib.crc32(f"{cond.numeral}/{source}".encode())
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


def _ou(rng: np.random.Generator, n: int, fs: float, tau: float) -> FloatArray:
    """Unit-variance Ornstein-Uhlenbeck process with correlation time ``tau`` s, ``(n,)``."""
    from scipy.signal import lfilter

    a = float(np.exp(-1.0 / (fs * tau)))
    e = rng.standard_normal(n)
    x0 = rng.standard_normal()
    out, _ = lfilter([np.sqrt(1.0 - a * a)], [1.0, -a], e, zi=[a * x0])
    return np.asarray(out, dtype=np.float64)


def _line_wave(line: Line, rng: np.random.Generator, n: int, fs: float) -> FloatArray:
    """One tonal source: jittered speed and amplitude, harmonics up to BAND_HIGH, ``(n,)``."""
    t = np.arange(n) / fs
    drift = np.cumsum(line.speed_jitter * _ou(rng, n, fs, line.time_scale)) / fs
    phase = 2.0 * np.pi * line.frequency * (t + drift)
    sa = line.amplitude_jitter
    amp = np.exp(sa * _ou(rng, n, fs, line.time_scale))
    # unit mean square over this record, not only in expectation: the slow jitter has
    # few independent values in a record, and the source's level is the condition's
    amp /= np.sqrt(np.mean(amp * amp))
    out = np.zeros(n)
    for h, a_h in enumerate(line.harmonics, start=1):
        offset = rng.uniform(0.0, 2.0 * np.pi)
        if a_h > 0.0 and h * line.frequency < BAND_HIGH:
            out += a_h * np.cos(h * phase + offset)
    return line.level * amp * out


def _multisine(rng: np.random.Generator, amplitude: FloatArray, n: int) -> FloatArray:
    """Random-phase multisine with the one-sided amplitude spectrum ``amplitude``, unit RMS.

    Deterministic amplitudes, uniform random phases: the record has exactly the
    prescribed spectrum, so its level does not depend on the seed.
    """
    phases = rng.uniform(0.0, 2.0 * np.pi, amplitude.size)
    spec = amplitude * np.exp(1j * phases)
    spec[0] = 0.0
    x = np.fft.irfft(spec, n)
    rms = float(np.sqrt(np.mean(x * x)))
    return x / rms if rms > 0.0 else x


def _mode_response(f: FloatArray, fn: float, zeta: float) -> FloatArray:
    """|T(f)|, the transmissibility of a base-excited mode (fn Hz, damping zeta)."""
    r = f / fn
    return np.sqrt((1.0 + (2.0 * zeta * r) ** 2) / ((1.0 - r * r) ** 2 + (2.0 * zeta * r) ** 2))


def _band(f: FloatArray, lo: float, hi: float, order: int = 2) -> FloatArray:
    """Butterworth band-pass magnitude, 0 at DC."""
    with np.errstate(divide="ignore"):
        hp = 1.0 / np.sqrt(1.0 + (lo / np.maximum(f, 1e-12)) ** (2 * order))
    lp = 1.0 / np.sqrt(1.0 + (f / hi) ** (2 * order))
    return hp * lp


def _random_level(cond: Condition) -> float:
    if cond.speed > 0.0:
        return float(np.sqrt(cond.speed_kmh / 10.0))  # unevenness power ~ speed
    return 1.0 if cond.separation_running else 0.0


def _random_sources(cond: Condition, seed: int, n: int, fs: float) -> tuple[FloatArray, FloatArray]:
    """Tyre modes and broadband floor at each DOF, each ``(6, n)``.

    The tyre modes are shared (through MODE_PARTICIPATION, so the DOFs are coherent);
    each DOF's sum is scaled to its expected RMS, ``level sqrt(sum of participation^2)``,
    which removes the seed-dependent cross terms of overlapping modes from its level.
    The floor is independent per DOF: flat acceleration from 1 Hz (fourth-order
    roll-off below) to BAND_HIGH, RMS ``level``.
    """
    level = _random_level(cond)
    modes = np.zeros((6, n))
    floor = np.zeros((6, n))
    if level == 0.0:
        return modes, floor
    f: FloatArray = np.asarray(np.fft.rfftfreq(n, 1.0 / fs), dtype=np.float64)
    lo, hi = UNEVENNESS_BAND
    for mode, (fn, zeta) in TYRE_MODES.items():
        # displacement ASD ~ 1/f (ISO 8608, waviness 2) -> acceleration ASD ~ f
        amplitude = _band(f, lo, hi) * _mode_response(f, fn, zeta) * f
        x = _multisine(_rng(seed, cond, f"tyre mode {mode}"), amplitude, n)
        modes += np.outer(MODE_PARTICIPATION[mode], x)
    expected = np.sqrt(np.sum(np.square(list(MODE_PARTICIPATION.values())), axis=0))
    actual = np.sqrt(np.mean(modes * modes, axis=1))
    modes *= (level * np.divide(expected, actual, out=np.zeros(6), where=actual > 0))[:, None]
    # machine and structure broadband: nothing below the tyre modes (fourth-order
    # roll-off under 1 Hz), where content would only cost the rig displacement
    floor_amp = _band(f, 1.0, 1e9, order=4) * (f <= BAND_HIGH)
    for d, name in enumerate(DOF_NAMES):
        floor[d] = level * _multisine(_rng(seed, cond, f"floor {name}"), floor_amp, n)
    return modes, floor


def principal_lines(cond: Condition) -> tuple[str | None, ...]:
    """Name of each DOF's principal tonal source in ``cond`` (None when nothing runs)."""
    running = {line.name for line in lines_for(cond)}
    return tuple(
        next((name for name in PRINCIPAL_LINE[dof] if name in running), None) for dof in DOF_NAMES
    )


def _line_sources(cond: Condition, seed: int, n: int, fs: float) -> tuple[FloatArray, FloatArray]:
    """The principal and the other tonal sources at each DOF, each ``(6, n)``."""
    principal = np.zeros((6, n))
    rest = np.zeros((6, n))
    chosen = principal_lines(cond)
    for line in lines_for(cond):
        wave = _line_wave(line, _rng(seed, cond, f"line {line.name}"), n, fs)
        for d, p in enumerate(LINE_PARTICIPATION[line.name]):
            (principal if chosen[d] == line.name else rest)[d] += p * wave
    return principal, rest


def _shock_rate(cond: Condition) -> float:
    """Shocks per second."""
    if cond.speed > 0.0:
        return SHOCK_DENSITY[cond.surface] * cond.speed
    return STATIONARY_SHOCK_RATE if cond.separation_running else 0.0


def _shock_level(cond: Condition) -> float:
    return cond.speed_kmh / 10.0 if cond.speed > 0.0 else 1.0


def _shock_pulse(cond: Condition) -> float:
    """Passage time of a bump, s."""
    if cond.speed > 0.0:
        return float(np.clip(TYRE_CONTACT_LENGTH / cond.speed, SHOCK_PULSE_MIN, SHOCK_PULSE_MAX))
    return SHOCK_PULSE_MIN


def _shock_responses(dof: str, fs: float, pulse: float) -> list[tuple[float, FloatArray]]:
    """A DOF's responses to a bump: (share of energy, unit-energy acceleration response)
    of its tyre mode and of its structural mode, each ``(m,)`` over 8 s.

    The bump is a half-sine displacement of duration ``pulse`` s; each mode (fn,
    damping zeta) responds with displacement ``H(s) B(s)``, ``H = wn^2/(s^2 + 2 zeta wn s
    + wn^2)``; the acceleration ``s^2 H B`` has no DC and no first moment, so the bump
    leaves the body where it found it (no velocity or displacement drift).
    """
    m = int(round(8.0 * fs))
    t = np.arange(m) / fs
    bump = np.where(t < pulse, np.sin(np.pi * t / pulse), 0.0)
    f = np.fft.rfftfreq(m, 1.0 / fs)
    s = 2j * np.pi * f
    spectrum = np.fft.rfft(bump)
    tyre_fn, tyre_zeta = TYRE_MODES[SHOCK_TYRE_MODE[dof]]
    out = []
    for fn, zeta, share in ((tyre_fn, tyre_zeta, SHOCK_TYRE_SHARE),
                            (SHOCK_MODE[dof], SHOCK_DAMPING, 1.0 - SHOCK_TYRE_SHARE)):
        wn = 2.0 * np.pi * fn
        h = np.fft.irfft(s * s * wn * wn / (s * s + 2.0 * zeta * wn * s + wn * wn) * spectrum, m)
        out.append((share, h / np.sqrt(np.sum(h * h) / fs)))
    return out


def _shock_sources(
    cond: Condition, seed: int, n: int, fs: float, patches: FloatArray
) -> FloatArray:
    """Poisson shock train through each DOF's modes, ``(6, n)``; RMS sqrt(rate) x level.

    The bumps lie on the rough patches: candidates at the condition's rate divided by
    the rough fraction are kept with probability ``patches`` at their instant. Each
    mode's part of the train is scaled to its expected energy: the record's shock energy
    is the condition's (like the track's roughness), only the bumps' places and sizes
    are random.
    """
    from scipy.signal import fftconvolve

    out = np.zeros((6, n))
    rate = _shock_rate(cond)
    if rate == 0.0:
        return out
    rng = _rng(seed, cond, "shocks")
    rough = max(float(np.mean(patches)), 0.05)
    candidates = rng.integers(0, n, rng.poisson(rate * n / fs / rough))
    index = candidates[rng.random(candidates.size) < patches[candidates]]
    count = index.size
    if count == 0:
        return out
    # Rayleigh amplitudes; each DOF sees the bump with its own sign and share (left or
    # right wheel, front or rear axle)
    amplitude = rng.rayleigh(np.sqrt(0.5), count)
    share = rng.uniform(0.5, 1.5, (6, count)) * rng.choice([-1.0, 1.0], (6, count))
    expected_ms = rate * _shock_level(cond) ** 2
    for d, name in enumerate(DOF_NAMES):
        impulses = np.zeros(n)
        np.add.at(impulses, index, amplitude * share[d])
        responses = _shock_responses(name, fs, _shock_pulse(cond))
        for energy, h in responses:
            part = fftconvolve(impulses, h)[:n]
            ms = float(np.mean(part * part))
            if ms > 0.0:
                out[d] += part * np.sqrt(energy * expected_ms / ms)
        # the few bumps of a record overlap at random, which moves energy between the
        # slow tyre ringing and the fast pulse: fix the comfort-weighted energy too (at
        # the single bump's weighted share of the expected energy)
        single = sum(np.sqrt(energy) * h for energy, h in responses)
        expected_w = expected_ms * _weighted_share(single, fs, name)
        actual_w = float(np.mean(out[d] * out[d])) * _weighted_share(out[d], fs, name)
        if actual_w > 0.0:
            out[d] *= np.sqrt(expected_w / actual_w)
    return out


def _weighted_share(x: FloatArray, fs: float, dof: str) -> float:
    """Share of ``x``'s power left by the DOF's comfort weighting (analog response)."""
    from shakerlab.comfort import weighting

    power = np.abs(np.fft.rfft(x)) ** 2
    total = float(power.sum())
    if total == 0.0:
        return 0.0
    f = np.fft.rfftfreq(x.size, 1.0 / fs)
    gain = np.abs(weighting(DOF_WEIGHTINGS[dof]).response(f)) ** 2
    return float(np.dot(power, gain)) / total


def _patches(cond: Condition, seed: int, n: int, fs: float) -> FloatArray:
    """The rough-patch indicator, ``(n,)`` in [0, 1]: 1 on a rough patch, 0 on a smooth one.

    Alternating patches with gamma-distributed (shape 2) lengths: rough patches of mean
    length ROUGH_PATCH[surface] travelled (or ROUGH_PATCH_TIME when stationary, where
    the "patches" are bursts of load), a rough fraction ROUGH_FRACTION, and
    raised-cosine transitions of PATCH_TRANSITION s.
    """
    if cond.speed > 0.0:
        t_rough = ROUGH_PATCH[cond.surface] / cond.speed
        q = ROUGH_FRACTION[cond.surface]
    else:
        t_rough = ROUGH_PATCH_TIME
        q = ROUGH_FRACTION["none"]
    t_smooth = t_rough * (1.0 - q) / q
    rng = _rng(seed, cond, "patches")
    total = n / fs
    state = bool(rng.random() < q)
    edges = [0.0]
    # first patch: a residual length, so that t = 0 is a random point of the sequence
    first = rng.gamma(2.0, (t_rough if state else t_smooth) / 2.0) * rng.random()
    edges.append(first)
    rough = [state]
    while edges[-1] < total:
        state = not state
        rough.append(state)
        edges.append(edges[-1] + rng.gamma(2.0, (t_rough if state else t_smooth) / 2.0))
    t = np.arange(n) / fs
    idx = np.searchsorted(np.asarray(edges), t, side="right") - 1
    indicator = np.asarray(rough, dtype=np.float64)[idx]
    m = max(1, int(round(PATCH_TRANSITION * fs)))
    kernel = np.hanning(m + 2)[1:-1]
    kernel /= kernel.sum()
    padded = np.pad(indicator, (m, m), mode="edge")
    return np.convolve(padded, kernel, mode="same")[m:-m]


def physical_sources(
    cond: Condition | str,
    *,
    sample_rate: float = DEFAULT_RATE,
    duration: float = DEFAULT_DURATION,
    seed: int = DEFAULT_SEED,
) -> SourceSet:
    """Generate the physical sources of condition ``cond`` (before the path gains).

    Raises:
        SignalError: unknown condition, sample rate below 100 Hz (the output carries
            content to 40 Hz and the comfort weightings need 100 Hz), or a duration
            shorter than 10 s.
    """
    c = condition(cond) if isinstance(cond, str) else cond
    fs = float(sample_rate)
    if not np.isfinite(fs) or fs < 100.0:
        raise SignalError(f"sample rate {sample_rate!r} Hz: must be at least 100 Hz")
    if not np.isfinite(duration) or duration < 10.0:
        raise SignalError(f"duration {duration!r} s: must be at least 10 s")
    n = int(round(duration * fs))
    principal, rest = _line_sources(c, int(seed), n, fs)
    patches = _patches(c, int(seed), n, fs)
    modes, floor = _random_sources(c, int(seed), n, fs)
    return SourceSet(
        sample_rate=fs,
        principal=principal,
        lines=rest,
        random=modes,
        floor=floor,
        shocks=_shock_sources(c, int(seed), n, fs, patches),
        patches=patches,
    )


def patch_envelope(patches: FloatArray, contrast: float) -> FloatArray:
    """Envelope ``1 - contrast + contrast * patches``, scaled to unit mean square.

    ``contrast`` 0: steady; 1: the contribution exists on the rough patches only.
    Scaling by the record's mean square keeps the condition's level (the track's
    roughness) and leaves only the arrangement of the patches random.
    """
    if contrast == 0.0:
        return np.ones_like(patches)
    env = 1.0 - contrast + contrast * patches
    ms = float(np.mean(env * env))
    return env / np.sqrt(ms) if ms > 0.0 else np.ones_like(patches)


def band_limit(x: FloatArray, fs: float) -> FloatArray:
    """Zero-phase band limit to BAND_LOW-BAND_HIGH Hz, fade in/out, zero mean; last axis."""
    n = x.shape[-1]
    f = np.fft.rfftfreq(n, 1.0 / fs)
    gain = np.ones_like(f)
    lo0 = BAND_LOW / 2.0
    ramp = (f > lo0) & (f < BAND_LOW)
    gain[f <= lo0] = 0.0
    gain[ramp] = np.sin(0.5 * np.pi * (f[ramp] - lo0) / (BAND_LOW - lo0)) ** 2
    hi1 = BAND_HIGH + 2.0
    ramp = (f > BAND_HIGH) & (f < hi1)
    gain[f >= hi1] = 0.0
    gain[ramp] = np.cos(0.5 * np.pi * (f[ramp] - BAND_HIGH) / (hi1 - BAND_HIGH)) ** 2
    y = np.fft.irfft(np.fft.rfft(x, axis=-1) * gain, n, axis=-1)
    m = int(round(FADE * fs))
    if 0 < 2 * m <= n:
        window = np.ones(n)
        window[:m] = np.sin(0.5 * np.pi * np.arange(m) / m) ** 2
        window[n - m:] = window[:m][::-1]
        y = y * window
        # the fades leave a small mean; remove it with the window's shape so that the
        # record still starts and ends at exactly zero
        y = y - (np.mean(y, axis=-1, keepdims=True) / np.mean(window)) * window
    return y


def modulate(x: FloatArray, patches: FloatArray, contrast: float) -> FloatArray:
    """``x`` modulated by :func:`patch_envelope`, at ``x``'s mean square.

    The envelope has unit mean square, so this is the modulated record's expected mean
    square; fixing it removes the chance correlation of a few patches with the local
    power of a narrow-band source (a tyre mode), which would otherwise move the level
    from one seed to the next.
    """
    if contrast == 0.0:
        return x
    y = patch_envelope(patches, contrast) * x
    ms, ms_y = float(np.mean(x * x)), float(np.mean(y * y))
    return y * np.sqrt(ms / ms_y) if ms_y > 0.0 else y


def combine(
    groups: dict[str, FloatArray], patches: FloatArray, levels: DofLevels, fs: float
) -> FloatArray:
    """One DOF's record, ``(n,)``, from its source groups (``principal``, ``lines``,
    ``random``, ``floor``, ``shocks``, each ``(n,)``) and its calibrated levels."""
    x = (
        modulate(levels.principal * groups["principal"] + levels.lines * groups["lines"],
                 patches, levels.line_contrast)
        + levels.random * modulate(groups["random"], patches, levels.random_contrast)
        + levels.floor * groups["floor"]
        + levels.shocks * groups["shocks"]
    )
    return band_limit(x, fs)


def assemble_dof(sources: SourceSet, dof: int, levels: DofLevels) -> FloatArray:
    """One DOF's record, ``(n,)``, from the sources and that DOF's calibrated levels."""
    groups = {g: getattr(sources, g)[dof] for g in ("principal", "lines", "random", "floor",
                                                     "shocks")}
    return combine(groups, sources.patches, levels, sources.sample_rate)


def assemble(sources: SourceSet, levels: tuple[DofLevels, ...]) -> FloatArray:
    """The six-DOF record, ``(n, 6)`` in m/s^2 and rad/s^2."""
    if len(levels) != 6:
        raise SignalError(f"need levels for 6 DOFs, got {len(levels)}")
    return np.column_stack([assemble_dof(sources, d, lv) for d, lv in enumerate(levels)])


def levels_for(cond: Condition | str) -> tuple[DofLevels, ...]:
    """The calibrated DOF levels ``cond`` uses (its own, or its parent's)."""
    c = condition(cond) if isinstance(cond, str) else cond
    if c.parent not in CALIBRATION:
        raise SignalError(
            f"condition {c.numeral}: no calibrated levels for its parent {c.parent} "
            "(run tools/calibrate_synth.py)"
        )
    return CALIBRATION[c.parent]


def synthesize_array(
    cond: Condition | str,
    *,
    duration: float = DEFAULT_DURATION,
    sample_rate: float = DEFAULT_RATE,
    seed: int = DEFAULT_SEED,
) -> FloatArray:
    """Six-DOF cab-base accelerations of ``cond``, ``(n, 6)``: x y z (m/s^2), roll pitch yaw (rad/s^2)."""
    c = condition(cond) if isinstance(cond, str) else cond
    levels = levels_for(c)
    sources = physical_sources(c, sample_rate=sample_rate, duration=duration, seed=seed)
    return assemble(sources, levels)


def synthesize(
    cond: Condition | str,
    *,
    duration: float = DEFAULT_DURATION,
    sample_rate: float = DEFAULT_RATE,
    seed: int = DEFAULT_SEED,
) -> TimeHistory:
    """Six-DOF cab-base accelerations of thesis Table 3.1 condition ``cond``.

    Args:
        cond: a :class:`Condition` or its numeral (``"IX"``).
        duration: record length, s (default 81.92 s = 65536 samples at 800 Hz).
        sample_rate: Hz, at least 100 (default 800, the rig's rate).
        seed: seed of the random sources; the calibration holds for the default.

    Returns:
        A :class:`~shakerlab.signals.TimeHistory` with channels ``x y z roll pitch
        yaw`` (m/s^2, rad/s^2), metadata naming the condition, seed and whether the
        condition is calibrated.

    Raises:
        SignalError: unknown condition, rate below 100 Hz, duration below 10 s.
    """
    from shakerlab.signals import Channel, TimeHistory

    c = condition(cond) if isinstance(cond, str) else cond
    data = synthesize_array(c, duration=duration, sample_rate=sample_rate, seed=seed)
    descriptions = {
        "x": "longitudinal acceleration at the cab base",
        "y": "lateral acceleration at the cab base",
        "z": "vertical acceleration at the cab base",
        "roll": "angular acceleration about x at the cab base",
        "pitch": "angular acceleration about y at the cab base",
        "yaw": "angular acceleration about z at the cab base",
    }
    channels = [Channel(n, u, descriptions[n]) for n, u in zip(DOF_NAMES, DOF_UNITS, strict=True)]
    metadata = {
        "source": "shakerlab.synth",
        "condition": c.numeral,
        "description": c.description,
        "seed": str(int(seed)),
        "calibrated": "yes" if c.calibrated else f"no (uses the path gains of {c.parent})",
    }
    return TimeHistory(data, float(sample_rate), channels, metadata=metadata)


def bundled_target(cond: str) -> Path:
    """Path of the bundled target file of condition ``cond`` (``"IX"``, ``"XIV"``, ``"XVIII"``).

    The files are RPC III FLOATING_POINT records of :func:`synthesize` with the default
    seed, rate and duration, in DOF channels; regenerate them with
    ``python tools/calibrate_synth.py --write-bundled``.

    Raises:
        SignalError: a condition that is not bundled.
        FileNotFoundError: the package data is missing (a broken install).
    """
    key = cond.strip().upper()
    if key not in BUNDLED_CONDITIONS:
        raise SignalError(
            f"no bundled target for condition {cond!r}; bundled: {', '.join(BUNDLED_CONDITIONS)}"
        )
    ref = resources.files("shakerlab.data").joinpath("targets", f"{key}.rsp")
    path = Path(str(ref))
    if not path.is_file():
        raise FileNotFoundError(f"bundled target {path} is missing; reinstall shakerlab")
    return path
