"""The time-history data model: equally sampled, multi-channel, float64 records.

A :class:`TimeHistory` holds ``data`` of shape ``(n_samples, n_channels)`` in float64,
the sample rate in Hz, one :class:`Channel` (name, unit, description) per column and a
free ``metadata`` mapping of string keys to string values (file header keys kept on
request, provenance). Instances are immutable: ``data`` is a read-only array and every
operation returns a new history.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike

from shakerlab.errors import SignalError
from shakerlab.units import conversion_factor, normalize_unit

__all__ = ["Channel", "TimeHistory"]


@dataclass(frozen=True)
class Channel:
    """One column of a time history.

    Attributes:
        name: unique, non-empty channel name.
        unit: engineering unit in SI-style spelling (``"m/s^2"``, ``"g"``, ``"m"``,
            ``"rad"``, ``"rad/s^2"``, ``"N"``, ``"Pa"``, ``"V"``); ``""`` when unknown.
        description: free text (transducer, location, ...).
    """

    name: str
    unit: str = ""
    description: str = ""


def _as_channel(item: Channel | str) -> Channel:
    if isinstance(item, Channel):
        return item
    if isinstance(item, str):
        return Channel(item)
    raise SignalError(f"a channel must be a Channel or a name string, not {type(item).__name__}")


class TimeHistory:
    """Equally sampled multi-channel record.

    Args:
        data: samples, shape ``(n_samples, n_channels)``; converted to float64.
            A 1-D array is accepted when there is exactly one channel.
        sample_rate: samples per second, Hz (finite, > 0).
        channels: one :class:`Channel` or channel name per column.
        metadata: free string header keys and values.

    Raises:
        SignalError: data not 2-D, a NaN or infinite sample (the message names the
            channel and the first bad sample index), empty or duplicate channel names,
            a non-positive or non-finite rate, or a channel count that does not match.
    """

    __slots__ = ("_channels", "_data", "_metadata", "_sample_rate")

    def __init__(
        self,
        data: ArrayLike,
        sample_rate: float,
        channels: Sequence[Channel | str],
        *,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        if isinstance(channels, (str, Channel)):
            channels = [channels]
        chans = tuple(_as_channel(c) for c in channels)
        try:
            arr = np.array(data, dtype=np.float64, copy=True)
        except (TypeError, ValueError) as exc:
            raise SignalError(f"time-history data is not numeric: {exc}") from None
        if arr.ndim == 1 and len(chans) == 1:
            arr = arr.reshape(-1, 1)
        if arr.ndim != 2:
            raise SignalError(
                f"time-history data must be 2-D (n_samples, n_channels), got shape {arr.shape}"
            )
        if arr.shape[1] != len(chans):
            raise SignalError(
                f"data has {arr.shape[1]} columns but {len(chans)} channels were named"
            )
        try:
            rate = float(sample_rate)
        except (TypeError, ValueError):
            raise SignalError(f"sample rate {sample_rate!r} is not a number") from None
        if not math.isfinite(rate) or rate <= 0.0:
            raise SignalError(f"sample rate must be finite and > 0 Hz, got {sample_rate!r}")
        seen: set[str] = set()
        for ch in chans:
            if not isinstance(ch.name, str) or not ch.name.strip():
                raise SignalError("channel names must be non-empty strings")
            if ch.name in seen:
                raise SignalError(f"duplicate channel name {ch.name!r}")
            seen.add(ch.name)
        bad = ~np.isfinite(arr)
        if bad.any():
            cols = np.flatnonzero(bad.any(axis=0))
            col = int(cols[0])
            row = int(np.flatnonzero(bad[:, col])[0])
            raise SignalError(
                f"channel {chans[col].name!r}: non-finite sample ({float(arr[row, col])!r}) "
                f"at index {row}"
            )
        arr.setflags(write=False)
        self._data = arr
        self._sample_rate = rate
        self._channels = chans
        md: dict[str, str] = {}
        for k, v in (metadata or {}).items():
            md[str(k)] = str(v)
        self._metadata = md

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        # rebuild through __init__ so an unpickled copy is validated and read-only again
        return (_rebuild, (self._data, self._sample_rate, self._channels, self._metadata))

    # ------------------------------------------------------------------ properties
    @property
    def data(self) -> np.ndarray:
        """Samples, shape ``(n_samples, n_channels)``, float64, read-only."""
        return self._data

    @property
    def sample_rate(self) -> float:
        """Sample rate, Hz."""
        return self._sample_rate

    @property
    def dt(self) -> float:
        """Sample interval, s."""
        return 1.0 / self._sample_rate

    @property
    def channels(self) -> tuple[Channel, ...]:
        """One :class:`Channel` per column."""
        return self._channels

    @property
    def metadata(self) -> dict[str, str]:
        """Free header keys (a copy; editing it does not change the history)."""
        return dict(self._metadata)

    @property
    def names(self) -> tuple[str, ...]:
        """Channel names, in column order."""
        return tuple(c.name for c in self._channels)

    @property
    def units(self) -> tuple[str, ...]:
        """Channel units, in column order."""
        return tuple(c.unit for c in self._channels)

    @property
    def n_samples(self) -> int:
        """Number of samples per channel."""
        return int(self._data.shape[0])

    @property
    def n_channels(self) -> int:
        """Number of channels."""
        return int(self._data.shape[1])

    @property
    def duration(self) -> float:
        """Record length ``n_samples / sample_rate``, s."""
        return self.n_samples / self._sample_rate

    @property
    def time(self) -> np.ndarray:
        """Sample times ``k / sample_rate``, shape ``(n_samples,)``, s."""
        return np.arange(self.n_samples, dtype=np.float64) / self._sample_rate

    # ------------------------------------------------------------------ access
    def index(self, name: str) -> int:
        """Column index of channel ``name``.

        Raises:
            SignalError: no such channel (the message lists the available ones).
        """
        for i, ch in enumerate(self._channels):
            if ch.name == name:
                return i
        raise SignalError(
            f"no channel {name!r}; available channels: {', '.join(self.names) or '(none)'}"
        )

    def channel(self, name: str) -> Channel:
        """The :class:`Channel` called ``name``."""
        return self._channels[self.index(name)]

    def column(self, name: str) -> np.ndarray:
        """Samples of channel ``name``, shape ``(n_samples,)``, read-only view."""
        return self._data[:, self.index(name)]

    def select(self, names: Sequence[str]) -> TimeHistory:
        """New history with the channels ``names``, in that order."""
        if isinstance(names, str):
            names = [names]
        idx = [self.index(n) for n in names]
        return TimeHistory(
            self._data[:, idx],
            self._sample_rate,
            [self._channels[i] for i in idx],
            metadata=self._metadata,
        )

    @overload
    def __getitem__(self, key: str) -> TimeHistory: ...
    @overload
    def __getitem__(self, key: Sequence[str]) -> TimeHistory: ...
    @overload
    def __getitem__(self, key: slice) -> TimeHistory: ...

    def __getitem__(self, key: str | Sequence[str] | slice) -> TimeHistory:
        """``h["x"]`` / ``h[["x", "y"]]`` select channels; ``h[a:b:k]`` slices samples.

        A sample slice with step ``k`` divides the sample rate by ``k`` (decimation
        without anti-alias filtering; use :func:`shakerlab.signals.resample` for that).
        """
        if isinstance(key, slice):
            step = 1 if key.step is None else int(key.step)
            if step <= 0:
                raise SignalError(f"sample slice step must be positive, got {key.step!r}")
            return TimeHistory(
                self._data[key],
                self._sample_rate / step,
                self._channels,
                metadata=self._metadata,
            )
        if isinstance(key, str):
            return self.select([key])
        if isinstance(key, Sequence) and all(isinstance(k, str) for k in key):
            return self.select(list(key))
        raise SignalError(
            f"index a TimeHistory by channel name(s) or a sample slice, not {key!r}"
        )

    def __len__(self) -> int:
        return self.n_samples

    def __iter__(self) -> Iterator[Channel]:
        return iter(self._channels)

    def __contains__(self, name: object) -> bool:
        return any(c.name == name for c in self._channels)

    def __repr__(self) -> str:
        chans = ", ".join(f"{c.name}[{c.unit}]" if c.unit else c.name for c in self._channels)
        return (
            f"TimeHistory({self.n_samples} samples x {self.n_channels} channels "
            f"@ {self._sample_rate:g} Hz, {self.duration:g} s: {chans})"
        )

    # ------------------------------------------------------------------ derived
    def with_data(
        self,
        data: ArrayLike,
        *,
        channels: Sequence[Channel | str] | None = None,
        sample_rate: float | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> TimeHistory:
        """New history with ``data`` and, unless given, the same channels, rate and metadata."""
        return TimeHistory(
            data,
            self._sample_rate if sample_rate is None else sample_rate,
            self._channels if channels is None else channels,
            metadata=self._metadata if metadata is None else metadata,
        )

    def with_metadata(self, metadata: Mapping[str, str]) -> TimeHistory:
        """New history with ``metadata`` replacing the current mapping."""
        return TimeHistory(self._data, self._sample_rate, self._channels, metadata=metadata)

    def rename(self, mapping: Mapping[str, str]) -> TimeHistory:
        """New history with channels renamed ``old -> new`` (others unchanged)."""
        for old in mapping:
            self.index(old)
        chans = [
            Channel(mapping.get(c.name, c.name), c.unit, c.description) for c in self._channels
        ]
        return self.with_data(self._data, channels=chans)

    def to_unit(self, unit: str, names: Sequence[str] | None = None) -> TimeHistory:
        """Convert channels ``names`` (default: all) to ``unit``.

        Only pure scale conversions between units of one quantity are done
        (``g`` <-> ``m/s^2`` with g = 9.80665 m/s^2, ``mm`` <-> ``m``, ``deg`` <-> ``rad``,
        ...; see :mod:`shakerlab.units`).

        Raises:
            SignalError: naming the channel, when its unit or ``unit`` is unknown or
                the two measure different quantities.
        """
        if isinstance(names, str):
            names = [names]
        idx = range(self.n_channels) if names is None else [self.index(n) for n in names]
        target = normalize_unit(unit)
        factors = np.ones(self.n_channels)
        chans = list(self._channels)
        for i in idx:
            ch = self._channels[i]
            try:
                factors[i] = conversion_factor(ch.unit, target)
            except SignalError as exc:
                raise SignalError(f"channel {ch.name!r}: {exc}") from None
            chans[i] = Channel(ch.name, target, ch.description)
        return self.with_data(self._data * factors, channels=chans)

    @classmethod
    def from_columns(
        cls,
        columns: Mapping[str, ArrayLike],
        sample_rate: float,
        units: Mapping[str, str] | None = None,
        *,
        descriptions: Mapping[str, str] | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> TimeHistory:
        """Build a history from ``{name: samples (n_samples,)}``, in mapping order.

        Raises:
            SignalError: columns of different lengths, or a unit/description for a
                name that is not a column.
        """
        units = dict(units or {})
        descriptions = dict(descriptions or {})
        for extra in (set(units) | set(descriptions)) - set(columns):
            raise SignalError(f"unit or description given for unknown column {extra!r}")
        arrays = []
        for name, col in columns.items():
            try:
                a = np.asarray(col, dtype=np.float64)
            except (TypeError, ValueError):
                raise SignalError(f"column {name!r} is not numeric") from None
            if a.ndim != 1:
                raise SignalError(f"column {name!r} must be 1-D, got shape {a.shape}")
            arrays.append(a)
        lengths = {len(a) for a in arrays}
        if len(lengths) > 1:
            desc = ", ".join(f"{n}={len(a)}" for n, a in zip(columns, arrays, strict=True))
            raise SignalError(f"columns differ in length: {desc}")
        n = lengths.pop() if lengths else 0
        data = np.column_stack(arrays) if arrays else np.empty((n, 0))
        chans = [
            Channel(name, units.get(name, ""), descriptions.get(name, "")) for name in columns
        ]
        return cls(data, sample_rate, chans, metadata=metadata)


def _rebuild(
    data: np.ndarray, rate: float, channels: tuple[Channel, ...], metadata: dict[str, str]
) -> TimeHistory:
    return TimeHistory(data, rate, channels, metadata=metadata)
