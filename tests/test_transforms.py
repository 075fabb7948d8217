"""vmrt.transforms: round trips, known values, small angles and angles near pi."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vmrt.transforms import (
    R_BODY_OPTICAL,
    angle_between,
    exp_so3,
    invert_T,
    log_so3,
    make_T,
    matrix_from_quat,
    planar_pose,
    quat_from_matrix,
    rot_x,
    rot_xyz,
    rot_y,
    rot_z,
    rotation_angle,
    skew,
    wrap_angle,
    yaw_of,
)


def _random_axis_angles(rng: np.random.Generator, n: int, max_angle: float) -> np.ndarray:
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0.0, max_angle, (n, 1))


def _is_rotation(R: np.ndarray) -> bool:
    return np.allclose(R @ R.T, np.eye(3), atol=1e-12) and abs(np.linalg.det(R) - 1.0) < 1e-12


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(0)
    v, w = rng.normal(size=3), rng.normal(size=3)
    assert np.allclose(skew(v) @ w, np.cross(v, w), atol=1e-15)
    assert np.allclose(skew(v), -skew(v).T)


def test_elementary_rotations_known_values():
    q = math.pi / 2
    assert np.allclose(rot_x(q) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    assert np.allclose(rot_y(q) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    assert np.allclose(rot_z(q) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    for axis, R in ((0, rot_x(0.3)), (1, rot_y(0.3)), (2, rot_z(0.3))):
        assert np.allclose(exp_so3(0.3 * np.eye(3)[axis]), R, atol=1e-15)
    assert np.allclose(rot_xyz(0.1, -0.2, 0.3), rot_z(0.3) @ rot_y(-0.2) @ rot_x(0.1), atol=1e-15)


def test_exp_matches_opencv_rodrigues_and_accepts_any_3_vector():
    rng = np.random.default_rng(1)
    for w in _random_axis_angles(rng, 50, math.pi):
        R = exp_so3(w)
        assert _is_rotation(R)
        assert np.allclose(R, cv2.Rodrigues(w)[0], atol=1e-14)
        assert np.array_equal(R, exp_so3(tuple(w.tolist())))  # the scalar fast path
        assert np.array_equal(R, exp_so3(list(w)))
        assert np.array_equal(R, exp_so3(w.reshape(3, 1)))


def test_log_exp_round_trip_all_angles():
    rng = np.random.default_rng(2)
    for w in _random_axis_angles(rng, 200, math.pi - 1e-6):
        assert np.allclose(log_so3(exp_so3(w)), w, atol=1e-12)
    for R in (exp_so3(w) for w in _random_axis_angles(rng, 50, math.pi)):
        assert np.allclose(exp_so3(log_so3(R)), R, atol=1e-12)


def test_small_angles_are_accurate():
    for th in (1e-3, 1e-6, 1e-9, 1e-12):
        w = th * np.array([0.6, -0.8, 0.0])
        R = exp_so3(w)
        assert np.allclose(log_so3(R), w, rtol=1e-9, atol=1e-20)
        assert rotation_angle(R) == pytest.approx(th, rel=1e-9)
        assert angle_between(R, np.eye(3)) == pytest.approx(th, rel=1e-9)
    assert np.array_equal(log_so3(np.eye(3)), np.zeros(3))
    assert rotation_angle(np.eye(3)) == 0.0
    assert np.array_equal(exp_so3(np.zeros(3)), np.eye(3))


@pytest.mark.parametrize("delta", [1e-2, 1e-5, 1e-8, 0.0])
def test_near_pi(delta):
    rng = np.random.default_rng(3)
    for _ in range(20):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        th = math.pi - delta
        R = exp_so3(th * u)
        w = log_so3(R)
        assert np.linalg.norm(w) == pytest.approx(th, abs=1e-12)
        assert rotation_angle(R) == pytest.approx(th, abs=1e-12)
        assert angle_between(R, np.eye(3)) == pytest.approx(th, abs=1e-12)
        assert np.allclose(exp_so3(w), R, atol=1e-12)
        if delta >= 1e-5:  # the axis's sign is defined (at pi, u and -u are the same rotation)
            assert np.allclose(w, th * u, atol=1e-9)
    # the symmetric cases: half turns about the axes
    for axis in np.eye(3):
        R = exp_so3(math.pi * axis)
        w = log_so3(R)
        assert np.allclose(np.abs(w), math.pi * axis, atol=1e-12)


def test_log_matches_opencv_rodrigues():
    rng = np.random.default_rng(4)
    for w in _random_axis_angles(rng, 50, 3.0):
        R = exp_so3(w)
        assert np.allclose(log_so3(R), cv2.Rodrigues(R)[0].ravel(), atol=1e-12)


def test_angle_between_is_the_angle_of_the_relative_rotation():
    rng = np.random.default_rng(5)
    for w1, w2 in zip(_random_axis_angles(rng, 30, 3.0), _random_axis_angles(rng, 30, 3.0), strict=True):
        R1, R2 = exp_so3(w1), exp_so3(w2)
        expected = np.linalg.norm(log_so3(R1 @ R2.T))
        assert angle_between(R1, R2) == pytest.approx(expected, abs=1e-12)
        assert angle_between(R2, R1) == pytest.approx(expected, abs=1e-12)
        assert rotation_angle(R1 @ R2.T) == pytest.approx(expected, abs=1e-12)
    assert angle_between(rot_z(0.4), rot_z(0.1)) == pytest.approx(0.3, abs=1e-15)


def test_quaternion_round_trip_and_known_values():
    assert np.allclose(quat_from_matrix(np.eye(3)), [0, 0, 0, 1])
    assert np.allclose(quat_from_matrix(rot_z(math.pi / 2)), [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    rng = np.random.default_rng(6)
    for w in _random_axis_angles(rng, 100, math.pi):
        R = exp_so3(w)
        q = quat_from_matrix(R)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        assert np.allclose(matrix_from_quat(q), R, atol=1e-12)
    for axis in np.eye(3):  # half turns: w = 0, the branches without a positive trace
        R = exp_so3(math.pi * axis)
        assert np.allclose(matrix_from_quat(quat_from_matrix(R)), R, atol=1e-12)


def test_poses_make_invert_and_planar():
    rng = np.random.default_rng(7)
    R, t = exp_so3(rng.normal(size=3)), rng.normal(size=3)
    T_a_b = make_T(R, t)
    assert np.array_equal(T_a_b[:3, :3], R) and np.array_equal(T_a_b[:3, 3], t)
    assert np.array_equal(T_a_b[3], [0, 0, 0, 1])
    assert np.allclose(invert_T(T_a_b) @ T_a_b, np.eye(4), atol=1e-12)
    assert np.allclose(invert_T(T_a_b), np.linalg.inv(T_a_b), atol=1e-12)
    assert np.array_equal(make_T(), np.eye(4))
    X_b = rng.normal(size=3)
    assert np.allclose((T_a_b @ np.r_[X_b, 1.0])[:3], R @ X_b + t)  # X_a = T_a_b X_b
    T = planar_pose(1.0, -2.0, 0.7, z=0.3)
    assert np.allclose(T[:3, 3], [1.0, -2.0, 0.3])
    assert np.allclose(T[:3, :3], rot_z(0.7))
    assert yaw_of(T) == pytest.approx(0.7)
    assert yaw_of(T[:3, :3]) == pytest.approx(0.7)
    assert yaw_of(planar_pose(0, 0, -3.0)) == pytest.approx(-3.0)
    assert yaw_of(rot_xyz(0.1, 0.05, 2.0)) == pytest.approx(2.0)


def test_body_optical_axes():
    # the optical z (forward) is the body x, the optical x (right) is the body -y, optical y
    # (down) is the body -z
    assert np.array_equal(R_BODY_OPTICAL @ [0, 0, 1], [1, 0, 0])
    assert np.array_equal(R_BODY_OPTICAL @ [1, 0, 0], [0, -1, 0])
    assert np.array_equal(R_BODY_OPTICAL @ [0, 1, 0], [0, 0, -1])
    assert _is_rotation(R_BODY_OPTICAL)
    with pytest.raises(ValueError):
        R_BODY_OPTICAL[0, 0] = 1.0  # a shared constant is read-only


def test_wrap_angle():
    assert wrap_angle(0.5) == pytest.approx(0.5)
    assert wrap_angle(2 * math.pi + 0.5) == pytest.approx(0.5)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_angle(3.0 - 2 * math.pi * 5) == pytest.approx(3.0)
    assert abs(wrap_angle(math.pi)) == pytest.approx(math.pi)
    for a in np.linspace(-20, 20, 101):
        w = wrap_angle(a)
        assert -math.pi <= w <= math.pi and math.cos(w - a) == pytest.approx(1.0)
