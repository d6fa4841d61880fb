"""`shakerlab info` and `shakerlab convert`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shakerlab import io
from shakerlab.cli import main
from shakerlab.io.rpc3 import read_header

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "rpc3"
TEST1 = FIXTURES / "ncode-test1.rsp"


def test_info_json_matches_ncode_statistics(tmp_path: Path) -> None:
    out = tmp_path / "info.json"
    assert main(["info", str(TEST1), "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["format"] == "rpc3" and rec["sample_rate"] == 250.0
    assert rec["n_samples"] == 2048 and rec["duration"] == pytest.approx(8.192)
    hdr = read_header(TEST1)
    for i, ch in enumerate(rec["channels"], 1):
        mx, mn, mean, _std, rms = (float(v) for v in hdr[f"NCODE_STAT1_CHAN_{i}"].split(","))
        lsb = float(hdr[f"SCALE.CHAN_{i}"])
        assert ch["unit"] == hdr[f"UNITS.CHAN_{i}"]
        assert abs(ch["max"] - mx) <= 2 * lsb and abs(ch["min"] - mn) <= 2 * lsb
        assert abs(ch["rms"] - rms) <= max(1e-4 * rms, lsb)
        assert abs(ch["mean"] - mean) <= max(1e-4 * rms, lsb)


def test_info_table_and_stdout_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(TEST1)]) == 0
    text = capsys.readouterr().out
    assert "FDO_54xLoc_sh" in text and "250 Hz" in text and "mm" in text
    assert main(["info", str(TEST1), "--json", "-", "--header"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["metadata"]["OPERATION"] == "nCode File Creation"


def test_convert_select_resample(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub.h5"
    assert main(["convert", str(TEST1), str(out), "--channels", "D_23magLo,ACC_76zGlob", "--resample", "125"]) == 0
    h = io.read(out)
    assert h.names == ("D_23magLo", "ACC_76zGlob") and h.units == ("mm", "m/s^2")
    assert h.sample_rate == 125.0 and h.n_samples == 1024
    src = io.read(TEST1)
    # the mean survives decimation by two (anti-alias filter has unit DC gain)
    assert h.column("ACC_76zGlob").mean() == pytest.approx(src.column("ACC_76zGlob").mean(), rel=1e-3)


def test_convert_to_rpc_keeps_header(tmp_path: Path) -> None:
    out = tmp_path / "copy.rsp"
    assert main(["convert", str(TEST1), str(out), "--keep-header"]) == 0
    assert read_header(out)["NCODE_STAT_DATE"] == read_header(TEST1)["NCODE_STAT_DATE"]
    a, b = io.read(TEST1), io.read(out)
    # re-quantised with shakerlab's own scale: within one LSB of the new file
    lsb = np.array([float(read_header(out)[f"SCALE.CHAN_{i}"]) for i in range(1, 6)])
    assert np.all(np.abs(a.data - b.data) <= lsb * (0.5 + 1e-9))


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["convert", str(TEST1), str(tmp_path / "x.csv"), "--channels", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no channel 'nope'" in err[0] and "ncode-test1.rsp" in err[0]
    bad = tmp_path / "bad.rsp"
    bad.write_bytes(TEST1.read_bytes()[:3000])
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.rsp" in err[0] and "NUM_HEADER_BLOCKS" in err[0]
    assert not (tmp_path / "x.csv").exists()
