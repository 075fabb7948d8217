"""PBVS (eq. 5-7) and IBVS laws against hand-computed values, convergence of their signs, and the registry."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from vmrt.errors import VmrtError
from vmrt.servoing import (
    IBVS,
    LAWS,
    PBVS,
    CameraMount,
    LawInput,
    PathFollower,
    ibvs_planar_velocity,
    interaction_matrix,
    make_law,
    pbvs_twist,
    register_law,
)
from vmrt.servoing.laws import available_laws
from vmrt.servoing.synthetic import exact_pose
from vmrt_sim.model import NAO_URDF

K = np.array([[544.0, 0.0, 320.0], [0.0, 544.0, 240.0], [0.0, 0.0, 1.0]])


def _scene(rng, n=200):
    """Points 1.5-5 m in front of a camera at the origin (its optical frame)."""
    u, v = rng.uniform(0, 640, n), rng.uniform(0, 480, n)
    z = rng.uniform(1.5, 5.0, n)
    return np.c_[u, v, np.ones(n)] @ np.linalg.inv(K).T * z[:, None]


def _se3(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def test_pbvs_hand_computed():
    nu = pbvs_twist([0.1, -0.02, 0.5], [0.0, 0.2, 0.01], h=0.5, lambda_t=0.3, lambda_r=0.4)
    np.testing.assert_allclose(nu, [0.015, -0.003, 0.075, 0.0, 0.04, 0.002])
    rp, _ = exact_pose(_scene(np.random.default_rng(0)), _se3(pin.exp3(np.array([0, 0.1, 0])), [0.05, 0, 0.3]), K)
    inp = LawInput(rp, K, scale=2.0, h=0.5, J_c_r=np.zeros((6, 3)))
    law = PBVS(lambda_t=0.3, lambda_r=0.4)
    np.testing.assert_allclose(law(inp), np.r_[0.3 * 0.5 * 2.0 * rp.t_a_b, 0.4 * 0.5 * rp.theta_u])
    paper = PBVS.paper()  # the paper's gains on t / d_a: the scale is not applied
    assert (paper.lambda_t, paper.lambda_r, paper.metric) == (0.065, 0.3, False)
    np.testing.assert_allclose(paper(inp), np.r_[0.065 * 0.5 * rp.t_a_b, 0.3 * 0.5 * rp.theta_u])


def _free_camera_servo(sign, steps=400, dt=0.1):
    """Integrate a free-flying camera under sign * |PBVS| towards a key camera; final distance, angle."""
    rng = np.random.default_rng(1)
    X_w = _scene(rng, 300)  # world = the key camera's frame
    T_w_c = _se3(pin.exp3(np.array([0.02, -0.25, 0.05])), [0.4, 0.05, -1.0])  # 1 m behind, turned
    law = PBVS(lambda_t=0.5, lambda_r=0.5)
    for _ in range(steps):
        T_c_w = np.linalg.inv(T_w_c)
        X_a = X_w @ T_c_w[:3, :3].T + T_c_w[:3, 3]
        rp, d_a = exact_pose(X_a, T_c_w, K, size=None)  # the key camera (world origin) seen from C
        nu = sign * law(LawInput(rp, K, d_a, 1.0, np.zeros((6, 3))))
        T_w_c = T_w_c @ pin.exp6(pin.Motion(nu[:3] * dt, nu[3:] * dt)).homogeneous
    return float(np.linalg.norm(T_w_c[:3, 3])), float(np.linalg.norm(pin.log3(T_w_c[:3, :3])))


def test_pbvs_sign_converges_in_vmrt_convention_and_the_papers_minus_does_not():
    dist, angle = _free_camera_servo(+1.0)
    assert dist < 1e-3 and angle < 1e-3
    dist_m, angle_m = _free_camera_servo(-1.0, steps=40)
    assert dist_m > 1.5 and angle_m > 0.4  # runs away from the key image


def test_interaction_matrix_against_finite_differences():
    rng = np.random.default_rng(2)
    X = _scene(rng, 20)
    dt = 1e-6
    for _ in range(6):
        nu = rng.normal(0, 1, 6) * [0.1, 0.1, 0.1, 0.3, 0.3, 0.3]
        T_c0_c1 = pin.exp6(pin.Motion(nu[:3] * dt, nu[3:] * dt)).homogeneous  # the camera moves by nu
        X1 = (X - T_c0_c1[:3, 3]) @ T_c0_c1[:3, :3]  # the fixed points seen from the moved camera
        x0, x1 = X[:, :2] / X[:, 2:], X1[:, :2] / X1[:, 2:]
        L = interaction_matrix(x0[:, 0], x0[:, 1], X[:, 2])
        np.testing.assert_allclose(L @ nu, ((x1 - x0) / dt).reshape(-1), atol=1e-6)


def test_interaction_matrix_hand_values():
    L = interaction_matrix([0.1], [-0.2], [2.0])
    np.testing.assert_allclose(L, [[-0.5, 0, 0.05, -0.02, -1.01, -0.2], [0, -0.5, -0.1, 1.04, 0.02, -0.1]])


def test_ibvs_tiny_hand_case():
    """Two points at x = +-0.1 (Z = 1 m) that must spread to +-0.11: move forward, not sideways.

    With J selecting the camera's (vx, vz): G = [[-1, .1], [0, 0], [-1, -.1], [0, 0]],
    e = (-.01, 0, .01, 0), G^+ e = (0, -0.1), so q_dot = -lambda (0, -0.1) = (0, 0.1 lambda).
    """
    J = np.zeros((6, 2))
    J[0, 0] = J[2, 1] = 1.0
    q = ibvs_planar_velocity([[0.1, 0.0], [-0.1, 0.0]], [[0.11, 0.0], [-0.11, 0.0]], [1.0, 1.0], J, gain=2.0)
    np.testing.assert_allclose(q, [0.0, 0.2], atol=1e-12)


@pytest.mark.parametrize("depths", ["triangulated", "plane"])
def test_ibvs_drives_the_image_error_down_on_the_robots_three_dof(depths):
    """A planar robot under IBVS, exact features: converges to the key pose (the signs and J are right).

    With the plane's depths (one virtual plane for a 3D scene) the image error falls too, but a
    sideways offset is traded for a turn and leaves slowly: why "triangulated" is the default.
    """
    mount = CameraMount(NAO_URDF)
    head = (0.0, 0.0)
    T_rc = mount.T_robot_camera(head)
    rng = np.random.default_rng(4)
    T_w_key = np.eye(4) @ T_rc  # key camera on a robot at the origin
    X_w = _scene(rng, 300) @ T_w_key[:3, :3].T + T_w_key[:3, 3]  # points in front of the key camera
    law = IBVS(lambda_=0.5, depths=depths)
    x, y, yaw = -0.4, 0.15, math.radians(8)
    errors = []
    for _ in range(300):
        T_w_c = _se3(pin.exp3(np.array([0, 0, yaw])), [x, y, 0.0]) @ T_rc
        T_c_w = np.linalg.inv(T_w_c)
        rp, d_a = exact_pose(X_w @ T_c_w[:3, :3].T + T_c_w[:3, 3], T_c_w @ T_w_key, K)
        inp = LawInput(rp, K, d_a, 1.0, mount.planar_jacobian(head))
        vx, vy, wz = mount.com_velocity(law(inp), head)
        errors.append(float(np.mean(np.linalg.norm(rp.matches.pts_a - rp.matches.pts_b, axis=1))))
        x += (math.cos(yaw) * vx - math.sin(yaw) * vy) * 0.1
        y += (math.sin(yaw) * vx + math.cos(yaw) * vy) * 0.1
        yaw += wz * 0.1
    if depths == "triangulated":
        assert math.hypot(x, y) < 0.01 and abs(yaw) < math.radians(0.2)
        assert errors[-1] < 0.01 * errors[0]
    else:
        assert errors[-1] < 0.1 * errors[0]
        assert abs(y) > 0.05  # still 12 cm to the side after 30 s


def test_registry_adds_and_builds_laws():
    assert set(LAWS) >= {"pbvs", "ibvs"}
    assert make_law("pbvs", lambda_t=0.1) == PBVS(lambda_t=0.1)
    assert make_law("ibvs").name == "ibvs"

    class Stop:
        name = "stop"

        def __call__(self, inp):
            return np.zeros(6)

    try:
        register_law("stop", Stop)
        assert isinstance(make_law("stop"), Stop)
        follower = PathFollower(CameraMount(NAO_URDF), "stop")
        assert follower.law.name == "stop"
        assert "stop" in available_laws()

        class Stop2(Stop):
            pass

        register_law("stop", Stop2)  # registered again (a second discovery): the last one wins
        assert isinstance(make_law("stop"), Stop2)
    finally:
        LAWS.pop("stop", None)
    with pytest.raises(VmrtError, match="unknown servoing law 'stop'.*ibvs, pbvs"):
        make_law("stop")
    with pytest.raises(VmrtError, match="bad parameters"):
        make_law("pbvs", gain=1.0)
    with pytest.raises(VmrtError, match="must be > 0"):
        make_law("pbvs", lambda_t=-1.0)
    with pytest.raises(VmrtError, match="must be callable"):
        register_law("x", 3)
    register_law("notalaw", lambda: object())
    try:
        with pytest.raises(VmrtError, match="no name or is not callable"):
            make_law("notalaw")
    finally:
        LAWS.pop("notalaw", None)
