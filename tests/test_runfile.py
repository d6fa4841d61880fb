"""Run files as the workflow writes them: plain-h5py layout, typed records, older files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from shakerlab.compare import indicator_rows
from shakerlab.rig import Rig
from shakerlab.runfile import RunFile, RunFileError
from shakerlab.twr.frf import FRF
from shakerlab.twr.indicators import Indicators

# test_report.py and test_runfile.py run in one worker (pytest-xdist --dist loadgroup, see
# pyproject.toml): both read the session's replicated_run (tests/conftest.py), made once
pytestmark = pytest.mark.xdist_group("replicated-run")


def _keys(obj: object) -> list[str]:
    if isinstance(obj, dict):
        return [str(k) for k in obj] + [k for v in obj.values() for k in _keys(v)]
    return []


def test_indicator_keys_are_names_not_prose(replicated_run) -> None:  # type: ignore[no-untyped-def]
    channel_names = set()
    with h5py.File(replicated_run.run_path, "r") as fh:
        records = [json.loads(g.attrs["indicators"]) for g in fh["iterations"].values()]
        records.append(json.loads(fh["verification"].attrs["indicators"]))
        channel_names |= {n.decode() if isinstance(n, bytes) else n for n in fh["target/data"].attrs["names"]}
    for record in records:
        for group in ("channels", "dofs"):
            ind = record[group]
            channel_names |= set(ind["names"])
            for key in _keys(ind):
                # an indicator's key is an identifier (rms_ratio, ...) or a channel name
                assert key.isidentifier() or key in channel_names, key
            assert set(ind["rms_ratio"]) == set(ind["names"])


def test_records_are_typed(replicated_run) -> None:  # type: ignore[no-untyped-def]
    run = RunFile(replicated_run.run_path)
    assert isinstance(run.load_rig(), Rig) and run.load_rig().name == "leuven-hexapod"
    assert isinstance(run.identification()[2], FRF)
    first = run.iteration(1)
    assert isinstance(first.channels, Indicators) and isinstance(first.dofs, Indicators)
    assert first.dofs.names == ("x", "y", "z", "roll", "pitch", "yaw")
    ver = run.verification()
    assert ver is not None and ver.converged is replicated_run.out["converged"]
    assert ver.band == (0.3, 40.0) and ver.span is not None and ver.span[1] == run.target().n_samples
    # the CLI's JSON rows are the same numbers as the typed indicators
    for row, value in zip(replicated_run.out["dofs"], ver.dofs.rms_ratio, strict=True):
        assert row["rms_error_ratio"] == pytest.approx(float(value), rel=1e-12)


def test_format_version_1_files_are_read(replicated_run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A file in the layout version 1 wrote (per-channel rows, FRF matrix as ``H``) reads back."""
    new = RunFile(replicated_run.run_path)
    ver = new.verification()
    assert ver is not None
    old_path = tmp_path / "v1.h5"
    shutil.copyfile(replicated_run.run_path, old_path)
    with h5py.File(old_path, "r+") as fh:
        fh.attrs["format_version"] = np.int64(1)
        for key, g in fh["iterations"].items():
            rec = new.iteration(int(key))
            g.attrs["indicators"] = json.dumps({**rec.summary, "channels": indicator_rows(rec.channels),
                                                "dofs": indicator_rows(rec.dofs)})
        fh["verification"].attrs["indicators"] = json.dumps({
            "best_iteration": ver.best_iteration, "channels": indicator_rows(ver.channels),
            "dofs": indicator_rows(ver.dofs), "span": list(ver.span or ()), "band_hz": list(ver.band or ())})
        frf = fh["identification/frf"]
        frf.move("data", "H")
        frf.attrs["version"] = 1
    old = RunFile(old_path)
    back = old.verification()
    assert back is not None and back.span == ver.span and back.band == ver.band
    np.testing.assert_allclose(back.dofs.rms_ratio, ver.dofs.rms_ratio, rtol=1e-12)
    np.testing.assert_allclose(old.iteration(1).channels.energy_ratio, new.iteration(1).channels.energy_ratio,
                               rtol=1e-12)
    assert np.all(np.isnan(back.dofs.peak_ratio))    # version 1 did not store it
    np.testing.assert_array_equal(old.identification()[2].data, new.identification()[2].data)


def test_unknown_format_version_is_one_clear_error(replicated_run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "future.h5"
    shutil.copyfile(replicated_run.run_path, path)
    with h5py.File(path, "r+") as fh:
        fh.attrs["format_version"] = np.int64(99)
    with pytest.raises(RunFileError, match=r"future\.h5: run file format version 99"):
        RunFile(path).settings()
