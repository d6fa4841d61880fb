"""The robustness benchmark's machinery (issue 13): rig variants, designed targets, one case
end to end. The family itself runs in ``shakerlab bench --only robustness``."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.errors import ShakerlabError
from shakerlab.rig import bundled_rig_path
from shakerlab.rig import load as load_rig
from shakerlab.twr import robustness as rb


def test_variant_rig_file_holds_the_drawn_values(tmp_path) -> None:  # type: ignore[no-untyped-def]
    base = load_rig()
    params = {"payload_mass": 800.0, "cog_offset": 0.2, "cog_height": 0.6, "valve_bandwidth": 70.0,
              "friction_scale": 2.0, "bulk_modulus": 0.9e9, "noise_scale": 3.0, "first_mode": 33.0}
    v = rb.make_variant(bundled_rig_path(), params, tmp_path, "v-test", angle=np.pi / 2)
    r = load_rig(v.path)
    assert r.name == "v-test" and r.payload.mass == pytest.approx(800.0)
    np.testing.assert_allclose(r.payload.cog, [0.0, 0.2, 0.6], atol=1e-4)
    # a uniform square block 1.2 m high of 800 kg at 1000 kg/m^3: side sqrt(800 / 1200) m
    side2 = 800.0 / (1000.0 * 1.2)
    np.testing.assert_allclose(np.diag(r.payload.inertia), [800 * (side2 + 1.44) / 12] * 2 + [800 * side2 / 6],
                               rtol=1e-3)
    assert r.valve.bandwidth == pytest.approx(70.0)
    assert r.cylinder.coulomb_friction == pytest.approx(2 * base.cylinder.coulomb_friction)
    assert r.cylinder.static_friction == pytest.approx(2 * base.cylinder.static_friction)
    assert r.hydraulics.bulk_modulus == pytest.approx(0.9e9)
    assert r.sensors.noise_density == pytest.approx(3 * base.sensors.noise_density, rel=1e-3)
    assert r.platform.first_mode_frequency == pytest.approx(33.0)
    text = v.path.read_text()
    assert "(assumed)" in text and "(variant) robustness benchmark" in text   # comments kept


def test_latin_hypercube_covers_every_stratum_once(tmp_path) -> None:  # type: ignore[no-untyped-def]
    n = 5
    variants, rejected = rb.rig_variants(n, out=tmp_path, seed=2, named=False)
    drawn = variants + []
    assert len(drawn) + len(rejected) == n
    for key, (lo, hi, scale) in rb.VARIATION.items():
        vals = np.array([v.params[key] for v in drawn])
        u = np.log(vals / lo) / np.log(hi / lo) if scale == "log" else (vals - lo) / (hi - lo)
        assert np.all((u >= 0) & (u <= 1))
        if not rejected:
            assert sorted(np.floor(u * n).astype(int)) == list(range(n))


def test_designed_targets_are_what_they_say(rig) -> None:  # type: ignore[no-untyped-def]
    def rms(x: np.ndarray) -> np.ndarray:
        return np.sqrt(np.mean(x**2, axis=0))

    dz = rb.designed_target("dominant-z", rig, duration=30, seed=1, ratio=15.0).data
    r = rms(dz)
    np.testing.assert_allclose(r[2] / np.delete(r, 2), 15.0, rtol=0.05)
    heave = rms(rb.designed_target("heave", rig, duration=30, seed=1).data)
    assert np.all(heave[2] / np.delete(heave, 2) > 50)
    rot = rms(rb.designed_target("rotation", rig, duration=30, seed=1).data)
    assert rot[3:].min() / rot[:3].max() > 8
    sh = rb.designed_target("shocks", rig, duration=60, seed=5).data[:, 2]
    assert np.max(np.abs(sh)) / rms(sh[:, None])[0] > 8           # crest factor above 8
    from shakerlab.simulator.design import loop_design

    modes = np.sort(loop_design(rig).hydraulic_modes)[:2]
    tones = rb.designed_target("tones", rig, duration=60, seed=6).data
    f = np.fft.rfftfreq(tones.shape[0], 1 / rig.sample_rate)
    for j, mode in ((0, modes[0]), (1, modes[1])):
        peak = f[np.argmax(np.abs(np.fft.rfft(tones[:, j])))]
        assert 0.8 * mode < peak < 1.15 * mode


def test_one_case_end_to_end(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A short case: the floor is measured from fresh-noise plays (positive, and the tolerance
    is max(0.05, 1.5 floor)), every play's errors are kept, the classic baseline runs on the
    same identification, and the engine's own floor agrees with the measured one."""
    v = rb.make_variant(bundled_rig_path(), {"payload_mass": 500.0, "cog_offset": 0.0, "cog_height": 0.25,
                                             "valve_bandwidth": 120.0, "friction_scale": 1.0,
                                             "bulk_modulus": 1.4e9, "noise_scale": 2.0, "first_mode": 38.52},
                        tmp_path, "nominal-noise2")
    th = rb.make_target("synth:XVIII", v.rig, duration=20.0, seed=3)
    case = rb.TargetCase("XVIII-20s", "synth:XVIII", th, "test")
    out = rb.run_case(v, case, plays=2)
    assert out["status"] == "ok", out.get("reason")
    floor, tol = np.array(out["floor"]), np.array(out["tolerance"])
    assert np.all(floor > 0)
    np.testing.assert_allclose(tol, np.maximum(0.05, 1.5 * floor))
    # the floor matters where it exceeds 0.033 (tolerance / 1.5): agree to 35 % or 0.002 absolute
    np.testing.assert_allclose(out["engine_floor"], floor, rtol=0.35, atol=0.002)
    assert len(out["per_play"]) == 2 and out["first_worst"] == pytest.approx(max(out["per_play"][0]))
    assert len(out["classic_worst"]) == 2
    # one correction, one model error per DOF
    assert len(out["model_error"]) == 1 and list(out["model_error"][0]) == out["names"]
    assert out["model_error_median"] == pytest.approx(max(out["model_error"][0].values()))
    # where the final worst DOF's error lies: the largest of 6 band shares (so >= 1/6)
    loc = out["final_error_location"]
    assert loc["name"] in out["names"] and loc["band"].endswith(" Hz")
    assert 1 / 6 <= loc["error_share"] <= 1 and 0 <= loc["target_share"] <= 1
    rows = rb.summarise([out])
    assert "plays to tolerance" in rows and "classic TWR / ours after 6 plays" in rows
    assert "where the final worst DOF's error lies" in rows
    assert 0 <= out["first_off_target"] <= out["first_worst"]
    assert "first play's worst DOF, error off the target's bands alone" in rows
    assert f"{loc['name']}'s error" in rows[f"{out['rig']} x {out['target']}"]["value"]
    assert any(k.startswith("model error") for k in rows)


def _fake_case(variant, case, **kw):  # type: ignore[no-untyped-def]
    import os

    return {"rig": variant.name, "target": case.name, "status": "error", "reason": f"pid {os.getpid()}"}


def test_jobs_run_the_cases_in_workers_and_keep_the_plan_order(monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    import os

    monkeypatch.setattr(rb, "run_case", _fake_case)     # the workers are forked: they see it too
    one = rb.bench_robustness(quick=True, jobs=1)
    two = rb.bench_robustness(quick=True, jobs=2)
    order = [(c["rig"], c["target"]) for c in one["_details"]["cases"]]
    assert order == [(c["rig"], c["target"]) for c in two["_details"]["cases"]]
    assert order == [("heavy-slow", "dominant-z-40s"), ("light-soft", "XVIII-s2-40s"), ("variant-01", "shocks-40s")]
    assert {c["reason"] for c in one["_details"]["cases"]} == {f"pid {os.getpid()}"}
    assert f"pid {os.getpid()}" not in {c["reason"] for c in two["_details"]["cases"]}
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("robustness case")]
    assert [ln.split(":")[0] for ln in lines] == [f"robustness case {k}/3" for k in (1, 2, 3)] * 2
    with pytest.raises(ShakerlabError, match="jobs must be >= 1"):
        rb.bench_robustness(quick=True, jobs=0)
