"""Rigid transforms and rotations: one convention for the project.

Naming: ``T_a_b`` is the 4x4 homogeneous pose of frame b in frame a, so a point maps as
``X_a = T_a_b X_b``; ``R_a_b`` and ``t_a_b`` are its rotation and translation (the origin of
b expressed in a). ``theta_u`` is an axis-angle vector (radians): ``R = exp_so3(theta_u)``
rotates by ``|theta_u|`` about ``theta_u / |theta_u|``. Quaternions are ``[x, y, z, w]``.
Frames: the world and robot bodies are z up (body x forward, y left); camera optical frames
are z forward, x right, y down (``R_BODY_OPTICAL``).

The small functions use scalar arithmetic on purpose: on 3-vectors and 3x3 matrices it is
several times faster than numpy's per-call overhead, and some of them sit in hot loops
(the Gauss-Newton pose refinement of ``vmrt.vision.epipolar``).
"""

from __future__ import annotations

import math

import numpy as np

# the optical frame (z forward, x right, y down) in a body frame (x forward, y left, z up)
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
R_BODY_OPTICAL.flags.writeable = False


def _rows(R) -> list:
    """The rows of a 3x3 matrix as lists of Python floats (no copy through asarray for arrays)."""
    return R.tolist() if type(R) is np.ndarray else np.asarray(R, dtype=np.float64).tolist()


def skew(v) -> np.ndarray:
    """[v]x: the 3x3 matrix with ``skew(v) @ w == cross(v, w)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_so3(theta_u) -> np.ndarray:
    """Rotation matrix of the axis-angle vector ``theta_u`` (Rodrigues' formula).

    Scalar arithmetic; a tuple of three floats is taken as it is (the fast path of the
    pose refinement), anything else is read as a 3-vector first.
    """
    if type(theta_u) is not tuple:
        theta_u = np.asarray(theta_u, dtype=np.float64).reshape(3).tolist()
    w0, w1, w2 = theta_u
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-24:
        a, b = 1.0, 0.0  # I + [w]x, exact to first order
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.array(
        [
            [1.0 - b * (w1 * w1 + w2 * w2), b * w0 * w1 - a * w2, b * w0 * w2 + a * w1],
            [b * w0 * w1 + a * w2, 1.0 - b * (w0 * w0 + w2 * w2), b * w1 * w2 - a * w0],
            [b * w0 * w2 - a * w1, b * w1 * w2 + a * w0, 1.0 - b * (w0 * w0 + w1 * w1)],
        ]
    )


def log_so3(R) -> np.ndarray:
    """Axis-angle vector ``theta_u`` of a rotation matrix, angle in [0, pi].

    The angle is ``atan2(sin, cos)`` of the antisymmetric part and the trace (accurate at
    small angles and near pi); near pi the axis comes from the symmetric part
    ``(R + R^T)/2 - cos(theta) I = (1 - cos(theta)) u u^T``. At exactly pi, u and -u are
    both valid; the one returned is unspecified.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rows(R)
    v0, v1, v2 = r21 - r12, r02 - r20, r10 - r01  # 2 sin(theta) u
    s = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    th = math.atan2(s, c)
    if c > -0.9:
        k = th / (2.0 * s) if s > 1e-300 else 0.5
        return np.array([k * v0, k * v1, k * v2])
    omc = 1.0 - c
    diag = (r00 - c, r11 - c, r22 - c)
    i = max(range(3), key=diag.__getitem__)
    ui = math.sqrt(max(diag[i], 0.0) / omc)
    sym = ((r00, r01 + r10, r02 + r20), (r01 + r10, r11, r12 + r21), (r02 + r20, r12 + r21, r22))
    u = [sym[i][j] / (2.0 * omc * ui) for j in range(3)]
    u[i] = ui
    if u[0] * v0 + u[1] * v1 + u[2] * v2 < 0.0:
        u = [-x for x in u]
    return np.array([th * u[0], th * u[1], th * u[2]])


def rotation_angle(R) -> float:
    """Angle (radians, in [0, pi]) of a rotation matrix (accurate at small angles and near pi)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rows(R)
    s = 0.5 * math.sqrt((r21 - r12) ** 2 + (r02 - r20) ** 2 + (r10 - r01) ** 2)
    return math.atan2(s, 0.5 * (r00 + r11 + r22 - 1.0))


def angle_between(R1, R2) -> float:
    """Angle (radians, in [0, pi]) of the rotation ``R1 R2^T`` taking R2 onto R1.

    ``acos`` of the trace where it is well conditioned (one C call: trace(R1 R2^T) is the
    elementwise product sum), else the accurate form of ``rotation_angle`` (small angles,
    near pi)."""
    c = 0.5 * (float(np.vdot(R1, R2)) - 1.0)
    if -0.99 < c < 0.9999:  # angles of 0.014 to 3.0 rad: acos to ~1e-14
        return math.acos(c)
    (a0, a1, a2), (a3, a4, a5), (a6, a7, a8) = _rows(R1)
    (b0, b1, b2), (b3, b4, b5), (b6, b7, b8) = _rows(R2)
    # the antisymmetric part of M = R1 R2^T: M_ij = (row i of R1) . (row j of R2)
    m21 = a6 * b3 + a7 * b4 + a8 * b5
    m12 = a3 * b6 + a4 * b7 + a5 * b8
    m02 = a0 * b6 + a1 * b7 + a2 * b8
    m20 = a6 * b0 + a7 * b1 + a8 * b2
    m10 = a3 * b0 + a4 * b1 + a5 * b2
    m01 = a0 * b3 + a1 * b4 + a2 * b5
    s = 0.5 * math.sqrt((m21 - m12) ** 2 + (m02 - m20) ** 2 + (m10 - m01) ** 2)
    return math.atan2(s, c)


def rot_x(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about x."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about y (in a camera optical frame: the vertical, down)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about z (in a body or world frame: the yaw)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """``Rz(rz) Ry(ry) Rx(rx)``: about the fixed x, then y, then z axes (radians); for a body
    frame, roll, pitch, yaw."""
    return rot_z(rz) @ rot_y(ry) @ rot_x(rx)


def make_T(R=None, t=None) -> np.ndarray:
    """4x4 ``T_a_b`` of a rotation ``R_a_b`` (default identity) and translation ``t_a_b`` (default 0)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert_T(T) -> np.ndarray:
    """``T_b_a`` of a rigid ``T_a_b`` (rotation transposed, no general inverse)."""
    T = np.asarray(T, dtype=np.float64)
    R_b_a = T[:3, :3].T
    out = np.eye(4)
    out[:3, :3] = R_b_a
    out[:3, 3] = -R_b_a @ T[:3, 3]
    return out


def planar_pose(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """T_world_base of a base at (x, y, z) heading ``yaw`` about world z."""
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = [x, y, z]
    return T


def wrap_angle(angle: float) -> float:
    """``angle`` (radians) wrapped to [-pi, pi]: ``atan2(sin, cos)``."""
    return math.atan2(math.sin(angle), math.cos(angle))


def yaw_of(T) -> float:
    """Heading (radians) about z of a rotation or pose (3x3 or 4x4): the angle of its x axis
    projected on the xy plane, ``atan2(R[1, 0], R[0, 0])``."""
    T = np.asarray(T)
    return math.atan2(float(T[1, 0]), float(T[0, 0]))


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (w >= 0) of a 3x3 rotation matrix."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a quaternion [x, y, z, w] (normalized here)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
