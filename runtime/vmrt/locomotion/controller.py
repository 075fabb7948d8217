"""The walking controller: one call per control tick (10 ms).

``WalkingController.step(v_ref, measured)`` takes the CoM velocity reference
(vx, vy, wz; robot frame; paper eq. 4) and the measured robot state, advances the
pattern generator one tick, and returns joint position targets from the whole-body IK.

Closed loop with the measured state (``MeasuredState``):

- re-anchoring (``reanchor``, needs the joints): when a swing foot lands, the gait takes
  its measured pose relative to the support foot (forward kinematics of the measured
  joints) instead of the planned one, so the next footsteps and the double-support
  polygon start from where the feet really are (PlaCo's ``set_T_world_support`` idea);
- velocity feedback (``velocity_gain``, needs the trunk pose): the reference given to
  the gait is corrected by the integral of (reference - measured velocity), the measured
  velocity being the trunk displacement over one gait cycle;
- gravity feed-forward (``gravity_ff``): the position servos sag by tau/kp under load;
  a part of the static gravity torque over kp is added to the targets.

A DCM correction of the CoM target (nao-model-facts.md) was tried and dropped: with
gain -0.5 it turned the straight walk by 0.4 rad in 10 s and made it shorter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vmrt.locomotion.gait import GaitParams, GaitSample
from vmrt.locomotion.ik import WholeBodyIK
from vmrt.locomotion.mpc import MpcParams
from vmrt.transforms import wrap_angle, yaw_of


class Gait(Protocol):
    """A pattern generator ticked at the control period (MpcGait, PlacoGait)."""

    def reset(self, left: np.ndarray, right: np.ndarray, com_xy: np.ndarray | None = None) -> None: ...
    def set_command(self, vx: float, vy: float, wz: float) -> None: ...
    def step(self) -> GaitSample: ...


@dataclass
class MeasuredState:
    """Measured robot state: joint angles (rad) and the trunk pose in the world (4x4)."""

    q: dict[str, float]
    T_world_trunk: np.ndarray | None = None
    t: float = 0.0


@dataclass
class ControllerParams:
    """Controller settings (s, m)."""

    dt: float = GaitParams.dt
    com_height: float = MpcParams.com_height  # the LIPM height of the gaits
    height_ramp: float = 0.5  # s to go from the standing CoM height to com_height
    reanchor: bool = True  # landed footsteps re-anchored on the measured feet
    reanchor_xy: float = 1.0  # fraction of the measured position error taken (0..1)
    reanchor_yaw: float = 1.0  # fraction of the measured yaw error taken (0..1)
    velocity_gain: float = 0.0  # 1/s, integral feedback of the measured (trunk) velocity
    velocity_window: float = 0.8  # s, measured velocity over one gait cycle (cancels sway)
    velocity_settle: float = 1.5  # s of steady reference before integrating
    velocity_int_limits: tuple[float, float, float] = (0.03, 0.03, 0.1)
    gravity_ff: float = 0.5  # fraction of tau_gravity / servo_kp added to the targets (servo sag)
    servo_kp: float = 150.0  # N m / rad of the position servos (the model's actuators)


@dataclass
class WalkingController:
    """Velocity reference + measured state -> joint targets, every ``dt``."""

    gait: Gait
    ik: WholeBodyIK
    params: ControllerParams = field(default_factory=ControllerParams)

    urdf: str = ""

    def __post_init__(self) -> None:
        self._est = None  # placo model of the measured joints, built on the first measurement
        if hasattr(self.gait, "on_landing"):
            self.gait.on_landing = self._measured_landing
        self.reset()

    def reset(self) -> None:
        """Standing posture; the gait starts from the IK's feet and CoM."""
        self.ik.reset()
        left, right = self.ik.feet_xy_yaw()
        c0 = self.ik.com()
        self.gait.reset(left, right, com_xy=c0[:2])
        self._z0 = float(c0[2])
        self.t = 0.0
        self._measured_ok = False
        self._poses: list[np.ndarray] = []
        self._v_int = np.zeros(3)
        self._last_ref: np.ndarray | None = None
        self._steady_since = 0.0

    def _update_estimator(self, m: MeasuredState) -> None:
        """Forward kinematics of the measured joints (feet and CoM relative to each other)."""
        if self._est is None:
            import placo

            self._est = placo.HumanoidRobot(str(self.urdf))
        for k, v in m.q.items():
            self._est.set_joint(k, v)
        self._est.update_kinematics()
        self._measured_ok = True

    def _measured_landing(self, side: int, support_xyyaw: np.ndarray, planned: np.ndarray | None = None):
        """Landed foot (x, y, yaw) in the gait frame: measured relative pose to the support,
        blended with the planned landing by ``reanchor_xy`` / ``reanchor_yaw``."""
        if not self._measured_ok or not self.params.reanchor:
            return None
        sup, sw = ("right_foot", "left_foot") if side > 0 else ("left_foot", "right_foot")
        T_sup_sw = self._est.get_T_a_b(sup, sw)
        x, y, yaw = support_xyyaw
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = T_sup_sw[0, 3], T_sup_sw[1, 3]
        dyaw = yaw_of(T_sup_sw)
        meas = np.array([x + c * dx - s * dy, y + s * dx + c * dy, yaw + dyaw])
        if planned is None:
            return meas
        p = self.params
        e = meas - planned
        e[2] = wrap_angle(e[2])
        return planned + np.array([p.reanchor_xy, p.reanchor_xy, p.reanchor_yaw]) * e

    def _velocity_feedback(self, v_ref: np.ndarray, m: MeasuredState | None) -> np.ndarray:
        """Command = reference + integral of (reference - measured trunk velocity).

        The measured velocity is the trunk displacement over one gait cycle
        (``velocity_window``), expressed in the mid-window heading, so the sway cancels. The
        integral only runs once the reference has been steady for ``settle`` s and the gait
        walks (no wind-up while accelerating or standing); a zero reference resets it.
        """
        p = self.params
        if p.velocity_gain == 0.0 or m is None or m.T_world_trunk is None:
            return v_ref
        T = m.T_world_trunk
        pose = np.array([T[0, 3], T[1, 3], yaw_of(T)])
        self._poses.append(pose)
        n = round(p.velocity_window / p.dt)
        if len(self._poses) > n:
            self._poses.pop(0)
        if self._last_ref is None or np.any(np.abs(v_ref - self._last_ref) > 1e-3):
            self._steady_since = self.t
        self._last_ref = v_ref.copy()
        moving = bool(np.any(np.abs(v_ref) > 1e-4))
        walking = getattr(self.gait, "mode", "walk") == "walk"
        steady = self.t - self._steady_since >= p.velocity_settle
        if moving and walking and steady and len(self._poses) == n:
            a, b = self._poses[0], self._poses[-1]
            dt = (n - 1) * p.dt
            dyaw = wrap_angle(b[2] - a[2])
            yaw_mid = a[2] + dyaw / 2
            c, s = np.cos(yaw_mid), np.sin(yaw_mid)
            d = (b[:2] - a[:2]) / dt
            v_meas = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], dyaw / dt])
            self._v_int += p.velocity_gain * p.dt * (v_ref - v_meas)
            lim = np.asarray(p.velocity_int_limits)
            self._v_int = np.clip(self._v_int, -lim, lim)
        elif not moving:
            self._v_int[:] = 0.0  # a zero reference means stop: exactly zero to the gait
        return v_ref + self._v_int

    def step(self, v_ref: tuple[float, float, float], measured: MeasuredState | None = None) -> dict[str, float]:
        """One control tick: joint targets (name -> rad)."""
        p = self.params
        if measured is not None and self.urdf:
            self._update_estimator(measured)
        v_cmd = self._velocity_feedback(np.asarray(v_ref, float), measured)
        self.gait.set_command(*v_cmd)
        s = self.gait.step()
        self.t += p.dt
        com = s.com.copy()
        a = min(self.t / p.height_ramp, 1.0) if p.height_ramp > 0 else 1.0
        com[2] = (1 - a) * self._z0 + a * p.com_height
        q = self.ik.solve(s.left, s.right, com, s.trunk_yaw)
        if p.gravity_ff > 0.0:
            q = self._gravity_feedforward(q, s)
        return q

    def _gravity_feedforward(self, q: dict[str, float], s: GaitSample) -> dict[str, float]:
        """Position servos sag under load by tau / kp: add (a fraction ``gravity_ff`` of) the
        static gravity torques of the commanded posture (support foot fixed; in double
        support a blend of both feet by where the CoM is between them) over the servo
        stiffness. The full amount tracked the plan best but fell in 2 of 10 random
        sequences; half removes most of the sag (forward walking 85% -> 98% open loop)."""
        robot = self.ik.robot
        if s.support == "both":
            a, b = s.left[:2], s.right[:2]
            ab = a - b
            w_left = float(np.clip(np.dot(s.com[:2] - b, ab) / max(np.dot(ab, ab), 1e-9), 0.0, 1.0))
        else:
            w_left = 1.0 if s.support == "left" else 0.0
        tau = {n: 0.0 for n in q}
        for frame, w in (("left_foot", w_left), ("right_foot", 1.0 - w_left)):
            if w <= 1e-6:
                continue
            for n, v in robot.static_gravity_compensation_torques_dict(frame).items():
                tau[n] += w * v
        # one motor for both HipYawPitch joints (MuJoCo: left actuated, right by equality)
        tau["LHipYawPitch"] += tau["RHipYawPitch"]
        tau["RHipYawPitch"] = tau["LHipYawPitch"]
        k = self.params.gravity_ff / self.params.servo_kp
        return {n: v + k * tau[n] for n, v in q.items()}
