"""Whole-body inverse kinematics with PlaCo, with priorities.

Tasks (PlaCo ``KinematicsSolver``; "hard" = equality constraint of the QP, "soft" =
weighted in the cost, so hard tasks have priority over soft ones):

| task | priority | what |
|---|---|---|
| left / right foot | hard | 6-D pose of the sole frames ``left_foot`` / ``right_foot`` |
| CoM | hard | CoM position (world) |
| HipYawPitch | hard | ``RHipYawPitch = LHipYawPitch`` (one motor on the Nao; a gear task) |
| trunk orientation | soft (1.0) | trunk roll/pitch 0 (or given), yaw between the feet |
| posture | soft (1e-3) | the standing posture (arms, head, and a tie-breaker) |

The floating base is a free variable: the joint solution depends only on where feet, CoM
and trunk are relative to each other, so the gait can work in its own odometry frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vmrt.errors import VmrtError
from vmrt.transforms import planar_pose, rot_xyz, yaw_of


@dataclass
class IkParams:
    """Weights of the soft tasks and the solver step."""

    trunk_weight: float = 1.0
    posture_weight: float = 1e-3
    trunk_pitch: float = 0.0
    dt: float = 0.01


class WholeBodyIK:
    """PlaCo kinematics of the robot description, feet + CoM hard, trunk + posture soft."""

    def __init__(self, urdf: str | Path, posture: dict[str, float], params: IkParams | None = None):
        import placo

        urdf = Path(urdf)
        if not urdf.is_file():
            raise VmrtError(f"whole-body ik: robot description {urdf} not found")
        self.params = params or IkParams()
        self.robot = placo.HumanoidRobot(str(urdf))
        names = list(self.robot.joint_names())
        missing = [n for n in posture if n not in names]
        if missing:
            raise VmrtError(f"whole-body ik: posture joints {missing} not in {urdf.name}")
        self.joint_names = names
        self.posture = dict(posture)
        self._set_posture_on_floor()
        s = placo.KinematicsSolver(self.robot)
        s.mask_fbase(False)
        s.enable_joint_limits(True)
        s.dt = self.params.dt
        self.solver = s
        self.left_task = s.add_frame_task("left_foot", self.robot.get_T_world_frame("left_foot"))
        self.left_task.configure("left_foot", "hard", 1.0)
        self.right_task = s.add_frame_task("right_foot", self.robot.get_T_world_frame("right_foot"))
        self.right_task.configure("right_foot", "hard", 1.0)
        self.com_task = s.add_com_task(self.robot.com_world())
        self.com_task.configure("com", "hard", 1.0)
        self.gear_task = s.add_gear_task()
        self.gear_task.set_gear("RHipYawPitch", "LHipYawPitch", 1.0)
        self.gear_task.configure("hip_yaw_pitch", "hard", 1.0)
        self.trunk_task = s.add_orientation_task("trunk", np.eye(3))
        self.trunk_task.configure("trunk", "soft", self.params.trunk_weight)
        self.posture_task = s.add_joints_task()
        self.posture_task.set_joints(self.posture)
        self.posture_task.configure("posture", "soft", self.params.posture_weight)

    def _set_posture_on_floor(self) -> None:
        for k, v in self.posture.items():
            self.robot.set_joint(k, v)
        self.robot.update_kinematics()
        T_l = self.robot.get_T_world_frame("left_foot")
        T_r = self.robot.get_T_world_frame("right_foot")
        mid = (T_l[:3, 3] + T_r[:3, 3]) / 2
        T_world_left = planar_pose(0.0, T_l[1, 3] - mid[1], 0.0)
        self.robot.set_T_world_frame("left_foot", T_world_left)
        self.robot.update_kinematics()

    def reset(self) -> None:
        """Back to the standing posture, feet on the floor around the origin."""
        self._set_posture_on_floor()

    def feet_xy_yaw(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (x, y, yaw) of the left and right sole frames in the IK world."""
        out = []
        for f in ("left_foot", "right_foot"):
            T = self.robot.get_T_world_frame(f)
            out.append(np.array([T[0, 3], T[1, 3], yaw_of(T)]))
        return out[0], out[1]

    def com(self) -> np.ndarray:
        """CoM (3,) in the IK world."""
        return np.array(self.robot.com_world())

    def solve(self, left: np.ndarray, right: np.ndarray, com: np.ndarray, trunk_yaw: float,
              iterations: int = 1) -> dict[str, float]:
        """Joint angles for soles ``left``/``right`` = (x, y, z, yaw), CoM (3,), trunk yaw."""
        (xl, yl, zl, yaw_l), (xr, yr, zr, yaw_r) = left, right
        self.left_task.T_world_frame = planar_pose(xl, yl, yaw_l, zl)
        self.right_task.T_world_frame = planar_pose(xr, yr, yaw_r, zr)
        self.com_task.target_world = np.asarray(com, float)
        self.trunk_task.R_world_frame = rot_xyz(0.0, self.params.trunk_pitch, trunk_yaw)
        for _ in range(iterations):
            self.solver.solve(True)
            self.robot.update_kinematics()
        return {n: float(self.robot.get_joint(n)) for n in self.joint_names}
