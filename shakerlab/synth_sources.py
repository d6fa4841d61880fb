"""The physical source model of the synthetic field targets (:mod:`shakerlab.synth`).

The thesis (Deprez 2009, ch. 3.2) saw in the spectra of the cab base of a combine harvester:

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
* **shocks**: bumps on the rough patches at a rate per metre travelled (per second when
  stationary), each a smooth displacement pulse (the tyre envelops an obstacle over its
  contact length) filtered by each DOF's tyre mode and a structural mode; the
  acceleration is the second derivative of the body's displacement, so a bump leaves
  no net velocity or displacement. They give the crest factors above 6 of the
  transport conditions;
* **rough patches** along the track (bursts of load when stationary): alternating
  rough and smooth stretches that modulate the tonal and random contributions.

Each DOF is a sum of these shared sources through fixed participation factors
(:data:`LINE_PARTICIPATION`, :data:`MODE_PARTICIPATION`; e.g. lateral and yaw carry the
roll mode and the knife, longitudinal the pitch mode and the cleaning shoe), so the DOFs
are coherent as on a rigid machine. Weightings assumed (ISO 2631-1, as thesis eq. 2.5
with its 1.4 factors implies): Wd for x and y, Wk for z, We for roll, pitch and yaw.

:func:`physical_sources` generates one record's sources (:class:`SourceSet`, before the
path gains); :mod:`shakerlab.synth` combines them with the calibrated gains into the record.
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.synth_conditions import CONDITIONS, Condition

FloatArray = NDArray[np.float64]

__all__ = [
    "DEFAULT_DURATION",
    "DEFAULT_RATE",
    "DEFAULT_SEED",
    "DOF_WEIGHTINGS",
    "Line",
    "SourceSet",
    "condition",
    "lines_for",
    "patch_envelope",
    "physical_sources",
    "principal_lines",
    "shock_severities",
]


#: ISO 2631-1 frequency weighting assumed per DOF for the calibration against the thesis
DOF_WEIGHTINGS: dict[str, str] = {
    "x": "Wd", "y": "Wd", "z": "Wk", "roll": "We", "pitch": "We", "yaw": "We",
}
DEFAULT_SEED = 2009
DEFAULT_RATE = 800.0
#: 65536 samples at 800 Hz
DEFAULT_DURATION = 81.92


FRONT_LUG_SPACING = 0.27  # m, thesis ch. 3.2.2
REAR_LUG_SPACING = 0.20  # m
BAND_LOW = 0.3  # Hz, high-pass corner of the output (ramp 0.15-0.3 Hz)
BAND_HIGH = 40.0  # Hz, the thesis' anti-alias low-pass (ramp 40-42 Hz)
FADE = 1.0  # s, raised-cosine fade-in and fade-out
#: Hz, the grid the sources are generated on (the thesis' recording rate): the record is
#: band-limited to 42 Hz, so a faster output is its exact (zero-padded spectrum)
#: interpolation
GENERATION_RATE = 200.0
# the random sources' envelope limit (peak / RMS) and the phase iterations that set it
RANDOM_PEAK = 2.2
ENVELOPE_ITERATIONS = 8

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
# shocks per metre travelled (stones, ruts, potholes, joints); per second stationary.
# An unpaved farm track is as rutted and stony as the field it leads to (0.08/m, 0.24
# bumps/s at 11 km/h); a rural paved road has a joint, patch or pothole every 20 m
# (0.05/m, 0.39 bumps/s at 28 km/h): the bumps that lift the machine on its tyres and
# work the cab's suspension into its end stops in transport (thesis ch. 7.2)
SHOCK_DENSITY = {"field": 0.08, "unpaved": 0.08, "paved": 0.05}
STATIONARY_SHOCK_RATE = 0.1
# structural mode each DOF's shocks ring through (Hz), besides the DOF's tyre mode
SHOCK_MODE = {"x": 6.0, "y": 3.0, "z": 7.0, "roll": 3.5, "pitch": 5.0, "yaw": 4.0}
SHOCK_TYRE_MODE = {"x": "pitch", "y": "roll", "z": "bounce", "roll": "roll",
                   "pitch": "pitch", "yaw": "roll"}
SHOCK_DAMPING = 0.15
# share of the bumps on which the tyre bottoms out: their severity is the population's cap
SHOCK_SATURATION = 0.1
SHOCK_CLEARANCE = 1.0  # s, no bump starts in the last second before the fade-out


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
        sample_rate: rate of the source arrays (the generation grid), Hz.
        principal: ``(6, n)`` each DOF's principal tonal source (participation applied).
        lines: ``(6, n)`` the other tonal sources at each DOF.
        random: ``(6, n)`` the tyre modes at each DOF (random, unevenness-driven).
        floor: ``(6, n)`` the broadband floor at each DOF (random, independent).
        shocks: ``(6, n)`` shock train at each DOF.
        patches: ``(n,)`` the rough-patch indicator in [0, 1] (1 = rough).
        output_rate: sample rate of the record assembled from them, Hz.
        n_output: samples of that record (same duration as the ``n`` source samples).
    """

    sample_rate: float
    principal: FloatArray
    lines: FloatArray
    random: FloatArray
    floor: FloatArray
    shocks: FloatArray
    patches: FloatArray
    output_rate: float
    n_output: int


def _rng(seed: int, cond: Condition, source: str) -> np.random.Generator:
    # one independent stream per (condition, source): a source's realisation does not
    # depend on which other sources run
    key = zlib.crc32(f"{cond.numeral}/{source}".encode())
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


def _fixed_phase(name: str) -> float:
    """A phase, rad, fixed by ``name`` alone (not by the seed)."""
    return 2.0 * np.pi * zlib.crc32(name.encode()) / 2.0**32


def _ou(rng: np.random.Generator, n: int, fs: float, tau: float) -> FloatArray:
    """Unit-variance Ornstein-Uhlenbeck process with correlation time ``tau`` s, ``(n,)``."""
    from scipy.signal import lfilter

    a = float(np.exp(-1.0 / (fs * tau)))
    e = rng.standard_normal(n)
    x0 = rng.standard_normal()
    out, _ = lfilter([np.sqrt(1.0 - a * a)], [1.0, -a], e, zi=[a * x0])
    return np.asarray(out, dtype=np.float64)


def _bounded_fluctuation(rng: np.random.Generator, n: int, fs: float, tau: float) -> FloatArray:
    """Smooth random fluctuation with a uniform marginal on (-sqrt 3, sqrt 3) (unit
    variance), correlation time about ``tau`` s, ``(n,)``: an Ornstein-Uhlenbeck process
    through the normal distribution function."""
    from scipy.special import ndtr

    return np.sqrt(3.0) * (2.0 * ndtr(_ou(rng, n, fs, tau)) - 1.0)


def _line_wave(line: Line, rng: np.random.Generator, n: int, fs: float) -> FloatArray:
    """One tonal source: jittered speed and amplitude, harmonics up to BAND_HIGH, ``(n,)``.

    The harmonics keep a phase relation to the fundamental fixed by the mechanism (by
    the source's name, not the seed), so the waveform of a line is the same in every
    record; the log amplitude fluctuates within +-sqrt(3) x ``amplitude_jitter``
    (a bounded fluctuation: a machine's forces do not grow without bound).
    """
    t = np.arange(n) / fs
    drift = np.cumsum(line.speed_jitter * _ou(rng, n, fs, line.time_scale)) / fs
    phase = 2.0 * np.pi * line.frequency * (t + drift) + rng.uniform(0.0, 2.0 * np.pi)
    amp = np.exp(line.amplitude_jitter * _bounded_fluctuation(rng, n, fs, line.time_scale))
    # unit mean square over this record, not only in expectation: the slow jitter has
    # few independent values in a record, and the source's level is the condition's
    amp /= np.sqrt(np.mean(amp * amp))
    out = np.zeros(n)
    for h, a_h in enumerate(line.harmonics, start=1):
        if a_h > 0.0 and h * line.frequency < BAND_HIGH:
            out += a_h * np.cos(h * phase + _fixed_phase(f"{line.name}/{h}"))
    return line.level * amp * out


def _band_gain(f: FloatArray) -> FloatArray:
    """Gain of the output band limit at ``f`` Hz: 0 below BAND_LOW/2, sine-squared ramp
    to 1 at BAND_LOW, 1 to BAND_HIGH, cosine-squared ramp to 0 at BAND_HIGH + 2 Hz."""
    gain = np.ones_like(f)
    lo0 = BAND_LOW / 2.0
    ramp = (f > lo0) & (f < BAND_LOW)
    gain[f <= lo0] = 0.0
    gain[ramp] = np.sin(0.5 * np.pi * (f[ramp] - lo0) / (BAND_LOW - lo0)) ** 2
    hi1 = BAND_HIGH + 2.0
    ramp = (f > BAND_HIGH) & (f < hi1)
    gain[f >= hi1] = 0.0
    gain[ramp] = np.cos(0.5 * np.pi * (f[ramp] - BAND_HIGH) / (hi1 - BAND_HIGH)) ** 2
    return gain


def _weighting_response(dof: str, f: FloatArray) -> NDArray[np.complex128]:
    """Complex analog response of ``dof``'s comfort weighting at ``f`` Hz."""
    from shakerlab.comfort import weighting

    return weighting(DOF_WEIGHTINGS[dof]).response(f)


def _freqs(n: int, fs: float) -> FloatArray:
    """The rfft bins of ``n`` samples at ``fs`` Hz."""
    return np.asarray(np.fft.rfftfreq(n, 1.0 / fs), dtype=np.float64)


@functools.lru_cache(maxsize=16)
def _grid(dof: str, n: int, fs: float) -> tuple[FloatArray, FloatArray, NDArray[np.complex128]]:
    """The rfft bins of ``n`` samples at ``fs`` Hz, the band limit's gain and ``dof``'s
    weighting on them (cached: read-only)."""
    f = _freqs(n, fs)
    gain = _band_gain(f)
    weighting = np.asarray(_weighting_response(dof, f), dtype=np.complex128)
    for a in (f, gain, weighting):
        a.flags.writeable = False
    return f, gain, weighting


def _bounded_multisine(
    rng: np.random.Generator,
    amplitude: FloatArray,
    n: int,
    *,
    weighting: NDArray[np.complex128] | None = None,
) -> FloatArray:
    """Random-phase multisine of ``n`` samples with the one-sided amplitude spectrum
    ``amplitude`` (``n // 2 + 1`` bins), unit RMS, and a bounded envelope.

    The amplitudes are deterministic and the phases random, so the record has exactly
    the prescribed spectrum; the phases are then adjusted so that the envelope (the
    modulus of the analytic signal) stays within RANDOM_PEAK x RMS: limit the envelope,
    restore the amplitude spectrum, repeat (the time-frequency swapping of Van der
    Ouderaa, Schoukens and Renneboog 1988). A Gaussian record's maximum grows without
    bound with its length (about sqrt(2 ln(f T))); this one's stays at the limit, as a
    measured record's crest factor does. With ``weighting`` (complex response on the
    bins) the limit holds for the record seen through that comfort weighting.
    """
    from scipy import fft

    target = amplitude if weighting is None else amplitude * np.abs(weighting)
    target = np.where(np.arange(target.size) == 0, 0.0, target)
    spec = target * np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, target.size))
    for _ in range(ENVELOPE_ITERATIONS):
        x = fft.irfft(spec, n)
        envelope = np.hypot(x, fft.irfft(-1j * spec, n))
        limit = RANDOM_PEAK * float(np.sqrt(np.mean(x * x)))
        x *= np.minimum(1.0, limit / np.maximum(envelope, 1e-300))
        spectrum = fft.rfft(x)
        spec = target * spectrum / np.maximum(np.abs(spectrum), 1e-300)
    if weighting is not None:
        w = np.abs(weighting)
        spec = np.where(w > 0.0, spec / np.where(w > 0.0, weighting, 1.0), 0.0)
    out = np.asarray(fft.irfft(spec, n), dtype=np.float64)
    rms = float(np.sqrt(np.mean(out * out)))
    return out / rms if rms > 0.0 else out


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

    Each tyre mode is a bounded multisine (:func:`_bounded_multisine`) shared by the
    DOFs through MODE_PARTICIPATION, so the DOFs are coherent; each DOF's sum is scaled
    to its expected RMS, ``level sqrt(sum of participation^2)``, which removes the
    seed-dependent cross terms of overlapping modes from its level. The floor is
    independent per DOF: flat acceleration from 1 Hz (fourth-order roll-off below) to
    BAND_HIGH, RMS ``level``, bounded as the DOF's comfort weighting sees it.
    """
    level = _random_level(cond)
    modes = np.zeros((6, n))
    floor = np.zeros((6, n))
    if level == 0.0:
        return modes, floor
    f: FloatArray = np.asarray(np.fft.rfftfreq(n, 1.0 / fs), dtype=np.float64)
    band = _band_gain(f)
    lo, hi = UNEVENNESS_BAND
    for mode, (fn, zeta) in TYRE_MODES.items():
        # displacement ASD ~ 1/f (ISO 8608, waviness 2) -> acceleration ASD ~ f
        amplitude = band * _band(f, lo, hi) * _mode_response(f, fn, zeta) * f
        x = _bounded_multisine(_rng(seed, cond, f"tyre mode {mode}"), amplitude, n)
        modes += np.outer(MODE_PARTICIPATION[mode], x)
    expected = np.sqrt(np.sum(np.square(list(MODE_PARTICIPATION.values())), axis=0))
    actual = np.sqrt(np.mean(modes * modes, axis=1))
    modes *= (level * np.divide(expected, actual, out=np.zeros(6), where=actual > 0))[:, None]
    # machine and structure broadband: nothing below the tyre modes (fourth-order
    # roll-off under 1 Hz), where content would only cost the rig displacement
    floor_amp = band * _band(f, 1.0, 1e9, order=4)
    for d, name in enumerate(DOF_NAMES):
        floor[d] = level * _bounded_multisine(_rng(seed, cond, f"floor {name}"), floor_amp, n,
                                              weighting=_weighting_response(name, f))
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


def shock_severities(u: ArrayLike) -> FloatArray:
    """Severity of the bumps at quantiles ``u`` in [0, 1) of the shock population.

    A bump's raw severity is Rayleigh distributed; the tyre bottoms out on the worst
    ones (the SHOCK_SATURATION share of bumps), whose severity is the cap: a bounded
    distribution with an atom at its top, scaled to unit mean square (the Rayleigh
    second moment below the cap ``c`` is ``2 (1 - exp(-c^2/2))``).
    """
    q = np.asarray(u, dtype=np.float64)
    cap = np.sqrt(-2.0 * np.log(SHOCK_SATURATION))
    raw = np.sqrt(-2.0 * np.log1p(-np.minimum(q, 1.0 - 1e-12)))
    return np.minimum(raw, cap) / np.sqrt(2.0 * (1.0 - SHOCK_SATURATION))


def _shock_response(dof: str, fs: float, pulse: float) -> FloatArray:
    """A DOF's unit-energy acceleration response to a bump, ``(m,)`` over 8 s
    (``sum h^2 / fs = 1``): its tyre mode (SHOCK_TYRE_SHARE of the energy) and its
    structural mode.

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
    out = np.zeros(m)
    for fn, zeta, share in ((tyre_fn, tyre_zeta, SHOCK_TYRE_SHARE),
                            (SHOCK_MODE[dof], SHOCK_DAMPING, 1.0 - SHOCK_TYRE_SHARE)):
        wn = 2.0 * np.pi * fn
        h = np.fft.irfft(s * s * wn * wn / (s * s + 2.0 * zeta * wn * s + wn * wn) * spectrum, m)
        out += np.sqrt(share) * h / np.sqrt(np.sum(h * h) / fs)
    return out / np.sqrt(np.sum(out * out) / fs)


def _shock_sources(
    cond: Condition, seed: int, n: int, fs: float, patches: FloatArray
) -> FloatArray:
    """The shock train through each DOF's modes, ``(6, n)``; RMS sqrt(rate) x level.

    A record of T s holds the condition's shock population: ``rate x T`` bumps (rounded
    at random), at the quantiles of :func:`shock_severities` (one per stratum) in random
    order, at stratified random places on the rough patches clear of the fades. A
    longer record holds more bumps of the same population, so its worst bump is near the
    population's cap at any length from a few bumps on, and its sums of squares and
    fourth powers are the population's. Each bump lifts the machine (z) under one wheel:
    left or right sets the sign of y, roll and yaw, front or rear that of x, pitch and
    yaw. Each DOF's train is scaled to its expected comfort-weighted energy, so that only
    the overlaps of the bumps' ringing are left to chance.
    """
    from scipy.signal import fftconvolve

    out = np.zeros((6, n))
    rate = _shock_rate(cond)
    if rate == 0.0:
        return out
    rng = _rng(seed, cond, "shocks")
    duration = n / fs
    count = int(np.floor(rate * duration + rng.random()))
    t = np.arange(n) / fs
    clear = (t >= FADE) & (t <= duration - FADE - SHOCK_CLEARANCE)
    rough_time = np.cumsum(patches * clear)
    if count == 0 or rough_time[-1] <= 0.0:
        return out
    places = (np.arange(count) + 0.5 + rng.uniform(-0.25, 0.25, count)) / count * rough_time[-1]
    index = np.minimum(np.searchsorted(rough_time, places), n - 1)
    quantiles = (rng.permutation(count) + rng.random(count)) / count
    # the worst bump of a record of a minute or more is one on which the tyre bottoms out
    quantiles[np.argmax(quantiles)] = 1.0
    severity = shock_severities(quantiles)
    side = rng.choice([-1.0, 1.0], count)
    axle = rng.choice([-1.0, 1.0], count)
    signs = {"x": axle, "y": side, "z": np.ones(count), "roll": side, "pitch": axle,
             "yaw": side * axle}
    m = int(round(8.0 * fs))
    level = _shock_level(cond)
    for d, name in enumerate(DOF_NAMES):
        response = _shock_response(name, fs, _shock_pulse(cond))
        impulses = np.zeros(n)
        np.add.at(impulses, index, severity * signs[name])
        train = fftconvolve(impulses, response)[:n]
        # expected weighted mean square: rate x (unit mean-square severities) x the
        # weighted energy of the unit-energy response
        _fh, gain_h, weighting_h = _grid(name, m, fs)
        wh = np.abs(np.fft.rfft(response)) * np.abs(weighting_h) * gain_h
        expected = rate * level**2 * _power_ms(wh * wh, m) * m / fs
        _f, gain, weighting = _grid(name, n, fs)
        wt = np.abs(np.fft.rfft(train)) * np.abs(weighting) * gain
        actual = _power_ms(wt * wt, n)
        out[d] = train * np.sqrt(expected / actual) if actual > 0.0 else train
    return out


def _patches(cond: Condition, seed: int, n: int, fs: float) -> FloatArray:
    """The rough-patch indicator, ``(n,)`` in [0, 1]: 1 on a rough patch, 0 on a smooth one.

    Alternating patches with gamma-distributed (shape 2) lengths: rough patches of mean
    length ROUGH_PATCH[surface] travelled (or ROUGH_PATCH_TIME when stationary, where
    the "patches" are bursts of load), and raised-cosine transitions of PATCH_TRANSITION
    s. The rough and the smooth lengths are then scaled so that the record's rough
    fraction is exactly the condition's ROUGH_FRACTION: only the arrangement of the
    patches is random, not how much of the track is rough.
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
    # first patch: a residual length, so that t = 0 is a random point of the sequence
    lengths = [rng.gamma(2.0, (t_rough if state else t_smooth) / 2.0) * rng.random()]
    rough = [state]
    while sum(lengths) < total:
        state = not state
        rough.append(state)
        lengths.append(rng.gamma(2.0, (t_rough if state else t_smooth) / 2.0))
    seg = np.asarray(lengths)
    is_rough = np.asarray(rough)
    # the parts of the segments inside the record, then the exact rough fraction
    ends = np.minimum(np.cumsum(seg), total)
    inside = np.diff(np.concatenate([[0.0], ends]))
    r_total, s_total = float(inside[is_rough].sum()), float(inside[~is_rough].sum())
    if r_total > 0.0 and s_total > 0.0:
        inside = np.where(is_rough, inside * q * total / r_total,
                          inside * (1.0 - q) * total / s_total)
    edges = np.concatenate([[0.0], np.cumsum(inside)])
    t = np.arange(n) / fs
    idx = np.minimum(np.searchsorted(edges, t, side="right") - 1, is_rough.size - 1)
    indicator = is_rough.astype(np.float64)[idx]
    m = max(1, int(round(PATCH_TRANSITION * fs)))
    kernel = np.hanning(m + 2)[1:-1]
    kernel /= kernel.sum()
    padded = np.pad(indicator, (m, m), mode="edge")
    return np.convolve(padded, kernel, mode="same")[m:-m]


def _generation_size(n: int, fs: float) -> int:
    """Samples of the generation grid for an output record of ``n`` samples at ``fs``."""
    if fs <= GENERATION_RATE:
        return n
    return int(np.ceil(n * GENERATION_RATE / fs))


def physical_sources(
    cond: Condition | str,
    *,
    sample_rate: float = DEFAULT_RATE,
    duration: float = DEFAULT_DURATION,
    seed: int = DEFAULT_SEED,
) -> SourceSet:
    """Generate the physical sources of condition ``cond`` (before the path gains).

    The sources are generated on a grid of about GENERATION_RATE (the output's length,
    ``ceil(n GENERATION_RATE / sample_rate)`` samples); :func:`combine` interpolates the
    band-limited record exactly to ``sample_rate``.

    Raises:
        SignalError: unknown condition, sample rate below 100 Hz (the output carries
            content to 40 Hz and the comfort weightings need 100 Hz), or a duration
            shorter than 10 s.
    """
    c = condition(cond) if isinstance(cond, str) else cond
    fs_out = float(sample_rate)
    if not np.isfinite(fs_out) or fs_out < 100.0:
        raise SignalError(f"sample rate {sample_rate!r} Hz: must be at least 100 Hz")
    if not np.isfinite(duration) or duration < 10.0:
        raise SignalError(f"duration {duration!r} s: must be at least 10 s")
    n_out = int(round(duration * fs_out))
    n = _generation_size(n_out, fs_out)
    fs = fs_out * n / n_out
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
        output_rate=fs_out,
        n_output=n_out,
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


def _power_ms(power: FloatArray, n: int) -> float:
    """Mean square of the ``n``-sample record whose rfft has squared modulus ``power``."""
    total = 2.0 * float(np.sum(power)) - float(power[0])
    if n % 2 == 0:
        total -= float(power[-1])
    return total / (n * n)
