"""Stewart kinematics of the bundled Leuven rig: closed forms, finite differences, thesis numbers."""

from __future__ import annotations

import numpy as np
import pytest

from shakerlab import kinematics as kin
from shakerlab.errors import KinematicsError


def random_workspace_poses(rig, n, rng):
    """Random poses with every leg inside the stroke (rejection sampling)."""
    scale = np.array([0.12, 0.12, 0.12, 0.15, 0.15, 0.15])
    out = []
    home = kin.home_lengths(rig)
    while sum(len(o) for o in out) < n:
        p = rng.uniform(-1, 1, size=(4 * n, 6)) * scale
        ext = kin.inverse(rig, p) - home
        out.append(p[np.all(np.abs(ext) < rig.envelope.half_stroke, axis=1)])
    return np.vstack(out)[:n]


def test_rotation_convention_is_zyx():
    roll, pitch, yaw = 0.1, -0.2, 0.3
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(kin.rotation_matrix([roll, pitch, yaw]), rz @ ry @ rx, atol=1e-15)


def test_home_pose_has_every_leg_at_mid_stroke_and_mirror_symmetry(rig):
    lengths = kin.home_lengths(rig)
    assert np.ptp(lengths) < 1e-6
    # the layout is mirror-symmetric about the x-z plane: legs (1,2), (3,4), (5,6)
    b, p = rig.base_joints, rig.platform_joints
    for i in (0, 2, 4):
        np.testing.assert_allclose(b[i] * [1, -1, 1], b[i + 1], atol=1e-12)
        np.testing.assert_allclose(p[i] * [1, -1, 1], p[i + 1], atol=1e-12)
    # a pure +y move lengthens one leg of each pair exactly as much as -y lengthens its mirror
    ly = kin.inverse(rig, [0, 0.05, 0, 0, 0, 0])
    lmy = kin.inverse(rig, [0, -0.05, 0, 0, 0, 0])
    np.testing.assert_allclose(ly[[0, 2, 4]], lmy[[1, 3, 5]], atol=1e-12)


def test_leg_length_is_distance_between_joints(rig):
    pose = np.array([0.01, -0.02, 0.03, 0.04, -0.05, 0.06])
    r = kin.rotation_matrix(pose[3:])
    t = pose[:3] + [0, 0, rig.home_height]
    expected = [np.linalg.norm(t + r @ rig.platform_joints[k] - rig.base_joints[k]) for k in range(6)]
    np.testing.assert_allclose(kin.inverse(rig, pose), expected, rtol=0, atol=1e-14)


def test_long_records_take_the_compiled_kernel_with_the_same_lengths(rig):
    """A drive record (more than COMPILED_FROM poses) goes through the numba kernel: every
    pose's legs are still the joint distances computed one by one."""
    rng = np.random.default_rng(3)
    poses = random_workspace_poses(rig, kin.COMPILED_FROM + 7, rng)
    lengths = kin.inverse(rig, poses)
    for i in (0, 1234, kin.COMPILED_FROM + 6):
        r = kin.rotation_matrix(poses[i, 3:])
        t = poses[i, :3] + [0, 0, rig.home_height]
        expected = [np.linalg.norm(t + r @ rig.platform_joints[k] - rig.base_joints[k]) for k in range(6)]
        np.testing.assert_allclose(lengths[i], expected, rtol=0, atol=1e-14)
    # and the whole record agrees with the numpy form (chunks short enough to take it)
    chunks = [kin.inverse(rig, poses[i:i + 1000]) for i in range(0, len(poses), 1000)]
    np.testing.assert_allclose(lengths, np.vstack(chunks), rtol=0, atol=1e-14)


def test_ik_fk_round_trip_1000_poses(rig):
    rng = np.random.default_rng(7)
    poses = random_workspace_poses(rig, 1000, rng)
    lengths = kin.inverse(rig, poses)
    back = kin.forward(rig, lengths)
    assert np.max(np.abs(kin.inverse(rig, back) - lengths)) < 1e-9
    assert np.max(np.abs(back[:, :3] - poses[:, :3])) < 1e-9


def test_forward_reports_non_convergence(rig):
    lengths = kin.home_lengths(rig) + np.array([0.9, -0.9, 0.9, -0.9, 0.9, -0.9])
    with pytest.raises(KinematicsError, match="did not converge"):
        kin.forward(rig, lengths)


def test_jacobian_matches_finite_differences(rig):
    rng = np.random.default_rng(3)
    for pose in random_workspace_poses(rig, 20, rng):
        rates = rng.normal(size=6)  # [xdot, ydot, zdot, roll_dot, pitch_dot, yaw_dot]
        h = 1e-6
        fd = (kin.inverse(rig, pose + h * rates) - kin.inverse(rig, pose - h * rates)) / (2 * h)
        twist = np.concatenate([rates[:3], kin.euler_rate_matrix(pose[3:]) @ rates[3:]])
        np.testing.assert_allclose(kin.jacobian(rig, pose) @ twist, fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("dof,amplitude", [(0, 0.15), (1, 0.15), (2, 0.15), (3, 0.2), (4, 0.2), (5, 0.2)])
def test_thesis_amplitudes_reachable_and_1_2x_not(rig, dof, amplitude):
    """Thesis ch. 7.1.1: 0.15 m per translation and 0.2 rad per rotation, each on its own."""
    home = kin.home_lengths(rig)
    for a in (amplitude, -amplitude):
        pose = np.zeros(6)
        pose[dof] = a
        assert np.max(np.abs(kin.inverse(rig, pose) - home)) <= rig.cylinder.stroke / 2
    beyond = []
    for a in (1.2 * amplitude, -1.2 * amplitude):
        pose = np.zeros(6)
        pose[dof] = a
        beyond.append(np.max(np.abs(kin.inverse(rig, pose) - home)) > rig.cylinder.stroke / 2)
    assert any(beyond)


def test_trajectory_check_names_leg_time_and_excess(rig):
    t = np.arange(800) / 800.0
    poses = np.zeros((800, 6))
    poses[:, 2] = 0.17 * np.sin(2 * np.pi * 1.0 * t)
    report = kin.check_trajectory(rig, poses)
    assert not report.ok
    text = " ".join(report.violations())
    assert "stroke" in text and "leg" in text and "t=" in text
    poses[:, 2] = 0.10 * np.sin(2 * np.pi * 1.0 * t)  # the thesis' 0.1 m at 1 Hz
    assert kin.check_trajectory(rig, poses).ok


def test_dof_authority_ratio_within_20_percent_of_thesis(rig):
    power = kin.dof_authority(rig)["power"]
    ratio = 10 * power / power[2]
    assert ratio[1] == pytest.approx(5.0, rel=0.2)
    assert ratio[0] == pytest.approx(4.0, rel=0.2)


def test_jacobian_condition_at_home_is_moderate(rig):
    assert 1.0 <= kin.condition_number(rig) < 20.0
