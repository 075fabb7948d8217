"""Gait scheduler around the walking MPC: step timing, start, stop, swing feet.

Timeline (``T`` = MPC sample, a step lasts ``n_step`` samples): in each step the swing
foot is in the air for the first ``n_ss`` samples and lands; during the remaining
``n_step - n_ss`` samples both feet are on the ground and the ZMP moves to the next
support foot, where it must be at the sample that starts the next step. From standstill
a start phase of ``n_start_ds`` double-support samples moves the ZMP onto the first
support foot; to stop, the last step lands beside the support foot and the ZMP is kept in
the double-support polygon of both feet.

The MPC is re-solved at every sample boundary (every ``T`` s) from its own integrated
LIPM state; between replans the first jerk is applied at the control period ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vmrt.errors import VmrtError
from vmrt.locomotion.lipm import integrate_jerk, zmp_of
from vmrt.locomotion.mpc import (
    DS,
    LEFT,
    RIGHT,
    HorizonPlan,
    MpcParams,
    MpcSolution,
    Step,
    WalkingMpc,
    convex_hull_halfplanes,
    foot_corners,
)
from vmrt.locomotion.qp import DEFAULT_BACKEND
from vmrt.locomotion.swing import SwingFoot
from vmrt.transforms import rot_z, wrap_angle


def clip_command(limits, vx: float, vy: float, wz: float) -> np.ndarray:
    """(vx, vy, wz) clipped to a generator's ``vx_limits``, ``vy_max``, ``wz_max``."""
    return np.array([
        float(np.clip(vx, *limits.vx_limits)),
        float(np.clip(vy, -limits.vy_max, limits.vy_max)),
        float(np.clip(wz, -limits.wz_max, limits.wz_max)),
    ])


@dataclass
class GaitParams:
    """Timing and limits of the gait (s, m, rad)."""

    dt: float = 0.01  # control period
    n_step: int = 4  # samples per step (0.4 s)
    n_ss: int = 3  # samples of single support (swing) per step
    n_start_ds: int = 3  # double-support samples before the first step
    foot_height: float = 0.02
    feet_spacing: float = MpcParams.feet_spacing
    max_dyaw: float = 0.2  # max yaw of a foot relative to the previous one
    stop_after_steps: int = 2  # steps in place with a zero command before standing
    vx_limits: tuple[float, float] = (-0.08, 0.14)
    vy_max: float = 0.08
    wz_max: float = 0.4


@dataclass
class GaitSample:
    """The gait's targets for one control tick, world (odometry) frame of the gait."""

    t: float
    com: np.ndarray  # (3,) CoM position, z = CoM height
    com_vel: np.ndarray  # (3,)
    zmp: np.ndarray  # (2,)
    left: np.ndarray  # (4,) x, y, z, yaw of the left sole frame
    right: np.ndarray  # (4,)
    support: str  # "both", "left" or "right" (foot on the ground alone)
    trunk_yaw: float
    mode: str


def _side_name(side: int) -> str:
    return "left" if side == LEFT else "right"


def mean_angle(a: float, b: float) -> float:
    """The angle halfway from ``a`` to ``b`` the short way round (radians)."""
    return float(a + wrap_angle(b - a) / 2.0)


@dataclass
class MpcGait:
    """Velocity reference -> CoM and feet targets, with the Herdt MPC deciding the footsteps."""

    params: GaitParams = field(default_factory=GaitParams)
    mpc_params: MpcParams = field(default_factory=MpcParams)
    backend: str = DEFAULT_BACKEND

    def __post_init__(self) -> None:
        p = self.params
        if self.mpc_params.T / p.dt - round(self.mpc_params.T / p.dt) > 1e-9:
            raise VmrtError("mpc gait: the MPC sample T must be a multiple of the control dt")
        self.mpc = WalkingMpc(self.mpc_params, self.backend)
        self.ticks_per_sample = round(self.mpc_params.T / p.dt)
        self.cmd = np.zeros(3)
        # callback(side, support (x, y, yaw), planned landing) -> (x, y, yaw) to use for it
        self.on_landing = None
        self.last_solution: MpcSolution | None = None
        self.solve_times: list[float] = []
        self.failed_solves = 0
        self.reset(np.array([0.0, p.feet_spacing / 2, 0.0]), np.array([0.0, -p.feet_spacing / 2, 0.0]))

    # ------------------------------------------------------------------ state
    def reset(self, left: np.ndarray, right: np.ndarray, com_xy: np.ndarray | None = None) -> None:
        """Standing on feet ``left``, ``right`` = (x, y, yaw); CoM at rest above ``com_xy``."""
        self.feet = {LEFT: np.asarray(left, float).copy(), RIGHT: np.asarray(right, float).copy()}
        if com_xy is None:
            com_xy = self._ds_zref()
        self.x_hat = np.array([com_xy[0], 0.0, 0.0])
        self.y_hat = np.array([com_xy[1], 0.0, 0.0])
        self.mode = "stand"
        self.support = RIGHT
        self.k = 0  # samples elapsed in the current step
        self.start_left = 0
        self.tick = 0
        self.t = 0.0
        self.jerk = np.zeros(2)
        self.swing: SwingFoot | None = None
        self.zero_steps = 0
        self.stop_xy: np.ndarray | None = None
        self.history_steps: list[tuple[int, np.ndarray]] = []

    def set_command(self, vx: float, vy: float, wz: float) -> None:
        """Velocity reference of the CoM in the robot frame (m/s, m/s, rad/s), clipped."""
        self.cmd = clip_command(self.params, vx, vy, wz)

    @property
    def heading(self) -> float:
        """Robot heading: mean yaw of both feet (landed poses)."""
        return mean_angle(self.feet[LEFT][2], self.feet[RIGHT][2])

    def _cmd_zero(self) -> bool:
        return bool(np.all(np.abs(self.cmd) < 1e-4))

    # ------------------------------------------------------------- schedule
    def _ds_polygon(self):
        pts = np.vstack([foot_corners(self.mpc_params, f[:2], f[2]) for f in self.feet.values()])
        return convex_hull_halfplanes(pts)

    def _ds_zref(self) -> np.ndarray:
        c = self.mpc_params.zmp_center
        return np.mean([f[:2] + rot_z(f[2])[:2, :2] @ c for f in self.feet.values()], axis=0)

    def _next_yaw(self, prev_yaw: float) -> float:
        """Yaw of a step after a step at ``prev_yaw``: the reference turn of one step period.

        Orientations are fixed before the QP (from the ``wz`` reference) so the ZMP and
        reachability constraints stay linear (Herdt 2010, sec. III-C).
        """
        p = self.params
        a = self.cmd[2] * p.n_step * self.mpc_params.T
        return prev_yaw + float(np.clip(a, -p.max_dyaw, p.max_dyaw))

    def _plan(self) -> HorizonPlan:
        mp, p = self.mpc_params, self.params
        N = mp.N
        sup = self.feet[self.support]
        ss = np.zeros(N, dtype=int)
        n_steps_needed = 1
        if self.mode == "stand":
            ss[:] = DS
        elif self.mode == "start":
            for j in range(1, N + 1):
                ss[j - 1] = DS if j < self.start_left else (j - self.start_left) // p.n_step
        elif self.mode == "walk":
            r = p.n_step - self.k
            for j in range(1, N + 1):
                ss[j - 1] = 0 if j < r else 1 + (j - r) // p.n_step
        elif self.mode == "stop":
            r = p.n_step - self.k
            for j in range(1, N + 1):
                ss[j - 1] = 0 if j < r else DS
            n_steps_needed = 2
        n_steps_needed = max(n_steps_needed, int(ss.max()) + 1)
        steps = [Step(self.support, float(sup[2]), sup[:2].copy())]
        side, yaw = self.support, float(sup[2])
        for i in range(1, n_steps_needed):
            side = -side
            if i == 1 and self.mode == "stop":  # the last step: beside the support foot
                yaw = float(sup[2])
                steps.append(Step(side, yaw, np.asarray(self.stop_xy)))
            elif i == 1 and self.mode == "walk" and self.k >= p.n_ss:  # already landed
                f = self.feet[side]
                yaw = float(f[2])
                steps.append(Step(side, yaw, f[:2].copy()))
            else:  # a free footstep of the QP, its orientation fixed beforehand
                yaw = self._next_yaw(yaw)
                steps.append(Step(side, yaw, None))
        v = np.zeros((N, 2))
        h = self.heading
        for j in range(N):
            v[j] = rot_z(h + self.cmd[2] * (j + 1) * mp.T)[:2, :2] @ self.cmd[:2]
        plan = HorizonPlan(steps, ss, v, step_duration=p.n_step * mp.T)
        if (ss == DS).any():
            if self.mode == "stop":
                side = -self.support
                saved = self.feet[side]
                self.feet[side] = np.array([*self.stop_xy, sup[2]])
                plan.ds_A, plan.ds_b = self._ds_polygon()
                plan.ds_zref = self._ds_zref()
                self.feet[side] = saved
            else:
                plan.ds_A, plan.ds_b = self._ds_polygon()
                plan.ds_zref = self._ds_zref()
        return plan

    def _replan(self) -> None:
        import time

        plan = self._plan()
        t0 = time.perf_counter()
        try:
            sol = self.mpc.solve(self.x_hat, self.y_hat, plan)
        except VmrtError:
            # no feasible QP even with widened boxes: keep the previous plan, shifted
            self.failed_solves += 1
            if self.last_solution is not None and len(self.last_solution.jerk) > 1:
                self.last_solution.jerk = self.last_solution.jerk[1:]
                self.jerk = self.last_solution.jerk[0].copy()
            else:
                self.jerk = np.zeros(2)
            return
        self.solve_times.append(time.perf_counter() - t0)
        self.last_solution = sol
        self.last_plan = plan
        self.jerk = sol.jerk[0].copy()
        if self.swing is not None and len(plan.steps) > 1 and self.k < self.params.n_ss:
            target = np.array([*sol.footsteps[1], plan.steps[1].yaw])
            self.swing.retarget(self.k * self.mpc_params.T + self.tick * self.params.dt, target)

    def _begin_step(self) -> None:
        """A new step starts: the old support foot becomes the swing foot."""
        p = self.params
        self.k = 0
        sw = -self.support
        self.swing = SwingFoot(self.feet[sw].copy(), p.n_ss * self.mpc_params.T, p.foot_height)
        self.swing_side = sw

    def _on_sample_boundary(self) -> None:
        p = self.params
        if self.mode == "start":
            self.start_left -= 1
            if self.start_left <= 0:
                self.mode = "walk"
                self.support = self.first_support
                self._begin_step()
            return
        if self.mode not in ("walk", "stop"):
            if not self._cmd_zero():
                self._start()
            return
        self.k += 1
        if self.k == p.n_ss and self.swing is not None:
            landed = self.swing.target.copy()
            if self.on_landing is not None:
                # re-anchor: where the foot really landed, relative to the support foot
                meas = self.on_landing(self.swing_side, self.feet[self.support].copy(), landed.copy())
                if meas is not None:
                    landed = np.asarray(meas, float)
            self.feet[self.swing_side] = landed
            self.swing.target = landed.copy()
            self.history_steps.append((self.swing_side, self.swing.target.copy()))
            self.swing = None
        if self.k < p.n_step:
            return
        # step boundary: support changes
        if self.mode == "stop":
            self.mode = "stand"
            self.k = 0
            return
        self.support = -self.support
        self._begin_step()
        if self._cmd_zero():
            self.zero_steps += 1
        else:
            self.zero_steps = 0
        if self.zero_steps >= p.stop_after_steps:
            self.mode = "stop"
            sup = self.feet[self.support]
            self.stop_xy = sup[:2] + rot_z(sup[2])[:2, :2] @ np.array([0.0, -self.support * p.feet_spacing])

    def _start(self) -> None:
        self.mode = "start"
        self.start_left = self.params.n_start_ds
        _vx, vy, wz = self.cmd
        first_swing = LEFT if (vy > 1e-4 or (abs(vy) <= 1e-4 and wz >= 0)) else RIGHT
        self.first_support = -first_swing
        self.support = self.first_support
        self.zero_steps = 0

    # ------------------------------------------------------------------ tick
    def step(self) -> GaitSample:
        """Advance one control period ``dt``; returns the targets at the end of it."""
        p = self.params
        if self.tick == 0:
            if self.mode == "stand" and not self._cmd_zero():
                self._start()
            self._replan()
        self.x_hat = integrate_jerk(self.x_hat, self.jerk[0], p.dt)
        self.y_hat = integrate_jerk(self.y_hat, self.jerk[1], p.dt)
        self.tick += 1
        self.t += p.dt
        boundary = self.tick == self.ticks_per_sample
        out = self.sample()
        if boundary:
            self.tick = 0
            self._on_sample_boundary()
        return out

    def sample(self) -> GaitSample:
        """Current targets (after the last integration)."""
        p, mp = self.params, self.mpc_params
        feet = {}
        for side in (LEFT, RIGHT):
            f = self.feet[side]
            feet[side] = np.array([f[0], f[1], 0.0, f[2]])
        support = "both"
        if self.swing is not None and self.mode in ("walk", "stop"):
            tau = self.k * mp.T + self.tick * p.dt
            if tau < self.swing.duration - 1e-9:
                pos, yaw = self.swing.pose(tau)
                feet[self.swing_side] = np.array([*pos, yaw])
                support = _side_name(self.support)
            else:
                tgt = self.swing.target
                feet[self.swing_side] = np.array([tgt[0], tgt[1], 0.0, tgt[2]])
        zmp = np.array([zmp_of(self.x_hat, mp.com_height, mp.gravity), zmp_of(self.y_hat, mp.com_height, mp.gravity)])
        trunk_yaw = mean_angle(feet[LEFT][3], feet[RIGHT][3])
        return GaitSample(
            t=self.t,
            com=np.array([self.x_hat[0], self.y_hat[0], mp.com_height]),
            com_vel=np.array([self.x_hat[1], self.y_hat[1], 0.0]),
            zmp=zmp,
            left=feet[LEFT],
            right=feet[RIGHT],
            support=support,
            trunk_yaw=trunk_yaw,
            mode=self.mode,
        )
