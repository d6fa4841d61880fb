"""Error indicators between a target and a response: ``shakerlab compare`` and the run files.

:func:`compare` is the one place where a response is judged against its target: the TWR
workflow computes the indicators of every iteration and of the verification play with
it (the rows a run file and ``replicate --json`` hold), and ``shakerlab compare`` with
any two files, so a response played later from the drive file gives the same numbers.

Alignment: a response as long as the target is compared sample for sample; a longer one
(``shakerlab play --whole``, the pads kept) is cut to the target's span named in its
header (``span_start``, ``span_samples``; :mod:`shakerlab.io.header`).

Channels and DOFs (with a rig): a response in the rig's sensor channels is compared with
a DOF target through the sensor transform (and a DOF response with a sensor target through
its inverse), so ``play`` with or without ``--dof`` compares alike. A target in exactly the rig's sensor channels gives the
per-channel table and, through the sensor transform (:func:`shakerlab.sensors.dof_from_sensors`),
the per-DOF table; a target in exactly the DOF channels ``x y z roll pitch yaw`` gives the
per-DOF table and the sensor channels through the inverse transform
(:func:`~shakerlab.sensors.sensors_from_dof`), as the replication reports them. Any
other set of channels is compared channel by channel, with the DOFs added when the set
holds every sensor channel of the rig. Target channels in ``g`` are converted to m/s^2
first (as the TWR engine does). The comfort values (ISO 2631-1 weighted RMS, VDV) are
given where every channel compared has a weighting (:func:`shakerlab.twr.indicators.weighting_for`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from shakerlab.errors import Fix, SignalError
from shakerlab.io.header import span_of
from shakerlab.kinematics import DOF_NAMES

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory
    from shakerlab.twr.indicators import Indicators

__all__ = ["Comparison", "align", "compare", "indicator_rows"]


@dataclass(frozen=True)
class Comparison:
    """The indicators of one response against its target.

    Attributes:
        target, response: the records compared (same channels, rate and length; the
            response cut to the target's span), in the target's channel order.
        channels: indicators per channel (the sensor channels for a DOF target).
        dofs: indicators per DOF, or None when the channels give no DOFs.
        span: ``(first sample, samples)`` of the response file that was compared.
        kind: ``"sensor"``, ``"dof"`` or ``"channels"`` (see the module docstring).
    """

    target: TimeHistory
    response: TimeHistory
    channels: Indicators
    dofs: Indicators | None
    span: tuple[int, int]
    kind: str

    @property
    def band(self) -> tuple[float, float]:
        return self.channels.band

    def to_dict(self) -> dict[str, Any]:
        """``{"band_hz", "sample_rate", "n_samples", "span": {"start", "samples"}, "kind",
        "channels": [row], "dofs": [row] | None}`` with the rows of :func:`indicator_rows`."""
        return {
            "band_hz": list(self.band), "sample_rate": self.target.sample_rate,
            "n_samples": self.target.n_samples, "span": {"start": self.span[0], "samples": self.span[1]},
            "kind": self.kind, "channels": indicator_rows(self.channels),
            "dofs": indicator_rows(self.dofs) if self.dofs is not None else None,
        }


def indicator_rows(ind: Indicators, floor: Any = None, tolerance: Any = None) -> list[dict[str, Any]]:
    """One JSON object per channel: ``name``, ``unit``, ``rms_error_ratio`` sqrt(sum e^2/sum t^2),
    ``energy_error_ratio`` sum e^2/sum t^2 (thesis eq. 7.3), ``rms_response_ratio``,
    ``response_energy_ratio`` (eq. 7.4), ``target_rms``, ``response_rms`` and, with the
    comfort values, ``weighting``, ``weighted_rms_target``, ``weighted_rms_response``,
    ``vdv_target``, ``vdv_response``; with ``floor`` and ``tolerance`` (per channel, a
    replication's), ``floor`` (the measurement floor) and ``tolerance`` (what the channel is
    judged against); with the error shares, ``error_band`` (the band holding most of the
    channel's error energy, :meth:`Indicators.error_location`), ``error_band_share`` and
    ``error_band_target_share`` (the shares of the error and of the target in it)."""
    rows = []
    for j, name in enumerate(ind.names):
        row: dict[str, Any] = {
            "name": name,
            "unit": ind.units[j],
            "rms_error_ratio": float(ind.rms_ratio[j]),
            "energy_error_ratio": float(ind.energy_ratio[j]),
            "rms_response_ratio": float(ind.response_rms_ratio[j]),
            "response_energy_ratio": float(ind.response_energy_ratio[j]),
            "target_rms": float(ind.target_rms[j]),
            "response_rms": float(ind.response_rms[j]),
        }
        if floor is not None:
            row["floor"] = float(floor[j])
        if tolerance is not None:
            row["tolerance"] = float(tolerance[j])
        located = ind.error_location(name) if ind.error_share is not None else None
        if located is not None:
            _name, band, e_share, t_share = located
            row.update(error_band=band, error_band_share=e_share, error_band_target_share=t_share)
        if ind.weighted_rms is not None and ind.vdv is not None and ind.weightings is not None:
            row.update(weighting=ind.weightings[j],
                       weighted_rms_target=float(ind.weighted_rms[0][j]),
                       weighted_rms_response=float(ind.weighted_rms[1][j]),
                       vdv_target=float(ind.vdv[0][j]), vdv_response=float(ind.vdv[1][j]))
        rows.append(row)
    return rows


def align(target: TimeHistory, response: TimeHistory, *, names: tuple[str, str] = ("target", "response"),
          resample: bool = False) -> tuple[TimeHistory, TimeHistory, tuple[int, int]]:
    """Target and response at one rate, the response cut to the target's span.

    Args:
        names: how the two records are called in errors (their files, say).
        resample: resample a target whose rate is not the response's (as the TWR engine
            does with ``resample=True``); else such a target is an error.

    Returns:
        ``(target, response, (first sample, samples))``: the response's span compared.

    Raises:
        SignalError: rates that differ (the error's fix is ``resample``), or a response
            that is neither as long as the target nor names a span of its length.
    """
    t_name, r_name = names
    if abs(target.sample_rate - response.sample_rate) > 1e-9 * response.sample_rate:
        if not resample:
            raise SignalError(f"{t_name} is sampled at {target.sample_rate:g} Hz, {r_name} at "
                              f"{response.sample_rate:g} Hz", fix=Fix("resample", True, "resample the target"))
        from shakerlab.signals import resample as resample_to

        target = resample_to(target, response.sample_rate)
    n = target.n_samples
    if response.n_samples == n:
        return target, response, (0, n)
    span = span_of(response, r_name)
    if span is None:
        raise SignalError(f"{r_name} has {response.n_samples} samples, {t_name} {n}, and {r_name} names no "
                          "span of the target in its header (span_start, span_samples)")
    if span.stop - span.start != n:
        raise SignalError(f"{r_name}: the span in its header has {span.stop - span.start} samples, "
                          f"{t_name} has {n}")
    return target, response[span], (span.start, n)


def _in_m_s2(history: TimeHistory) -> TimeHistory:
    g = [c.name for c in history.channels if c.unit == "g"]
    return history.to_unit("m/s^2", g) if g else history


def compare(target: TimeHistory, response: TimeHistory, *, rig: Rig | None = None,
            band: tuple[float, float] | None = None, channels: Sequence[str] | None = None,
            names: tuple[str, str] = ("target", "response"), resample: bool = False,
            psd_bands: Sequence[float] | None = None, fatigue: bool = True, comfort: bool = True,
            wohler_exponent: float = 5.0) -> Comparison:
    """The indicators of ``response`` against ``target`` (module docstring).

    Args:
        target, response: the records; the response may be longer when its header names
            the target's span (:func:`align`).
        rig: gives the DOFs (or the sensor channels of a DOF target); None: channels only.
        band: replication band, Hz (default :data:`shakerlab.twr.indicators.DEFAULT_BAND`).
        channels: compare only these channels (default: every target channel).
        names: how the records are called in errors (their files, say).
        resample: resample a target whose rate is not the response's.
        psd_bands, fatigue, comfort, wohler_exponent: indicator options
            (:func:`shakerlab.twr.indicators.compute_indicators`).

    Raises:
        SignalError: a channel missing from either record (naming it and the record),
            rates or lengths that do not match, a target channel without content in the band.
    """
    from shakerlab.sensors import dof_from_sensors, sensors_from_dof
    from shakerlab.twr.indicators import DEFAULT_BAND, indicators

    t_name, r_name = names
    wanted = list(channels) if channels is not None else list(target.names)
    if rig is not None:
        response = _in_channels(response, wanted, rig)
    for label, h in ((t_name, target), (r_name, response)):
        missing = [c for c in wanted if c not in h.names]
        if missing:
            raise SignalError(f"{label} lacks the channels {missing} (it has {list(h.names)})")
    target, response, span = align(target.select(wanted), response.select(wanted), names=names,
                                   resample=resample)
    target, response = _in_m_s2(target), _in_m_s2(response)
    kw: dict[str, Any] = dict(band=tuple(band) if band is not None else DEFAULT_BAND, psd_bands=psd_bands,
                              fatigue=fatigue, comfort=comfort, wohler_exponent=wohler_exponent)
    got = set(wanted)
    sensors = tuple(rig.response_names) if rig is not None else ()
    if rig is not None and got in (set(sensors), set(DOF_NAMES)):
        # the replication's two views: the target's own channels and the other set through the transform
        kind = "sensor" if got == set(sensors) else "dof"
        own = sensors if kind == "sensor" else DOF_NAMES
        convert = dof_from_sensors if kind == "sensor" else sensors_from_dof
        t, r = target.select(own), response.select(own)
        mine, other = indicators(t, r, **kw), indicators(convert(rig, t), convert(rig, r), **kw)
        return Comparison(t, r, *((mine, other) if kind == "sensor" else (other, mine)), span, kind)
    dofs = None
    if rig is not None and set(sensors) <= got:
        dofs = indicators(dof_from_sensors(rig, target), dof_from_sensors(rig, response), **kw)
    if comfort and not all(_has_weighting(n) for n in wanted):
        kw["comfort"] = False     # channels that are not accelerations of a seat or a cab
    return Comparison(target, response, indicators(target, response, **kw), dofs, span, "channels")


def _in_channels(response: TimeHistory, wanted: Sequence[str], rig: Rig) -> TimeHistory:
    """``response`` with the DOFs added from its sensor channels (or the sensor channels from
    its DOFs) when ``wanted`` asks for them and it lacks them."""
    from shakerlab.sensors import dof_from_sensors, sensors_from_dof

    have = set(response.names)
    missing = [n for n in wanted if n not in have]
    if not missing:
        return response
    if set(missing) <= set(DOF_NAMES) and set(rig.response_names) <= have:
        extra = dof_from_sensors(rig, response)
    elif set(missing) <= set(rig.response_names) and set(DOF_NAMES) <= have:
        extra = sensors_from_dof(rig, response)
    else:
        return response
    new = [c for c in extra.channels if c.name not in have]
    data = np.column_stack([np.asarray(response.data)] + [extra.column(c.name) for c in new])
    return response.with_data(data, channels=[*response.channels, *new])


def _has_weighting(name: str) -> bool:
    from shakerlab.twr.indicators import weighting_for

    try:
        weighting_for(name)
    except SignalError:
        return False
    return True

