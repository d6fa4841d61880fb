"""The rig's calibrated twin: the rig file's simulated hexapod with its uncertain physical
parameters fitted to the identification's own records, and the first drive iterated on it.

Why: the first drive of TWR is the inverse of a linear model applied to the target (eq.
7.1). A servo-hydraulic rig is not linear where a target lives: the seal friction jumps at
every leg reversal and rings the platform, and for a target with one dominant axis that
ringing is larger than the small axes' targets (ch. 7.1.4), so the first play of a
vertical-dominant road on a heavy rig is three times worse than no drive. A simulator of
the rig predicts that ringing, but only when its payload, friction, valves and oil are the
rig's: the rig file's nominal values are not (a variant 30 % off in friction misses half of
a correction above 20 Hz).

:func:`calibrate` fits :data:`PARAMETERS` by least squares on the time records the
identification played anyway (no extra rig time): the simulated sensors, driven by the
identification's leg drives, against the measured ones. :func:`twin_first_drive` then
iterates the engine offline on the calibrated, noise-free twin and returns its best drive,
which the rig plays as its first (``ReplicationOptions.first_drive = "twin"``).

The twin can only be as right as the simulator's structure: on a rig whose physics the
simulator lacks, the fit leaves a residual (:attr:`Twin.residual`), and a twin whose
residual is above :data:`MAX_RESIDUAL` is not used (the inverse's first drive is).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import ReplicationError
from shakerlab.twr.options import TWIN_TRUST_MAX

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.iteration import Replication
    from shakerlab.twr.options import Gain

FloatArray = NDArray[np.float64]

#: The fitted parameters: name -> (rig-file attribute, unit, lower and upper bound
#: relative to the rig file's value or, for the CoG, absolute in m, and whether the
#: parameter is fitted in log). The payload's principal moments of inertia about its CoG
#: are fitted along the rig file's axes (its products of inertia scale with the mean of
#: the three); the seal's static friction scales with its Coulomb friction.
PARAMETERS: dict[str, tuple[str, str, float, float, bool]] = {
    "payload_mass": ("payload.mass", "kg", 0.2, 2.5, False),
    "cog_x": ("payload.cog[0]", "m", -0.5, 0.5, False),
    "cog_y": ("payload.cog[1]", "m", -0.5, 0.5, False),
    "cog_z": ("payload.cog[2]", "m", 0.02, 1.5, False),
    "inertia_x": ("payload.inertia[0][0]", "kg m^2", 0.1, 10.0, True),
    "inertia_y": ("payload.inertia[1][1]", "kg m^2", 0.1, 10.0, True),
    "inertia_z": ("payload.inertia[2][2]", "kg m^2", 0.1, 10.0, True),
    "valve_bandwidth": ("valve.bandwidth", "Hz", 0.3, 2.5, False),
    "seal_friction": ("cylinder.coulomb_friction", "N", 0.15, 8.0, True),
    "bulk_modulus": ("hydraulics.bulk_modulus", "Pa", 0.3, 2.0, False),
    "first_mode": ("platform.first_mode_frequency", "Hz", 0.5, 1.6, False),
}
_ABSOLUTE = ("cog_x", "cog_y", "cog_z")
#: Typical change of each parameter, for the optimiser's scaling (relative, or m).
_SCALE = {"payload_mass": 0.2, "cog_x": 0.1, "cog_y": 0.1, "cog_z": 0.1, "inertia_x": 0.3,
          "inertia_y": 0.3, "inertia_z": 0.3, "valve_bandwidth": 0.2,
          "seal_friction": 0.3, "bulk_modulus": 0.15, "first_mode": 0.08}

#: Largest mean-square residual (sensors, each divided by its RMS) of a usable twin. Set on
#: four development cases (not the robustness family): twins the fit left at 0.007 and 0.086
#: made the first play 7x and 2x better than the inverse's, one left at 0.39 made it 1.8x
#: worse; the exact twin leaves the sensors' noise (1e-5 to 1e-4).
MAX_RESIDUAL = 0.15

#: Finite-difference step of the fit's Jacobian, relative to each parameter's typical change.
STEP = 0.05

#: Stage 1 of the fit sees the response below this share of the rig file's plate mode.
LOW_PASS = 0.6

#: Points of stage 2's scan of the plate mode over its bounds.
MODE_SCAN = 12

#: Transient at the start of each identification record left out of the fit, s.
SKIP = 1.0

#: Hz: the band edges of a twin correction's band search (:func:`twin_correction`,
#: ``twin_search``; its bands run from 0 to the first edge and from the last to the
#: correction band's top). Above 16 Hz the friction's ringing and the plate mode want
#: other gains than the band below: with one 16-40 Hz band (the indicators' PSD band)
#: heavy-slow x vertical-dominant played 2.36 and, sixth, 1.83 x tolerance; with these
#: 1.86 and 1.75. Set on four development cases (not the robustness family), like the
#: gains below.
SEARCH_EDGES = (4.0, 8.0, 16.0, 25.0)
#: The band search's first gain in each band, its growth after an offline play that
#: improved, its division after one that did not, the largest gain, and the gain below
#: which a band is given up.
SEARCH_GAIN = 0.3
SEARCH_GROWTH = 1.5
SEARCH_SHRINK = 3.0
SEARCH_MAX_GAIN = 1.0
SEARCH_MIN_GAIN = 0.03

#: The twin's trust: the share of the rig's worst DOF over its tolerance that one twin
#: correction may promise to remove (the band search stops there): from the option
#: ``twin_trust`` at the start, at most :data:`~shakerlab.twr.options.TWIN_TRUST_MAX`;
#: halved after a play that realised less than :data:`TRUST_SHRINK_BELOW` of the promise,
#: grown 1.5x after one that realised more than :data:`TRUST_GROW_ABOVE` (a trust region,
#: with the twin as the model).
TRUST_SHRINK_BELOW = 0.25
TRUST_GROW_ABOVE = 0.75


@dataclass(frozen=True)
class Twin:
    """A calibrated twin.

    Attributes:
        rig: the rig file with the fitted values (its sensors noise-free).
        values: fitted value per :data:`PARAMETERS` name (SI).
        nominal: the rig file's value per name.
        residual: mean square of the normalised sensor residual after the fit.
        initial_residual: the same with the rig file's values.
        records: how many identification records the fit used.
        simulations: simulator runs the fit took.
        compute_time: wall time of the fit, s.
    """

    rig: Rig
    values: dict[str, float]
    nominal: dict[str, float]
    residual: float
    initial_residual: float
    records: int
    simulations: int
    compute_time: float

    @property
    def usable(self) -> bool:
        """True when the residual is at most :data:`MAX_RESIDUAL`."""
        return self.residual <= MAX_RESIDUAL

    def to_dict(self) -> dict[str, Any]:
        """Plain record (run file, ``--json``)."""
        return {"values": dict(self.values), "nominal": dict(self.nominal), "residual": self.residual,
                "initial_residual": self.initial_residual, "usable": self.usable, "records": self.records,
                "simulations": self.simulations, "compute_time_s": self.compute_time}

    def table(self) -> str:
        """One line per parameter: rig file, fitted, ratio."""
        lines = [f"{'parameter':16s} {'rig file':>11s} {'fitted':>11s}"]
        for name, (_, unit, *_rest) in PARAMETERS.items():
            lines.append(f"{name:16s} {self.nominal[name]:11.4g} {self.values[name]:11.4g} {unit}")
        lines.append(f"residual {self.initial_residual:.3g} -> {self.residual:.3g} "
                     f"({'used' if self.usable else 'not used: above ' + format(MAX_RESIDUAL, 'g')})")
        return "\n".join(lines)


def nominal_values(rig: Rig) -> dict[str, float]:
    """The rig file's value of every :data:`PARAMETERS` entry (SI)."""
    cog = np.asarray(rig.payload.cog, dtype=float)
    inertia = np.asarray(rig.payload.inertia, dtype=float)
    return {"payload_mass": float(rig.payload.mass), "cog_x": float(cog[0]), "cog_y": float(cog[1]),
            "cog_z": float(cog[2]), "inertia_x": float(inertia[0, 0]), "inertia_y": float(inertia[1, 1]),
            "inertia_z": float(inertia[2, 2]), "valve_bandwidth": float(rig.valve.bandwidth),
            "seal_friction": float(rig.cylinder.coulomb_friction),
            "bulk_modulus": float(rig.hydraulics.bulk_modulus),
            "first_mode": float(rig.platform.first_mode_frequency)}


def twin_rig(rig: Rig, values: dict[str, float], *, noise: bool = False) -> Rig:
    """``rig`` with the :data:`PARAMETERS` set to ``values`` (missing ones kept).

    Args:
        rig: the rig file.
        values: SI values by parameter name.
        noise: keep the sensors' noise (False: a noise-free twin).
    """
    v = {**nominal_values(rig), **values}
    i0 = np.asarray(rig.payload.inertia, dtype=float)
    diag = np.array([v["inertia_x"], v["inertia_y"], v["inertia_z"]])
    inertia = i0 * (float(np.mean(diag)) / max(float(np.mean(np.diag(i0))), 1e-12))
    inertia[np.diag_indices(3)] = diag
    payload = replace(rig.payload, mass=v["payload_mass"], cog=np.array([v["cog_x"], v["cog_y"], v["cog_z"]]),
                      inertia=inertia)
    f_c = float(rig.cylinder.coulomb_friction)
    ratio = v["seal_friction"] / f_c if f_c > 0 else 1.0
    cylinder = replace(rig.cylinder, coulomb_friction=v["seal_friction"],
                       static_friction=float(rig.cylinder.static_friction) * ratio)
    out = replace(rig, payload=payload, cylinder=cylinder,
                  valve=replace(rig.valve, bandwidth=v["valve_bandwidth"]),
                  hydraulics=replace(rig.hydraulics, bulk_modulus=v["bulk_modulus"]),
                  platform=replace(rig.platform, first_mode_frequency=v["first_mode"]))
    if not noise:
        out = replace(out, sensors=replace(out.sensors, noise_density=0.0))
    return out


def _vector(values: dict[str, float], nominal: dict[str, float]) -> FloatArray:
    x = []
    for name, (*_, log) in PARAMETERS.items():
        if name in _ABSOLUTE:
            x.append(values[name])
        else:
            r = values[name] / nominal[name]
            x.append(math.log(r) if log else r)
    return np.array(x)


def _values(x: FloatArray, nominal: dict[str, float]) -> dict[str, float]:
    out = {}
    for xi, (name, (*_, log)) in zip(x, PARAMETERS.items(), strict=True):
        if name in _ABSOLUTE:
            out[name] = float(xi)
        else:
            out[name] = nominal[name] * (math.exp(xi) if log else float(xi))
    return out


def _bounds() -> tuple[FloatArray, FloatArray]:
    lo, hi = [], []
    for _, _, a, b, log in PARAMETERS.values():
        lo.append(math.log(a) if log else a)
        hi.append(math.log(b) if log else b)
    return np.array(lo), np.array(hi)


def simulate_records(rig: Rig, drives: Sequence[TimeHistory]) -> list[FloatArray]:
    """The simulated sensors ``(n, n_sensors)`` of each leg-drive record, every one from rest."""
    from shakerlab.simulator import SimulatorBackend

    backend = SimulatorBackend(rig, seed=0, noise="repeat")
    out = []
    with backend:
        backend.arm()
        for d in drives:
            r = backend.play(d)
            out.append(np.column_stack([r.column(n) for n in rig.response_names]))
    return out


def calibrate(rig: Rig, drives: Sequence[TimeHistory], responses: Sequence[TimeHistory], *,
              records: int = 2, max_evaluations: int = 320) -> Twin:
    """Fit :data:`PARAMETERS` of ``rig`` to ``records`` of the rig's played records (the
    identification's last step: :attr:`Identification.drives`, ``.responses``).

    The records are spread over the experiments (each excites every leg with another
    phase pattern). The residual is every sensor's simulated minus measured acceleration
    after :data:`SKIP`, divided by that sensor's measured RMS; it is minimised by
    scipy's bounded trust-region least squares from the rig file's values, in three
    stages: (1) everything but the plate's first mode, on the residual below
    :data:`LOW_PASS` times that mode (the mode lines up with the response only near its
    own frequency, and a start far from it leaves the rest in a false minimum); (2) a
    scan of the mode over its bounds; (3) all together, on the full band.

    Args:
        rig: the rig file (the structure and the starting values).
        drives, responses: played leg-drive records and the sensors' response to each.
        records: records used, spread over them (12 s each from an identification).
        max_evaluations: residual evaluations (each a simulation of the records, plus
            one per parameter for every Jacobian).

    Raises:
        ReplicationError: no records, unequal numbers of them, or records in other channels.
    """
    from scipy.optimize import least_squares

    if not drives or len(drives) != len(responses):
        raise ReplicationError(f"calibrating a twin needs played records: {len(drives)} drives and "
                               f"{len(responses)} responses given")
    t0 = time.perf_counter()
    n_all = len(drives)
    pick = sorted({int(i) for i in np.linspace(0, n_all, max(1, min(records, n_all)), endpoint=False)})
    played = [drives[i] for i in pick]
    meas = []
    for i in pick:
        r = responses[i]
        if r.n_samples != drives[i].n_samples:
            raise ReplicationError(f"record {i}: response has {r.n_samples} samples, its drive {drives[i].n_samples}")
        missing = [n for n in rig.response_names if n not in r.names]
        if missing:
            raise ReplicationError(f"identification record {i} lacks sensor channels {missing}")
        meas.append(np.column_stack([r.column(n) for n in rig.response_names]))
    skip = int(SKIP * rig.sample_rate)
    meas = [m[skip:] for m in meas]
    scale = np.std(np.vstack(meas), axis=0)
    scale[scale <= 0] = 1.0
    nominal = nominal_values(rig)
    count = [0]
    size = sum(m.size for m in meas)

    fs = float(rig.sample_rate)
    names = list(PARAMETERS)
    mode = names.index("first_mode")
    lo, hi = _bounds()
    xs = np.array([_SCALE[n] for n in PARAMETERS])
    step = STEP * xs
    cache: dict[tuple[bytes, float], FloatArray] = {}

    def lowpassed(res: FloatArray, f_hi: float) -> FloatArray:
        if f_hi >= fs / 2:
            return res
        spec = np.fft.rfft(res, axis=0)
        spec[np.fft.rfftfreq(res.shape[0], 1.0 / fs) > f_hi] = 0.0
        return np.fft.irfft(spec, res.shape[0], axis=0)

    def residual(x: FloatArray, f_hi: float) -> FloatArray:
        key = (np.asarray(x, dtype=float).tobytes(), f_hi)
        if key in cache:
            return cache[key]
        count[0] += 1
        try:
            sims = simulate_records(twin_rig(rig, _values(x, nominal)), played)
            res = np.concatenate([lowpassed((s[skip:] - m) / scale, f_hi).ravel()
                                  for s, m in zip(sims, meas, strict=True)])
        except Exception:     # a parameter set the simulator cannot run counts as far off
            res = np.full(size, 10.0)
        if not np.all(np.isfinite(res)):
            res = np.full(size, 10.0)
        if len(cache) > 64:
            cache.clear()
        cache[key] = res
        return res

    def fit(x: FloatArray, free: list[int], f_hi: float, budget: int) -> FloatArray:
        def fun(z: FloatArray) -> FloatArray:
            y = x.copy()
            y[free] = z
            return residual(y, f_hi)

        def jac(z: FloatArray) -> FloatArray:
            # forward differences with a step per parameter: scipy's relative step is ~1e-8
            # for a parameter at 0 (the CoG's and the log ones' start), below what the
            # simulation resolves, and the fit then never moves them
            f0 = fun(z)
            cols = []
            for j, i in enumerate(free):
                h = step[i] if z[j] + step[i] <= hi[i] else -step[i]
                zj = z.copy()
                zj[j] += h
                cols.append((fun(zj) - f0) / h)
            return np.column_stack(cols)

        sol = least_squares(fun, x[free], jac=jac, bounds=(lo[free], hi[free]), x_scale=xs[free],
                            max_nfev=max(1, budget // (len(free) + 1)))
        out = x.copy()
        out[free] = sol.x
        return out

    def cost(x: FloatArray) -> float:
        return float(np.mean(residual(x, np.inf) ** 2))

    x = np.clip(_vector(nominal, nominal), lo + 1e-9, hi - 1e-9)
    r0 = cost(x)
    # 1. everything but the plate's mode, on the response well below it
    below = [i for i in range(len(names)) if i != mode]
    x = fit(x, below, LOW_PASS * nominal["first_mode"], max_evaluations // 2)
    # 2. the plate's mode: a scan (the residual has a minimum at each mode it can line up)
    grid = np.linspace(lo[mode], hi[mode], MODE_SCAN)
    trials = [x.copy() for _ in grid]
    for t, g in zip(trials, grid, strict=True):
        t[mode] = g
    x = min([x, *trials], key=cost)
    # 3. all together, full band
    x = fit(x, list(range(len(names))), np.inf, max_evaluations - max_evaluations // 2)
    final = residual(x, np.inf)
    sol_fun, sol_x = final, x
    values = _values(sol_x, nominal)
    return Twin(rig=twin_rig(rig, values), values=values, nominal=nominal,
                residual=float(np.mean(sol_fun ** 2)), initial_residual=r0,
                records=len(pick), simulations=count[0], compute_time=time.perf_counter() - t0)


def twin_first_drive(rep: Replication, twin: Twin, *, plays: int) -> tuple[TimeHistory, list[float]]:
    """Iterate ``rep``'s target ``plays`` times offline on ``twin`` (noise-free), from
    ``rep``'s model; returns the best drive (leg channels) and each offline play's worst
    true RMS error ratio."""
    best, worst, _ = _offline(rep, twin, plays=plays, gain=rep.options.gain)
    return best, worst


def twin_correction(rep: Replication, twin: Twin, drive: TimeHistory, response: TimeHistory, *,
                    plays: int, search: int = 0, floor: float = 0.0) -> tuple[TimeHistory, list[float], float]:
    """The drive after ``drive`` solved offline on ``twin``: the rig's response to ``drive``
    differs from the twin's by what the twin does not know (noise, unmodelled physics); that
    difference, band-limited, is added to the target, and ``plays`` engine iterations on the
    twin from ``drive`` solve for it. The best of them is returned (``drive`` itself when no
    correction improves on it on the twin), with every offline play's worst true RMS error
    ratio (the first is ``drive``'s on the twin, which is the rig's error).

    Why: the engine's linear correction mispredicts where the seal friction acts (a model
    error of 0.7 above 16 Hz), and from a good first drive it then makes the next play
    worse; on the twin a correction is tried, and kept only if it helps, without rig time.
    The offline corrections use ``twin_gain`` (0.15): from a good drive a full-gain
    correction overshoots on the twin too (heavy-slow x vertical-dominant, exact twin, the
    offline play after the rig's 0.403: 0.63 at gain 0.8, 0.36 at 0.3, 0.355 at 0.15; the
    rig's plays then 0.403, 0.369, 0.370 and stop at 0.8, 0.403 ... 0.250 at 0.3, 0.403 ...
    0.203 in 6 at 0.15).

    After them, with ``search`` > 0, a band search (:func:`_band_search`) goes on from the
    better of ``drive`` and their best, by the worst DOF over its tolerance: the error is
    corrected one band (:data:`SEARCH_EDGES`) at a time (the band holding the most of it
    first), each band at its own gain, kept where the twin improves, from the rig's model
    (not the offline plays' secant updates, which made the search find almost nothing).
    The engine's corrections move every band at one gain, and from a good drive a
    correction that helps in one band makes another worse (light-soft x XVIII, calibrated
    twin: the rig's second play 1.30 x tolerance after the engine's 8 offline corrections,
    0.91 with the band search after them).

    Args:
        rep: the rig's replication (its target, model, band and options).
        twin: a calibrated twin.
        drive: the leg drive the rig played.
        response: the rig's response to it (its sensors).
        plays: offline corrections on the twin.
        search: offline plays of the band search (0: none).
        floor: the band search stops once the twin's worst DOF over tolerance is at or
            below this (the trust region: what one correction may promise).

    Returns:
        The drive (legs), every offline play's worst true RMS error ratio, and the twin's
        worst DOF over tolerance for that drive (what it predicts the rig will show).
    """
    return _offline(rep, twin, plays=plays + 1, gain=rep.options.twin_gain, start=(drive, response),
                    search=search, floor=floor)


def next_trust(trust: float, *, base: float, predicted: float, realised: float) -> float:
    """The twin's trust after a play of a drive it corrected (a trust region's update, the
    twin being the model): ``base`` is the worst DOF over its tolerance of the play the
    correction was solved from, ``predicted`` the twin's for the corrected drive, and
    ``realised`` the rig's. Halved when the rig realised less than
    :data:`TRUST_SHRINK_BELOW` of the promised improvement (or got worse), grown 1.5x (to
    at most :data:`~shakerlab.twr.options.TWIN_TRUST_MAX`) when it realised more than
    :data:`TRUST_GROW_ABOVE`; unchanged when nothing was promised (the twin found no
    improvement, or made no prediction: NaN)."""
    promised = base - predicted
    if not promised > 0:
        return trust
    ratio = (base - realised) / promised
    if ratio < TRUST_SHRINK_BELOW:
        return trust / 2.0
    if ratio > TRUST_GROW_ABOVE:
        return min(trust * 1.5, TWIN_TRUST_MAX)
    return trust


def _offline(rep: Replication, twin: Twin, *, plays: int, gain: Gain,
             start: tuple[TimeHistory, TimeHistory] | None = None, search: int = 0,
             floor: float = 0.0) -> tuple[TimeHistory, list[float], float]:
    """``plays`` engine plays of ``rep``'s target on the noise-free ``twin``, at ``gain``:
    from ``rep``'s model and its inverse's drive, or, with ``start`` (a drive and the rig's
    response to it), from that drive with the rig's difference from the twin added to the
    target (its twin play is the first), then ``search`` plays of the band search down to
    ``floor``. Returns the best drive, every play's worst true RMS error ratio, and the
    best drive's worst DOF over ``rep``'s tolerance on the twin (NaN without the search)."""
    from shakerlab.simulator import SimulatorBackend
    from shakerlab.twr.indicators import band_limit

    stop = replace(rep.options.stop, max_iterations=plays, patience=plays, max_divergences=plays,
                   tolerance=1e-3)
    opts = replace(rep.options, stop=stop, first_drive="inverse", twin_corrections=0, fatigue=False,
                   comfort=False, gain=gain)
    backend = SimulatorBackend(twin.rig, seed=0, noise="repeat")
    worst: list[float] = []
    with backend:
        if start is None:
            inner = type(rep)(twin.rig, backend, rep.target, options=opts)   # a Replication
            inner.use_model(rep.model if rep.model is not None else rep.fine_model)
        else:
            drive, response = start
            backend.arm()
            own = backend.play(drive)
            shift = band_limit(rep.response_in_target_channels(own).data
                               - rep.response_in_target_channels(response).data, rep.fs, rep.options.band)
            inner = type(rep)(twin.rig, backend, rep.target_shifted(shift), options=opts)
            inner.use_model(rep.fine_model)
            inner.resume(drive, iteration=1, response=own)
            assert inner.last_indicators is not None     # resume absorbed the rig's play
            worst.append(inner.last_indicators.worst_rms_ratio)
        for res in inner.iterate():
            worst.append(float(res.indicators.rms_ratio.max()))
            if res.iteration >= plays:
                break
        if not search:
            return inner.best_drive, worst, math.nan
        search_from = [inner.best_drive] if start is None else [start[0], inner.best_drive]
        inner.use_model(rep.fine_model)     # the rig's model, not the offline plays' secant updates
        return _band_search(inner, search_from, plays=search, tolerances=rep.tolerances,
                            floor=floor, worst=worst)


def _band_search(inner: Replication, drives: Sequence[TimeHistory], *, plays: int,
                 tolerances: FloatArray, floor: float, worst: list[float]) -> tuple[TimeHistory, list[float], float]:
    """The band search of :func:`twin_correction` on ``inner`` (a replication on the twin,
    its backend armed): from the best of ``drives`` (leg drives, scored by playing them),
    up to ``plays`` offline plays, each correcting one band (:data:`SEARCH_EDGES`) of the last kept play's
    error at that band's gain; an improvement is kept (and the band's gain grows), a
    failure divides the gain, and a band whose gain falls below :data:`SEARCH_MIN_GAIN` is
    given up; the search ends when every band is, when the budget is spent, or when the
    worst DOF over ``tolerances`` is at or below ``floor``. Appends every play's worst true
    RMS error ratio to ``worst``; returns the kept drive (legs), ``worst``, and its score."""
    import scipy.fft

    def play(d: FloatArray) -> tuple[float, FloatArray]:
        played = inner.trial(d)
        if played is None:
            return math.inf, np.zeros((0, 0))      # never kept: the rig may not play it
        ind, error = played
        worst.append(ind.worst_rms_ratio)
        return ind.over_tolerance(tolerances), error

    starts = [inner.drive_from_legs(d) for d in drives]
    score, error, drive = min(((*play(d), d) for d in starts), key=lambda t: t[0])
    edges = [0.0, *SEARCH_EDGES, math.inf]
    f = inner.line_frequencies
    masks = [((f >= lo) & (f < hi)).astype(float) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    gains = [SEARCH_GAIN] * len(masks)
    given_up: set[int] = set()
    spent = 0
    while spent < plays and score > floor:
        spec = np.abs(scipy.fft.rfft(error * inner.weights[None, :], axis=0)[inner.lines]) ** 2
        share = [float(spec[m > 0].sum()) for m in masks]
        open_bands = [b for b in np.argsort(share)[::-1] if b not in given_up and share[b] > 0]
        if not open_bands:
            break
        b = int(open_bands[0])
        new = inner.corrected(drive, error, gain=gains[b] * masks[b][:, None])
        new_score, new_error = play(new)
        spent += 1
        if new_score < score:
            score, error, drive = new_score, new_error, new
            gains[b] = min(gains[b] * SEARCH_GROWTH, SEARCH_MAX_GAIN)
        else:
            gains[b] /= SEARCH_SHRINK
            if gains[b] < SEARCH_MIN_GAIN:
                given_up.add(b)
    return inner.leg_drive(drive), worst, score

