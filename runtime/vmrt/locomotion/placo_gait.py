"""The alternative pattern generator: PlaCo's own walk (footstep planner + LIPM).

PlaCo's ``FootstepsPlannerRepetitive`` turns the velocity reference into a short plan of
``n_steps`` repeated steps (dx, dy, dtheta per step = velocity x step period), and
``WalkPatternGenerator`` plans the CoM (LIPM, ZMP in the supports) and the swing feet over
those supports. The plan is replanned every ``replan_period`` s when PlaCo allows it
(``can_replan_supports``). With a zero reference the robot steps in place until the plan
ends with its final double support, then stands; a non-zero reference plans a new start.

Settings are the ones measured to walk this Nao model (nao-model-facts.md): single
support 0.35 s, double support ratio 0.1, start/end ratio 1.5, CoM height 0.26, foot
height 0.02, feet spacing 0.12, foot 0.14 x 0.07, ZMP margin 0.01, 4-step plan.
The targets are sampled into :class:`GaitSample`, so the same whole-body IK tracks them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vmrt.locomotion.gait import GaitParams, GaitSample, clip_command, mean_angle
from vmrt.locomotion.mpc import MpcParams
from vmrt.transforms import planar_pose, yaw_of


@dataclass
class PlacoGaitParams:
    """PlaCo walk settings (s, m, rad)."""

    dt: float = GaitParams.dt
    single_support_duration: float = 0.35
    single_support_timesteps: int = 10
    double_support_ratio: float = 0.1
    startend_double_support_ratio: float = 1.5
    planned_timesteps: int = 48
    com_height: float = MpcParams.com_height
    foot_height: float = GaitParams.foot_height
    feet_spacing: float = MpcParams.feet_spacing
    trunk_pitch: float = 0.0
    foot_length: float = 0.14
    foot_width: float = 0.07
    zmp_margin: float = 0.01
    max_dx_forward: float = 0.08
    max_dx_backward: float = 0.03
    max_dy: float = 0.05
    max_dtheta: float = 0.35
    n_steps: int = 4
    replan_period: float = 0.1
    stop_after: float = 0.8  # s of zero reference before letting the plan run out
    vx_limits: tuple[float, float] = (-0.05, 0.2)
    vy_max: float = 0.1
    wz_max: float = 0.5


def _xyzyaw(T: np.ndarray) -> np.ndarray:
    return np.array([T[0, 3], T[1, 3], T[2, 3], yaw_of(T)])


@dataclass
class PlacoGait:
    """Velocity reference -> CoM and feet targets from PlaCo's walk pattern generator."""

    urdf: str
    params: PlacoGaitParams = field(default_factory=PlacoGaitParams)

    def __post_init__(self) -> None:
        import placo

        self.placo = placo
        p = self.params
        self.robot = placo.HumanoidRobot(self.urdf)
        hp = placo.HumanoidParameters()
        hp.single_support_duration = p.single_support_duration
        hp.single_support_timesteps = p.single_support_timesteps
        hp.double_support_ratio = p.double_support_ratio
        hp.startend_double_support_ratio = p.startend_double_support_ratio
        hp.planned_timesteps = p.planned_timesteps
        hp.walk_com_height = p.com_height
        hp.walk_foot_height = p.foot_height
        hp.walk_trunk_pitch = p.trunk_pitch
        hp.feet_spacing = p.feet_spacing
        hp.foot_length = p.foot_length
        hp.foot_width = p.foot_width
        hp.zmp_margin = p.zmp_margin
        hp.walk_max_dx_forward = p.max_dx_forward
        hp.walk_max_dx_backward = p.max_dx_backward
        hp.walk_max_dy = p.max_dy
        hp.walk_max_dtheta = p.max_dtheta
        self.hp = hp
        self.walk = placo.WalkPatternGenerator(self.robot, hp)
        self.planner = placo.FootstepsPlannerRepetitive(hp)
        self.cmd = np.zeros(3)
        self.solve_times: list[float] = []
        self.reset(np.array([0.0, p.feet_spacing / 2, 0.0]), np.array([0.0, -p.feet_spacing / 2, 0.0]))

    @property
    def step_period(self) -> float:
        """Duration of one step (single + double support), s."""
        return self.hp.single_support_duration + self.hp.double_support_duration()

    def reset(self, left: np.ndarray, right: np.ndarray, com_xy: np.ndarray | None = None) -> None:
        """Standing on ``left``, ``right`` = (x, y, yaw); CoM above ``com_xy``."""
        self.left = planar_pose(*left)
        self.right = planar_pose(*right)
        mid = (self.left[:3, 3] + self.right[:3, 3]) / 2
        self.com_stand = np.array([*(com_xy if com_xy is not None else mid[:2]), self.params.com_height])
        self.trajectory = None
        self.t = 0.0
        self.last_replan = 0.0
        self.zero_time = 0.0
        self.mode = "stand"

    def set_command(self, vx: float, vy: float, wz: float) -> None:
        """Velocity reference (m/s, m/s, rad/s, robot frame), clipped to the limits."""
        self.cmd = clip_command(self.params, vx, vy, wz)

    def _configure_planner(self) -> None:
        T = self.step_period
        self.planner.configure(self.cmd[0] * T, self.cmd[1] * T, self.cmd[2] * T, self.params.n_steps)

    def _start(self) -> None:
        import time

        placo = self.placo
        self._configure_planner()
        swing_left = self.cmd[1] > 0 or (self.cmd[1] == 0 and self.cmd[2] >= 0)
        # PlaCo's planner takes the first support foot: the one opposite the first swing
        side = placo.HumanoidRobot_Side.right if swing_left else placo.HumanoidRobot_Side.left
        t0 = time.perf_counter()
        footsteps = self.planner.plan(side, self.left, self.right)
        supports = placo.FootstepsPlanner.make_supports(footsteps, self.t, True, self.hp.has_double_support(), True)
        self.trajectory = self.walk.plan(supports, self.com_stand, self.t)
        self.solve_times.append(time.perf_counter() - t0)
        self.last_replan = self.t
        self.mode = "walk"

    def step(self) -> GaitSample:
        """Advance one control period and sample the trajectory."""
        import time

        p = self.params
        self.t += p.dt
        moving = bool(np.any(np.abs(self.cmd) > 1e-4))
        self.zero_time = 0.0 if moving else self.zero_time + p.dt
        tr = self.trajectory
        if tr is None or self.t > tr.t_end:
            if tr is not None:
                self._hold_end()
            if moving:
                self._start()
            tr = self.trajectory
        elif (self.t - self.last_replan >= p.replan_period - 1e-9 and self.zero_time < p.stop_after
              and self.walk.can_replan_supports(tr, self.t)):
            t0 = time.perf_counter()
            self._configure_planner()
            supports = self.walk.replan_supports(self.planner, tr, self.t, self.last_replan)
            self.trajectory = self.walk.replan(supports, tr, self.t)
            self.solve_times.append(time.perf_counter() - t0)
            self.last_replan = self.t
            tr = self.trajectory
        if tr is None or self.t > tr.t_end:
            self.mode = "stand"
            return self._sample_static()
        self.mode = "walk"
        t = self.t
        com = np.array(tr.get_p_world_CoM(t))
        com_vel = np.array(tr.get_v_world_CoM(t))
        left = _xyzyaw(tr.get_T_world_left(t))
        right = _xyzyaw(tr.get_T_world_right(t))
        support = "both" if tr.support_is_both(t) else str(tr.support_side(t))
        support = "left" if support.endswith("left") else ("right" if support.endswith("right") else "both")
        R = tr.get_R_world_trunk(t)
        zmp = np.array(tr.get_p_world_ZMP(t, 0.0))[:2] if hasattr(tr, "get_p_world_ZMP") else com[:2]
        return GaitSample(t, com, com_vel, zmp, left, right, support, yaw_of(R), self.mode)

    def _hold_end(self) -> None:
        tr = self.trajectory
        te = tr.t_end
        self.left = np.array(tr.get_T_world_left(te))
        self.right = np.array(tr.get_T_world_right(te))
        self.left[2, 3] = self.right[2, 3] = 0.0
        self.com_stand = np.array(tr.get_p_world_CoM(te))
        self.trajectory = None

    def _sample_static(self) -> GaitSample:
        left, right = _xyzyaw(self.left), _xyzyaw(self.right)
        return GaitSample(self.t, self.com_stand.copy(), np.zeros(3), self.com_stand[:2].copy(),
                          left, right, "both", mean_angle(left[3], right[3]), "stand")
