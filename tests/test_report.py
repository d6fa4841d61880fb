"""The HTML replication report (shakerlab.report) on the run file ``shakerlab replicate`` writes.

The run is the session's short replication on the linear model backend (tests/conftest.py).
The numbers the page prints are checked against the run file's records read with plain
h5py and recomputed here: true RMS error ratios from the stored target and verification
response (band-limited by an FFT mask of this file's own), DOFs through the pseudo-inverse
of the rig's sensor matrix, and the combined comfort value by thesis eq. 2.5.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from shakerlab import rig as rigmod
from shakerlab.report import write_report
from shakerlab.runfile import RunFileError
from shakerlab.sensors import sensor_matrix

# test_report.py and test_runfile.py run in one worker (pytest-xdist --dist loadgroup, see
# pyproject.toml): both read the session's replicated_run (tests/conftest.py), made once
pytestmark = pytest.mark.xdist_group("replicated-run")

BAND = (0.3, 40.0)
TOLERANCE = 0.05
DOFS = ("x", "y", "z", "roll", "pitch", "yaw")

EXPECTED_FIGURES = {
    "psd_channels.png", "psd_dofs.png", "time_overlay.png", "error_iterations.png",
    "frf_magnitude.png", "frf_phase.png", "coherence_multiple.png", "singular_values.png",
}


def band_limit(x: np.ndarray, fs: float) -> np.ndarray:
    f = np.fft.rfftfreq(x.shape[0], 1 / fs)
    spec = np.fft.rfft(x, axis=0)
    spec[(f < BAND[0]) | (f > BAND[1])] = 0
    return np.fft.irfft(spec, x.shape[0], axis=0)


def error_ratio(t: np.ndarray, r: np.ndarray, fs: float) -> np.ndarray:
    t, r = band_limit(t, fs), band_limit(r, fs)
    return np.sqrt(np.sum((r - t) ** 2, axis=0) / np.sum(t**2, axis=0))


def stored_verification(run_path: Path) -> dict:
    """Target, verification response over the target's span, names and span, by plain h5py."""
    with h5py.File(run_path, "r") as fh:
        target = fh["target/data"][()]
        t_names = [n.decode() if isinstance(n, bytes) else str(n) for n in fh["target/data"].attrs["names"]]
        resp = fh["verification/response/data"][()]
        r_names = [n.decode() if isinstance(n, bytes) else str(n)
                   for n in fh["verification/response/data"].attrs["names"]]
        fs = float(fh["target"].attrs["sample_rate"])
        record = json.loads(fh["verification"].attrs["indicators"])
    start, n = record["span"]
    return {"target": target, "t_names": t_names, "response": resp[start:start + n], "r_names": r_names,
            "fs": fs, "record": record}


# --------------------------------------------------------------------------- PNG checks
def png_size(path: Path) -> tuple[int, int]:
    """Width and height of a PNG, checking the signature, the IHDR chunk and its CRC."""
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name}: not a PNG signature"
    length, kind = struct.unpack(">I4s", raw[8:16])
    assert kind == b"IHDR" and length == 13, f"{path.name}: first chunk is not IHDR"
    crc = struct.unpack(">I", raw[29:33])[0]
    assert zlib.crc32(raw[12:29]) == crc, f"{path.name}: IHDR CRC mismatch"
    assert raw[-12:-4] == b"\x00\x00\x00\x00IEND", f"{path.name}: no IEND chunk at the end"
    w, h = struct.unpack(">II", raw[16:24])
    try:
        from PIL import Image
    except ImportError:
        return w, h
    with Image.open(path) as im:
        im.load()    # decodes every IDAT: a truncated or corrupt file raises
        assert im.size == (w, h)
        extrema = im.convert("L").getextrema()
        assert extrema[0] < extrema[1], f"{path.name}: blank image"
    return w, h


def img_sources(page: str) -> list[str]:
    return [html.unescape(s) for s in re.findall(r'<img[^>]*\ssrc="([^"]+)"', page)]


# --------------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def report(replicated_run, tmp_path_factory: pytest.TempPathFactory) -> Path:  # type: ignore[no-untyped-def]
    return write_report(replicated_run.run_path, tmp_path_factory.mktemp("report") / "out")


def test_every_referenced_figure_is_a_nonempty_png(report: Path) -> None:
    index = report
    assert index.name == "index.html" and index.is_file()
    page = index.read_text(encoding="utf-8")
    srcs = img_sources(page)
    assert set(srcs) >= EXPECTED_FIGURES
    for src in srcs:
        p = index.parent / src
        assert p.resolve().parent == index.parent.resolve()   # beside the page, relative
        w, h = png_size(p)
        assert w >= 600 and h >= 300, f"{src}: {w}x{h} px"
    # self-contained: no external resource, no script
    assert not re.search(r"(src|href)\s*=\s*\"(https?:|//|file:)", page)
    assert "<script" not in page.lower() and "<link" not in page.lower()


def test_printed_error_ratios_are_those_of_the_stored_signals(replicated_run, report: Path) -> None:  # type: ignore[no-untyped-def]
    page = html.unescape(report.read_text(encoding="utf-8"))
    text = re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", page))
    assert "leuven-hexapod" in text and "0.3–40 Hz" in text
    v = stored_verification(replicated_run.run_path)
    rig = rigmod.load()
    # the target is in DOFs; the response holds the rig's sensors: DOFs by pinv(S)
    assert v["t_names"] == list(DOFS)
    sensors = v["response"][:, [v["r_names"].index(n) for n in rig.response_names]]
    dof_resp = sensors @ np.linalg.pinv(sensor_matrix(rig)).T
    ratios = error_ratio(v["target"], dof_resp, v["fs"])
    # the linear plant converges in the three iterations allowed; the verdict says so
    assert replicated_run.code == 0 and replicated_run.out["converged"] is True
    assert np.all(ratios <= TOLERANCE) and np.all(ratios > 1e-4)
    assert "converged" in text and "tolerance 0.05" in text
    table = re.search(r"<h3>Per DOF</h3>.*?<table[^>]*>(.*?)</table>", page, re.S)
    assert table is not None
    printed = {}
    for label, cells in re.findall(r"<tr><th>([^<]+)</th>(.*?)</tr>", table.group(1), re.S):
        first = re.search(r'<td class="(?:ok|bad)">([-0-9.e+]+)</td>', cells)
        if first:
            printed[label.split(" ")[0]] = float(first.group(1))
    assert list(printed) == list(DOFS)
    for j, d in enumerate(DOFS):   # 4 significant digits on the page
        assert printed[d] == pytest.approx(ratios[j], rel=1e-3)


def test_error_share_table_is_that_of_the_stored_signals(replicated_run, report: Path) -> None:  # type: ignore[no-untyped-def]
    """The per-DOF "where the error lies" table: each band's share of the DOF's error energy
    (and of its target's), recomputed here from the stored target and verification response."""
    page = html.unescape(report.read_text(encoding="utf-8"))
    table = re.search(r"<h3>Per DOF: where the error lies[^<]*</h3>.*?<table[^>]*>(.*?)</table>", page, re.S)
    assert table is not None
    bands = re.findall(r"<th>([0-9.]+)–([0-9.]+) Hz</th>", table.group(1))
    assert bands and float(bands[0][0]) == BAND[0] and float(bands[-1][1]) == BAND[1]
    v = stored_verification(replicated_run.run_path)
    rig = rigmod.load()
    sensors = v["response"][:, [v["r_names"].index(n) for n in rig.response_names]]
    t = band_limit(v["target"], v["fs"])
    e = t - band_limit(sensors @ np.linalg.pinv(sensor_matrix(rig)).T, v["fs"])
    f = np.fft.rfftfreq(t.shape[0], 1 / v["fs"])
    pe, pt = np.abs(np.fft.rfft(e, axis=0)) ** 2, np.abs(np.fft.rfft(t, axis=0)) ** 2
    rows = dict(re.findall(r"<tr><th>([^<]+)</th>(.*?)</tr>", table.group(1), re.S))
    for j, d in enumerate(DOFS):
        label = next(k for k in rows if k.split(" ")[0] == d)
        cells = re.findall(r"<td>([0-9.]+) % \(([0-9.]+) %\)</td>", rows[label])
        assert len(cells) == len(bands)
        for (lo, hi), (e_pct, t_pct) in zip(bands, cells, strict=True):
            sel = (f >= float(lo)) & ((f < float(hi)) if float(hi) < BAND[1] else (f <= float(hi)))
            assert float(e_pct) == pytest.approx(100 * pe[sel, j].sum() / pe[:, j].sum(), abs=0.06)
            assert float(t_pct) == pytest.approx(100 * pt[sel, j].sum() / pt[:, j].sum(), abs=0.06)


def test_comfort_table_sums_by_eq_2_5(report: Path) -> None:
    page = html.unescape(report.read_text(encoding="utf-8"))
    # comfort table: x y z, the ∑ row, roll pitch yaw; ∑ RMS = eq. 2.5 of the x, y, z rows
    table = re.search(r'<table class="grid comfort">(.*?)</table>', page, re.S)
    assert table is not None
    rows = [(lab, cells) for lab, cells in re.findall(r"<tr[^>]*><th>(.*?)</th>(.*?)</tr>", table.group(1), re.S)
            if "<td" in cells]
    labels = [re.sub(r"<.*", "", lab).strip() for lab, _ in rows]
    assert [lab.split(" ")[0] for lab in labels] == ["x", "y", "z", "∑", "roll", "pitch", "yaw"]
    values = {lab.split(" ")[0]: [float(v) for v in re.findall(r"<td>([-0-9.e+]+)</td>", cells)]
              for lab, (_, cells) in zip(labels, rows, strict=True)}
    for col in (0, 1):      # target, response weighted RMS
        ax, ay, az = (values[k][col] for k in "xyz")
        expect = np.sqrt((1.4 * ax) ** 2 + (1.4 * ay) ** 2 + az**2)
        assert values["∑"][col] == pytest.approx(expect, rel=2e-3)
    # the response reproduces the target to within the tolerance in every comfort value
    for lab in DOFS:
        assert values[lab][2] == pytest.approx(1.0, abs=0.05)


def test_iteration_table_lists_every_stored_iteration(replicated_run, report: Path) -> None:  # type: ignore[no-untyped-def]
    page = html.unescape(report.read_text(encoding="utf-8"))
    with h5py.File(replicated_run.run_path, "r") as fh:
        stored = sorted(fh["iterations"])
    table = re.search(r"<h3>Iterations</h3>.*?</table>", page, re.S)
    assert table is not None
    rows = re.findall(r"<tr><th>(\d+|verification)</th><td>", table.group(0))
    assert rows == [str(int(k)) for k in stored] + ["verification"]
    assert len(stored) == replicated_run.out["iterations"]


def test_missing_run_file_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RunFileError, match=r"nope\.h5: run file not found"):
        write_report(tmp_path / "nope.h5", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_renders_in_headless_chromium(report: Path, tmp_path: Path) -> None:
    browser = next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)
    if browser is None:
        pytest.skip("no Chromium installed; the PNG checks above stand for the acceptance point")
    index = report
    shot = tmp_path / "shot.png"
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--hide-scrollbars", f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}",
           "--window-size=1400,2000", index.resolve().as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert shot.is_file(), f"no screenshot; chromium said: {proc.stderr[-2000:]}"
    w, h = png_size(shot)
    assert (w, h) == (1400, 2000)
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(shot) as im:
        # the page drew figures: many distinct colours, not a blank or error page
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 200


def test_page_leads_with_verdict_dof_table_and_figures_details_collapsed(report: Path) -> None:
    index = report
    page = index.read_text(encoding="utf-8")
    at = {what: page.find(marker) for what, marker in (
        ("verdict", '<span class="status'), ("dof table", "<h3>Per DOF</h3>"), ("figure", "<figure>"),
        ("channel table", "<h3>Per channel</h3>"), ("details", "<details>"), ("settings", "<h3>Settings</h3>"),
        ("identification", "<h3>Identification</h3>"), ("frf", 'src="frf_magnitude.png"'))}
    assert all(v > 0 for v in at.values()), at
    assert at["verdict"] < at["dof table"] < at["figure"] < at["channel table"] < at["details"]
    assert at["details"] < at["settings"] < at["identification"] < at["frf"]
    assert page.count("<details>") == 2 and "<details open" not in page    # collapsed
