"""A MuJoCo loop for a walking controller (tests, benchmarks), no Zenoh, no sim node.

``MujocoWalk(controller)`` with, for example, the walking plugins' controller on this Nao:
``vmrt_plugins.walking_mpc.make_controller(MpcWalkingParams())``.

Loads the Nao scene (``vmrt_sim.model.SCENE_MJCF``) with mujoco directly, starts from the ``home``
keyframe, and every control period (10 ms) feeds the measured joints and trunk pose to a
:class:`WalkingController` and applies its joint targets to the position servos, stepping
physics at the model's 2 ms timestep.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vmrt.locomotion.controller import MeasuredState, WalkingController
from vmrt.transforms import yaw_of


@dataclass
class WalkLog:
    """What happened in a run: times (s), trunk poses (x, y, yaw), fall time or None."""

    t: list[float] = field(default_factory=list)
    pose: list[np.ndarray] = field(default_factory=list)
    fell_at: float | None = None
    tick_s: list[float] = field(default_factory=list)  # wall time of each controller tick

    @property
    def poses(self) -> np.ndarray:
        return np.array(self.pose)


class MujocoWalk:
    """The Nao scene in MuJoCo driven by a WalkingController."""

    def __init__(self, controller: WalkingController):
        import mujoco

        from vmrt_sim.model import SCENE_MJCF

        self.mj = mujoco
        self.model = mujoco.MjModel.from_xml_path(str(SCENE_MJCF))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.trunk = m.body("torso").id
        self.act_names = [m.actuator(i).name for i in range(m.nu)]
        self.joints = [(m.joint(i).name, int(m.joint(i).qposadr[0])) for i in range(m.njnt)
                       if m.joint(i).type == mujoco.mjtJoint.mjJNT_HINGE]
        self.controller = controller
        self.substeps = round(controller.params.dt / m.opt.timestep)
        self.reset()

    def reset(self) -> None:
        """Home keyframe, controller reset."""
        self.mj.mj_resetDataKeyframe(self.model, self.data, 0)
        self.mj.mj_forward(self.model, self.data)
        self.controller.reset()

    def T_world_trunk(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.trunk].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.trunk]
        return T

    def measured(self) -> MeasuredState:
        q = {n: float(self.data.qpos[a]) for n, a in self.joints}
        return MeasuredState(q, self.T_world_trunk(), float(self.data.time))

    def fallen(self) -> bool:
        """Trunk tilted more than 40 degrees or lower than 0.2 m."""
        T = self.T_world_trunk()
        return bool(T[2, 2] < np.cos(np.radians(40)) or T[2, 3] < 0.2)

    def run(self, command: Callable[[float], tuple[float, float, float]], duration: float,
            log_every: int = 10) -> WalkLog:
        """Walk ``duration`` s with ``command(t) -> (vx, vy, wz)``; stops early on a fall."""
        log = WalkLog()
        d = self.data
        ticks = round(duration / self.controller.params.dt)
        for k in range(ticks):
            t = k * self.controller.params.dt
            w0 = time.perf_counter()
            q = self.controller.step(command(t), self.measured())
            log.tick_s.append(time.perf_counter() - w0)
            d.ctrl[:] = [q[n] for n in self.act_names]
            for _ in range(self.substeps):
                self.mj.mj_step(self.model, d)
            if k % log_every == 0 or k == ticks - 1:
                T = self.T_world_trunk()
                log.t.append(float(d.time))
                log.pose.append(np.array([T[0, 3], T[1, 3], yaw_of(T)]))
            if self.fallen():
                log.fell_at = float(d.time)
                break
        return log
