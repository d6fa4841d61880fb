"""Calibrate the field-target synthesiser against thesis Tables 3.2 and 7.2.

For each condition with published comfort values this script generates the physical
sources of :mod:`shakerlab.synth` for an ensemble of records (ENSEMBLE: the default
81.92 s record, three of 60 s and one of 300 s with other seeds; not the seeds 1-3 the
tests check), and, DOF by DOF, searches the shares of weighted power of the five source groups
(principal line, other lines, tyre modes, floor, shocks) and the two patch contrasts so
that the 5-minute VDV and the crest factor of every record match the thesis (the mean
and the worst squared log errors of the ensemble both count); the weighted record's
peak limit is then set so that the ensemble's crest factors centre on the thesis', and
the overall gain so that their weighted RMS does. The resulting levels replace the table between the
markers in ``shakerlab/synth_conditions.py`` (``--write``).

Besides the comfort values, barriers keep what the thesis' spectra show and what its
rig could replay: the unevenness band 0.5-2.5 Hz carrying most of the roll and pitch
when driving (unless Table 3.2 shows shocks there, crest above 6), the machine's lines
(drum, cleaning shoe) and the lug lines standing out of the vertical spectrum, and
displacement, velocity and acceleration peaks within the rig's amplitudes and its
+-2 g sensors (see the constants below).

Weightings (ISO 2631-1): Wd for x and y, Wk for z, We for roll, pitch and yaw.
VDV_5min = VDV_T (300 s / T)^(1/4): the thesis adjusts the VDV of a record of T s "to
give the equivalent value for a five minutes drive" (ch. 7.2) by the t^(1/4) time
dependence of ch. 2.1.3 (ISO 2631-1).

Condition IX: Table 7.2 prints the RMS and VDV of the harvesting condition replicated at
the cab base ("in" column) but no crest factor; the crest targets used are those of the
neighbouring harvesting condition X (6 km/h) of Table 3.2, a choice, not a measurement.

Usage (from the repository root)::

    python tools/calibrate_synth.py            # calibrate, print the table
    python tools/calibrate_synth.py --write    # ... and store it in synth_conditions.py
    python tools/calibrate_synth.py --check    # only print achieved vs thesis values
    python tools/calibrate_synth.py --check --durations 60 300 600 --seeds 1 2 3
    python tools/calibrate_synth.py --conditions V VII --save a.json   # part of the work
    python tools/calibrate_synth.py --merge a.json b.json             # store the parts
    python tools/calibrate_synth.py --refine --conditions V --save v.json  # peaks, gains only
    python tools/calibrate_synth.py --write-bundled   # regenerate the bundled targets
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import sys
from pathlib import Path

# one BLAS thread: the search evaluates many small products, for which a threaded BLAS
# on a shared machine is hundreds of times slower
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from shakerlab import synth, synth_sources  # noqa: E402
from shakerlab.synth_conditions import Condition, DofLevels  # noqa: E402

# thesis Table 3.2 (V, VII, X, XIV, XVIII) and Table 7.2 harvesting "in" (IX), DOF order
# x y z roll pitch yaw: weighted RMS (m/s^2, rad/s^2), VDV 5 min (m/s^1.75, rad/s^1.75),
# crest factor
TARGETS: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "V": ((0.0662, 0.0486, 0.2722, 0.2797, 0.1105, 0.0780),
          (0.3285, 0.2606, 1.4321, 1.6133, 0.6243, 0.4414),
          (2.5559, 3.6847, 3.5370, 2.5993, 4.1516, 4.2903)),
    "VII": ((0.0737, 0.1135, 0.3501, 0.3558, 0.5411, 0.5551),
            (0.3789, 0.5985, 1.9135, 1.9317, 3.0438, 3.0626),
            (2.7340, 3.0266, 4.0949, 3.5316, 3.3601, 3.6834)),
    "IX": ((0.0869, 0.0930, 0.9106, 0.5277, 0.2630, 0.2931),
           (0.4228, 0.4490, 4.6173, 2.6314, 1.3457, 1.4170),
           (3.0520, 4.2816, 3.1287, 2.7268, 3.8001, 3.6703)),  # crest: chosen, = X
    "X": ((0.1007, 0.1025, 1.0078, 0.9810, 0.3955, 0.1150),
          (0.5421, 0.5670, 5.1673, 5.3093, 2.1405, 0.6273),
          (3.0520, 4.2816, 3.1287, 2.7268, 3.8001, 3.6703)),
    "XIV": ((0.1661, 0.4583, 0.6759, 0.2172, 0.1893, 0.1224),
            (1.0899, 3.2427, 3.7664, 1.6786, 1.1674, 0.8092),
            (4.5792, 6.3061, 5.1655, 7.5571, 6.2235, 4.2448)),
    "XVIII": ((0.1335, 0.2800, 1.2081, 0.4270, 0.2787, 0.1126),
              (0.6952, 1.5729, 6.9687, 2.3826, 1.5695, 0.6331),
              (3.1751, 3.5731, 5.6754, 4.1719, 4.5096, 3.6475)),
}
GROUPS = ("principal", "lines", "random", "floor", "shocks")
UNWEIGHTED_PENALTY = 5e-4
MIN_SHARE = 0.003  # least share of weighted power of the best-weighted source (see below)
# The thesis replicated IX, XIV and XVIII on its shaker (Table 7.2), rated for 0.15 m and
# 0.2 rad single-DOF amplitudes (ch. 7.1.1) and 90 l/min per valve (0.1 m at 1 Hz, about
# 0.6 m/s): the targets keep their displacement and velocity peaks (drift-free
# integration above 0.3 Hz) below these, with margin for the DOFs acting together.
DISPLACEMENT_LIMIT = np.array([0.065, 0.065, 0.065, 0.085, 0.085, 0.085])  # m, rad
VELOCITY_LIMIT = np.array([0.35, 0.35, 0.35, 0.5, 0.5, 0.5])  # m/s, rad/s
# peak (unweighted) acceleration per DOF, m/s^2 and rad/s^2: the rig's +-2 g sensors sit
# 0.4-0.6 m from the reference point, so z plus 0.6 m x a rotation must stay well inside
# 2 g; weighting suppresses content (rotations above a few Hz) the sensors still see;
# likewise y plus 0.6 m x yaw at the lateral sensors (a bump under one wheel moves both)
ACCEL_LIMIT = np.array([4.0, 6.0, 8.5, 10.0, 10.0, 10.0])
# ... and where a condition's bumps drive y and yaw together to a lateral sensor's 2 g
# (XIV, unpaved road: y 6.3 m/s^2 and yaw 7 rad/s^2 reached 10.2 m/s^2 at y2 with the
# yaw at 10), a lower limit for that DOF
ACCEL_LIMIT_OF: dict[str, dict[str, float]] = {"XIV": {"yaw": 5.0}}
PEAK_FACTOR = 4.0  # peak / RMS of displacement and velocity in the fast search
RESTARTS = 2  # searches per DOF at most, until every record is within GOOD_ENOUGH (log)
GOOD_ENOUGH = 0.05
N_STARTS = 300  # random starts of the fast search
FAST_CANDIDATES = 5  # of which the best are refined (fast), then
POLISHED = 2  # refined on the exact records, at most this many iterations each:
POLISH_ITERATIONS = 150
PEAK_REFINEMENTS = 2
# the records the levels are fitted on, (duration s, seed): the default record, three
# short ones (where a record's peak and fourth moment vary most) and a five-minute one;
# the seeds are not those the tests check, 1-3
ENSEMBLE = ((81.92, 2009), (60.0, 2010), (60.0, 2012), (60.0, 2013), (300.0, 2011))
BARRIER = 30.0  # weight of the squared log excess over a limit or a spectral requirement
# what the thesis' spectra show (ch. 3.2, Fig. 3.8): when driving, the unevenness band
# 0.5-2.5 Hz carries most of the roll and pitch in transport (power in 0.5-2.5 Hz over
# power in 2.5-40 Hz at least this), except where shocks dominate (Table 3.2 crest above
# 6); when harvesting, the machine's lines do (straw walkers in roll: crest below 3) ...
BAND_DOMINANCE = 1.2
# ... and the vertical spectra show the machine's lines (drum, cleaning shoe first and
# second order) and, in transport, the lug lines below 20 Hz, clearly above their
# neighbourhood:
# Welch PSD peak (8192 points) within +-half-width over the median PSD of 2-20 Hz, at
# least this (the drum's requirement is higher in the stationary reference V, whose
# gains the stationary conditions at lower drum speeds borrow: imbalance ~ rpm^2)
LINE_VISIBILITY = 25.0
LINE_VISIBILITY_STATIONARY_DRUM = 45.0


def _weight(x: np.ndarray, fs: float, dof: str) -> np.ndarray:
    from shakerlab import comfort

    return np.asarray(comfort.weight(x, fs, synth.DOF_WEIGHTINGS[dof]), dtype=np.float64)


def _metrics(aw: np.ndarray, fs: float) -> tuple[float, float, float]:
    """Weighted RMS, 5-minute VDV, crest factor of a weighted record.

    The 5-minute VDV of a record of T s is its VDV scaled by the fourth-root time rule,
    ``VDV_T (300 s / T)^(1/4)`` (thesis ch. 7.2: "adjusted to give the equivalent value
    for a five minutes drive"; ISO 2631-1's t^(1/4) dependence, thesis ch. 2.1.3).
    """
    a2 = aw * aw
    rms = float(np.sqrt(np.mean(a2)))
    t = aw.size / fs
    vdv5 = float((np.sum(a2 * a2) / fs) ** 0.25 * (300.0 / t) ** 0.25)
    return rms, vdv5, float(np.max(np.abs(aw)) / rms)


class _Realisation:
    """One record's source groups at one DOF, with what the fast search needs."""

    def __init__(self, sources: synth_sources.SourceSet, d: int):
        self.fs = sources.sample_rate
        self.dof = synth.DOF_NAMES[d]
        self.raw = {g: getattr(sources, g)[d] for g in GROUPS}
        self.w = sources.patches
        n = self.w.size
        f = np.fft.rfftfreq(n, 1.0 / self.fs)
        omega = 2.0 * np.pi * np.maximum(f, 1e-9)
        self.to_vel = np.where(f > 0.3, 1.0 / (1j * omega), 0.0)
        self.to_disp = np.where(f > 0.3, -1.0 / omega**2, 0.0)
        # band-limited (unweighted) and weighted groups, scaled to unit weighted RMS; the
        # weighted ones serve the fast approximate search: the envelopes vary slowly
        # (patches of seconds) against the content (0.5-40 Hz), so weighting and
        # modulating nearly commute
        self.norm: dict[str, float] = {}
        self.fast: dict[str, np.ndarray] = {}
        # mean squares per unit weighted RMS: unweighted, displacement, velocity
        self.ms: dict[str, dict[str, float]] = {"u": {}, "d": {}, "v": {}}
        self.psd: dict[str, np.ndarray] = {}
        for g, x in self.raw.items():
            if np.any(x):
                xb = synth.band_limit(x, self.fs)
                aw = _weight(xb, self.fs, self.dof)
                self.norm[g] = float(np.sqrt(np.mean(aw * aw)))
                self.fast[g] = aw / self.norm[g]
                self.psd_f, psd = _psd(xb, self.fs)
                self.psd[g] = psd / self.norm[g] ** 2
                xs = np.fft.rfft(xb)
                for k, sig in (("u", xb), ("d", np.fft.irfft(xs * self.to_disp, n)),
                               ("v", np.fft.irfft(xs * self.to_vel, n))):
                    self.ms[k][g] = float(np.mean(sig * sig)) / self.norm[g] ** 2

    def record(self, lv: DofLevels) -> tuple[np.ndarray, np.ndarray]:
        """The DOF's record as the generator makes it, and its weighted version."""
        xb = synth.combine(self.raw, self.w, lv, self.fs, self.dof)
        return xb, _weight(xb, self.fs, self.dof)


class DofProblem:
    """One DOF of one condition: the ensemble's sources, the targets, and the records
    for given shares."""

    def __init__(self, ensemble: list[synth_sources.SourceSet], d: int,
                 target: tuple[float, float, float], cond: Condition):
        self.records = [_Realisation(sources, d) for sources in ensemble]
        first = self.records[0]
        self.fs = first.fs
        self.dof = first.dof
        self.norm = first.norm
        self.target = target
        self.disp_limit = float(DISPLACEMENT_LIMIT[d])
        self.vel_limit = float(VELOCITY_LIMIT[d])
        self.accel_limit = ACCEL_LIMIT_OF.get(cond.numeral, {}).get(self.dof,
                                                                  float(ACCEL_LIMIT[d]))
        self.band_dominance = (self.dof in ("roll", "pitch") and cond.speed > 0.0
                               and not cond.separation_running and target[2] < 6.0)
        self.visible = _visible_lines(cond) if self.dof == "z" else []
        self.present = [g for g in GROUPS if g in self.norm]
        # every running source keeps a little of the DOF's unweighted power (so its line
        # or band stays visible in the spectrum): the floor of its weighted share is
        # scaled by how strongly the weighting suppresses it
        u_min = min(first.ms["u"][g] for g in self.present)
        self.min_share = np.array([MIN_SHARE * u_min / first.ms["u"][g] for g in self.present])
        # the weighted record's peak limit: at the crest factor wanted (refined in levels())
        self.peak = float(target[2]) if "shocks" in self.present else 0.0
        self.exact = True

    def unpack(self, z: np.ndarray) -> tuple[dict[str, float], float, float]:
        logits = np.concatenate([[0.0], z[: len(self.present) - 1]])
        p = np.exp(logits - logits.max())
        p = self.min_share + (1.0 - self.min_share.sum()) * p / p.sum()
        shares = dict(zip(self.present, p, strict=True))
        contrasts = 1.0 / (1.0 + np.exp(-np.clip(z[len(self.present) - 1:], -30.0, 30.0)))
        return shares, float(contrasts[0]), float(contrasts[1])

    def _unscaled(self, z: np.ndarray) -> DofLevels:
        shares, dl, dr = self.unpack(z)
        gains = {g: np.sqrt(shares.get(g, 0.0)) / self.norm[g] if g in self.norm else 0.0
                 for g in GROUPS}
        return DofLevels(principal=gains["principal"], lines=gains["lines"],
                         random=gains["random"], floor=gains["floor"], shocks=gains["shocks"],
                         line_contrast=dl, random_contrast=dr, peak=self.peak)

    def levels(self, z: np.ndarray) -> DofLevels:
        """The DOF levels for ``z``: the peak limit set so that the ensemble's crest
        factors centre on the target's, the gains so that their weighted RMS does."""
        return self.finish(self._unscaled(z))

    def finish(self, lv: DofLevels) -> DofLevels:
        """``lv`` with the peak limit and the overall gain set on the ensemble (the
        shares of the groups and the contrasts kept)."""
        for _ in range(PEAK_REFINEMENTS if self.peak > 0.0 else 0):
            crest = [_metrics(self.records[k].record(lv)[1], self.fs)[2]
                     for k in range(len(self.records))]
            # the records that meet a bump at the motion's crest reach the limit, the
            # others stay below it: centre the range of the ensemble on the target
            lv = dataclasses.replace(
                lv, peak=lv.peak * self.target[2] / float(np.sqrt(min(crest) * max(crest))))
        rms = [_metrics(r.record(lv)[1], r.fs)[0] for r in self.records]
        scale = self.target[0] / float(np.exp(np.mean(np.log(rms))))
        return dataclasses.replace(lv, principal=lv.principal * scale, lines=lv.lines * scale,
                                   random=lv.random * scale, floor=lv.floor * scale,
                                   shocks=lv.shocks * scale)

    def errors_of(self, lv: DofLevels) -> np.ndarray:
        """Log errors of RMS, 5-minute VDV and crest of every record for the levels
        ``lv``, ``(n_records, 3)``."""
        out = []
        for r in self.records:
            rms, vdv5, crest = _metrics(r.record(lv)[1], r.fs)
            out.append([rms / self.target[0], vdv5 / self.target[1], crest / self.target[2]])
        return np.log(np.array(out))

    def spectral_excess(self, psd: np.ndarray | None, f: np.ndarray) -> float:
        """Log shortfall of the record's spectrum against the thesis' spectra (0 when met)."""
        excess = 0.0
        if psd is None:
            return excess
        if self.band_dominance:
            low = float(psd[(f > 0.5) & (f < 2.5)].sum())
            high = float(psd[(f > 2.5) & (f < 40.0)].sum())
            excess = max(excess, float(np.log(BAND_DOMINANCE * high / max(low, 1e-300))))
        if self.visible:
            ref = float(np.median(psd[(f > 2.0) & (f < 20.0)]))
            for f0, half_width, ratio in self.visible:
                peak = float(psd[(f > f0 - half_width) & (f < f0 + half_width)].max())
                excess = max(excess, float(np.log(ratio * ref / max(peak, 1e-300))))
        return excess

    def _evaluate_one(
        self, r: _Realisation, z: np.ndarray
    ) -> tuple[float, float, float, float, tuple[float, float, float], float]:
        """Weighted RMS, 5-minute VDV and crest of one record for ``z`` (before the
        gains' scaling), the log of its unweighted-to-weighted mean-square ratio, its
        displacement, velocity and acceleration peaks (before the scaling) and the log
        shortfall of its spectrum against the spectral requirements."""
        if self.exact:
            x, aw = r.record(self._unscaled(z))
            xs = np.fft.rfft(x)
            disp = np.fft.irfft(xs * r.to_disp, x.size)
            vel = np.fft.irfft(xs * r.to_vel, x.size)
            psd = _psd(x, r.fs)[1] if self.band_dominance or self.visible else None
            rms, vdv5, crest = _metrics(aw, r.fs)
            ratio = float(np.log(np.mean(x * x) / (rms * rms)))
            peaks = (float(np.abs(disp).max()), float(np.abs(vel).max()),
                     float(np.abs(x).max()))
        else:
            # groups nearly uncorrelated, envelopes of unit mean square: mean squares add;
            # peaks of displacement and velocity estimated as PEAK_FACTOR x their RMS
            shares, dl, dr = self.unpack(z)
            aw = np.zeros_like(r.w)
            env_l = synth_sources.patch_envelope(r.w, dl)
            env_r = synth_sources.patch_envelope(r.w, dr)
            for g in self.present:
                aw = aw + np.sqrt(shares[g]) * self._env(g, env_l, env_r) * r.fast[g]
            ms = {k: sum(shares[g] * r.ms[k][g] for g in self.present) for k in r.ms}
            psd = np.sum([shares[g] * r.psd[g] for g in self.present], axis=0)
            if self.peak > 0.0:
                # the peak limit, approximated by clipping
                limit = self.peak * float(np.sqrt(np.mean(aw * aw)))
                aw = np.clip(aw, -limit, limit)
            rms, vdv5, crest = _metrics(aw, r.fs)
            ratio = float(np.log(ms["u"] / (rms * rms)))
            peaks = (PEAK_FACTOR * np.sqrt(ms["d"]), PEAK_FACTOR * np.sqrt(ms["v"]),
                     crest * np.sqrt(ms["u"]))
        return rms, vdv5, crest, ratio, peaks, self.spectral_excess(psd, r.psd_f)

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Log errors of every record's weighted RMS, 5-minute VDV and crest factor,
        ``(n_records, 3)``, for the gains scaled to the target RMS (one scale for all),
        the largest log unweighted-to-weighted mean-square ratio, and the largest log
        excess of the displacement, velocity and acceleration peaks over their limits and
        of the spectral requirements (0 when all are met)."""
        rows = [self._evaluate_one(r, z) for r in self.records]
        scale = self.target[0] / float(np.exp(np.mean(np.log([row[0] for row in rows]))))
        errors = np.array([[np.log(rms * scale / self.target[0]),
                            np.log(vdv5 * scale / self.target[1]),
                            np.log(crest / self.target[2])]
                           for rms, vdv5, crest, _r, _p, _s in rows])
        excess = 0.0
        for _rms, _v, _c, _ratio, peaks, spectral in rows:
            excess = max(excess, float(np.log(scale * peaks[0] / self.disp_limit)),
                         float(np.log(scale * peaks[1] / self.vel_limit)),
                         float(np.log(scale * peaks[2] / self.accel_limit)), spectral)
        return errors, max(row[3] for row in rows), excess

    @staticmethod
    def _env(g: str, env_l: np.ndarray, env_r: np.ndarray) -> np.ndarray | float:
        if g in ("principal", "lines"):
            return env_l
        return env_r if g == "random" else 1.0

    def cost(self, z: np.ndarray) -> float:
        errors, ratio, excess = self.evaluate(z)
        shares, dl, dr = self.unpack(z)
        e2 = errors * errors
        # weak preferences, only what the data need: steady sources, few shocks, and the
        # least unweighted acceleration that explains the weighted values (content the
        # weighting suppresses, e.g. lug lines at 30-40 Hz in a rotation, is not
        # constrained by the thesis' values and would load the rig and its +-2 g
        # sensors); a steep barrier keeps displacement and velocity within the rig's;
        # the records' mean and worst errors both count, so that the levels hold for
        # any record, not for one
        return (float(np.mean(e2)) * 3.0 + float(np.max(e2))
                + 1e-4 * (dl * dl + dr * dr)
                + 1e-4 * shares.get("shocks", 0.0) + UNWEIGHTED_PENALTY * ratio
                + BARRIER * excess * excess)

    def solve(self, rng: np.random.Generator, n_starts: int = N_STARTS) -> np.ndarray:
        """Shares and contrasts (unconstrained vector) that best meet the targets."""
        dim = len(self.present) - 1 + 2
        starts = rng.uniform(-6.0, 4.0, (n_starts, dim))
        starts[:, dim - 2:] = rng.uniform(-6.0, 6.0, (n_starts, 2))
        # and the corners: one group dominant, steady or patchy
        corners = []
        for k in range(len(self.present)):
            logits = np.full(len(self.present), -6.0)
            logits[k] = 6.0
            for cl in (-6.0, 6.0):
                for cr in (-6.0, 6.0):
                    corners.append(np.concatenate([logits[1:] - logits[0], [cl, cr]]))
        starts = np.vstack([starts, corners])
        self.exact = False
        costs = np.array([self.cost(z) for z in starts])
        candidates = []
        for z0 in starts[np.argsort(costs)[:FAST_CANDIDATES]]:
            res = minimize(self.cost, z0, method="Nelder-Mead",
                           options={"maxiter": 500, "xatol": 1e-4, "fatol": 1e-9})
            candidates.append((float(res.fun), res.x))
        candidates.sort(key=lambda item: item[0])
        # polish the best few on the exact records (modulation before weighting, peak limit)
        self.exact = True
        best_z, best_c = candidates[0][1], np.inf
        for _c, z0 in candidates[:POLISHED if POLISH_ITERATIONS > 0 else 1]:
            if POLISH_ITERATIONS == 0:
                best_z, best_c = z0, self.cost(z0)
                break
            res = minimize(self.cost, z0, method="Nelder-Mead",
                           options={"maxiter": POLISH_ITERATIONS, "xatol": 1e-4,
                                    "fatol": 1e-9})
            if res.fun < best_c:
                best_z, best_c = res.x, float(res.fun)
            if best_c < 1e-4:
                break
        return best_z


def _psd(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import welch

    # the resolution of 8192 points at the rig's 800 Hz, whatever the rate
    f, p = welch(x, fs, nperseg=int(round(8192 * fs / 800.0)))
    return np.asarray(f), np.asarray(p)


def _visible_lines(cond: Condition) -> list[tuple[float, float, float]]:
    """(frequency Hz, half-width Hz, least peak-to-median ratio) of the lines the
    vertical spectrum of ``cond`` must show."""
    out: list[tuple[float, float, float]] = []
    if cond.separation_running:
        drum = LINE_VISIBILITY_STATIONARY_DRUM if cond.speed == 0.0 else LINE_VISIBILITY
        out += [(cond.drum_rpm / 60.0, 0.3, drum), (5.1, 0.3, LINE_VISIBILITY),
                (10.2, 0.3, LINE_VISIBILITY)]
    elif cond.speed > 0.0:
        out += [(cond.speed / synth_sources.FRONT_LUG_SPACING, 0.6, LINE_VISIBILITY),
                (cond.speed / synth_sources.REAR_LUG_SPACING, 0.8, LINE_VISIBILITY)]
    return [(f0, hw, r) for f0, hw, r in out if f0 < 20.0]


def _ensemble(numeral: str) -> list[synth_sources.SourceSet]:
    """The sources of the calibration records of condition ``numeral`` (ENSEMBLE)."""
    return [synth_sources.physical_sources(numeral, duration=t, seed=seed, sample_rate=synth.DEFAULT_RATE)
            for t, seed in ENSEMBLE]


def _print_worst(c: str, prob: DofProblem, lv: DofLevels, excess: float | None = None) -> None:
    """Print the worst deviation of the ensemble's records from the targets for ``lv``
    (and the log excess over the limits and spectral requirements, if given)."""
    worst = np.max(np.abs(np.expm1(prob.errors_of(lv))), axis=0)
    extra = "" if excess is None else f"  limits/spectra excess {100 * np.expm1(excess):.2f} %"
    print(f"{c:>5} {prob.dof:<5} worst of the ensemble: RMS {100 * worst[0]:5.2f} %  "
          f"VDV {100 * worst[1]:5.2f} %  crest {100 * worst[2]:5.2f} %{extra}", flush=True)


def calibrate(numerals: list[str], seed: int = 1,
              dofs: tuple[str, ...] = synth.DOF_NAMES) -> dict[str, tuple[DofLevels, ...]]:
    """Levels of ``numerals`` searched anew for the DOFs ``dofs`` (the stored levels kept
    for the others)."""
    rng = np.random.default_rng(seed)
    table: dict[str, tuple[DofLevels, ...]] = {}
    for c in numerals:
        cond = synth.condition(c)
        ensemble = _ensemble(c)
        rows = []
        for d in range(6):
            if synth.DOF_NAMES[d] not in dofs:
                rows.append(synth.levels_for(c)[d])
                continue
            target = tuple(TARGETS[c][k][d] for k in range(3))
            prob = DofProblem(ensemble, d, target, cond)  # type: ignore[arg-type]
            # the fast search's approximation can mislead the polish into a poor local
            # minimum: restart from fresh points until the exact records meet the targets
            best: tuple[float, np.ndarray, tuple[np.ndarray, float, float]] | None = None
            for _attempt in range(RESTARTS):
                z = prob.solve(rng)          # ends on the exact records (prob.exact)
                evaluation = prob.evaluate(z)
                cost = prob.cost(z)
                if best is None or cost < best[0]:
                    best = (cost, z, evaluation)
                errors, _ratio, excess = best[2]
                if float(np.max(np.abs(errors))) < GOOD_ENOUGH and excess < 0.01:
                    break
            assert best is not None
            lv = prob.levels(best[1])
            _print_worst(c, prob, lv, best[2][2])
            rows.append(lv)
        table[c] = tuple(rows)
    return table


def refine(numerals: list[str]) -> dict[str, tuple[DofLevels, ...]]:
    """The stored levels of ``numerals`` with only their peak limits and overall gains
    set anew on the ensemble (after a change of the generator that moves the records'
    peaks and levels but not the balance of their sources)."""
    table: dict[str, tuple[DofLevels, ...]] = {}
    for c in numerals:
        cond = synth.condition(c)
        ensemble = _ensemble(c)
        rows = []
        for d in range(6):
            target = tuple(TARGETS[c][k][d] for k in range(3))
            prob = DofProblem(ensemble, d, target, cond)  # type: ignore[arg-type]
            stored = synth.levels_for(c)[d]
            lv = prob.finish(dataclasses.replace(stored, peak=stored.peak or prob.peak))
            _print_worst(c, prob, lv)
            rows.append(lv)
        table[c] = tuple(rows)
    return table


def format_table(table: dict[str, tuple[DofLevels, ...]]) -> str:
    lines = [
        "# DofLevels(principal, lines, random, floor, shocks, line_contrast, random_contrast,",
        "#           peak)",
        "CALIBRATION: dict[str, tuple[DofLevels, ...]] = {",
    ]
    for c, rows in table.items():
        lines.append(f'    "{c}": (')
        for lv in rows:
            # gains and contrasts below 1e-6 contribute nothing measurable: print 0
            v = [0.0 if abs(a) < 1e-6 else a for a in dataclasses.astuple(lv)]
            lines.append("        DofLevels(" + ", ".join(f"{a:.6g}" for a in v) + "),")
        lines.append("    ),")
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_table(table: dict[str, tuple[DofLevels, ...]]) -> None:
    from shakerlab.synth_conditions import CALIBRATION

    merged = {**CALIBRATION, **table}
    table = {c: merged[c] for c in TARGETS if c in merged}
    path = REPO / "shakerlab" / "synth_conditions.py"
    text = path.read_text()
    new, count = re.subn(
        r"(# CALIBRATION-TABLE-START\n).*?(# CALIBRATION-TABLE-END)",
        lambda m: m.group(1) + format_table(table) + m.group(2),
        text,
        flags=re.S,
    )
    if count != 1:
        raise SystemExit(f"{path}: calibration markers not found")
    path.write_text(new)
    print(f"wrote {path}")


def check(numerals: list[str], records: list[tuple[float, int]] | None = None,
          verbose: bool = False, rate: float = synth.DEFAULT_RATE) -> float:
    """Print, per condition and record (duration s, seed), the worst deviation of the
    RMS, 5-minute VDV and crest factor of the DOFs from the thesis (the DOF's values
    too with ``verbose``); return the worst relative deviation of all."""
    import importlib

    import shakerlab.synth_conditions

    importlib.reload(shakerlab.synth_conditions)
    importlib.reload(synth)
    records = records or [(synth.DEFAULT_DURATION, synth.DEFAULT_SEED)]
    worst = 0.0
    # per record: the worst deviation of each quantity over the conditions, and where
    summary: dict[tuple[float, int], list[tuple[float, str]]] = {
        r: [(0.0, "")] * 3 for r in records}
    print(f"{'cond':>5} {'length s':>8} {'seed':>5}   worst deviation from the thesis, "
          f"RMS / VDV 5 min / crest (DOF)")
    for c in numerals:
        for duration, seed in records:
            data = synth.synthesize(c, duration=duration, seed=seed, sample_rate=rate).data
            dev = np.zeros((6, 3))
            for d, dof in enumerate(synth.DOF_NAMES):
                values = _metrics(_weight(data[:, d], rate, dof), rate)
                dev[d] = [values[k] / TARGETS[c][k][d] - 1.0 for k in range(3)]
                if verbose:
                    print(f"{'':>21}{dof:<6}" + "  ".join(
                        f"{values[k]:8.4f} ({TARGETS[c][k][d]:.4f})" for k in range(3)))
            cells = []
            for k in range(3):
                d = int(np.argmax(np.abs(dev[:, k])))
                cells.append(f"{100 * dev[d, k]:+6.1f} % ({synth.DOF_NAMES[d]})")
                if abs(dev[d, k]) > abs(summary[(duration, seed)][k][0]):
                    summary[(duration, seed)][k] = (float(dev[d, k]),
                                                    f"{c} {synth.DOF_NAMES[d]}")
            worst = max(worst, float(np.max(np.abs(dev))))
            print(f"{c:>5} {duration:8.2f} {seed:5d}   " + "  ".join(cells), flush=True)
    if len(numerals) > 1:
        print(f"\n{'length s':>8} {'seed':>5}   worst over {' '.join(numerals)}: "
              "RMS / VDV 5 min / crest (condition DOF)")
        for (duration, seed), cells3 in summary.items():
            print(f"{duration:8.2f} {seed:5d}   " + "  ".join(
                f"{100 * v:+6.1f} % ({where:<11})" for v, where in cells3))
    print(f"worst relative deviation: {100 * worst:.2f} %")
    return worst


def write_bundled() -> None:
    from shakerlab import io

    target_dir = REPO / "shakerlab" / "data" / "targets"
    target_dir.mkdir(parents=True, exist_ok=True)
    for c in synth.BUNDLED_CONDITIONS:
        path = target_dir / f"{c}.rsp"
        io.write(path, synth.synthesize(c), data_type="FLOATING_POINT")
        print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    global POLISH_ITERATIONS, RESTARTS
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--conditions", nargs="*", default=list(TARGETS))
    parser.add_argument("--write", action="store_true", help="store the table")
    parser.add_argument("--check", action="store_true", help="only compare with the thesis")
    parser.add_argument("--durations", type=float, nargs="*", default=None,
                        help="with --check: record lengths, s (default: the default record)")
    parser.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3],
                        help="with --check --durations: seeds (default 1 2 3)")
    parser.add_argument("--verbose", action="store_true", help="with --check: every DOF")
    parser.add_argument("--rate", type=float, default=synth.DEFAULT_RATE, metavar="HZ",
                        help="with --check: sample rate of the records (default 800)")
    parser.add_argument("--polish", type=int, default=POLISH_ITERATIONS, metavar="N",
                        help="iterations of the polish on the exact records per candidate "
                        f"(default {POLISH_ITERATIONS}; 0: none, the fast search's result)")
    parser.add_argument("--restarts", type=int, default=RESTARTS, metavar="N",
                        help=f"searches per DOF at most (default {RESTARTS})")
    parser.add_argument("--dofs", nargs="*", default=list(synth.DOF_NAMES),
                        choices=synth.DOF_NAMES,
                        help="calibrate only these DOFs (the stored levels kept for the rest)")
    parser.add_argument("--accel-limit", type=float, nargs=6, default=None,
                        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                        help="peak unweighted acceleration per DOF, m/s^2 and rad/s^2 "
                        f"(default {' '.join(f'{v:g}' for v in ACCEL_LIMIT)})")
    parser.add_argument("--refine", action="store_true",
                        help="keep the stored shares and contrasts, set only the peak limits "
                        "and overall gains anew")
    parser.add_argument("--save", metavar="JSON", help="also save the levels found as JSON")
    parser.add_argument("--merge", metavar="JSON", nargs="+",
                        help="store the levels of earlier --save runs (no calibration)")
    parser.add_argument("--write-bundled", action="store_true",
                        help="regenerate shakerlab/data/targets/{IX,XIV,XVIII}.rsp")
    args = parser.parse_args(argv)
    POLISH_ITERATIONS, RESTARTS = max(0, args.polish), max(1, args.restarts)
    if args.accel_limit is not None:
        ACCEL_LIMIT[:] = args.accel_limit
    if args.write_bundled:
        write_bundled()
        return 0
    if args.merge:
        table = {}
        for path in args.merge:
            for c, rows in json.loads(Path(path).read_text()).items():
                table[c] = tuple(DofLevels(**row) for row in rows)
        write_table(table)
        return 0 if check(list(table)) < 0.10 else 1
    if not args.check:
        table = (refine(args.conditions) if args.refine
                 else calibrate(args.conditions, dofs=tuple(args.dofs)))
        print(format_table(table))
        if args.save:
            Path(args.save).write_text(json.dumps(
                {c: [dataclasses.asdict(lv) for lv in rows] for c, rows in table.items()},
                indent=1))
        if args.write:
            write_table(table)
    if args.check or args.write:
        records = [(synth.DEFAULT_DURATION, synth.DEFAULT_SEED)]
        if args.durations:
            records = [(t, seed) for t in args.durations for seed in args.seeds]
        worst = check(args.conditions, records, args.verbose, args.rate)
        return 0 if worst < 0.10 else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
