"""The simulator node: a MuJoCo Nao in an indoor world, the session clock, ground truth.

Publishes (key suffixes under ``vmrt/<ns>/``): ``clock`` (session clock, simulated time),
``camera/top/image`` (RGB, with K) at ``camera_hz``, ``joint_states``,
``ground_truth/camera_pose`` and ``ground_truth/torso_pose`` (our Optitrack) at
``state_hz``, ``sim/events`` (``started``, ``fall``, ``reset``, ``collision``).
Subscribes to ``joint_targets`` (dynamic mode: position servo targets; kinematic mode:
head/arm positions), ``cmd/base_velocity`` (kinematic mode: holonomic base motion) and,
with ``camera_lockstep``, ``servo/state`` (the image the vision loop has handled).
Serves ``sim/reset`` (m.ResetRequest -> m.Reply): the robot standing at (x, y, yaw).

Commands are untrusted: a non-finite velocity or target, an unknown joint, a reset pose
outside the world are refused; a velocity beyond ``vmrt_sim.runner.BASE_VELOCITY_LIMITS``
and a target outside its joint's range are saturated; each counted in the node status
(``rejected``) and logged once (see :mod:`vmrt_sim.runner`).

The camera model (``params.camera``: noise, blur, exposure, distortion; docs/sim.md) runs
inside the simulation; with distortion the images carry its coefficients in ``D``.

The loop lives in :mod:`vmrt_sim.runner`; this module only wires it to the node.
"""

from __future__ import annotations

from vmrt import messages as m
from vmrt.plugin import Input, Output, Service, plugin
from vmrt_sim.params import SimParams


@plugin(
    name="mujoco_sim",
    clock=True,
    inputs={
        "joint_targets": Input("joint_targets", m.JointTargets, queue=1, required=False,
                               doc="position servo targets (rad)"),
        "base_velocity": Input("cmd/base_velocity", m.VelocityCommand, queue=1, required=False,
                               doc="kinematic mode: body-frame base velocity"),
        "camera_ack": Input("servo/state", m.ServoState, queue=1, required=False,
                            doc="camera_lockstep: which image the vision loop has handled"),
    },
    outputs={
        "image": Output("camera/top/image", m.Image, doc="top camera, RGB, with intrinsics (and D)"),
        "joint_states": Output("joint_states", m.JointState),
        "camera_pose": Output("ground_truth/camera_pose", m.Pose, doc="optical frame in world"),
        "torso_pose": Output("ground_truth/torso_pose", m.Pose, doc="torso in world"),
        "events": Output("sim/events", m.Event, doc="started | fall | reset | collision"),
    },
    services={"reset": Service("sim/reset", m.ResetRequest, m.Reply, doc="put the robot at (x, y, yaw)")},
    params=SimParams,
)
def run(node, params: SimParams) -> None:
    """MuJoCo Nao simulator: camera, joint states, ground-truth poses, clock."""
    from vmrt_sim.runner import SimRunner  # heavy (mujoco): only when the node runs

    D: list[float] = []

    def send(name: str, msg) -> None:
        if name == "image" and D:
            msg.D = D  # the distortion of the camera model, for perception to remove
        node.send(name, msg)

    runner = SimRunner(params, publish=send, log=node.log, reject=node.reject,
                       clock=lambda t: node.publish_clock(t, runner.realtime_factor()))
    D[:] = runner.sim.camera_distortion()
    if params.camera is not None and params.camera.active:
        c = params.camera
        node.log.info("sim: camera model: %s", ", ".join(k for k in ("noise", "blur", "exposure", "distortion")
                                                         if getattr(c, k).enabled))
    handlers = {"joint_targets": runner.on_joint_targets, "base_velocity": runner.on_base_velocity,
                "camera_ack": runner.on_camera_ack}

    def poll() -> bool:
        for ev in node.poll():
            if ev.kind == "input":
                handlers[ev.name](ev.value)
            elif ev.kind == "request":
                ev.reply(runner.on_reset(ev.value))
        return not node.stopping

    try:
        runner.run(poll)
    finally:
        runner.close()
