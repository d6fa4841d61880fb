"""The calibrated twin (shakerlab.twr.twin): the rig it builds, and a fit that finds a rig's
payload and seal friction from its sensors."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.errors import ReplicationError
from shakerlab.rig import bundled_rig_path, load
from shakerlab.signals import Channel, TimeHistory
from shakerlab.twr import twin
from shakerlab.twr.options import TWIN_TRUST_MAX, ReplicationOptions


@pytest.fixture(scope="module")
def rig():
    return load(bundled_rig_path())


def test_twin_rig_sets_the_parameters(rig):
    values = {"payload_mass": 650.0, "cog_x": 0.1, "cog_y": -0.05, "cog_z": 0.4, "inertia_x": 70.0,
              "inertia_y": 80.0, "inertia_z": 90.0, "valve_bandwidth": 80.0, "seal_friction": 300.0,
              "bulk_modulus": 1.0e9, "first_mode": 33.0}
    t = twin.twin_rig(rig, values)
    assert twin.nominal_values(t) == pytest.approx(values)
    # the static friction keeps its ratio to the Coulomb friction (250 / 150 in the rig file)
    assert t.cylinder.static_friction == pytest.approx(rig.cylinder.static_friction * 2.0)
    assert t.sensors.noise_density == 0.0
    assert twin.twin_rig(rig, {}, noise=True).sensors.noise_density == rig.sensors.noise_density
    # what is not fitted is the rig file's
    assert t.cylinder.viscous_friction == rig.cylinder.viscous_friction
    assert t.hydraulics.supply_pressure == rig.hydraulics.supply_pressure


def _records(rig, n: int, seconds: float) -> list[TimeHistory]:
    """Band-limited (0.5-25 Hz) random leg drives, 0.6 mm RMS, faded in and out."""
    fs = float(rig.sample_rate)
    m = int(seconds * fs)
    f = np.fft.rfftfreq(m, 1 / fs)
    rng = np.random.default_rng(5)
    fade = np.ones(m)
    k = int(0.5 * fs)
    fade[:k] = fade[-k:][::-1] = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    out = []
    for _ in range(n):
        spec = (rng.standard_normal((f.size, 6)) + 1j * rng.standard_normal((f.size, 6)))
        spec[(f < 0.5) | (f > 25.0)] = 0.0
        x = np.fft.irfft(spec, m, axis=0)
        x *= 0.6e-3 / np.std(x, axis=0) * fade[:, None]
        out.append(TimeHistory(x, fs, [Channel(nm, "m") for nm in rig.drive_names]))
    return out


def test_calibrate_finds_payload_and_friction(rig):
    """A rig carrying 650 kg (the file says 500) with twice the file's seal friction: the fit
    from the rig file's values finds both from 2 x 4 s of its noisy sensors."""
    true = {"payload_mass": 650.0, "inertia_x": 52.1 * 1.3, "inertia_y": 52.1 * 1.3, "inertia_z": 83.3 * 1.3,
            "seal_friction": 300.0}
    real = twin.twin_rig(rig, true, noise=True)
    drives = _records(rig, 2, 4.0)
    measured = twin.simulate_records(real, drives)
    responses = [TimeHistory(r, d.sample_rate, [Channel(nm, "m/s^2") for nm in rig.response_names])
                 for r, d in zip(measured, drives, strict=True)]
    fit = twin.calibrate(rig, drives, responses, records=2, max_evaluations=240)
    assert fit.residual < 0.05 * fit.initial_residual
    assert fit.values["payload_mass"] == pytest.approx(650.0, rel=0.05)
    assert fit.values["seal_friction"] == pytest.approx(300.0, rel=0.15)
    assert fit.usable
    assert "seal_friction" in fit.table() and fit.to_dict()["records"] == 2


def test_calibrate_needs_records(rig):
    with pytest.raises(ReplicationError, match="needs played records: 0 drives"):
        twin.calibrate(rig, [], [])
    drive = _records(rig, 1, 2.0)[0]
    with pytest.raises(ReplicationError, match="record 0: response has 800 samples, its drive 1600"):
        twin.calibrate(rig, [drive], [drive[0:800]])


@pytest.mark.parametrize(("key", "value", "message"), [
    ("first_drive", "oracle", "first_drive 'oracle' is not one of"),
    ("twin_plays", 0, "twin_plays must be >= 1"),
    ("twin_records", 0, "twin_records must be >= 1"),
    ("twin_corrections", -1, "twin_corrections must be >= 0"),
    ("twin_gain", 0.0, "twin_gain must lie in"),
    ("twin_search", -1, "twin_search must be >= 0"),
    ("twin_trust", 0.0, "twin_trust must lie in"),
    ("twin_trust", 0.95, "twin_trust must lie in"),
])
def test_twin_options_are_validated(key, value, message):
    with pytest.raises(ReplicationError, match=message):
        ReplicationOptions(**{key: value})


def test_twin_first_drive_on_a_heavier_rig(rig):
    """A rig heavier, higher and stickier than its file: the twin calibrated from the file's
    values finds it, the first drive made on the twin is better than no drive and than the
    inverse's first drive (which is not, ch. 7.1.4's vertical-dominant case), and the
    corrections made on it do not make a play worse."""
    from shakerlab.simulator import SimulatorBackend
    from shakerlab.twr.iteration import Replication
    from shakerlab.twr.robustness import designed_target

    real = twin.twin_rig(rig, {"payload_mass": 700.0, "cog_z": 0.6, "inertia_x": 120.0, "inertia_y": 120.0,
                               "seal_friction": 350.0, "valve_bandwidth": 80.0}, noise=True)
    target = designed_target("dominant-z", real, duration=20.0, seed=1)
    with SimulatorBackend(real, seed=0, noise="fresh") as backend:
        rep = Replication(real, backend, target)
        ident = rep.identify()
        plain = next(iter(rep.iterate())).indicators.worst_rms_ratio
        fitted = twin.calibrate(rig, ident.drives, ident.responses, records=1, max_evaluations=200)
        assert fitted.usable
        assert fitted.values["seal_friction"] == pytest.approx(350.0, rel=0.15)
        assert fitted.values["payload_mass"] == pytest.approx(700.0, rel=0.1)
        runs = {}
        for search in (0, 8):
            with_twin = Replication(real, backend, target, twin_plays=8, twin_corrections=4, twin_search=search)
            with_twin.use_model(ident)
            with_twin.use_twin(fitted)
            worst, over = [], []
            for res in with_twin.iterate():
                worst.append(res.indicators.worst_rms_ratio)
                over.append(float(np.max(res.indicators.rms_ratio / with_twin.tolerances)))
                if res.iteration == 4:
                    break
            runs[search] = (worst, over, with_twin)
    worst, over, engine = runs[0]
    assert len(engine.twin_worst) == 8
    # each correction made on the twin: its first offline play is the drive the rig played,
    # then four corrections of it
    assert [len(w) for w in engine.twin_correction_worst] == [5] * (len(worst) - 1)
    assert plain > 1.0            # the inverse's first drive: worse than no drive
    assert worst[0] < 1.0 and worst[0] < 0.5 * plain
    for plays, _, _ in runs.values():
        # no play more than 10 % worse than the best before it (a correction is kept only
        # where the twin says it helps)
        assert all(w <= 1.1 * min(plays[:k]) for k, w in enumerate(plays) if k), plays
    # the band search (each band of the error at its own gain) leaves the worst DOF over
    # its tolerance well below the engine's corrections on the same twin (measured: 1.15
    # and 1.70 after 4 plays)
    searched_over, searched = runs[8][1], runs[8][2]
    assert searched_over[-1] < 0.8 * over[-1], (searched_over, over)
    # what the twin predicted for each drive it gave is below the rig's play it was solved
    # from (here always the last: no play got worse)
    assert len(searched.twin_predicted) == len(searched_over) - 1 == len(searched.twin_trust)
    assert all(p < b for p, b in zip(searched.twin_predicted, searched_over, strict=False))
    assert searched.twin_trust[0] == searched.options.twin_trust
    # the run file's iteration summary says how each drive was solved on the twin
    assert searched.twin_correction_record(1) is None
    record = searched.twin_correction_record(2)
    assert record is not None and record["predicted_worst_over_tolerance"] == searched.twin_predicted[0]
    assert record["trust"] == searched.options.twin_trust and record["offline_worst"] == searched.twin_correction_worst[0]


def test_trust_follows_what_the_rig_realised():
    """The trust region's update: the rig realising less than a quarter of the twin's
    promise halves the trust, more than three quarters grows it 1.5x (capped), and a
    correction that promised nothing leaves it."""
    assert twin.next_trust(0.6, base=2.0, predicted=1.0, realised=1.9) == pytest.approx(0.3)   # 10 %
    assert twin.next_trust(0.6, base=2.0, predicted=1.0, realised=2.4) == pytest.approx(0.3)   # worse
    assert twin.next_trust(0.6, base=2.0, predicted=1.0, realised=1.5) == pytest.approx(0.6)   # 50 %
    assert twin.next_trust(0.6, base=2.0, predicted=1.0, realised=1.1) == pytest.approx(0.9)   # 90 %
    assert twin.next_trust(0.8, base=2.0, predicted=1.0, realised=0.5) == pytest.approx(TWIN_TRUST_MAX)
    assert twin.next_trust(0.6, base=2.0, predicted=2.0, realised=1.0) == 0.6
    assert twin.next_trust(0.6, base=2.0, predicted=float("nan"), realised=1.0) == 0.6


def test_run_file_gives_back_the_identification_records(replicated_run):
    """The twin of a stored run (``shakerlab iterate`` with ``first_drive="twin"``) is fitted
    to the identification's records as they were played: cut back out of the stored
    excitation at the recorded experiment lengths."""
    from shakerlab.runfile import RunFile

    run = RunFile(replicated_run.run_path)
    excitation, response, _, summary = run.identification()
    drives, responses = run.identification_records()
    assert [d.n_samples for d in drives] == summary["experiment_samples"]
    assert [r.n_samples for r in responses] == summary["experiment_samples"]
    assert np.array_equal(np.vstack([d.data for d in drives]), excitation.data)
    assert np.array_equal(np.vstack([r.data for r in responses]), response.data)
    assert drives[0].names == excitation.names and responses[-1].names == response.names


def test_cli_names_a_bad_first_drive(capsys):
    from shakerlab.cli import main

    with pytest.raises(SystemExit):
        main(["replicate", "--backend", "model", "--first-drive", "oracle"])
    assert "--first-drive: invalid choice: 'oracle'" in capsys.readouterr().err


def test_cli_names_a_bad_twin_search(capsys):
    from shakerlab.cli import main

    with pytest.raises(SystemExit):
        main(["replicate", "--backend", "model", "--twin-search", "-1"])
    assert "--twin-search must be at least 0, got -1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "--only", "robustness", "--twin-search", "some"])
    assert "--twin-search takes a whole number of offline plays, not 'some'" in capsys.readouterr().err


def test_cli_names_a_bad_twin_plays(capsys):
    from shakerlab.cli import main

    for args in (["replicate", "--backend", "model"], ["bench", "--only", "robustness"]):
        with pytest.raises(SystemExit):
            main([*args, "--twin-plays", "0"])
        assert "--twin-plays must be at least 1, got 0" in capsys.readouterr().err


@pytest.mark.parametrize(("command", "value", "message"), [
    ("replicate", "0", "--twin-trust must lie in (0, 0.9], got 0"),
    ("identify", "1.5", "--twin-trust must lie in (0, 0.9], got 1.5"),
    ("bench", "half", "--twin-trust takes a number, not 'half'"),
])
def test_cli_names_a_bad_twin_trust(capsys, command, value, message):
    from shakerlab.cli import main

    args = ["bench", "--only", "robustness"] if command == "bench" else [command, "--backend", "model"]
    with pytest.raises(SystemExit):
        main([*args, "--twin-trust", value])
    assert message in capsys.readouterr().err
