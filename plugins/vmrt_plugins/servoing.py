"""The servoing plugins ``pbvs`` and ``ibvs``: visual path following (Algorithm 3).

They differ only in their law (``vmrt.servoing.PBVS`` / ``IBVS``): a config switches with
``--set servoing.plugin=ibvs``. Each frame of ``perception/features`` is one iteration of
:class:`vmrt.servoing.PathFollower`: the current points are matched with the current key
image of the path, the law's camera twist (eq. 5-7) becomes the CoM velocity (eq. 3-4,
at the current head angles from ``joint_states``, saturated), the switching rule (eq. 8)
moves along the path, and the last key image ends with ``arrived`` and zero velocity.
Bad frames hold the last reference decaying to zero, then ``lost`` (the mission
relocalizes); nothing non-finite is ever published.

The path comes from ``servo/path`` (vmrt.FollowRequest, latched: a node that starts or
restarts after the mission sent it still receives it); an empty path stops the robot.
Every iteration publishes ``cmd/com_velocity``, the camera twist ``servo/camera_twist``
and ``servo/state`` (vmrt.ServoState, stamped with the image's stamp: with
``camera_lockstep`` the simulator waits for it before the next image).

A third-party law gets the same plugin with :func:`servo_plugin` (and registers the law
itself through the ``vmrt_servo_laws`` hook).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from pydantic import Field, create_model, field_validator

from vmrt import messages as m
from vmrt.errors import VmrtError
from vmrt.plugin import Input, Output, PluginSpec, plugin
from vmrt.servoing import IBVS, PBVS, FollowerParams
from vmrt_plugins.memory_params import MemoryParams

INPUTS = {
    "features": Input("perception/features", m.Features, queue=1, doc="the current image's points (perception)"),
    "joint_states": Input("joint_states", m.JointState, queue=1, wake=False,
                          doc="HeadYaw, HeadPitch for eq. (3)-(4) (read at each frame)"),
    "path": Input("servo/path", m.FollowRequest, queue=1, latched=True, doc="the visual path (mission)"),
}
OUTPUTS = {
    "cmd": Output("cmd/com_velocity", m.VelocityCommand, doc="CoM velocity reference (eq. 4), saturated"),
    "twist": Output("servo/camera_twist", m.Twist, doc="camera velocity nu_c (eq. 7), optical frame"),
    "state": Output("servo/state", m.ServoState, doc="Algorithm 3's state, one per iteration"),
}
HEAD = ("HeadYaw", "HeadPitch")


def _dataclass_field(cls):
    """A params field holding the algorithm's own parameter dataclass (one declaration: its
    defaults and checks are the algorithm's; a bad value is a config error, not a crash)."""

    def check(v, handler):
        try:
            return handler(v)
        except VmrtError as e:
            raise ValueError(str(e)) from None

    return Field(default_factory=cls), check


def servo_plugin(name: str, law_cls: type, doc: str) -> PluginSpec:
    """The servoing plugin ``name`` for the law dataclass ``law_cls`` (its fields: the gains)."""
    law_field, law_check = _dataclass_field(law_cls)
    fol_field, fol_check = _dataclass_field(FollowerParams)
    params = create_model(
        f"{law_cls.__name__}ServoParams", __base__=MemoryParams,
        law=(law_cls, law_field), follower=(FollowerParams, fol_field),
        __validators__={"_law_ok": field_validator("law", mode="wrap")(law_check),
                        "_follower_ok": field_validator("follower", mode="wrap")(fol_check)},
    )
    params.__doc__ = (f"Parameters of ``{name}``: the memory, the law's gains (``law``: {law_cls.__name__}) "
                      "and Algorithm 3's (``follower``: vmrt.servoing.FollowerParams).")

    def run(node, p) -> None:
        _serve(node, p, p.law)

    run.__doc__ = doc
    return plugin(name=name, inputs=INPUTS, outputs=OUTPUTS, params=params)(run)


class Servo:
    """One servoing node's state without the bus: the follower, the memory's key images,
    the latest head angles; ``on_features`` is one iteration of Algorithm 3."""

    def __init__(self, memory, memory_path: str, law, follower: FollowerParams, log) -> None:
        from vmrt.servoing import CameraMount, PathFollower
        from vmrt_sim.model import NAO_URDF

        self.mem = memory
        self.memory_path = memory_path
        self.log = log
        self.follower = PathFollower(CameraMount(NAO_URDF), law, follower)
        self.head = (0.0, 0.0)
        self.goal_id = 0
        self.warned: set[str] = set()

    def _warn_once(self, kind: str, text: str) -> None:
        if kind not in self.warned:
            self.warned.add(kind)
            self.log.warning("servoing: %s", text)

    def on_joint_states(self, js: m.JointState) -> None:
        idx = {n: i for i, n in enumerate(js.names)}
        if all(h in idx for h in HEAD) and len(js.position) == len(js.names):
            q = (float(js.position[idx[HEAD[0]]]), float(js.position[idx[HEAD[1]]]))
            if all(math.isfinite(v) for v in q):
                self.head = q

    def on_path(self, req: m.FollowRequest) -> str:
        """Follow ``req.path`` (empty: stop); the reason it was refused, or ''."""
        if req.memory and Path(req.memory).expanduser().resolve() != Path(self.memory_path).expanduser().resolve():
            return f"path for memory {req.memory}, this node follows {self.memory_path}: refused"
        unknown = [k for k in req.path if k not in self.mem]
        if unknown:
            return f"path names key images {unknown} that are not in the memory: refused"
        self.goal_id = req.goal_id
        if not req.path:
            self.follower.stop()
            return ""
        first = self.mem.key(req.path[0])
        self.follower.set_path(req.path, lambda k: self.mem.key(k).features, first.K)
        self.log.info("servoing: following %d key images %s (goal %d)", len(req.path),
                      " -> ".join(map(str, req.path)), req.goal_id)
        return ""

    def on_features(self, f: m.Features):
        """One iteration: (VelocityCommand, Twist, ServoState)."""
        from vmrt.vision import Features

        t0 = time.perf_counter()
        feats = None
        if f.method != self.mem.feature_method:
            self._warn_once("method", f"features of method {f.method!r}, the memory's are "
                                      f"{self.mem.feature_method!r}: frames treated as bad")
        elif len(f.points) and f.descriptors.shape[0] == len(f.points):
            feats = Features(np.asarray(f.points, np.float32), np.asarray(f.descriptors), f.method,
                             (int(f.width), int(f.height)))
        out = self.follower.step(feats, self.head)
        s = out.state
        vx, vy, wz = (float(v) for v in out.com_velocity)
        cmd = m.VelocityCommand(vx=vx, vy=vy, wz=wz, stamp=f.stamp)
        twist = m.Twist(frame_id=f.frame_id, linear=[float(v) for v in out.nu_c[:3]],
                        angular=[float(v) for v in out.nu_c[3:]], stamp=f.stamp)
        if s.event:
            self.log.info("servoing: %s at key image %d (%d of %d), epsilon %.1f px", s.event, s.key_image,
                          s.path_index + 1, s.path_length, _finite(s.epsilon_px))
        state = m.ServoState(status=s.status, key_image=s.key_image, path_index=s.path_index,
                             path_length=s.path_length, path=list(self.follower.path), goal_id=self.goal_id,
                             epsilon_px=_finite(s.epsilon_px), h=float(s.h), n_points=int(s.n_points),
                             below_threshold_count=int(s.below_threshold_count), iteration=int(s.iteration),
                             t_norm=_finite(s.t_norm), theta_deg=_finite(s.theta_deg), law=s.law,
                             image_stamp=float(f.stamp), text=s.event, stamp=f.stamp,
                             compute_ms=1e3 * (time.perf_counter() - t0))
        return cmd, twist, state


def _finite(v: float) -> float:
    """A message field never carries NaN: -1 marks "not measured"."""
    return float(v) if math.isfinite(v) else -1.0


def _serve(node, p, law) -> None:
    from vmrt.memory import load_memory

    mem = load_memory(p.memory, load_images=False)
    servo = Servo(mem, p.memory, law, p.follower, node.log)
    node.log.info("servoing: %s over memory %s (%d key images)", law.name, p.memory, len(mem))
    for ev in node.events():
        if ev.kind != "input":
            continue
        if ev.name == "features":
            if (js := node.latest("joint_states")) is not None:
                servo.on_joint_states(js)
            for port, msg in zip(("cmd", "twist", "state"), servo.on_features(ev.value), strict=True):
                node.send(port, msg)
        elif ev.name == "path":
            why = servo.on_path(ev.value)
            if why:
                node.log.error("servoing: %s", why)


pbvs = servo_plugin("pbvs", PBVS, "Position-based visual path following: s = (t, theta u) (eq. 5-7), eq. (8).")
ibvs = servo_plugin("ibvs", IBVS, "Image-based visual path following: point features, L+ (eq. 7), eq. (8).")
