"""What the walking plugins share: their ports, common parameters, the controller built on
the Nao's model, and the event loop (``walking_mpc`` and ``walking_placo`` differ only in
the pattern generator they hand in).

Inputs: the CoM velocity reference (m.VelocityCommand), the measured joints
(m.JointState), optionally the trunk pose (m.Pose: ground truth or an IMU/odometry
estimate; it enables the velocity feedback) and the simulator events (``reset``).
Every tick (``rate_hz`` of session time) it publishes joint position targets.

Safety: when no reference arrived for ``timeout`` s of session time the reference is
zero, so the robot steps in place and then stands (the gait's own stop). A reference
with a NaN or infinite component is taken as zero.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from vmrt import messages as m
from vmrt.plugin import Input, Output

INPUTS = {
    "cmd": Input("cmd/com_velocity", m.VelocityCommand, queue=1, doc="CoM velocity reference (eq. 4)"),
    "joint_states": Input("joint_states", m.JointState, queue=1, wake=False, doc="measured joints (read each tick)"),
    "torso_pose": Input("ground_truth/torso_pose", m.Pose, queue=1, required=False, wake=False,
                        doc="trunk pose (optional; read each tick)"),
    "events": Input("sim/events", m.Event, required=False, doc="reset -> gait reset (optional)"),
}
OUTPUTS = {"joint_targets": Output("joint_targets", m.JointTargets, doc="position servo targets (rad)")}


class WalkingParams(BaseModel):
    """Parameters every walking plugin has (each plugin's model extends it)."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(100.0, gt=0, le=1000, description="control rate (session clock)")
    timeout: float = Field(0.5, gt=0, le=60, description="s without a reference before stopping")
    velocity_gain: float = Field(0.3, ge=0, le=10, description="1/s, integral velocity feedback (needs torso_pose)")
    reanchor: bool = Field(True, description="re-anchor landed footsteps on the measured feet")

    @field_validator("rate_hz")
    @classmethod
    def _whole_ticks_per_sample(cls, v: float) -> float:
        if abs(0.1 * v - round(0.1 * v)) > 1e-9:  # the gaits plan in 0.1 s samples
            raise ValueError("must be a multiple of 10 Hz (the gaits plan in samples of 0.1 s)")
        return v


def nao_controller(gait, params: WalkingParams):
    """A WalkingController for ``gait`` on the vmrt Nao (its URDF and standing posture)."""
    from vmrt.locomotion.controller import ControllerParams, WalkingController
    from vmrt.locomotion.ik import IkParams, WholeBodyIK
    from vmrt_sim.model import NAO_URDF, STAND_POSTURE

    dt = 1.0 / params.rate_hz  # one control period for the gait, the controller and the IK solver
    cp = ControllerParams(dt=dt, velocity_gain=params.velocity_gain, reanchor=params.reanchor)
    return WalkingController(gait, WholeBodyIK(NAO_URDF, STAND_POSTURE, IkParams(dt=dt)), cp, urdf=str(NAO_URDF))


class WalkingNode:
    """Holds the latest inputs and ticks a WalkingController (the plugins' logic, no bus)."""

    def __init__(self, controller, params: WalkingParams) -> None:
        self.controller = controller
        self.params = params
        self.ref = np.zeros(3)
        self.last_ref_time = -np.inf
        self.q: dict[str, float] | None = None
        self.T_world_trunk: np.ndarray | None = None
        self.names = list(controller.ik.joint_names)
        self.stopped_by_timeout = False

    def on_command(self, msg: m.VelocityCommand, now: float) -> None:
        ref = np.array([msg.vx, msg.vy, msg.wz], dtype=float)
        self.ref = ref if np.all(np.isfinite(ref)) else np.zeros(3)
        self.last_ref_time = now

    def on_joint_states(self, msg: m.JointState) -> None:
        if len(msg.names) == len(msg.position):
            self.q = {n: float(v) for n, v in zip(msg.names, msg.position, strict=True)}

    def on_torso_pose(self, msg: m.Pose) -> None:
        self.T_world_trunk = msg.matrix()

    def on_event(self, msg: m.Event) -> None:
        if msg.kind == "reset":
            self.controller.reset()
            self.T_world_trunk = None

    def reference(self, now: float) -> np.ndarray:
        """The reference in force: zero after ``timeout`` s without one."""
        self.stopped_by_timeout = now - self.last_ref_time > self.params.timeout
        return np.zeros(3) if self.stopped_by_timeout else self.ref

    def tick(self, now: float) -> m.JointTargets:
        from vmrt.locomotion.controller import MeasuredState

        meas = MeasuredState(self.q, self.T_world_trunk, now) if self.q is not None else None
        q = self.controller.step(tuple(self.reference(now)), meas)
        return m.JointTargets(names=self.names, position=np.array([q[n] for n in self.names]))


def run_walking(node, params: WalkingParams, controller) -> None:
    """The event loop of a walking plugin around ``controller``."""
    w = WalkingNode(controller, params)
    handlers = {"cmd": lambda msg: w.on_command(msg, node.now()), "events": w.on_event}
    node.every(1.0 / params.rate_hz, "tick")
    for ev in node.events():
        if ev.kind == "input":
            handlers[ev.name](ev.value)
        elif ev.kind == "timer":
            if (js := node.latest("joint_states")) is not None:
                w.on_joint_states(js)
            if (pose := node.latest("torso_pose")) is not None:
                w.on_torso_pose(pose)
            node.send("joint_targets", w.tick(node.now()))
