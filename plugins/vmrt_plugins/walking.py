"""What the walking plugins share: their ports, common parameters, the controller built on
the Nao's model, and the event loop (``walking_mpc`` and ``walking_placo`` differ only in
the pattern generator they hand in).

Inputs: the CoM velocity reference (m.VelocityCommand), the measured joints
(m.JointState), optionally the trunk pose (m.Pose: ground truth or an IMU/odometry
estimate; it enables the velocity feedback) and the simulator events (``reset``).
Every tick (``rate_hz`` of session time) it publishes joint position targets.

Safety: when no reference arrived for ``timeout`` s of session time the reference is
zero, so the robot steps in place and then stands (the gait's own stop). Inputs are
untrusted, each refusal or correction counted in the node status (``rejected``) and
logged once: a reference with a NaN or infinite component is refused (the previous one
holds until ``timeout``, then the robot stops), one beyond the gait's limits (``vx_limits``,
``vy_max``, ``wz_max``) is clipped into them; joint states and trunk poses that are not
finite are refused (the last good ones are used).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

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


def _log_once(log) -> Callable[[str, str], None]:
    """A reject() for a WalkingNode without a node (tests, tools): logged once per ``what``."""
    seen: set[str] = set()

    def reject(what: str, detail: str = "") -> None:
        if what not in seen:
            seen.add(what)
            log.warning("%s: %s", what, detail)

    return reject


class WalkingNode:
    """Holds the latest inputs and ticks a WalkingController (the plugins' logic, no bus).

    ``reject(what, detail)`` is told of every input refused or corrected for its meaning
    (the node's :meth:`vmrt.node.Node.reject`)."""

    def __init__(self, controller, params: WalkingParams, reject: Callable[[str, str], None] | None = None) -> None:
        self.controller = controller
        self.params = params
        self.reject = reject or _log_once(logging.getLogger("vmrt_plugins.walking"))
        self.ref = np.zeros(3)
        self.last_ref_time = -np.inf
        self.q: dict[str, float] | None = None
        self.T_world_trunk: np.ndarray | None = None
        self.names = list(controller.ik.joint_names)
        self.stopped_by_timeout = False

    def on_command(self, msg: m.VelocityCommand, now: float) -> None:
        """A CoM velocity reference: finite (else refused), clipped to the gait's limits."""
        from vmrt.locomotion.gait import clip_command

        ref = np.array([msg.vx, msg.vy, msg.wz], dtype=float)
        if not np.all(np.isfinite(ref)):
            self.reject("cmd: non-finite, refused", f"{ref.tolist()}: the previous reference holds for timeout "
                        f"({self.params.timeout:g} s), then the robot stops")
            return
        limits = self.controller.gait.params
        clipped = clip_command(limits, *ref)
        if np.any(clipped != ref):
            self.reject("cmd: over the gait's limits, saturated",
                        f"{ref.tolist()} clipped to {clipped.tolist()} (vx in {list(limits.vx_limits)}, "
                        f"|vy| <= {limits.vy_max}, |wz| <= {limits.wz_max})")
        self.ref = clipped
        self.last_ref_time = now

    def on_joint_states(self, msg: m.JointState) -> None:
        if len(msg.names) != len(msg.position) or not np.all(np.isfinite(msg.position)):
            self.reject("joint_states: not finite, or not one position per name, refused",
                        f"{len(msg.names)} names, positions {np.asarray(msg.position).tolist()[:5]}...")
            return
        self.q = {n: float(v) for n, v in zip(msg.names, msg.position, strict=True)}

    def on_torso_pose(self, msg: m.Pose) -> None:
        if not (np.all(np.isfinite(msg.position)) and np.all(np.isfinite(msg.orientation))
                and abs(float(np.linalg.norm(msg.orientation)) - 1.0) < 1e-3):
            self.reject("torso_pose: not a finite pose with a unit quaternion, refused",
                        f"position {list(msg.position)}, orientation {list(msg.orientation)}")
            return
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
    w = WalkingNode(controller, params, reject=node.reject)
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
