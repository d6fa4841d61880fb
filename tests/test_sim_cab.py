"""The suspended cab (thesis ch. 5): its rigid-body modes in the simulation against the
eigenvalues of the thesis' linear six-DOF model, built here from M, K, C and eq. 5.15."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from shakerlab.simulator import PAYLOADS, Mount, Simulator, build_payload, register_payload
from shakerlab.simulator import model as md
from shakerlab.simulator.payloads import cab_on_mounts

# thesis ch. 5 / 5.3 numbers, restated here so that the test does not lean on the code's copy
MASS, INERTIA, COG_ABOVE_FLOOR = 706.0, (380.0, 305.0, 350.0), 0.78
K_S, K_SA, D, K_QR = 86e3, 27e3, 0.11, 29e3
KT = (230.0, 5.0, 5.0)
ZETA = 0.03


def linear_cab_poles(arms: np.ndarray) -> np.ndarray:
    """Poles (rad/s, upper half plane) of eq. 5.12 with k_p of eq. 5.15, platform fixed.

    Mounts are vertical (P = z, Q = x, R = y): per mount k_xx = k_yy = K_QR, k_zz = k_p
    (eq. 5.3), torsion k_zz^t = KT[0], k_xx^t = k_yy^t = KT[1] (eq. 5.5). The P spring is
    K_SA (s D + 1) / (s D K_SA / K_S + 1): a spring K_SA in parallel with K_S - K_SA in
    series with a damper c1 = D K_SA (K_S - K_SA) / K_S (one state per mount).
    """
    n = len(arms)
    m = np.diag([MASS] * 3 + list(INERTIA))
    kdiag = np.array([K_QR, K_QR, K_SA])
    ktdiag = np.array([KT[1], KT[2], KT[0]])
    inertia = np.array(INERTIA)
    cdiag = 2 * ZETA * np.sqrt(kdiag * MASS / n)
    ctdiag = 2 * ZETA * np.sqrt(ktdiag * inertia / n)
    k = np.zeros((6, 6))
    c = np.zeros((6, 6))
    rows = []
    for a in arms:
        # displacement of the mount point for body DOF q: q_t + q_r x a
        t = np.zeros((6, 6))
        t[:3, :3] = np.eye(3)
        t[:3, 3:] = np.array([[0, a[2], -a[1]], [-a[2], 0, a[0]], [a[1], -a[0], 0]])
        t[3:, 3:] = np.eye(3)
        kk = np.diag(np.concatenate([kdiag, ktdiag]))
        cc = np.diag(np.concatenate([cdiag, ctdiag]))
        k += t.T @ kk @ t
        c += t.T @ cc @ t
        rows.append(t[2])                     # vertical displacement at the mount
    k1 = K_S - K_SA
    c1 = D * K_SA * k1 / K_S
    ns = 12 + n
    a_mat = np.zeros((ns, ns))
    minv = np.linalg.inv(m)
    a_mat[:6, 6:12] = np.eye(6)
    a_mat[6:12, :6] = -minv @ k
    a_mat[6:12, 6:12] = -minv @ c
    for i, tz in enumerate(rows):
        # force on the body k1 (dz - s) with dz = -tz q; its generalised force tz * force
        a_mat[6:12, :6] -= k1 * minv @ np.outer(tz, tz)
        a_mat[6:12, 12 + i] = -k1 * minv @ tz
        a_mat[12 + i, :6] = -k1 / c1 * tz
        a_mat[12 + i, 12 + i] = -k1 / c1
    ev = np.linalg.eigvals(a_mat)
    return np.sort_complex(ev[ev.imag > 0])


def matrix_pencil(y: np.ndarray, order: int, rows: int) -> np.ndarray:
    """Discrete poles of a multichannel free decay ``y`` (n, channels), Hankel SVD + shift."""
    n = y.shape[0]
    hankel = np.vstack([y[i:n - rows + i].T for i in range(rows)])
    _, _, vt = np.linalg.svd(hankel, full_matrices=False)
    v = vt[:order].T
    return np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:])


def test_cab_modes_match_the_linear_model(rig):  # type: ignore[no-untyped-def]
    """Free decays of the cab (platform held on closed valves), identified from the cab-floor
    accelerometers, give all six rigid-body modes within 3 % of the linear model's poles."""
    sim = Simulator(rig, payload="cab-air-springs", seed=2)
    payload = sim.payload
    arms = payload.mount_arms()
    assert np.allclose(arms[:, 2], -COG_ABOVE_FLOOR)
    model = linear_cab_poles(arms)
    assert model.size == 6
    idx = [sim.output_names.index(s.name) for s in payload.sensors]
    smat = np.array([np.concatenate([s.direction, np.cross(s.position, s.direction)]) for s in payload.sensors])
    to_dof = np.linalg.pinv(smat)
    fs = rig.sample_rate
    found = []
    for dof in range(6):
        sim.reset()
        sim.set_valves_active(False)
        y = sim.state
        y[md.S_CAB + dof] += 0.01                # 10 mm or 10 mrad off equilibrium
        sim.set_state(y)
        out = sim.step(np.zeros((int(6 * fs), 6)))
        acc = out[:, idx] @ to_dof.T
        acc -= acc[-int(fs):].mean(axis=0)
        dec = signal.decimate(acc, 16, ftype="fir", axis=0, zero_phase=True)
        fsd = fs / 16
        z = matrix_pencil(dec[int(0.3 * fsd):], order=24, rows=60)
        s = np.log(z) * fsd
        found.append(s[(s.imag > 2 * np.pi * 0.5) & (s.imag < 2 * np.pi * 8) & (-s.real < 0.7 * np.abs(s))])
    poles = np.concatenate(found)
    for p in model:
        nearest = poles[np.argmin(np.abs(poles - p))]
        print(f"model {abs(p) / 2 / np.pi:.3f} Hz, simulated {abs(nearest) / 2 / np.pi:.3f} Hz, "
              f"pole distance {abs(nearest - p) / abs(p):.2%}")
        assert abs(nearest - p) <= 0.03 * abs(p), (p / 2 / np.pi, nearest / 2 / np.pi)


def test_cab_payload_channels_and_static_load(rig):  # type: ignore[no-untyped-def]
    sim = Simulator(rig, payload="cab-air-springs")
    assert sim.output_names[:6] == rig.response_names
    names = sim.output_names[6:12]
    assert names == ("cab_x", "cab_y1", "cab_y2", "cab_z1", "cab_z2", "cab_z3")
    out = sim.step(np.zeros((400, 6)))
    assert out[:, sim.output_names.index("cab_z1")].mean() == pytest.approx(9.80665, abs=0.02)
    # the four air springs share the 706 kg equally (symmetric layout)
    pre = sim.payload.preloads()
    assert np.allclose(pre[:, 2], MASS * 9.80665 / 4, rtol=1e-9)


def test_payload_registry_takes_variants(rig):  # type: ignore[no-untyped-def]
    """A variant (here: rubber mounts) is a Mount factory and a registry entry."""
    def rubber(position):  # type: ignore[no-untyped-def]
        return Mount(position=position, axis=(0.0, 0.0, 1.0), k_p=400e3, k_q=150e3, k_r=150e3,
                     damping_ratio=0.08)

    name = "test-cab-rubber"
    register_payload(name, lambda r: cab_on_mounts(r, name, rubber), replace=True)
    try:
        payload = build_payload(rig, name)
        k = payload.stiffness_matrix()
        # vertical mode of the rigid cab on four 400 kN/m mounts: sqrt(4 k / m)
        w = np.sqrt(np.linalg.eigvals(np.linalg.solve(payload.mass_matrix(), k)).real)
        assert np.any(np.isclose(w, np.sqrt(4 * 400e3 / MASS), rtol=1e-6))
        sim = Simulator(rig, payload=name)
        assert "cab_z3" in sim.output_names
    finally:
        PAYLOADS.pop(name, None)
    with pytest.raises(Exception, match="unknown payload"):
        Simulator(rig, payload="no-such-payload")


def test_travel_limited_mounts_stiffen_beyond_their_travel(rig):  # type: ignore[no-untyped-def]
    """A mount variant with +-20 mm free travel and progressive end zones: pushed 30 mm, the
    cab's vertical acceleration is the air springs' k_S (unrelaxed) plus the end-zone law."""
    from shakerlab.simulator.payloads import air_spring_1m1a

    travel, k_end, zone = 0.02, 200e3, 0.005

    def limited(position):  # type: ignore[no-untyped-def]
        return dataclasses.replace(air_spring_1m1a(position), travel=travel, end_stiffness=k_end, end_zone=zone)

    name = "test-cab-travel"
    register_payload(name, lambda r: cab_on_mounts(r, name, limited), replace=True)
    try:
        accel = {}
        for label in ("cab-air-springs", name):
            sim = Simulator(rig, payload=label)
            y = sim.state
            y[md.S_CAB + 2] -= 0.03              # cab 30 mm down: every spring 30 mm compressed
            sim.set_state(y)
            accel[label] = sim.derivatives()[md.S_CAB + 8]
    finally:
        PAYLOADS.pop(name, None)
    assert accel["cab-air-springs"] == pytest.approx(4 * K_S * 0.03 / MASS, rel=1e-3)
    e = 0.03 - travel
    assert accel[name] == pytest.approx((4 * K_S * 0.03 + 4 * k_end * e * (1 + (e / zone) ** 2)) / MASS, rel=1e-3)
