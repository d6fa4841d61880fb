"""The batch's parts on their own: the envelope target, the plan, the catalogue, a stopped run."""

from __future__ import annotations

import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from scipy import signal as sps

from shakerlab.batch.catalogue import ROW_KEYS, make_row, write_catalogue, write_index
from shakerlab.batch.envelope import TargetSurvey, envelope_target
from shakerlab.batch.plan import BatchError, RigSpec, make_plan
from shakerlab.progress import Progress

FS = 800.0
BAND = (0.3, 40.0)


def _in_band_power(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Power per column in [lo, hi] Hz, from the DFT (Parseval)."""
    spec = np.abs(np.fft.rfft(x, axis=0)) ** 2
    f = np.fft.rfftfreq(x.shape[0], 1.0 / FS)
    return spec[(f >= lo) & (f <= hi)].sum(axis=0)


def _survey(x: np.ndarray) -> TargetSurvey:
    f, p = sps.welch(x, fs=FS, nperseg=4096, axis=0)
    return TargetSurvey(FS, f, p, np.sqrt(np.mean(x**2, axis=0)))


def _noise(lo: float, hi: float, rms: np.ndarray, seed: int, n: int = 32768) -> np.ndarray:
    sos = sps.butter(6, [lo, hi], "bandpass", fs=FS, output="sos")
    x = sps.sosfiltfilt(sos, np.random.default_rng(seed).normal(size=(n, 6)), axis=0)
    return x * rms / x.std(axis=0)


def test_envelope_has_the_groups_largest_rms_per_dof_and_every_targets_band():
    # two targets in disjoint bands, each the larger one in three DOFs
    a = _noise(1.0, 4.0, np.array([0.2, 0.5, 1.0, 0.05, 0.3, 0.1]), seed=1)
    b = _noise(10.0, 20.0, np.array([0.4, 0.1, 1.0, 0.2, 0.1, 0.3]), seed=2)
    env = envelope_target([_survey(a), _survey(b)], band=BAND, seed=0)
    assert env.names == ("x", "y", "z", "roll", "pitch", "yaw")
    x = env.data
    total = _in_band_power(x, *BAND)
    rms = np.sqrt(total / x.shape[0] ** 2 * 2)           # one-sided DFT power -> mean square
    expected = np.maximum(a.std(axis=0), b.std(axis=0))
    np.testing.assert_allclose(rms, expected, rtol=0.02)
    # z: both targets at 1.0 in their own band, so each band carries half of z's power
    share_a = _in_band_power(x, 1.0, 4.0) / total
    share_b = _in_band_power(x, 10.0, 20.0) / total
    assert 0.35 < share_a[2] < 0.65 and 0.35 < share_b[2] < 0.65
    # y: target a is 5x b (25x the power) in its band: a's band carries nearly all of y
    assert share_a[1] > 0.9
    assert np.all(share_a + share_b > 0.95)             # nothing where neither target has content


def test_envelope_refuses_nothing_to_cover_and_mixed_rates():
    a = _survey(_noise(1.0, 4.0, np.ones(6), seed=1))
    with pytest.raises(Exception, match="at least one target"):
        envelope_target([], band=BAND)
    b = TargetSurvey(1000.0, a.frequencies, a.psd, a.rms)
    with pytest.raises(Exception, match="sample rate"):
        envelope_target([a, b], band=BAND)


RIG = RigSpec("leuven-hexapod", "leuven-hexapod", "leuven-hexapod", "0" * 64)


def test_plan_is_targets_x_rigs_x_payloads_with_unique_folders():
    other = RigSpec("variant.toml", "/r/variant.toml", "leuven-hexapod", "1" * 64)   # same name, other content
    plan = make_plan(["/a/road.rsp", "/b/road.rsp", "bundled:ix"], [RIG, other], [None, "cab-air-springs"])
    assert len(plan.jobs) == 12 and len(plan.groups) == 4 and len(plan.surveys) == 6
    names = [j.name for j in plan.jobs]
    assert len(set(names)) == 12
    assert "IX__leuven-hexapod-" in next(n for n in names if n.startswith("IX"))
    assert all("/" not in n for n in names)
    assert {j.payload for j in plan.jobs} == {None, "cab-air-springs"}
    assert {j.group for j in plan.jobs} == {g.name for g in plan.groups}
    with pytest.raises(BatchError, match="given twice"):
        make_plan(["/a/road.rsp", "/a/road.rsp"], [RIG], [None])
    with pytest.raises(BatchError, match="at least one target"):
        make_plan([], [RIG], [None])


class _Table(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.rows: list[list[str]] = []
        self.links: list[str] = []
        self.external: list[str] = []
        self.scripts = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr":
            self.rows.append([])
        if tag == "a":
            self.links.append(a["href"])
        if tag == "script":
            self.scripts += 1
            if "src" in a:
                self.external.append(a["src"])
        if tag == "link":
            self.external.append(a.get("href", ""))

    def handle_data(self, data):
        if self.rows and data.strip():
            self.rows[-1].append(data.strip())


def test_catalogue_rows_are_the_issue_schema_and_the_index_links_what_exists(tmp_path):
    (tmp_path / "a__r__rigid" / "report").mkdir(parents=True)
    (tmp_path / "a__r__rigid" / "report" / "index.html").write_text("<html></html>")
    (tmp_path / "a__r__rigid" / "run.h5").write_bytes(b"")
    ok = make_row(target="/t/a.rsp", rig="r", payload=None, status="converged", reason="converged:\n fine",
                  iterations=4, worst_rms_error_ratio=0.031, run_file="a__r__rigid/run.h5",
                  drive_file="a__r__rigid/drive.drv", identification="_identification/r__rigid/run.h5", wall_s=12.5)
    bad = make_row(target="/t/b.rsp", rig="r", payload="cab", status="failed", reason="b.rsp: corrupt",
                   iterations=0, worst_rms_error_ratio=None, run_file="b__r__cab/run.h5", drive_file=None,
                   identification="_identification/r__cab/run.h5", wall_s=0.0)
    assert tuple(ok) == ROW_KEYS and ok["reason"] == "converged: fine"
    with pytest.raises(ValueError, match="status"):
        make_row(**{**ok, "status": "done"})
    write_catalogue(tmp_path, [ok, bad])
    data = json.loads((tmp_path / "catalogue.json").read_text())
    assert list(data) == ["jobs"] and data["jobs"] == [ok, bad]
    page = _Table()
    page.feed(write_index(tmp_path, [ok, bad]).read_text())
    assert page.external == [] and page.scripts == 1
    assert "a__r__rigid/report/index.html" in page.links and "a__r__rigid/run.h5" in page.links
    assert not any(link.startswith("b__r__cab") for link in page.links)   # nothing of b exists
    assert [r[0] for r in page.rows[1:]] == ["a__r__rigid", "b__r__cab"]


# --------------------------------------------------------------------------- a stopped run
class _CopyAtVerification(Progress):
    """A progress sink that copies the run file when the verification play starts: the run
    file a process stopped during that play leaves behind."""

    def __init__(self, path: Path, copy: Path) -> None:
        self.path, self.copy = path, copy

    def stage(self, text: str) -> None:
        if text == "verification":
            shutil.copyfile(self.path, self.copy)


def test_verify_stopped_verifies_the_best_iteration_as_the_uninterrupted_run_does(tmp_path, rig):
    """A run whose iterations ended without a verification (a process stopped during the
    verification play) is verified as replicate would have verified it."""
    from shakerlab import synth
    from shakerlab.runfile import RunFile
    from shakerlab.simulator.linear import LinearPlant
    from shakerlab.workflow import Session, make_options, replicate, verify_stopped

    target = synth.synthesize("XIV", duration=10.0, seed=5)
    options = make_options(tolerance=1e-6, max_iterations=2)
    path, stopped = tmp_path / "run.h5", tmp_path / "stopped.h5"
    session = Session(rig=rig, backend=LinearPlant(rig), target=target, options=options,
                      progress=_CopyAtVerification(path, stopped))
    whole = replicate(session, path)
    assert RunFile(stopped).verification() is None and RunFile(stopped).attrs()["status"] == "iterating"
    again = Session(rig=rig, backend=LinearPlant(rig), target=target, options=options)
    resumed = verify_stopped(again, RunFile(stopped))
    assert again.backend.state.name == "CLOSED"             # whoever opens a device closes it
    assert resumed.best_iteration == whole.best_iteration
    assert resumed.iterations == whole.iterations == 2
    assert resumed.reason == whole.reason and "max_iterations" in resumed.reason
    for a, b in zip(resumed.dofs + resumed.channels, whole.dofs + whole.channels, strict=True):
        assert a["rms_error_ratio"] == pytest.approx(b["rms_error_ratio"], rel=1e-9)
    assert RunFile(stopped).attrs()["status"] == "not converged"


def test_verify_stopped_refuses_a_run_without_identification_or_iterations(tmp_path, rig):
    from shakerlab import synth
    from shakerlab.runfile import RunFile, RunFileError
    from shakerlab.simulator.linear import LinearPlant
    from shakerlab.workflow import Session, make_options, start_run, verify_stopped

    session = Session(rig=rig, backend=LinearPlant(rig), target=synth.synthesize("IX", duration=10.0),
                      options=make_options())
    start_run(tmp_path / "run.h5", session, {})
    with pytest.raises(RunFileError, match="no identification"):
        verify_stopped(session, RunFile(tmp_path / "run.h5"))
    assert Path(tmp_path / "run.h5").exists()
