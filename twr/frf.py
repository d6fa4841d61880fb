"""The frequency-response-function data object of the TWR engine.

An :class:`FRF` holds a MIMO frequency response ``H`` as complex :attr:`FRF.data` of shape
``(n_freq, n_out, n_in)`` (python-control indexes ``[out, in]``; the frequency axis
comes first so that ``data[k]`` is the ``(n_out, n_in)`` matrix of line ``k``), the line
frequencies in Hz and the input and output channel names and units. Optional
per-line statistics travel with it: the multiple coherence of each output
``(n_freq, n_out)`` and, for multisine estimates, the noise and non-linear-distortion
variances of each element ``(n_freq, n_out, n_in)`` (variances of the estimate
itself, in the squared units of ``H``).

``frf["z1", "leg3"]`` is the ``(n_freq,)`` complex response from input ``leg3`` to
output ``z1``; lists, slices or integer positions select a sub-FRF.

HDF5 layout (:meth:`FRF.save` / :meth:`FRF.load`; written to a temporary file in the
target directory and moved into place, so a crash never leaves half a file)::

    /                       attrs: format = "shakerlab-frf", version = 2,
                                   metadata (JSON object of strings)
    /frequency              float64 (n_freq,)            Hz, strictly increasing, >= 0
    /data                   complex128 (n_freq, n_out, n_in), FRF.data
    /input_names            UTF-8 strings (n_in,)        attrs: units (n_in,)
    /output_names           UTF-8 strings (n_out,)       attrs: units (n_out,)
    /coherence              float64 (n_freq, n_out)      optional, multiple coherence
    /noise_variance         float64 (n_freq, n_out, n_in) optional
    /distortion_variance    float64 (n_freq, n_out, n_in) optional

Version 1 files (the response matrix as ``/H``) are read as well.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shakerlab.errors import SignalError, SignalFileError

__all__ = ["FRF"]

ComplexArray = NDArray[np.complex128]
FloatArray = NDArray[np.float64]

FORMAT = "shakerlab-frf"
VERSION = 2
#: versions :meth:`FRF.from_hdf5_group` reads -> name of the response dataset
_DATA_NAME = {1: "H", 2: "data"}

Key = int | str | slice | Sequence[int | str]


def _names(names: Sequence[str], what: str) -> tuple[str, ...]:
    if isinstance(names, str):
        names = [names]
    out = tuple(str(n) for n in names)
    if any(not n.strip() for n in out):
        raise SignalError(f"FRF {what} names must be non-empty strings")
    if len(set(out)) != len(out):
        raise SignalError(f"FRF {what} names are not unique: {list(out)}")
    return out


def _units(units: Sequence[str] | None, n: int, what: str) -> tuple[str, ...]:
    if units is None:
        return ("",) * n
    if isinstance(units, str):
        units = [units] * n
    out = tuple(str(u) for u in units)
    if len(out) != n:
        raise SignalError(f"FRF has {n} {what} channels but {len(out)} {what} units")
    return out


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class FRF:
    """A MIMO frequency response on a set of frequency lines.

    Args:
        data: complex responses, ``(n_freq, n_out, n_in)``, in output unit per input unit.
        frequencies: line frequencies, Hz, ``(n_freq,)``, strictly increasing and >= 0.
        input_names: ``n_in`` unique names (e.g. the drive channels ``leg1..leg6``).
        output_names: ``n_out`` unique names (e.g. the sensors ``x y1 y2 z1 z2 z3``).
        input_units, output_units: one unit per channel (default ``""``).
        coherence: multiple coherence of each output, ``(n_freq, n_out)``, in [0, 1].
        noise_variance: variance of each element of the estimate due to noise,
            ``(n_freq, n_out, n_in)``.
        distortion_variance: variance due to stochastic non-linear distortions,
            ``(n_freq, n_out, n_in)``.
        metadata: free string keys and values (estimator, averages, band, ...).

    Raises:
        SignalError: shapes that do not agree, non-finite data, frequencies not
            strictly increasing, duplicate names.
    """

    __slots__ = (
        "_coherence", "_data", "_distortion_variance", "_frequencies", "_input_names",
        "_input_units", "_metadata", "_noise_variance", "_output_names", "_output_units",
    )

    def __init__(
        self,
        data: ArrayLike,
        frequencies: ArrayLike,
        input_names: Sequence[str],
        output_names: Sequence[str],
        *,
        input_units: Sequence[str] | None = None,
        output_units: Sequence[str] | None = None,
        coherence: ArrayLike | None = None,
        noise_variance: ArrayLike | None = None,
        distortion_variance: ArrayLike | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        h = np.array(data, dtype=np.complex128, copy=True)
        f = np.array(frequencies, dtype=np.float64, copy=True).reshape(-1)
        ins = _names(input_names, "input")
        outs = _names(output_names, "output")
        if h.ndim != 3:
            raise SignalError(f"FRF data must be (n_freq, n_out, n_in), got shape {h.shape}")
        if h.shape != (f.size, len(outs), len(ins)):
            raise SignalError(
                f"FRF data shape {h.shape} does not match {f.size} frequencies x "
                f"{len(outs)} outputs x {len(ins)} inputs"
            )
        if not np.all(np.isfinite(h)):
            k = int(np.argwhere(~np.isfinite(h))[0][0])
            raise SignalError(f"FRF data is not finite (first at line {k}, {f[k]:g} Hz)")
        if not np.all(np.isfinite(f)) or (f.size and f[0] < 0.0):
            raise SignalError("FRF frequencies must be finite and >= 0 Hz")
        if f.size > 1 and np.any(np.diff(f) <= 0.0):
            raise SignalError("FRF frequencies must be strictly increasing")
        self._data = _readonly(h)
        self._frequencies = _readonly(f)
        self._input_names = ins
        self._output_names = outs
        self._input_units = _units(input_units, len(ins), "input")
        self._output_units = _units(output_units, len(outs), "output")
        self._coherence = self._optional(coherence, (f.size, len(outs)), "coherence")
        self._noise_variance = self._optional(noise_variance, h.shape, "noise_variance")
        self._distortion_variance = self._optional(
            distortion_variance, h.shape, "distortion_variance"
        )
        self._metadata = {str(k): str(v) for k, v in (metadata or {}).items()}

    @staticmethod
    def _optional(a: ArrayLike | None, shape: tuple[int, ...], what: str) -> FloatArray | None:
        if a is None:
            return None
        arr = np.array(a, dtype=np.float64, copy=True)
        if arr.shape != shape:
            raise SignalError(f"FRF {what} must have shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise SignalError(f"FRF {what} is not finite")
        return _readonly(arr)

    # ------------------------------------------------------------------ properties
    @property
    def data(self) -> ComplexArray:
        """Complex responses ``(n_freq, n_out, n_in)``, read-only."""
        return self._data

    @property
    def frequencies(self) -> FloatArray:
        """Line frequencies, Hz, ``(n_freq,)``, read-only."""
        return self._frequencies

    @property
    def input_names(self) -> tuple[str, ...]:
        return self._input_names

    @property
    def output_names(self) -> tuple[str, ...]:
        return self._output_names

    @property
    def input_units(self) -> tuple[str, ...]:
        return self._input_units

    @property
    def output_units(self) -> tuple[str, ...]:
        return self._output_units

    @property
    def coherence(self) -> FloatArray | None:
        """Multiple coherence of each output ``(n_freq, n_out)``, or None."""
        return self._coherence

    @property
    def noise_variance(self) -> FloatArray | None:
        """Noise variance of each element ``(n_freq, n_out, n_in)``, or None."""
        return self._noise_variance

    @property
    def distortion_variance(self) -> FloatArray | None:
        """Non-linear-distortion variance of each element ``(n_freq, n_out, n_in)``, or None."""
        return self._distortion_variance

    @property
    def metadata(self) -> dict[str, str]:
        return dict(self._metadata)

    @property
    def n_freq(self) -> int:
        return int(self._data.shape[0])

    @property
    def n_out(self) -> int:
        return int(self._data.shape[1])

    @property
    def n_in(self) -> int:
        return int(self._data.shape[2])

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(n_freq, n_out, n_in)``."""
        return (self.n_freq, self.n_out, self.n_in)

    def __repr__(self) -> str:
        f = self._frequencies
        span = f"{f[0]:g}-{f[-1]:g} Hz" if f.size else "no lines"
        return (
            f"FRF({self.n_freq} lines {span}, outputs {list(self._output_names)}, "
            f"inputs {list(self._input_names)})"
        )

    # ------------------------------------------------------------------ indexing
    @staticmethod
    def _resolve(key: Key, names: tuple[str, ...], what: str) -> list[int] | int:
        if isinstance(key, str):
            try:
                return names.index(key)
            except ValueError:
                raise SignalError(
                    f"FRF has no {what} {key!r}; {what}s: {', '.join(names)}"
                ) from None
        if isinstance(key, (int, np.integer)):
            k = int(key)
            if not -len(names) <= k < len(names):
                raise SignalError(f"FRF {what} index {k} out of range (0..{len(names) - 1})")
            return k % len(names)
        if isinstance(key, slice):
            return list(range(len(names)))[key]
        if isinstance(key, Sequence):
            out: list[int] = []
            for item in key:
                if not isinstance(item, (int, np.integer, str)):
                    raise SignalError(f"nested {what} selection {key!r}")
                r = FRF._resolve(item, names, what)
                assert isinstance(r, int)
                out.append(r)
            return out
        raise SignalError(f"cannot index FRF {what}s by {key!r}")

    def index(self, output: str, input: str) -> tuple[int, int]:  # noqa: A002 - [out, in]
        """Positions ``(i_out, i_in)`` of the named output and input."""
        o = self._resolve(output, self._output_names, "output")
        i = self._resolve(input, self._input_names, "input")
        assert isinstance(o, int) and isinstance(i, int)
        return o, i

    def __getitem__(self, key: tuple[Key, Key]) -> ComplexArray | FRF:
        """``frf[out, in]``: a ``(n_freq,)`` complex array for two single keys, else a sub-FRF."""
        if not (isinstance(key, tuple) and len(key) == 2):
            raise SignalError("index an FRF as frf[output, input] (names, positions, lists, slices)")
        o = self._resolve(key[0], self._output_names, "output")
        i = self._resolve(key[1], self._input_names, "input")
        if isinstance(o, int) and isinstance(i, int):
            return self._data[:, o, i]
        oo = [o] if isinstance(o, int) else o
        ii = [i] if isinstance(i, int) else i
        return self._sub(oo, ii)

    def _sub(self, oo: list[int], ii: list[int]) -> FRF:
        def pick(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a[:, oo][:, :, ii]

        return FRF(
            self._data[:, oo][:, :, ii], self._frequencies,
            [self._input_names[i] for i in ii], [self._output_names[o] for o in oo],
            input_units=[self._input_units[i] for i in ii],
            output_units=[self._output_units[o] for o in oo],
            # multiple coherence depends on all inputs: keep it only when they all stay
            coherence=None if self._coherence is None or len(ii) != self.n_in
            else self._coherence[:, oo],
            noise_variance=pick(self._noise_variance),
            distortion_variance=pick(self._distortion_variance),
            metadata=self._metadata,
        )

    # ------------------------------------------------------------------ derived
    def replace(self, **changes: Any) -> FRF:
        """A copy with some constructor arguments replaced (``data=``, ``metadata=``, ...)."""
        args: dict[str, Any] = {
            "data": self._data, "frequencies": self._frequencies,
            "input_names": self._input_names, "output_names": self._output_names,
            "input_units": self._input_units, "output_units": self._output_units,
            "coherence": self._coherence, "noise_variance": self._noise_variance,
            "distortion_variance": self._distortion_variance, "metadata": self._metadata,
        }
        unknown = set(changes) - set(args)
        if unknown:
            raise SignalError(f"FRF.replace: unknown fields {sorted(unknown)}")
        args.update(changes)
        return FRF(**args)

    def band(self, f_low: float, f_high: float) -> FRF:
        """The lines with ``f_low <= f <= f_high`` Hz."""
        keep = (self._frequencies >= f_low) & (self._frequencies <= f_high)
        if not np.any(keep):
            raise SignalError(f"FRF has no lines in {f_low:g}-{f_high:g} Hz")

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[keep]

        return self.replace(
            data=self._data[keep], frequencies=self._frequencies[keep],
            coherence=pick(self._coherence), noise_variance=pick(self._noise_variance),
            distortion_variance=pick(self._distortion_variance),
        )

    def interpolate(self, frequencies: ArrayLike) -> ComplexArray:
        """Responses at ``frequencies`` (Hz), ``(n, n_out, n_in)``, linear in real and imaginary part.

        Outside the FRF's lines the end values are held; callers restrict the use of
        the result to the identified band.
        """
        f = np.asarray(frequencies, dtype=float).reshape(-1)
        src = self._data.reshape(self.n_freq, -1)
        if self.n_freq == 1:
            return np.broadcast_to(self._data, (f.size, self.n_out, self.n_in)).copy()
        # np.interp per column: the columns are few (36), the lines many
        out = np.empty((f.size, src.shape[1]), dtype=np.complex128)
        for j in range(src.shape[1]):
            out[:, j] = np.interp(f, self._frequencies, src[:, j].real) + 1j * np.interp(
                f, self._frequencies, src[:, j].imag
            )
        return out.reshape(f.size, self.n_out, self.n_in)

    def singular_values(self) -> FloatArray:
        """Singular values of each line's matrix, ``(n_freq, min(n_out, n_in))``, descending."""
        return np.linalg.svd(self._data, compute_uv=False)

    def condition_number(self) -> FloatArray:
        """2-norm condition number of each line's matrix, ``(n_freq,)`` (inf where singular)."""
        s = self.singular_values()
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(s[:, -1] > 0, s[:, 0] / s[:, -1], np.inf)

    def relative_change(
        self, previous: FRF, band: tuple[float, float] | None = None
    ) -> tuple[FloatArray, float]:
        """Relative change against ``previous`` (an earlier identification step).

        Returns the per-line ``||H - H_prev||_F / ||H_prev||_F`` ``(n_freq,)`` and the
        band total ``sqrt(sum ||H - H_prev||^2 / sum ||H_prev||^2)`` over the lines in
        ``band`` (all lines when None). ``previous`` is interpolated onto these lines
        when its grid differs.
        """
        if previous.input_names != self._input_names or previous.output_names != self._output_names:
            raise SignalError("relative_change: the two FRFs have different channels")
        if previous.n_freq == self.n_freq and np.allclose(previous.frequencies, self._frequencies):
            old = previous.data
        else:
            old = previous.interpolate(self._frequencies)
        diff = np.sum(np.abs(self._data - old) ** 2, axis=(1, 2))
        ref = np.sum(np.abs(old) ** 2, axis=(1, 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            per_line = np.sqrt(np.where(ref > 0, diff / ref, np.inf))
        sel = np.ones(self.n_freq, bool)
        if band is not None:
            sel = (self._frequencies >= band[0]) & (self._frequencies <= band[1])
        total = float(np.sqrt(diff[sel].sum() / ref[sel].sum())) if ref[sel].sum() > 0 else np.inf
        return per_line, total

    # ------------------------------------------------------------------ HDF5
    def to_hdf5_group(self, h5: Any) -> None:
        """Write the FRF into an open h5py file or group (layout in the module docstring)."""
        import h5py

        h5.attrs["format"] = FORMAT
        h5.attrs["version"] = VERSION
        h5.attrs["metadata"] = json.dumps(self._metadata, sort_keys=True)
        h5.create_dataset("frequency", data=self._frequencies)
        h5.create_dataset(_DATA_NAME[VERSION], data=self._data)
        str_t = h5py.string_dtype("utf-8")
        d = h5.create_dataset("input_names", data=list(self._input_names), dtype=str_t)
        d.attrs.create("units", list(self._input_units), dtype=str_t)
        d = h5.create_dataset("output_names", data=list(self._output_names), dtype=str_t)
        d.attrs.create("units", list(self._output_units), dtype=str_t)
        for name in ("coherence", "noise_variance", "distortion_variance"):
            arr = getattr(self, name)
            if arr is not None:
                h5.create_dataset(name, data=arr)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the FRF to an HDF5 file (layout in the module docstring), atomically."""
        import h5py

        from shakerlab.io import atomic_path

        target = Path(path)
        with atomic_path(target) as tmp, h5py.File(tmp, "w") as h5:
            self.to_hdf5_group(h5)
        return target

    @classmethod
    def from_hdf5_group(cls, h5: Any, where: str = "") -> FRF:
        """Read an FRF from an open h5py file or group; ``where`` names it in errors.

        Raises:
            SignalFileError: wrong format tag or version, missing or inconsistent
                datasets (naming the file and the key).
        """
        p = where or f"{h5.file.filename}:{h5.name}"
        fmt = h5.attrs.get("format")
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        if fmt != FORMAT:
            raise SignalFileError(f"{p}: attribute 'format' is {fmt!r}, not {FORMAT!r}")
        version = int(h5.attrs.get("version", -1))
        if version not in _DATA_NAME:
            raise SignalFileError(f"{p}: FRF format version {version} is not one of {sorted(_DATA_NAME)}")
        data_name = _DATA_NAME[version]
        for key in ("frequency", data_name, "input_names", "output_names"):
            if key not in h5:
                raise SignalFileError(f"{p}: dataset {key!r} is missing")

        def strings(ds: Any) -> list[str]:
            return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]

        def unit_attr(ds: Any) -> list[str] | None:
            if "units" not in ds.attrs:
                return None
            return [s.decode() if isinstance(s, bytes) else str(s) for s in ds.attrs["units"]]

        optional = {k: h5[k][()] for k in ("coherence", "noise_variance", "distortion_variance") if k in h5}
        try:
            meta = json.loads(h5.attrs.get("metadata", "{}"))
        except (TypeError, ValueError):
            raise SignalFileError(f"{p}: attribute 'metadata' is not JSON") from None
        try:
            return cls(
                h5[data_name][()], h5["frequency"][()], strings(h5["input_names"]), strings(h5["output_names"]),
                input_units=unit_attr(h5["input_names"]), output_units=unit_attr(h5["output_names"]),
                metadata=meta, **optional,
            )
        except SignalError as exc:
            raise SignalFileError(f"{p}: {exc}") from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> FRF:
        """Read an FRF written by :meth:`save`.

        Raises:
            SignalFileError: missing file, not HDF5, wrong format tag or version,
                missing or inconsistent datasets (naming the file and the key).
        """
        import h5py

        p = Path(path)
        if not p.is_file():
            raise SignalFileError(f"{p}: no such FRF file")
        try:
            h5 = h5py.File(p, "r")
        except OSError as exc:
            raise SignalFileError(f"{p}: not an HDF5 file ({exc})") from None
        with h5:
            return cls.from_hdf5_group(h5, str(p))
