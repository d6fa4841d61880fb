"""Physics of the simulated rig, each checked against a number from outside the simulator:
statics (J^-T and the weights), the thesis' specification points, orifice-law flow limits,
the closed-form loop design, the first platform mode of the rig file, leakage bounds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from shakerlab import kinematics as K
from shakerlab.simulator import Simulator

G0 = 9.80665


@pytest.fixture(scope="module")
def sim(rig):  # type: ignore[no-untyped-def]
    return Simulator(rig, seed=5)


def cols(sim, out: np.ndarray, fmt: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.column_stack([out[:, sim.output_names.index(fmt.format(k + 1))] for k in range(6)])


def dof_drive(rig, dof: int, amp: float, freq: float, seconds: float, fade: float = 0.5):  # type: ignore[no-untyped-def]
    """Leg-extension setpoints (inverse kinematics) of a faded single-DOF sine; returns (t, poses, ext)."""
    fs = rig.sample_rate
    t = np.arange(int(seconds * fs)) / fs
    env = np.clip(np.minimum(t, t[-1] - t) / fade, 0.0, 1.0)
    poses = np.zeros((t.size, 6))
    poses[:, dof] = amp * np.sin(2 * np.pi * freq * t) * env
    return t, poses, K.inverse(rig, poses) - K.home_lengths(rig)


def orifice_k(rig) -> float:  # type: ignore[no-untyped-def]
    """Per-land orifice coefficient: rated flow at half the rated (two-land) pressure drop."""
    return rig.valve.rated_flow / math.sqrt(rig.valve.rated_pressure_drop / 2)


# ----------------------------------------------------------------------------- statics
@pytest.mark.parametrize("payload", [None, "cab-air-springs"])
def test_static_chamber_pressures_balance_the_weight(rig, payload):  # type: ignore[no-untyped-def]
    """pA A_p - pB A_r of each leg equals the leg force J^-T W (+ its piston's weight) within 1 %."""
    s = Simulator(rig, payload=payload)
    out = s.step(np.zeros((400, 6)))
    pa = cols(s, out, "leg{}_pressure_a")[-100:].mean(axis=0)
    pb = cols(s, out, "leg{}_pressure_b")[-100:].mean(axis=0)
    force = pa * rig.cylinder.piston_area - pb * rig.cylinder.annulus_area
    bodies = [(rig.platform.mass, np.asarray(rig.platform.cog))]
    if payload is None:
        bodies.append((rig.payload.mass, np.asarray(rig.payload.cog)))
    else:
        bodies.append((706.0, np.array([0.0, 0.0, 0.075 + 0.78])))   # thesis cab on 75 mm air springs
    m = sum(b[0] for b in bodies)
    cog = sum(b[0] * b[1] for b in bodies) / m
    wrench = np.concatenate([[0.0, 0.0, m * G0], np.cross(cog, [0.0, 0.0, m * G0])])
    jac = K.jacobian(rig, np.zeros(6))
    expected = np.linalg.solve(jac.T, wrench) + rig.cylinder.moving_mass * G0 * jac[:, 2]
    assert np.all(np.abs(force - expected) <= 0.01 * np.abs(expected)), (force, expected)


def test_closed_valves_hold_the_pose(rig, sim):  # type: ignore[no-untyped-def]
    """With the spools held closed the platform does not follow the setpoints; it only creeps
    by the valves' leakage, bounded by c_l (p_s - p_t) / (2 A_r) per leg."""
    sim.reset()
    sim.set_valves_active(False)
    start = sim.leg_positions
    seconds = 2.0
    ramp = np.linspace(0.0, 0.02, int(seconds * rig.sample_rate))[:, None] * np.ones(6)
    sim.step(ramp)
    drift = np.abs(sim.leg_positions - start)
    bound = rig.valve.leakage_coefficient * (rig.hydraulics.supply_pressure - rig.hydraulics.tank_pressure) \
        / (2 * rig.cylinder.annulus_area) * seconds
    assert np.all(drift <= bound), (drift, bound)
    assert np.all(drift < 0.05 * 0.02)
    sim.reset()


def test_end_stops_bound_leg_travel(rig, sim):  # type: ignore[no-untyped-def]
    """A step to the stroke end drives two legs into their stops at speed: the stops take it,
    with a penetration no larger than an impact of the whole moving mass at the full-open
    valve speed (v sqrt(M / k)) plus the static full-pressure force over k."""
    sim.reset()
    sp = np.zeros(6)
    sp[2:4] = 0.25                               # beyond the stroke: the controller input clips
    half = rig.cylinder.stroke / 2
    peak = -1.0
    vmax = 0.0
    for _ in range(800):
        sim.step(sp[None, :])
        peak = max(peak, float(sim.leg_positions[2:4].max()))
        vmax = max(vmax, float(sim.leg_velocities[2:4].max()))
    k_stop = rig.cylinder.end_stop_stiffness
    total_mass = rig.platform.mass + rig.payload.mass + 6 * rig.cylinder.moving_mass
    v_open = orifice_k(rig) * math.sqrt(rig.hydraulics.supply_pressure) / rig.cylinder.piston_area
    f_max = rig.hydraulics.supply_pressure * rig.cylinder.piston_area
    assert peak > half, "the legs must reach their stops in this test"
    assert vmax <= v_open
    assert peak - half <= v_open * math.sqrt(total_mass / k_stop) + f_max / k_stop
    # at rest against the stop the penetration is static: at most the full-pressure force over k
    assert float(sim.leg_positions[2:4].max()) - half <= f_max / k_stop
    sim.reset()


# ----------------------------------------------------------------------------- capability
def _amplitude(rig, sim, dof: int, amp: float, freq: float) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Measured DOF amplitude (forward kinematics of the leg feedback) and its distortion."""
    seconds = max(3.0, 8.0 / freq) + 1.0
    t, poses, ext = dof_drive(rig, dof, amp, freq, seconds)
    sim.reset()
    out = sim.step(ext)
    legs = cols(sim, out, "leg{}_position")
    pose = K.forward(rig, legs + K.home_lengths(rig))[:, dof]
    fs = rig.sample_rate
    first = int(0.6 * fs)
    n = int(int((t.size - 2 * first) * freq / fs) * fs / freq)
    x, tt = pose[first:first + n], t[first:first + n]
    c = 2 * np.mean(x * np.exp(-2j * np.pi * freq * tt))
    resid = x - np.real(c * np.exp(2j * np.pi * freq * tt))
    return abs(c), float(np.sqrt(np.mean(resid**2)) * math.sqrt(2) / abs(c))


@pytest.mark.parametrize("dof", [0, 1, 2])
def test_thesis_specification_points_are_reached(rig, sim, dof):  # type: ignore[no-untyped-def]
    """0.1 m at 1 Hz and 1 mm at 10 Hz in each translation with 500 kg (thesis ch. 7.1.1):
    after at most three amplitude corrections of the inverse-kinematics drive (as TWR
    iterates) the DOF amplitude is within 2 % of the specification, without saturation."""
    assert rig.payload.mass == pytest.approx(rig.spec_payload_mass)
    for point in rig.spec:
        drive = point.amplitude
        got, _ = _amplitude(rig, sim, dof, drive, point.frequency)
        assert 0.5 < got / point.amplitude < 1.5
        for _ in range(3):
            if abs(got / point.amplitude - 1) <= 0.02:
                break
            drive *= point.amplitude / got
            got, distortion = _amplitude(rig, sim, dof, drive, point.frequency)
            assert distortion < 0.25
        assert got == pytest.approx(point.amplitude, rel=0.02)


def test_beyond_the_flow_limit_motion_saturates(rig, sim):  # type: ignore[no-untyped-def]
    """A leg asked for 2.5 m/s extends no faster than the full-open orifice lets oil in,
    v <= K sqrt(p_s - p_cav) / A_p, but well beyond the rated-flow speed; and the supply
    sags when the six legs draw more than the pump's 285 l/min, then recovers."""
    fs = rig.sample_rate
    t = np.arange(int(1.5 * fs)) / fs
    env = np.clip(np.minimum(t, t[-1] - t) / 0.2, 0.0, 1.0)
    sp = np.zeros((t.size, 6))
    sp[:, 2] = 0.05 * np.sin(2 * np.pi * 8.0 * t) * env          # demanded peak rate 2.5 m/s
    sim.reset()
    out = sim.step(sp)
    pos = cols(sim, out, "leg{}_position")[:, 2]
    v = np.gradient(pos, 1 / fs)
    v_bound = orifice_k(rig) * math.sqrt(rig.hydraulics.supply_pressure) / rig.cylinder.piston_area
    v_rated = rig.valve.rated_flow / rig.cylinder.piston_area
    assert v.max() <= 1.02 * v_bound
    assert v.max() > 1.2 * v_rated
    assert v.max() < 0.7 * 2 * np.pi * 8.0 * 0.05                 # saturated: far below the demand
    # supply: a 0.1 m, 4 Hz heave needs ~3x the pump flow on the up-strokes
    _, _, ext = dof_drive(rig, 2, 0.1, 4.0, 2.0, fade=0.3)
    sim.reset()
    out = sim.step(np.vstack([ext, np.zeros((int(1.5 * fs), 6))]))
    ps = out[:, sim.output_names.index("supply_pressure")]
    nominal = rig.hydraulics.supply_pressure
    assert ps[: ext.shape[0]].min() < 0.9 * nominal
    assert ps[-1] == pytest.approx(nominal, rel=0.01)
    sim.reset()


# ----------------------------------------------------------------------------- loop design
def design_bandwidth(rig) -> float:  # type: ignore[no-untyped-def]
    """The closed-form design, computed here from the rig file alone: valve velocity gain
    from the orifice law at the static load, integrator loop with the 2nd-order valve and
    the controller delay; -3 dB of T = L / (1 + L)."""
    cyl, hyd, ctl = rig.cylinder, rig.hydraulics, rig.controller
    ap, ar = cyl.piston_area, cyl.annulus_area
    ps, pt = hyd.supply_pressure, hyd.tank_pressure
    jac = K.jacobian(rig, np.zeros(6))
    m = rig.platform.mass + rig.payload.mass
    cog = (rig.platform.mass * np.asarray(rig.platform.cog) + rig.payload.mass * np.asarray(rig.payload.cog)) / m
    wrench = np.concatenate([[0, 0, m * G0], np.cross(cog, [0, 0, m * G0])])
    force = float(np.mean(np.linalg.solve(jac.T, wrench) + cyl.moving_mass * G0 * jac[:, 2]))
    k = orifice_k(rig)
    v_ext = k * math.sqrt((ps * ap - pt * ar - force) / (ap**3 + ar**3))
    v_ret = k * math.sqrt((force - pt * ap + ps * ar) / (ap**3 + ar**3))
    kvel = ctl.position_gain * 0.5 * (v_ext + v_ret)
    f = np.linspace(0.1, 100.0, 200000)
    s = 2j * np.pi * f
    wv = 2 * np.pi * rig.valve.bandwidth
    loop = kvel / s * wv**2 / (s**2 + 2 * rig.valve.damping * wv * s + wv**2) \
        * np.exp(-s * (ctl.delay_samples + 0.5) / ctl.rate)
    mag = np.abs(loop / (1 + loop))
    return float(f[np.flatnonzero(mag < 1 / math.sqrt(2))[0]])


def test_small_signal_bandwidth_matches_the_loop_design(rig, sim):  # type: ignore[no-untyped-def]
    """Setpoint -> leg position FRF from a zippered multisine (each leg its own lines, 1 mm rms):
    the six legs' mean -3 dB frequency is within 10 % of the closed-form design."""
    from shakerlab.simulator.design import loop_design

    expected = design_bandwidth(rig)
    assert loop_design(rig).bandwidth == pytest.approx(expected, rel=0.01)
    fs = rig.sample_rate
    n, periods = 4800, 4
    kk = np.arange(n // 2 + 1)
    f = kk * fs / n
    rng = np.random.default_rng(0)
    sp = np.zeros((n, 6))
    lines = []
    for leg in range(6):
        sel = (f >= 0.3) & (f <= 40.0) & (kk % 6 == leg)
        spec = np.zeros(n // 2 + 1, complex)
        spec[sel] = np.exp(2j * np.pi * rng.random(sel.sum()))
        x = np.fft.irfft(spec, n)
        sp[:, leg] = x * 1e-3 / x.std()
        lines.append(np.flatnonzero(sel))
    sim.reset()
    out = sim.step(np.tile(sp, (periods, 1)))
    y = cols(sim, out, "leg{}_position")[n:].reshape(periods - 1, n, 6).mean(axis=0)
    ys, us = np.fft.rfft(y, axis=0), np.fft.rfft(sp, axis=0)
    bws = []
    for leg in range(6):
        mag = np.abs(ys[lines[leg], leg] / us[lines[leg], leg])
        fl = f[lines[leg]]
        i = int(np.flatnonzero(mag < 1 / math.sqrt(2))[0])
        bws.append(math.exp(np.interp(1 / math.sqrt(2), [mag[i], mag[i - 1]], [math.log(fl[i]), math.log(fl[i - 1])])))
    assert np.mean(bws) == pytest.approx(expected, rel=0.10), bws
    sim.reset()


# ----------------------------------------------------------------------------- non-linearity
def test_frf_depends_on_the_excitation_level(rig, sim):  # type: ignore[no-untyped-def]
    """FRF heave drive -> z1 accelerometer (scipy.signal.csd) at 10 % and 100 % of the
    specification level (the 4 m/s^2 line through 0.1 m at 1 Hz and 1 mm at 10 Hz) differs
    by more than 5 % somewhere in 1-20 Hz (friction, flow law, supply: thesis ch. 7.1.4)."""
    fs = rig.sample_rate
    iz = sim.output_names.index("z1")
    a_spec = 0.1 * (2 * np.pi) ** 2
    diffs = []
    for freq in (2.0, 5.0, 10.0, 20.0):
        h = []
        for level in (0.1, 1.0):
            t, poses, ext = dof_drive(rig, 2, level * a_spec / (2 * np.pi * freq) ** 2, freq,
                                      max(2.0, 6.0 / freq) + 1.0, fade=0.25)
            sim.reset()
            out = sim.step(ext)
            sel = slice(int(0.75 * fs), t.size - int(0.3 * fs))
            x, y = poses[sel, 2], out[sel, iz]
            ff, pxy = signal.csd(x, y, fs=fs, nperseg=int(fs), window="boxcar")
            _, pxx = signal.welch(x, fs=fs, nperseg=int(fs), window="boxcar")
            k = int(round(freq))
            h.append(pxy[k] / pxx[k])
        diffs.append(abs(h[0] / h[1] - 1))
    assert max(diffs) >= 0.05, diffs
    sim.reset()


# ----------------------------------------------------------------------------- platform mode
def _heave_frf(rig, seconds: float = 6.0):  # type: ignore[no-untyped-def]
    s = Simulator(rig, seed=3)
    fs = rig.sample_rate
    n = int(fs)
    kk = np.arange(n // 2 + 1)
    f = kk * fs / n
    sel = (f >= 20) & (f <= 60)
    spec = np.zeros(n // 2 + 1, complex)
    spec[sel] = np.exp(2j * np.pi * np.random.default_rng(1).random(sel.sum()))
    x = np.fft.irfft(spec, n)
    z = np.tile(x * 0.3e-3 / x.std(), int(seconds) + 1)
    poses = np.zeros((z.size, 6))
    poses[:, 2] = z
    out = s.step(K.inverse(rig, poses) - K.home_lengths(rig))
    ff, pxy = signal.csd(z[n:], out[n:, s.output_names.index("z1")], fs=fs, nperseg=n, window="boxcar")
    _, pxx = signal.welch(z[n:], fs=fs, nperseg=n, window="boxcar")
    band = (ff >= 20) & (ff <= 60)
    return ff[band], np.abs(pxy[band] / pxx[band])


def test_first_platform_mode_shows_in_the_accelerometer_frf(rig):  # type: ignore[no-untyped-def]
    """The heave FRF to the centre accelerometer peaks near the rig file's 38.52 Hz platform
    mode, and the peak goes away when the mode is moved out of the band."""
    f, nominal = _heave_frf(rig)
    stiff = dataclasses.replace(rig, platform=dataclasses.replace(rig.platform, first_mode_frequency=150.0))
    _, without = _heave_frf(stiff)
    smooth = np.convolve(nominal, np.ones(3) / 3, mode="same")   # 1 Hz lines: average out the noise
    i = int(np.argmax(smooth))
    # the mode rides on the platform, which moves on its oil columns: a small upward shift
    assert f[i] == pytest.approx(rig.platform.first_mode_frequency, rel=0.05)
    assert smooth[i] > 3.0 * np.convolve(without, np.ones(3) / 3, mode="same")[i]


def test_integration_converges_at_the_controller_rate(rig):  # type: ignore[no-untyped-def]
    """RK4 at the 4 kHz controller rate against four substeps (16 kHz): leg positions agree
    to 1e-3 of their range and the accelerometers (below 60 Hz) to 2 % rms."""
    from shakerlab.simulator.bench import _drive

    sp = _drive(rig, 3.0)
    coarse = Simulator(rig, seed=1).step(sp)
    fine_sim = Simulator(rig, seed=1, substeps=4)
    assert fine_sim.integration_rate == 4 * rig.controller.rate
    fine = fine_sim.step(sp)
    ip = fine_sim.output_names.index("leg1_position")
    pos_c, pos_f = coarse[:, ip:ip + 6], fine[:, ip:ip + 6]
    assert np.abs(pos_c - pos_f).max() <= 1e-3 * np.abs(pos_f).max()
    b, a = signal.butter(4, 60.0, fs=rig.sample_rate)
    acc_c = signal.filtfilt(b, a, coarse[:, :6] - coarse[:, :6].mean(axis=0), axis=0)
    acc_f = signal.filtfilt(b, a, fine[:, :6] - fine[:, :6].mean(axis=0), axis=0)
    assert np.sqrt(np.mean((acc_c - acc_f) ** 2)) <= 0.02 * np.sqrt(np.mean(acc_f**2))
