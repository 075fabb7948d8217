"""Eq. (3)-(4): the camera twist in the robot (CoM) frame at the current head angles, and saturation."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from vmrt.errors import VmrtError
from vmrt.servoing import CameraMount, saturate, twist_transform
from vmrt_sim.model import NAO_URDF

TORSO_HEIGHT = 0.317


@pytest.fixture(scope="module")
def mount():
    return CameraMount(NAO_URDF, torso_height=TORSO_HEIGHT)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _hand_T_robot_camera(yaw, pitch):
    """The Nao's head chain written out from nao-model-facts.md (not from the URDF)."""
    R_opt = np.array([[0, 0, 1.0], [-1.0, 0, 0], [0, -1.0, 0]])  # rpy(-pi/2, 0, -pi/2)
    R_head = _rz(yaw) @ _ry(pitch)
    p = np.array([0, 0, 0.1265]) + R_head @ np.array([0.05871, 0, 0.06364]) + [0, 0, TORSO_HEIGHT]
    T = np.eye(4)
    T[:3, :3] = R_head @ _ry(0.0209) @ R_opt
    T[:3, 3] = p
    return T


def test_optical_frame_matches_the_urdf_and_the_measured_axes(mount):
    T = mount.T_robot_camera((0.0, 0.0))
    model = pin.buildModelFromUrdf(str(NAO_URDF))
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    oMf = data.oMf[model.getFrameId("CameraTop_optical_frame")]
    np.testing.assert_allclose(T[:3, :3], oMf.rotation, atol=1e-5)
    np.testing.assert_allclose(T[:3, 3], oMf.translation + [0, 0, TORSO_HEIGHT], atol=1e-9)
    R = T[:3, :3]  # servoing-facts.md: camera x = -base y, y = -base z, z = +base x, 1.2 deg down
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(R[:, 2], [math.cos(0.0209), 0, -math.sin(0.0209)], atol=1e-9)
    assert T[0, 3] == pytest.approx(0.0587, abs=1e-3) and T[2, 3] == pytest.approx(0.507, abs=2e-3)


@pytest.mark.parametrize("yaw,pitch", [(0.0, 0.0), (0.4, -0.3), (-1.1, 0.35)])
def test_T_robot_camera_follows_the_head_angles(mount, yaw, pitch):
    np.testing.assert_allclose(mount.T_robot_camera((yaw, pitch)), _hand_T_robot_camera(yaw, pitch), atol=1e-9)


def test_eq3_eq4_against_a_hand_computed_case_head_turned_and_pitched(mount):
    yaw, pitch = 0.4, -0.3
    nu_c = np.array([0.02, -0.01, 0.08, 0.01, -0.05, 0.02])
    T = _hand_T_robot_camera(yaw, pitch)
    R, p = T[:3, :3], T[:3, 3]
    omega_r = R @ nu_c[3:]
    v_r = R @ nu_c[:3] + np.cross(p, omega_r)  # velocity of the robot origin, same rigid body
    expected = np.array([v_r[0], v_r[1], omega_r[2]])
    np.testing.assert_allclose(mount.twist_to_robot(nu_c, (yaw, pitch)), np.r_[v_r, omega_r], atol=1e-12)
    np.testing.assert_allclose(mount.com_velocity(nu_c, (yaw, pitch)), expected, atol=1e-12)
    # the same numbers, spelled out: the head turned left 0.4 rad makes camera forward (+z)
    # mostly robot forward and partly robot left
    fwd = mount.com_velocity([0, 0, 1.0, 0, 0, 0], (yaw, pitch))
    assert fwd[0] == pytest.approx(math.cos(yaw) * math.cos(pitch + 0.0209), abs=1e-9)
    assert fwd[1] == pytest.approx(math.sin(yaw) * math.cos(pitch + 0.0209), abs=1e-9)
    assert fwd[2] == 0.0


def test_twist_transform_is_the_se3_action_matrix():
    rng = np.random.default_rng(3)
    for _ in range(5):
        M = pin.SE3(pin.exp3(rng.normal(0, 1, 3)), rng.normal(0, 1, 3))
        np.testing.assert_allclose(twist_transform(M.homogeneous), M.toActionMatrix(), atol=1e-12)
        X = twist_transform(M.homogeneous) @ twist_transform(M.inverse().homogeneous)
        np.testing.assert_allclose(X, np.eye(6), atol=1e-12)


def test_planar_jacobian_against_finite_differences_of_the_camera_pose(mount):
    head = (0.3, 0.2)
    J = mount.planar_jacobian(head)
    T_rc = mount.T_robot_camera(head)
    dt = 1e-6
    for q_dot in ([0.1, 0, 0], [0, 0.05, 0], [0, 0, 0.3], [0.07, -0.02, 0.2]):
        vx, vy, wz = q_dot
        T_w_r = pin.exp6(pin.Motion(np.array([vx, vy, 0.0]) * dt, np.array([0, 0, wz]) * dt)).homogeneous
        T_c0_c1 = np.linalg.inv(T_rc) @ T_w_r @ T_rc  # camera motion seen from the camera at t = 0
        nu = pin.log6(pin.SE3(T_c0_c1)).vector / dt
        np.testing.assert_allclose(J @ q_dot, nu, atol=1e-6)
        np.testing.assert_allclose(mount.com_velocity(J @ np.array(q_dot), head), q_dot, atol=1e-12)


def test_saturate_keeps_the_direction():
    lim = (0.1, 0.05, 0.3)
    v = np.array([0.3, -0.02, 0.6])
    s = saturate(v, lim)
    assert np.all(np.abs(s) <= np.array(lim) + 1e-15)
    assert abs(s[0]) == pytest.approx(0.1)  # the binding limit is reached
    np.testing.assert_allclose(np.cross(s, v), 0, atol=1e-15)  # parallel
    assert s @ v > 0
    inside = np.array([0.05, 0.01, -0.1])
    np.testing.assert_array_equal(saturate(inside, lim), inside)
    np.testing.assert_allclose(saturate(np.array([0, -0.2, 0]), lim), [0, -0.05, 0])


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [0, 0, -np.inf]])
def test_saturate_refuses_non_finite(bad):
    with pytest.raises(VmrtError):
        saturate(np.array(bad), (0.1, 0.05, 0.3))


def test_mount_errors_name_what_is_wrong(mount, tmp_path):
    with pytest.raises(VmrtError, match="no URDF"):
        CameraMount(tmp_path / "none.urdf")
    with pytest.raises(VmrtError, match="no frame 'eye'"):
        CameraMount(NAO_URDF, camera_frame="eye")
    with pytest.raises(VmrtError, match="no joint 'Neck'"):
        CameraMount(NAO_URDF, head_joints=("Neck", "HeadPitch"))
    for bad in ((0.0,), (0.0, np.nan), (np.inf, 0.0), (0.1, 0.2, 0.3)):
        with pytest.raises(VmrtError, match="head_angles"):
            mount.com_velocity(np.zeros(6), bad)
