"""From the camera twist to the CoM velocity reference, eq. (3)-(4), and its saturation.

Frames
------
* camera: the top camera's OPTICAL frame (z forward, x right, y down), the frame of
  vmrt.vision and of nu_c. It is the URDF's camera link (x forward, y left, z up, pitched
  1.2 deg down on the Nao) rotated by rpy (-pi/2, 0, -pi/2) (nao-model-facts.md), i.e.
  ``vmrt.transforms.R_BODY_OPTICAL``; the URDF's ``CameraTop_optical_frame`` is the same frame.
* torso: the URDF's root link. The camera-to-torso transform depends on HeadYaw and
  HeadPitch and is computed by forward kinematics (pinocchio) at the CURRENT head angles,
  so the paper's constant ^rT_c (head fixed) becomes a per-frame one.
* robot (the CoM frame of eq. 3-4): x forward, y left, z up, origin on the ground under
  the torso (``torso_height`` below it), axes those of the torso (the torso is taken as
  upright). (vx, vy, wz) are what a walking pattern generator takes.

Eq. (3): nu_r = ^rT_c nu_c with the 6x6 twist transform of T_robot_camera = (R, p):
    v_r = R v_c + p x (R omega_c),   omega_r = R omega_c.
Eq. (4): x_dot_r = (v_r[0], v_r[1], omega_r[2]) = (vx, vy, wz).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from vmrt.errors import VmrtError
from vmrt.transforms import R_BODY_OPTICAL, invert_T, skew

TORSO_HEIGHT = 0.317  # m, torso origin above the soles in the model's standing posture
LIMITS = (0.1, 0.05, 0.3)  # |vx| m/s, |vy| m/s, |wz| rad/s for a Nao walking pattern generator
PLANAR = (0, 1, 5)  # rows of (vx, vy, wz) in a twist (v, omega), eq. (4)
SELECT = np.eye(6)[list(PLANAR)]  # the 3x6 selection matrix of eq. (4)


def twist_transform(T_a_b: np.ndarray) -> np.ndarray:
    """The 6x6 ^aT_b taking a twist (v, omega) of a body expressed at b into a: [[R, [p]x R], [0, R]]."""
    T_a_b = np.asarray(T_a_b, dtype=float)
    R, p = T_a_b[:3, :3], T_a_b[:3, 3]
    X = np.zeros((6, 6))
    X[:3, :3] = R
    X[:3, 3:] = skew(p) @ R
    X[3:, 3:] = R
    return X


def saturate(v: np.ndarray, limits=LIMITS) -> np.ndarray:
    """Scale the whole vector so every |v_i| <= limits_i, keeping its direction.

    Raises VmrtError on a non-finite input or a limit that is not > 0.
    """
    v = np.asarray(v, dtype=float)
    lim = np.asarray(limits, dtype=float)
    if v.shape != lim.shape:
        raise VmrtError(f"saturate: {v.shape} velocity against {lim.shape} limits")
    if not np.all(np.isfinite(v)):
        raise VmrtError(f"saturate: non-finite velocity {v.tolist()}")
    if not np.all(lim > 0):
        raise VmrtError(f"saturate: limits must be > 0, got {lim.tolist()}")
    ratio = float(np.max(np.abs(v) / lim))
    return v / ratio if ratio > 1.0 else v.copy()


def _check_head(head_angles) -> tuple[float, float]:
    a = np.asarray(head_angles, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise VmrtError(f"servoing: head_angles must be two finite angles (yaw, pitch) in rad, got {head_angles!r}")
    return float(a[0]), float(a[1])


class CameraMount:
    """The camera on the head: T_robot_camera at given head angles, eq. (3)-(4), the planar Jacobian.

    urdf: path of the robot's URDF (the plugin passes ``vmrt_sim.model.NAO_URDF``).
    base_frame, camera_frame: URDF frames of the torso and of the camera LINK (x forward).
    head_joints: the (yaw, pitch) joint names; ``head_angles`` arguments follow this order.
    torso_height: m from the robot frame's origin (the ground) up to the torso origin.
    R_link_optical: the optical frame in the camera link's frame (rpy (-pi/2, 0, -pi/2)).
    """

    def __init__(
        self,
        urdf: str | Path,
        *,
        base_frame: str = "torso",
        camera_frame: str = "CameraTop_frame",
        head_joints: tuple[str, str] = ("HeadYaw", "HeadPitch"),
        torso_height: float = TORSO_HEIGHT,
        R_link_optical: np.ndarray = R_BODY_OPTICAL,
    ) -> None:
        path = Path(urdf)
        if not path.is_file():
            raise VmrtError(f"CameraMount: no URDF at {path}")
        try:
            self.model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError on a bad file
            raise VmrtError(f"CameraMount: cannot load URDF {path}: {exc}") from None
        self._data = self.model.createData()
        for f in (base_frame, camera_frame):
            if not self.model.existFrame(f):
                raise VmrtError(f"CameraMount: {path.name} has no frame {f!r}")
        self._q_idx = []
        for j in head_joints:
            if not self.model.existJointName(j):
                raise VmrtError(f"CameraMount: {path.name} has no joint {j!r}")
            joint = self.model.joints[self.model.getJointId(j)]
            if joint.nq != 1:
                raise VmrtError(f"CameraMount: joint {j!r} of {path.name} is not a 1-DOF joint")
            self._q_idx.append(joint.idx_q)
        self._base = self.model.getFrameId(base_frame)
        self._camera = self.model.getFrameId(camera_frame)
        self.torso_height = float(torso_height)
        self.R_link_optical = np.array(R_link_optical, dtype=float).reshape(3, 3)
        self.frames = (base_frame, camera_frame)
        self.head_joints = tuple(head_joints)
        self._cache: tuple[tuple[float, float], np.ndarray] | None = None

    def T_robot_camera(self, head_angles) -> np.ndarray:
        """4x4 pose of the optical frame in the robot frame at head angles (yaw, pitch), rad."""
        key = _check_head(head_angles)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1].copy()
        q = pin.neutral(self.model)
        q[self._q_idx[0]], q[self._q_idx[1]] = key
        pin.framesForwardKinematics(self.model, self._data, q)
        T_torso_link = self._data.oMf[self._base].actInv(self._data.oMf[self._camera])
        T = np.eye(4)
        T[:3, :3] = T_torso_link.rotation @ self.R_link_optical  # optical = link rotated by rpy (-pi/2, 0, -pi/2)
        T[:3, 3] = T_torso_link.translation + (0.0, 0.0, self.torso_height)  # robot origin under the torso
        self._cache = (key, T)
        return T.copy()

    def twist_to_robot(self, nu_c: np.ndarray, head_angles) -> np.ndarray:
        """nu_r = ^rT_c nu_c, eq. (3): (6,) twist of the robot frame from the camera's."""
        nu_c = np.asarray(nu_c, dtype=float).reshape(6)
        return twist_transform(self.T_robot_camera(head_angles)) @ nu_c  # eq. (3)

    def com_velocity(self, nu_c: np.ndarray, head_angles) -> np.ndarray:
        """(vx, vy, wz) = S ^rT_c nu_c, eq. (3)-(4), not saturated."""
        return SELECT @ self.twist_to_robot(nu_c, head_angles)  # eq. (4)

    def planar_jacobian(self, head_angles) -> np.ndarray:
        """(6, 3) J with nu_c = J (vx, vy, wz): the camera twist the robot's planar motion gives."""
        X_c_r = twist_transform(invert_T(self.T_robot_camera(head_angles)))  # ^cT_r = (^rT_c)^-1
        return X_c_r[:, list(PLANAR)]
