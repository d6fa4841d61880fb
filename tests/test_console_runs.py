"""The console's runs folder takes every time-history suffix :mod:`shakerlab.io` reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shakerlab import io
from shakerlab.console.runs import RunsError, RunsFolder

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "rpc3"


@pytest.mark.parametrize("name", ["road.rpc", "road.RPC3", "road.rsp"])
def test_an_ncode_file_uploads_under_every_rpc_suffix(tmp_path: Path, name: str) -> None:
    """nCode's own RPC III file, uploaded as .rpc/.rpc3/.rsp, is kept and reads back the same."""
    source = FIXTURES / "ncode-test1.rsp"
    runs = RunsFolder(tmp_path)
    saved = runs.save_upload("target", name, source.read_bytes())
    assert saved == f"targets/{name}"
    assert saved in runs.listing()["targets"]
    a, b = io.read(source), io.read(tmp_path / saved)
    assert a.names == b.names and np.array_equal(a.data, b.data)


def test_an_unknown_suffix_is_refused_with_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(RunsError, match=r"road\.txt.*\.rpc .*\.mat") as exc:
        RunsFolder(tmp_path).save_upload("target", "road.txt", b"1,2")
    assert ".rpc3" in str(exc.value)
    assert not (tmp_path / "targets" / "road.txt").exists()
