"""The HTML replication report (shakerlab.report) on a small but real run file.

The run file is built through :class:`shakerlab.runfile.RunFile` from a known linear
plant: each leg is a second-order servo (position setpoint -> piston position), the
platform follows the legs through the inverse Jacobian at home and the accelerometers
read the platform's rigid-body acceleration through the sensor matrix, so
``H(f) = S J^-1 diag((i 2 pi f)^2 G_k(f))`` in (m/s^2)/m. The identification plays
band-limited noise through the plant (with sensor noise), the FRF is the engine's H1
estimate, and three TWR iterations (eq. 7.1, 7.2 with gain 0.7) plus a verification
play follow; the indicators are computed here, band-limited to 0.3-40 Hz.
"""

from __future__ import annotations

import html
import re
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from shakerlab import rig as rigmod
from shakerlab.kinematics import DOF_NAMES, jacobian
from shakerlab.report import write_report
from shakerlab.runfile import RunFile, RunFileError
from shakerlab.sensors import dof_from_sensors, sensor_matrix, sensors_from_dof
from shakerlab.signals import Channel, TimeHistory

FS = 800.0
BAND = (0.3, 40.0)
TOLERANCE = 0.05
NOISE = 2e-3      #: sensor noise, m/s^2 RMS
GAIN = 0.8

EXPECTED_FIGURES = {
    "psd_channels.png", "psd_dofs.png", "time_overlay.png", "error_iterations.png",
    "frf_magnitude.png", "frf_phase.png", "coherence_multiple.png", "coherence_matrix.png",
    "singular_values.png",
}


# --------------------------------------------------------------------------- the plant
def plant(rig: rigmod.Rig, f: np.ndarray) -> np.ndarray:
    """``H(f)`` ``(n_f, n_sensors, 6)``: accelerometer readings (m/s^2) per leg setpoint (m)."""
    fn = np.array([18.0, 19.0, 20.0, 21.0, 22.0, 23.0])   # servo bandwidths, Hz
    zeta = 0.6
    s = 2j * np.pi * f[:, None]
    wn = 2 * np.pi * fn[None, :]
    servo = wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)     # (n_f, 6) leg position / setpoint
    leg_acc = s**2 * servo                                  # leg acceleration / setpoint
    dof_per_leg = np.linalg.inv(jacobian(rig, np.zeros(6)))  # (6 dof, 6 legs), small motion
    sens = sensor_matrix(rig) @ dof_per_leg                  # (n_s, 6 legs)
    return sens[None, :, :] * leg_acc[:, None, :]


def play(rig: rigmod.Rig, drive: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Periodic (FFT) response of the plant to ``drive`` ``(n, 6)`` plus sensor noise."""
    n = drive.shape[0]
    f = np.fft.rfftfreq(n, 1 / FS)
    y = np.fft.irfft(np.einsum("fol,fl->fo", plant(rig, f), np.fft.rfft(drive, axis=0)), n, axis=0)
    return y + NOISE * rng.standard_normal(y.shape)


def band_limit(x: np.ndarray) -> np.ndarray:
    f = np.fft.rfftfreq(x.shape[0], 1 / FS)
    spec = np.fft.rfft(x, axis=0)
    spec[(f < BAND[0]) | (f > BAND[1])] = 0
    return np.fft.irfft(spec, x.shape[0], axis=0)


def ratios(t: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, r = band_limit(t), band_limit(r)
    st = np.sum(t**2, axis=0)
    return np.sqrt(np.sum((r - t) ** 2, axis=0) / st), np.sqrt(np.sum(r**2, axis=0) / st)


def indicators(rig: rigmod.Rig, target: TimeHistory, response: TimeHistory) -> dict:
    """The ``replicate --json`` layout: rows per channel and DOF, ratios computed here."""
    out: dict = {"band": list(BAND)}
    for group, (t, r) in {
        "channels": (target, response),
        "dofs": (dof_from_sensors(rig, target), dof_from_sensors(rig, response)),
    }.items():
        err, resp = ratios(np.asarray(t.data), np.asarray(r.data))
        out[group] = [{"name": n, "rms_error_ratio": float(e), "energy_error_ratio": float(e * e),
                       "rms_response_ratio": float(q)}
                      for n, e, q in zip(t.names, err, resp, strict=True)]
    return out


def engine_indicators(rig: rigmod.Rig, target: TimeHistory, response: TimeHistory) -> dict:
    """What the TWR engine writes: :meth:`Indicators.to_dict` per channel space."""
    from shakerlab.twr.indicators import indicators as twr_indicators

    return {"channels": twr_indicators(target, response, band=BAND).to_dict(),
            "dofs": twr_indicators(dof_from_sensors(rig, target), dof_from_sensors(rig, response),
                                   band=BAND).to_dict()}


def field_target(duration: float, rng: np.random.Generator) -> TimeHistory:
    """Cab-base-like DOF accelerations: a 0.5-2.5 Hz ride band, a 2-40 Hz floor and machine lines.

    RMS levels roughly those of thesis Table 3.2 (harvesting): vertical largest.
    """
    n = round(duration * FS)
    f = np.fft.rfftfreq(n, 1 / FS)
    shape = np.where((f >= 0.5) & (f <= 2.5), 1.0, 0.0) + np.where((f > 2.5) & (f <= 40.0), 0.25, 0.0)
    x = np.fft.irfft(np.fft.rfft(rng.standard_normal((n, 6)), axis=0) * shape[:, None], n, axis=0)
    t = np.arange(n) / FS
    lines = {3.7: (0, 2), 5.1: (0, 4), 9.5: (1, 5), 12.0: (2, 3)}   # straw walkers, shoe, knife, fan
    for freq, dofs in lines.items():
        for d in dofs:
            x[:, d] += 1.5 * np.std(x[:, d]) * np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi))
    level = np.array([0.3, 0.3, 1.0, 1.0, 0.5, 0.5])   # m/s^2, rad/s^2 RMS
    x *= level / np.std(x, axis=0)
    fade = np.minimum(1.0, np.minimum(t, t[::-1]) / 1.0)
    x *= (0.5 - 0.5 * np.cos(np.pi * fade))[:, None]
    units = ["m/s^2"] * 3 + ["rad/s^2"] * 3
    return TimeHistory(x, FS, [Channel(nm, u) for nm, u in zip(DOF_NAMES, units, strict=True)])


def sensor_history(rig: rigmod.Rig, data: np.ndarray) -> TimeHistory:
    return TimeHistory(data, FS, [Channel(n, "m/s^2") for n in rig.response_names])


def drive_history(rig: rigmod.Rig, data: np.ndarray) -> TimeHistory:
    return TimeHistory(data, FS, [Channel(n, "m") for n in rig.drive_names])


def build_run(path: Path, *, n_iterations: int = 3) -> tuple[RunFile, list[dict]]:
    from shakerlab.twr.estimate import h1
    from shakerlab.twr.excitation import band_limited_noise

    rig = rigmod.load()
    rng = np.random.default_rng(7)
    target = sensors_from_dof(rig, field_target(12.0, rng))
    settings = {"tolerance": TOLERANCE, "band": list(BAND), "gain": GAIN, "backend": "linear test plant",
                "max_iterations": n_iterations}
    run = RunFile.create(path, rig=rig, target=target, settings=settings)

    # leg displacement density ~ 1/f: acceleration rising with f, near the target's level
    exc = band_limited_noise(65536, 6, sample_rate=FS, band=(0.2, 60.0),
                             density=lambda f: 0.02 / (2 * np.pi * np.maximum(f, 0.2)), seed=1)
    excitation = drive_history(rig, exc)
    response = sensor_history(rig, play(rig, exc, rng))
    frf = h1(excitation, response, nperseg=8192)
    run.write_identification(excitation, response, frf,
                             {"estimator": "H1", "band": list(BAND), "nperseg": 8192, "duration_s": 81.92})

    n = target.n_samples
    f = np.fft.rfftfreq(n, 1 / FS)
    inband = (f >= BAND[0]) & (f <= BAND[1])
    h_inv = np.zeros((f.size, 6, 6), dtype=complex)
    h_inv[inband] = np.linalg.pinv(frf.interpolate(f[inband]))

    def correction(err: np.ndarray) -> np.ndarray:
        return np.fft.irfft(np.einsum("flo,fo->fl", h_inv, np.fft.rfft(err, axis=0)), n, axis=0) * GAIN

    drive = correction(np.asarray(target.data))                      # eq. 7.1
    records = []
    for k in range(1, n_iterations + 1):
        resp = sensor_history(rig, play(rig, drive, rng))
        ind = indicators(rig, target, resp)
        # as the workflow stores them: rows per channel and DOF, plus the engine's full set
        stored = {"iteration": k, "gain_scale": 1.0, **ind,
                  "indicators": engine_indicators(rig, target, resp)["channels"]}
        run.append_iteration(k, drive_history(rig, drive), resp, stored)
        records.append(ind)
        if k < n_iterations:
            drive = drive + correction(np.asarray(target.data) - np.asarray(resp.data))   # eq. 7.2
    final_drive = drive_history(rig, drive)                           # replayed for verification
    resp = sensor_history(rig, play(rig, drive, rng))
    ind = indicators(rig, target, resp)
    worst = max(d["rms_error_ratio"] for d in ind["dofs"])
    converged = worst <= TOLERANCE
    run.write_verification(final_drive, resp, engine_indicators(rig, target, resp), converged=converged,
                           reason=f"worst DOF true RMS error ratio {worst:.3g} "
                                  f"{'<=' if converged else '>'} tolerance {TOLERANCE}")
    records.append(ind)
    return run, records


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
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    tmp = tmp_path_factory.mktemp("report")
    run, records = build_run(tmp / "run.h5")
    index = write_report(run.path, tmp / "out")
    return index, records


def test_every_referenced_figure_is_a_nonempty_png(report: tuple[Path, list[dict]]) -> None:
    index, _ = report
    assert index.name == "index.html" and index.is_file()
    page = index.read_text(encoding="utf-8")
    srcs = img_sources(page)
    assert set(srcs) == EXPECTED_FIGURES
    for src in srcs:
        p = index.parent / src
        assert p.resolve().parent == index.parent.resolve()   # beside the page, relative
        w, h = png_size(p)
        assert w >= 600 and h >= 300, f"{src}: {w}x{h} px"
    # self-contained: no external resource, no script
    assert not re.search(r"(src|href)\s*=\s*\"(https?:|//|file:)", page)
    assert "<script" not in page.lower() and "<link" not in page.lower()


def test_header_and_tables_state_the_run(report: tuple[Path, list[dict]]) -> None:
    index, records = report
    page = html.unescape(index.read_text(encoding="utf-8"))
    text = re.sub(r"<[^>]+>", " ", page)
    assert "leuven-hexapod" in text
    assert "0.3–40 Hz" in text
    final = records[-1]
    worst = max(d["rms_error_ratio"] for d in final["dofs"])
    # the plant is linear and the noise small: the iteration converges (0.3^3 ~ 0.03)
    assert worst <= TOLERANCE
    assert "converged" in text and "tolerance 0.05" in text
    # every stored per-DOF true RMS error ratio is printed (4 significant digits)
    for d in final["dofs"]:
        assert f"{d['rms_error_ratio']:.4g}" in text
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
    for lab in ("x", "y", "z", "roll", "pitch", "yaw"):
        assert values[lab][2] == pytest.approx(1.0, abs=0.05)


def test_error_ratio_is_computed_when_indicators_lack_it(tmp_path: Path) -> None:
    """Indicators without the ratio: the report computes √(Σe²/Σt²) from the stored signals.

    Response = (1 + eps) * target exactly, so the true RMS error ratio is eps in every
    channel and DOF (closed form), whatever the band.
    """
    rig = rigmod.load()
    target = sensors_from_dof(rig, TimeHistory(
        np.random.default_rng(2).standard_normal((4000, 6)) * 0.3, FS,
        [Channel(n, "m/s^2" if n in "xyz" else "rad/s^2") for n in DOF_NAMES]))
    run = RunFile.create(tmp_path / "bare.h5", rig=rig, target=target, settings={"tolerance": 0.02})
    for k, eps in ((1, 0.25), (2, 0.0125)):
        resp = target.with_data(np.asarray(target.data) * (1 + eps))
        run.append_iteration(k, drive_history(rig, np.zeros((4000, 6))), resp, {"peak_error": eps})
    index = write_report(run.path, tmp_path / "rep")
    page = html.unescape(index.read_text(encoding="utf-8"))
    rows = re.findall(r"<tr><th>(\d)</th><td>[^<]*</td>(.*?)</tr>", page, re.S)
    assert [r[0] for r in rows] == ["1", "2"]
    for (_, cells), eps in zip(rows, (0.25, 0.0125), strict=True):
        nums = [float(v) for v in re.findall(r'<td class="(?:ok|bad)">([-0-9.e+]+)</td>', cells)]
        assert nums == pytest.approx([eps, eps], rel=1e-9)
    assert "No FRF in the run file" in page
    # comfort values computed from the signals: weighting, RMS and VDV are all linear, so
    # every response/target ratio is exactly 1 + eps of the last iteration
    table = re.search(r'<table class="grid comfort">(.*?)</table>', page, re.S)
    assert table is not None
    ratios_found = []
    for cells in re.findall(r"</th>((?:<td>[^<]*</td>)+)</tr>", table.group(1)):
        nums = [float(v) for v in re.findall(r"<td>([-0-9.e+]+)</td>", cells)]
        ratios_found += nums[2::3]
    assert len(ratios_found) == 7 * 3      # x y z ∑ roll pitch yaw; RMS, VDV, 5-min VDV
    assert ratios_found == pytest.approx([1.0125] * 21, abs=6e-4)
    for src in img_sources(page):
        png_size(index.parent / src)
    assert "frf_magnitude.png" not in img_sources(page)


def test_missing_run_file_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RunFileError, match=r"nope\.h5: run file not found"):
        write_report(tmp_path / "nope.h5", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_renders_in_headless_chromium(report: tuple[Path, list[dict]], tmp_path: Path) -> None:
    browser = next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)
    if browser is None:
        pytest.skip("no Chromium installed; the PNG checks above stand for the acceptance point")
    index, _ = report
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


def test_page_leads_with_verdict_dof_table_and_figures_details_collapsed(report: tuple[Path, list[dict]]) -> None:
    index, _ = report
    page = index.read_text(encoding="utf-8")
    at = {what: page.find(marker) for what, marker in (
        ("verdict", '<span class="status'), ("dof table", "<h3>Per DOF</h3>"), ("figure", "<figure>"),
        ("channel table", "<h3>Per channel</h3>"), ("details", "<details>"), ("settings", "<h3>Settings</h3>"),
        ("identification", "<h3>Identification</h3>"), ("frf", 'src="frf_magnitude.png"'))}
    assert all(v > 0 for v in at.values()), at
    assert at["verdict"] < at["dof table"] < at["figure"] < at["channel table"] < at["details"]
    assert at["details"] < at["settings"] < at["identification"] < at["frf"]
    assert page.count("<details>") == 2 and "<details open" not in page    # collapsed
