"""The safety supervisor: fades without touching the drive, prediction, stops, registry defaults."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab.drivers import (
    DriveRejectedError,
    RigInterfaceError,
    RigState,
    backend_class,
    open_backend,
)
from shakerlab.drivers import cia408 as c4
from shakerlab.drivers.canbus import CanRig, bus_config
from shakerlab.drivers.supervisor import SupervisedRig, supervise
from shakerlab.signals import Channel, TimeHistory


def th(rig, data):  # type: ignore[no-untyped-def]
    return TimeHistory(data, rig.sample_rate, [Channel(n, "m") for n in rig.drive_names])


def cos_drive(rig, seconds: float = 1.0):  # type: ignore[no-untyped-def]
    t = np.arange(int(seconds * rig.sample_rate)) / rig.sample_rate
    x = 0.01 * np.cos(2 * np.pi * 2 * t)            # starts 10 mm out, at rest; ends moving
    return np.column_stack([x, -x, 0.5 * x, x, 0.2 * x, -0.3 * x])


def test_lead_in_and_out_leave_the_drive_untouched(rig) -> None:  # type: ignore[no-untyped-def]
    sp = cos_drive(rig)
    with open_backend("sim", rig, seed=2) as bare:
        bare.arm()
        with pytest.raises(DriveRejectedError):          # does not start at home
            bare.play(th(rig, sp))
        sup = SupervisedRig(bare)
        full, n_in, n_out = sup.with_fades(sp)
        assert n_in > 0 and n_out > 0
        np.testing.assert_array_equal(full[n_in:n_in + sp.shape[0]], sp)
        expected = bare.play(th(rig, full)).data[n_in:n_in + sp.shape[0]]
        got = sup.play(th(rig, sp))
    assert got.data.shape == (sp.shape[0], len(rig.response_names))
    np.testing.assert_array_equal(got.data, expected)


def test_taper_fade(rig) -> None:  # type: ignore[no-untyped-def]
    sp = cos_drive(rig) + 0.005
    with open_backend("sim", rig, seed=2) as bare:
        bare.arm()
        sup = SupervisedRig(bare, fade="taper", fade_time=0.2)
        full, n_in, n_out = sup.with_fades(sp)
        assert (n_in, n_out) == (0, 0) and np.all(full[0] == 0) and np.all(full[-1] == 0)
        np.testing.assert_array_equal(full[200:-200], sp[200:-200])
        expected = bare.play(th(rig, full)).data
        np.testing.assert_array_equal(sup.play(th(rig, sp)).data, expected)


def test_prediction_refuses_a_resonant_drive_before_anything_moves(rig) -> None:  # type: ignore[no-untyped-def]
    t = np.arange(800) / rig.sample_rate
    x = 0.03 * np.sin(2 * np.pi * 4 * t) * np.sin(np.pi * t / t[-1]) ** 2
    sp = x[:, None] * np.array([1, -1, 1, 1, -1, 1.0])
    with open_backend("can", rig, virtual=True, seed=0) as r:
        r.arm()
        r.check_envelope(sp)                              # the setpoints are inside the envelope
        before = r.inner.physics.samples
        with pytest.raises(DriveRejectedError, match=r"rig model predicts the legs leave their limits: leg \d"):
            r.play(th(rig, sp))
        assert r.inner.physics.samples == before and r.state is RigState.ARMED
        # the refusal is the prediction's: without it the same drive passes every other check
        full, n_in, n_out = SupervisedRig(r.inner, predict=False).prepare(th(rig, sp))
        assert full.shape == (800 + n_in + n_out, 6) and r.inner.physics.samples == before


def test_exception_in_a_stream_leaves_no_valve_active(rig) -> None:  # type: ignore[no-untyped-def]
    t = np.arange(800) / rig.sample_rate
    x = 0.02 * np.sin(2 * np.pi * 1 * t) * np.sin(0.5 * np.pi * np.minimum(1, t / 0.3)) ** 2
    sp = x[:, None] * np.ones(6)

    def blocks():  # type: ignore[no-untyped-def]
        for i in range(0, 800, 80):
            if i == 320:
                raise ValueError("the application failed")
            yield sp[i:i + 80]

    with open_backend("can", rig, virtual=True, seed=0) as r:
        r.arm()
        with pytest.raises(ValueError, match="application failed"):
            list(r.stream(blocks()))
        assert r.state is RigState.FAULT and r.inner.state is RigState.DISARMED
        assert all(n.sm.state is c4.DeviceState.HOLD for n in r.inner.valves.nodes)
        assert np.all(np.abs(r.inner.physics.leg_positions) < 1e-3)
        r.disarm()
        r.arm()
        assert all(n.sm.state is c4.DeviceState.ACTIVE for n in r.inner.valves.nodes)


def test_supervisor_refuses_a_slow_watchdog(rig) -> None:  # type: ignore[no-untyped-def]
    r = SupervisedRig(CanRig(rig, virtual=True, rpdo_timeout=0.06))
    with r:
        with pytest.raises(RigInterfaceError, match=r"0.06 s after the host stops"):
            r.arm()


def test_registry_defaults(rig) -> None:  # type: ignore[no-untyped-def]
    assert backend_class("can") is CanRig
    assert isinstance(open_backend("can", rig, virtual=True), SupervisedRig)
    assert not isinstance(open_backend("sim", rig), SupervisedRig)
    s = open_backend("sim", rig, supervised=True, fade="none")
    assert isinstance(s, SupervisedRig) and s.fade == "none"
    assert supervise(s) is s
    with pytest.raises(TypeError, match="supervisor options"):
        open_backend("sim", rig, supervised=False, fade="none")
    with pytest.raises(RigInterfaceError, match="fade"):
        open_backend("sim", rig, supervised=True, fade="sideways")


def test_bus_settings_follow_python_can_conventions(rig, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr("can.util.CONFIG_FILES", [])
    cfg = bus_config(rig)                                  # the rig file's [hardware]
    assert (cfg["interface"], cfg["channel"], cfg["bitrate"]) == ("virtual", "shakerlab", 1_000_000)
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "can1")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    cfg = bus_config(rig)                                  # the environment overrides the rig file
    assert (cfg["interface"], cfg["channel"], cfg["bitrate"]) == ("socketcan", "can1", 500000)
    cfg = bus_config(rig, interface="virtual", channel="x")   # arguments override both
    assert (cfg["interface"], cfg["channel"], cfg["bitrate"]) == ("virtual", "x", 500000)
    monkeypatch.setenv("CAN_INTERFACE", "no-such-interface")
    with pytest.raises(RigInterfaceError, match="CAN configuration"):
        bus_config(rig)


def _variant(tmp_path, name: str, old: str, new: str):  # type: ignore[no-untyped-def]
    from pathlib import Path

    from shakerlab import rig as rigmod

    text = (Path(__file__).parents[1] / "rigs" / "leuven-hexapod.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new, 1))
    return rigmod.load(path)


def test_a_drive_made_for_another_rig_file_is_refused_in_one_line(rig, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from shakerlab.drivers.supervisor import check_drive_header
    from shakerlab.io.header import drive_header, rig_fingerprint

    n = int(rig.sample_rate)
    drive = th(rig, np.zeros((n, 6))).with_metadata(drive_header(rig, target="T.rsp", span=(0, n)))
    check_drive_header(rig, drive)                                   # made for this rig: played
    check_drive_header(rig, drive.with_metadata({}))                 # another tool's drive: no header to check
    edited = _variant(tmp_path, "edited", "# The KU Leuven", "# Comment edited. The KU Leuven")
    assert rig_fingerprint(edited) == rig_fingerprint(rig)            # comments do not count
    check_drive_header(edited, drive)
    heavy = _variant(tmp_path, "heavy", 'mass = "500 kg"', 'mass = "600 kg"')   # same name, another payload
    other = _variant(tmp_path, "copy", 'name = "leuven-hexapod"', 'name = "leuven-copy"')
    for variant, names in ((heavy, ["'leuven-hexapod'", "'leuven-hexapod'"]),
                           (other, ["'leuven-hexapod'", "'leuven-copy'"])):
        with pytest.raises(DriveRejectedError) as exc:
            check_drive_header(variant, drive, "run/drive.drv")
        msg = str(exc.value)
        assert "\n" not in msg and msg.startswith("run/drive.drv was made for rig 'leuven-hexapod'")
        assert rig_fingerprint(rig)[:12] in msg and rig_fingerprint(variant)[:12] in msg
        assert msg.index(names[0]) < msg.rindex(names[1]) and str(variant.source) in msg
    # the supervisor re-checks at play, before anything moves
    sup = SupervisedRig(backend_class("sim")(heavy), predict=False)
    with sup:
        sup.arm()
        before = sup.inner.status().leg_positions.copy()
        with pytest.raises(DriveRejectedError, match="was made for rig 'leuven-hexapod'"):
            sup.play(drive)
        assert sup.state is RigState.ARMED
        np.testing.assert_array_equal(sup.inner.status().leg_positions, before)


def test_check_drive_refuses_a_drive_made_for_another_rig_file_as_play_does(rig, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from shakerlab import io
    from shakerlab.cli import main
    from shakerlab.io.header import drive_header

    n = int(rig.sample_rate)
    drive = th(rig, np.zeros((n, 6))).with_metadata(drive_header(rig, target="T.rsp", span=(0, n)))
    path = tmp_path / "drive.drv"
    io.write(path, drive)
    assert main(["check-drive", str(path)]) == 0
    heavy = _variant(tmp_path, "heavy", 'mass = "500 kg"', 'mass = "600 kg"')
    assert main(["check-drive", "--rig", str(heavy.source), str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{path} was made for rig 'leuven-hexapod'" in err and str(heavy.source) in err
