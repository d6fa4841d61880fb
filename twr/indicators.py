"""Replication error indicators (thesis eq. 7.3, 7.4 and more) and the stop criteria.

Every indicator compares a response ``r`` with its target ``t`` after both were
band-limited alike to the replication band (default 0.3-40 Hz; the band is stored with
the result and printed in every table), channel by channel, with ``e = t - r``:

* **energy ratio** ``sum e^2 / sum t^2`` -- what thesis eq. 7.3 and Table 7.1 print
  under the name "RMS_error / RMS_target";
* **true RMS ratio** ``sqrt(sum e^2 / sum t^2)`` = RMS(e) / RMS(t), the acceptance
  measure of shakerlab;
* **response energy ratio** ``sum r^2 / sum t^2`` (thesis eq. 7.4 as printed) and the
  **response RMS ratio** ``sqrt(sum r^2 / sum t^2)``;
* **PSD error** per frequency band, dB: ``10 log10(power_r / power_t)`` in the band;
* **error share** per frequency band: the part of a channel's error energy ``sum e^2``
  that lies in the band, beside the **target share** (the same for ``t``). Where the
  error lives tells what it is: an error in the bands that hold the target is the target
  not yet matched; most of it in a band the target barely reaches is motion the rig
  makes of its own (its non-linearities exciting its modes), which the per-line inverse
  cancels only as well as it predicts what its corrections do there;
* **peak ratio** ``max|r| / max|t|`` and **peak error** ``max|e| / max|t|``;
* **relative fatigue damage** ``D_r / D_t`` with ``D = sum_cycles n S^m`` from rainflow
  counting (the ``rainflow`` package, ASTM E1049 four-point method) and Basquin
  exponent ``m`` (default 5);
* **comfort values**: frequency-weighted RMS and VDV (:mod:`shakerlab.comfort`) of
  target and response, with ISO 2631-1 weightings per channel (Wd horizontal, Wk
  vertical, We rotational).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError
from shakerlab.twr.inverse import band_window

__all__ = [
    "DEFAULT_BAND",
    "DEFAULT_PSD_BANDS",
    "OFF_TARGET_SHARE",
    "Indicators",
    "StopCriteria",
    "band_limit",
    "compute_indicators",
    "damage",
    "energy_ratio",
    "indicators",
    "rms_ratio",
    "stop_reason",
    "weighting_for",
]

FloatArray = NDArray[np.float64]

DEFAULT_BAND: tuple[float, float] = (0.3, 40.0)
#: a PSD band holding less than this share of a channel's target energy is "off the
#: target": an error there is motion the rig makes of its own, not target left unmatched
OFF_TARGET_SHARE = 0.05
#: band edges (Hz) of the PSD error table; clipped to the replication band
DEFAULT_PSD_BANDS: tuple[float, ...] = (0.3, 1.0, 2.0, 4.0, 8.0, 16.0, 40.0)


def band_limit(
    data: ArrayLike,
    sample_rate: float,
    band: tuple[float, float] = DEFAULT_BAND,
    transition: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """Zero-phase band limit of ``(n, c)`` samples by the FFT of the whole record.

    Lines outside ``band`` are removed (raised-cosine edges of ``transition`` Hz when
    given, see :func:`shakerlab.twr.inverse.band_window`); the record is treated as one
    period, so callers band-limit a record that starts and ends at rest.
    """
    x = np.asarray(data, dtype=float)
    one = x.ndim == 1
    x = x[:, None] if one else x
    n = x.shape[0]
    f = np.fft.rfftfreq(n, 1.0 / sample_rate)
    w = band_window(f, band, transition)
    y = np.fft.irfft(np.fft.rfft(x, axis=0) * w[:, None], n, axis=0)
    return y[:, 0] if one else y


def energy_ratio(error: ArrayLike, target: ArrayLike) -> FloatArray:
    """``sum e^2 / sum t^2`` per channel (thesis eq. 7.3 as printed)."""
    e = np.asarray(error, dtype=float)
    t = np.asarray(target, dtype=float)
    den = np.sum(t * t, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, np.sum(e * e, axis=0) / den, np.inf)


def rms_ratio(error: ArrayLike, target: ArrayLike) -> FloatArray:
    """True RMS ratio ``sqrt(sum e^2 / sum t^2)`` = RMS(e) / RMS(t) per channel."""
    return np.sqrt(energy_ratio(error, target))


def damage(x: ArrayLike, exponent: float = 5.0) -> FloatArray:
    """Relative fatigue damage ``sum n S^m`` of each column from rainflow ranges ``S``."""
    import rainflow

    a = np.asarray(x, dtype=float)
    a = a[:, None] if a.ndim == 1 else a
    out = np.empty(a.shape[1])
    for j in range(a.shape[1]):
        total = 0.0
        for rng, _mean, count, _i0, _i1 in rainflow.extract_cycles(a[:, j]):
            total += count * rng**exponent
        out[j] = total
    return out


def weighting_for(name: str) -> str:
    """ISO 2631-1 weighting of a channel: Wk vertical, Wd horizontal, We rotational.

    DOF channels are ``x y z roll pitch yaw``; sensor channels are classified by their
    first letter (``x``, ``y*`` horizontal; ``z*`` vertical).
    """
    if name in ("roll", "pitch", "yaw"):
        return "We"
    if name.startswith("z"):
        return "Wk"
    if name.startswith(("x", "y")):
        return "Wd"
    raise SignalError(f"no comfort weighting known for channel {name!r}")


def _fmt(v: float, width: int = 9) -> str:
    if not math.isfinite(v):
        return f"{'-':>{width}}"
    if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e4):
        return f"{v:>{width}.2e}"
    return f"{v:>{width}.4f}"


@dataclass(frozen=True)
class Indicators:
    """Error indicators of one response against its target (module docstring).

    All arrays are per channel, in :attr:`names` order, except ``psd_error_db``,
    ``error_share`` and ``target_share``, ``(n_bands, n_channels)`` with band edges
    :attr:`psd_bands` (Hz). A share is a fraction of the channel's energy in the
    replication band (each column sums to 1); the shares are absent (None) in
    indicators read from a run file written before they existed.
    """

    band: tuple[float, float]
    names: tuple[str, ...]
    units: tuple[str, ...]
    target_rms: FloatArray
    response_rms: FloatArray
    energy_ratio: FloatArray
    rms_ratio: FloatArray
    response_energy_ratio: FloatArray
    response_rms_ratio: FloatArray
    peak_ratio: FloatArray
    peak_error: FloatArray
    psd_bands: tuple[float, ...]
    psd_error_db: FloatArray
    error_share: FloatArray | None = None
    target_share: FloatArray | None = None
    damage_ratio: FloatArray | None = None
    wohler_exponent: float = 5.0
    weightings: tuple[str, ...] | None = None
    weighted_rms: tuple[FloatArray, FloatArray] | None = None   #: (target, response)
    vdv: tuple[FloatArray, FloatArray] | None = None             #: (target, response)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def worst_rms_ratio(self) -> float:
        """The largest true RMS ratio over the channels."""
        return float(np.max(self.rms_ratio))

    @property
    def overall_rms_ratio(self) -> float:
        """``sqrt(mean over channels of the energy ratios)``: every channel counted at its own level."""
        return float(np.sqrt(np.mean(self.energy_ratio)))

    def over_tolerance(self, tolerances: ArrayLike) -> float:
        """The largest true RMS ratio over its channel's tolerance (``(n_channels,)`` or one
        for all): at most 1 when every channel is within its tolerance."""
        return float(np.max(self.rms_ratio / np.asarray(tolerances, dtype=float)))

    def within(self, tolerance: float) -> bool:
        """True when every channel's true RMS ratio is at most ``tolerance``."""
        return bool(np.all(self.rms_ratio <= tolerance))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (what run files store), read back by :meth:`from_dict`.

        Keys are the attribute names; ``band`` is ``band_hz``. Per-channel arrays are
        ``{channel: value}``; ``psd_error_db`` is ``{channel: [dB per band]}`` with the
        band edges in ``psd_bands``; the comfort pairs are ``weighted_rms_target`` /
        ``weighted_rms_response`` and ``vdv_target`` / ``vdv_response``; ``error_share``
        and ``target_share`` are ``{channel: [fraction per band]}`` like the PSD error;
        ``worst_rms_ratio`` and ``overall_rms_ratio`` are the derived scalars (for a
        reader without shakerlab). Optional values are left out when absent.
        """
        def per(a: FloatArray) -> dict[str, float]:
            return {n: float(v) for n, v in zip(self.names, a, strict=True)}

        out: dict[str, Any] = {
            "band_hz": list(self.band),
            "names": list(self.names),
            "units": list(self.units),
            "target_rms": per(self.target_rms),
            "response_rms": per(self.response_rms),
            "energy_ratio": per(self.energy_ratio),
            "rms_ratio": per(self.rms_ratio),
            "response_energy_ratio": per(self.response_energy_ratio),
            "response_rms_ratio": per(self.response_rms_ratio),
            "peak_ratio": per(self.peak_ratio),
            "peak_error": per(self.peak_error),
            "psd_bands": list(self.psd_bands),
            "psd_error_db": {n: [float(v) for v in self.psd_error_db[:, j]] for j, n in enumerate(self.names)},
            "wohler_exponent": self.wohler_exponent,
            "worst_rms_ratio": self.worst_rms_ratio,
            "overall_rms_ratio": self.overall_rms_ratio,
        }
        for key, share in (("error_share", self.error_share), ("target_share", self.target_share)):
            if share is not None:
                out[key] = {n: [float(v) for v in share[:, j]] for j, n in enumerate(self.names)}
        if self.damage_ratio is not None:
            out["damage_ratio"] = per(self.damage_ratio)
        if self.weightings is not None:
            out["weightings"] = dict(zip(self.names, self.weightings, strict=True))
        if self.weighted_rms is not None:
            out["weighted_rms_target"] = per(self.weighted_rms[0])
            out["weighted_rms_response"] = per(self.weighted_rms[1])
        if self.vdv is not None:
            out["vdv_target"] = per(self.vdv[0])
            out["vdv_response"] = per(self.vdv[1])
        if self.extra:
            out["extra"] = dict(self.extra)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Indicators:
        """The indicators of a :meth:`to_dict` mapping.

        Raises:
            SignalError: a key is missing or a channel lacks a value (naming both).
        """
        try:
            names = tuple(str(n) for n in data["names"])

            def arr(key: str) -> FloatArray:
                values = data[key]
                return np.array([float(values[n]) for n in names], dtype=np.float64)

            def opt(key: str) -> FloatArray | None:
                return arr(key) if key in data else None

            def bands(key: str) -> FloatArray:
                return np.array([[float(v) for v in data[key][n]] for n in names], dtype=np.float64
                                ).reshape(len(names), -1).T
            weighted = (arr("weighted_rms_target"), arr("weighted_rms_response")) \
                if "weighted_rms_target" in data else None
            vdv = (arr("vdv_target"), arr("vdv_response")) if "vdv_target" in data else None
            weightings = tuple(str(data["weightings"][n]) for n in names) if "weightings" in data else None
            lo, hi = data["band_hz"]
            return cls(
                band=(float(lo), float(hi)), names=names, units=tuple(str(u) for u in data["units"]),
                target_rms=arr("target_rms"), response_rms=arr("response_rms"),
                energy_ratio=arr("energy_ratio"), rms_ratio=arr("rms_ratio"),
                response_energy_ratio=arr("response_energy_ratio"),
                response_rms_ratio=arr("response_rms_ratio"), peak_ratio=arr("peak_ratio"),
                peak_error=arr("peak_error"), psd_bands=tuple(float(e) for e in data["psd_bands"]),
                psd_error_db=bands("psd_error_db"),
                error_share=bands("error_share") if "error_share" in data else None,
                target_share=bands("target_share") if "target_share" in data else None,
                damage_ratio=opt("damage_ratio"), wohler_exponent=float(data.get("wohler_exponent", 5.0)),
                weightings=weightings, weighted_rms=weighted, vdv=vdv, extra=dict(data.get("extra", {})),
            )
        except KeyError as exc:
            raise SignalError(f"indicators: no value for {exc.args[0]!r}") from None

    def table(self, title: str | None = None) -> str:
        """A plain-text table, one row per channel, naming the band."""
        head = f"{title + ': ' if title else ''}band-limited to {self.band[0]:g}-{self.band[1]:g} Hz"
        cols = ["channel", "sum e2/sum t2", "RMS e/RMS t", "sum r2/sum t2", "RMS r/RMS t",
                "max|e|/max|t|"]
        if self.damage_ratio is not None:
            cols.append(f"D_r/D_t (m={self.wohler_exponent:g})")
        if self.weighted_rms is not None:
            cols.append("aw_r/aw_t")
        if self.vdv is not None:
            cols.append("VDV_r/VDV_t")
        widths = [max(9, len(c)) for c in cols]
        lines = [head, "  ".join(c.rjust(w) for c, w in zip(cols, widths, strict=True))]
        for j, name in enumerate(self.names):
            vals = [self.energy_ratio[j], self.rms_ratio[j], self.response_energy_ratio[j],
                    self.response_rms_ratio[j], self.peak_error[j]]
            if self.damage_ratio is not None:
                vals.append(self.damage_ratio[j])
            if self.weighted_rms is not None:
                vals.append(self.weighted_rms[1][j] / self.weighted_rms[0][j])
            if self.vdv is not None:
                vals.append(self.vdv[1][j] / self.vdv[0][j])
            cells = [name.rjust(widths[0])] + [
                _fmt(float(v), w) for v, w in zip(vals, widths[1:], strict=True)]
            lines.append("  ".join(cells))
        psd = ["PSD error (dB) per band: " + "  ".join(
            f"{lo:g}-{hi:g} Hz" for lo, hi in zip(self.psd_bands[:-1], self.psd_bands[1:], strict=True))]
        for j, name in enumerate(self.names):
            psd.append(f"{name:>9}: " + "  ".join(f"{v:+7.2f}" for v in self.psd_error_db[:, j]))
        if self.error_share is not None and self.target_share is not None:
            psd.append("error share per band, % of the channel's error energy (the target's share):")
            for j, name in enumerate(self.names):
                psd.append(f"{name:>9}: " + "  ".join(
                    f"{100 * e:5.1f} ({100 * t:4.1f})"
                    for e, t in zip(self.error_share[:, j], self.target_share[:, j], strict=True)))
        return "\n".join(lines + psd)

    def _shares(self) -> tuple[FloatArray, FloatArray]:
        """``(error_share, target_share)``, or the error that says they are absent."""
        if self.error_share is None or self.target_share is None:
            raise SignalError("these indicators carry no error shares (a run file written before them)")
        return self.error_share, self.target_share

    def off_target_error(self, share: float = OFF_TARGET_SHARE) -> FloatArray:
        """Per channel, the true RMS error ratio counted over the PSD bands that hold less
        than ``share`` of the channel's target energy only: ``RMS(e) / RMS(t)`` times the
        square root of the error shares there. Above 1, the error in bands the target
        barely reaches (the rig's own motion, or the model's mismatch there) already makes
        the response worse than no drive at all.

        Raises:
            SignalError: the shares are absent (a run file written before them).
        """
        e_share, t_share = self._shares()
        off = np.sum(np.where(t_share < share, e_share, 0.0), axis=0)
        return np.asarray(self.rms_ratio * np.sqrt(off), dtype=np.float64)

    def error_location(self, channel: str | None = None) -> tuple[str, str, float, float] | None:
        """Where a channel's error lies: ``(channel, band label, error share, target share)``
        for the band holding the largest share of its error energy; None for a channel
        without error (its response equal to its target: nothing to locate). ``channel``
        defaults to the one with the largest true RMS ratio.

        Raises:
            SignalError: the shares are absent, or no such channel.
        """
        e_share, t_share = self._shares()
        name = channel if channel is not None else self.names[int(np.argmax(self.rms_ratio))]
        if name not in self.names:
            raise SignalError(f"no channel {name!r} in the indicators; they hold {list(self.names)}")
        j = self.names.index(name)
        if not e_share[:, j].sum() > 0:
            return None
        b = int(np.argmax(e_share[:, j]))
        label = f"{self.psd_bands[b]:g}-{self.psd_bands[b + 1]:g} Hz"
        return name, label, float(e_share[b, j]), float(t_share[b, j])

def _psd_bands(band: tuple[float, float], bands: Sequence[float] | None) -> tuple[float, ...]:
    edges = list(DEFAULT_PSD_BANDS if bands is None else bands)
    inner = [e for e in edges if band[0] < e < band[1]]
    return tuple([band[0], *inner, band[1]])


def compute_indicators(
    target: ArrayLike,
    response: ArrayLike,
    sample_rate: float,
    *,
    names: Sequence[str],
    units: Sequence[str] | None = None,
    band: tuple[float, float] = DEFAULT_BAND,
    band_limited: bool = False,
    psd_bands: Sequence[float] | None = None,
    fatigue: bool = True,
    comfort: bool = True,
    wohler_exponent: float = 5.0,
) -> Indicators:
    """Indicators of ``response`` against ``target``, both ``(n, c)`` in the same channel order.

    Args:
        band: replication band, Hz.
        band_limited: True when both are already band-limited alike (e.g. over a longer
            played record by the iteration); else they are band-limited here.
        psd_bands: PSD-error band edges (Hz), clipped to ``band``.
        fatigue: compute the rainflow damage ratio.
        comfort: compute weighted RMS and VDV (needs ``sample_rate >= 100`` Hz).
    """
    t = np.asarray(target, dtype=float)
    r = np.asarray(response, dtype=float)
    if t.ndim == 1:
        t, r = t[:, None], r[:, None]
    if t.shape != r.shape:
        raise SignalError(f"target {t.shape} and response {r.shape} differ in shape")
    names = tuple(names)
    if len(names) != t.shape[1]:
        raise SignalError(f"{len(names)} names for {t.shape[1]} channels")
    if not band_limited:
        t = band_limit(t, sample_rate, band)
        r = band_limit(r, sample_rate, band)
    e = t - r
    tt = np.sum(t * t, axis=0)
    if np.any(tt <= 0):
        raise SignalError(
            f"target channel {names[int(np.argmin(tt))]!r} has no content in {band[0]:g}-{band[1]:g} Hz"
        )
    er = energy_ratio(e, t)
    rr = energy_ratio(r, t)
    tmax = np.max(np.abs(t), axis=0)
    edges = _psd_bands(band, psd_bands)
    n = t.shape[0]
    f = np.fft.rfftfreq(n, 1.0 / sample_rate)
    pt = np.abs(np.fft.rfft(t, axis=0)) ** 2
    pr = np.abs(np.fft.rfft(r, axis=0)) ** 2
    pe = np.abs(np.fft.rfft(e, axis=0)) ** 2
    psd = np.empty((len(edges) - 1, t.shape[1]))
    e_band = np.empty_like(psd)
    t_band = np.empty_like(psd)
    for b, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        sel = (f >= lo) & (f < hi) if b < len(edges) - 2 else (f >= lo) & (f <= hi)
        e_band[b], t_band[b] = pe[sel].sum(axis=0), pt[sel].sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            psd[b] = 10.0 * np.log10(pr[sel].sum(axis=0) / t_band[b])
    # a zero error (a response equal to its target) has no location: its shares are 0
    e_total = e_band.sum(axis=0)
    error_share = np.divide(e_band, e_total, out=np.zeros_like(e_band), where=e_total > 0)
    target_share = t_band / t_band.sum(axis=0)
    dmg = None
    if fatigue:
        dmg = damage(r, wohler_exponent) / damage(t, wohler_exponent)
    weightings = aw = vd = None
    if comfort:
        from shakerlab import comfort as cf

        weightings = tuple(weighting_for(nm) for nm in names)
        aw_t, aw_r, v_t, v_r = (np.empty(t.shape[1]) for _ in range(4))
        for w in set(weightings):
            cols = [j for j, ww in enumerate(weightings) if ww == w]
            wt = cf.weight(t[:, cols], sample_rate, w)
            wr = cf.weight(r[:, cols], sample_rate, w)
            aw_t[cols], aw_r[cols] = cf.effective_rms(wt), cf.effective_rms(wr)
            v_t[cols], v_r[cols] = cf.vdv(wt, sample_rate), cf.vdv(wr, sample_rate)
        aw, vd = (aw_t, aw_r), (v_t, v_r)
    return Indicators(
        band=(float(band[0]), float(band[1])), names=names,
        units=tuple(units) if units is not None else ("",) * len(names),
        target_rms=np.sqrt(tt / n), response_rms=np.sqrt(np.sum(r * r, axis=0) / n),
        energy_ratio=er, rms_ratio=np.sqrt(er), response_energy_ratio=rr,
        response_rms_ratio=np.sqrt(rr), peak_ratio=np.max(np.abs(r), axis=0) / tmax,
        peak_error=np.max(np.abs(e), axis=0) / tmax, psd_bands=edges, psd_error_db=psd,
        error_share=error_share, target_share=target_share,
        damage_ratio=dmg, wohler_exponent=float(wohler_exponent), weightings=weightings,
        weighted_rms=aw, vdv=vd,
    )


def indicators(target: Any, response: Any, **options: Any) -> Indicators:
    """:func:`compute_indicators` for two :class:`~shakerlab.signals.TimeHistory` records.

    The response must hold every target channel (matched by name) at the same rate and
    length; extra response channels are ignored.
    """
    if abs(target.sample_rate - response.sample_rate) > 1e-9 * target.sample_rate:
        raise SignalError(f"target at {target.sample_rate:g} Hz, response at {response.sample_rate:g} Hz")
    missing = [n for n in target.names if n not in response.names]
    if missing:
        raise SignalError(f"response lacks the target channels {missing}")
    if target.n_samples != response.n_samples:
        raise SignalError(f"target has {target.n_samples} samples, response {response.n_samples}")
    r = np.column_stack([response.column(n) for n in target.names])
    return compute_indicators(target.data, r, target.sample_rate, names=target.names,
                              units=target.units, **options)


@dataclass(frozen=True)
class StopCriteria:
    """When to stop iterating.

    Attributes:
        tolerance: stop when every channel's true RMS ratio is at most this.
        max_iterations: plays after identification, the initial drive being the first.
        patience: stop when the overall error has not improved by ``min_improvement``
            (relative) over this many iterations.
        min_improvement: relative improvement that counts.
        divergence: an iteration whose overall error exceeds the best by this factor
            counts as diverging (the engine then halves the gain and restarts from
            the best drive); ``max_divergences`` such events in a row stop it.
        max_divergences: see ``divergence``.
        floor_factor: a channel whose measurement floor (the repeatability of a play, see
            :class:`~shakerlab.twr.records.NoiseFloor`) is above ``tolerance /
            floor_factor`` is judged against ``floor_factor`` times its floor instead: no
            engine can bring a channel closer to its target than the noise of one play.
            0 judges every channel against ``tolerance`` alone.
    """

    tolerance: float = 0.05
    max_iterations: int = 6
    patience: int = 2
    min_improvement: float = 0.02
    divergence: float = 1.2
    max_divergences: int = 2
    floor_factor: float = 1.5

    def __post_init__(self) -> None:
        if not (self.tolerance > 0 and self.max_iterations >= 1 and self.patience >= 1
                and 0 <= self.min_improvement < 1 and self.divergence > 1
                and self.max_divergences >= 1 and self.floor_factor >= 0):
            raise SignalError(f"invalid stop criteria {self!r}")

    def tolerances(self, floor: ArrayLike | None, n: int) -> FloatArray:
        """``(n,)`` per-channel tolerance: ``tolerance``, or ``floor_factor`` x the floor where larger."""
        tol = np.full(n, float(self.tolerance))
        if floor is None:
            return tol
        return np.maximum(tol, self.floor_factor * np.asarray(floor, dtype=float))


def stop_reason(
    history: Sequence[Indicators], criteria: StopCriteria, consecutive_divergences: int = 0,
    tolerances: ArrayLike | None = None, progress: Sequence[float] | None = None,
) -> str | None:
    """Why to stop after the iterations in ``history`` (oldest first), or None to go on.

    ``tolerances`` (per channel, :meth:`StopCriteria.tolerances`) replaces the single
    ``criteria.tolerance`` when given. ``progress`` (one number per iteration, lower is
    better) is what the stall rule watches; by default each iteration's overall RMS ratio.
    Returns ``"converged"``, ``"max_iterations"``, ``"diverged"`` or ``"stalled"``.
    """
    if not history:
        return None
    last = history[-1]
    tol = criteria.tolerance if tolerances is None else np.asarray(tolerances, dtype=float)
    if bool(np.all(last.rms_ratio <= tol)):
        return "converged"
    if consecutive_divergences >= criteria.max_divergences:
        return "diverged"
    if len(history) >= criteria.max_iterations:
        return "max_iterations"
    k = criteria.patience
    measure = [h.overall_rms_ratio for h in history] if progress is None else list(progress)
    if len(measure) > k:
        before = min(measure[:-k])
        recent = min(measure[-k:])
        if recent > before * (1.0 - criteria.min_improvement):
            return "stalled"
    return None
