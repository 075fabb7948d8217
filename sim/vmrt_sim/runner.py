"""The sim node's loop, without Zenoh: steps a Simulation, paces it against the wall clock,
and hands messages to a ``publish(name, message)`` callable.

The plugin ``vmrt_plugins.sim_mujoco`` wires this to the bus; the benchmark
(``tools/bench_sim.py``) and the tests drive it directly.

Output names handed to ``publish``: ``clock`` (m.Clock), ``image`` (m.Image, with K),
``joint_states`` (m.JointState), ``camera_pose`` and ``torso_pose`` (m.Pose in ``world``),
``events`` (m.Event: ``fall``, ``reset``, ``collision``, ``started``). Every message's
``stamp`` is the simulated time (s) it describes.

Commands are checked for what they mean where they enter (their types were checked when
they were decoded), and each refusal or correction goes to ``reject(what, detail)`` (the
node's :meth:`vmrt.node.Node.reject`: counted in its status, logged once):

- base velocity: a non-finite component refuses the command (the previous one holds until
  ``cmd_timeout``, then the base stops); beyond :data:`BASE_VELOCITY_LIMITS` it is scaled
  down into them, its direction kept;
- joint targets: a non-finite value or an unknown joint refuses the message; a target
  outside the model's joint range is clipped to it;
- reset poses: non-finite, or outside the world's arena ``[0, W] x [0, H]``: refused.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vmrt import messages as m

from .core import Simulation, Sway
from .model import JOINT_NAMES
from .params import SimParams

Publish = Callable[[str, Any], None]
Reject = Callable[[str, str], None]  # (what, detail): see vmrt.node.Node.reject

__all__ = ["BASE_VELOCITY_LIMITS", "SimParams", "SimRunner", "saturate_velocity"]

#: |vx|, |vy| (m/s) and |wz| (rad/s) of the kinematic base at most: ten times a Nao's walking
#: speed, so an experiment may run faster than the robot walks, but a runaway command cannot
#: cross the world in a few ticks
BASE_VELOCITY_LIMITS = (1.0, 1.0, 2.0)
JOINT_LIMIT_TOLERANCE = 1e-6  # rad: a target this close outside its range is clipped without being counted


def saturate_velocity(v: tuple[float, float, float], limits: tuple[float, float, float]) -> tuple[float, float, float]:
    """``v`` scaled down so that every ``|v_i| <= limits_i``, its direction kept (``v`` finite)."""
    ratio = max(abs(x) / lim for x, lim in zip(v, limits))
    return v if ratio <= 1.0 else (v[0] / ratio, v[1] / ratio, v[2] / ratio)


def _log_once(log: logging.Logger) -> Reject:
    """A reject() for a runner without a node: counted in the returned function's ``counts``, logged once."""
    counts: dict[str, int] = {}

    def reject(what: str, detail: str = "") -> None:
        counts[what] = counts.get(what, 0) + 1
        if counts[what] == 1:
            log.warning("%s: %s", what, detail)

    reject.counts = counts  # type: ignore[attr-defined]
    return reject


class SimRunner:
    """One sim node's state: the Simulation, schedules, latest commands, fall edge detection."""

    def __init__(self, params: SimParams, publish: Publish, clock: Callable[[float], None] | None = None,
                 log: logging.Logger | None = None, reject: Reject | None = None) -> None:
        self.p = params
        self.publish = publish
        self.clock = clock
        self.log = log or logging.getLogger("vmrt_sim")
        self.reject = reject or _log_once(self.log)
        self.sim = Simulation(params.world, mode=params.mode, camera=params.camera, width=params.width,
                              height=params.height, seed=params.seed, sway=Sway(enabled=params.sway),
                              fall_height=params.fall_height, fall_tilt=params.fall_tilt, start=params.start)
        self.K = self.sim.camera_intrinsics()
        model = self.sim.model
        #: joint name -> (lower, upper) rad, the model's ranges
        self.joint_limits = {n: tuple(float(x) for x in model.jnt_range[model.joint(n).id]) for n in JOINT_NAMES}
        self._next_image = 0.0
        self._next_state = 0.0
        self._last_cmd_time = -math.inf
        self._was_fallen = False
        self._was_colliding = False
        self._wall0: float | None = None
        self._sim0 = 0.0
        self._rtf_window: list[tuple[float, float]] = []
        self.frames = 0
        self._targets_stamp: float | None = None  # stamp of the latest joint targets
        self._lockstep_warned = False
        self._image_stamp: float | None = None  # stamp of the latest image published
        self._ack_stamp: float | None = None  # latest image the vision loop says it handled
        self._ack_lost: float | None = None  # the ack stamp when acknowledgements stopped (a timeout)
        self.viewer = None
        if params.viewer:
            self._open_viewer()

    # ------------------------------------------------------------------ inputs
    def on_joint_targets(self, msg: m.JointTargets) -> None:
        """Position targets by name (one per name: checked at decode), clipped to the joint ranges."""
        q = np.asarray(msg.position, dtype=float)
        if len(msg.names) != len(q):  # a message made in-process (a test) skips the codec
            self.reject("joint_targets: not one position per name, refused",
                        f"{len(msg.names)} names, {len(q)} positions")
            return
        if not np.all(np.isfinite(q)):
            bad = [n for n, v in zip(msg.names, q) if not math.isfinite(v)]
            self.reject("joint_targets: non-finite, refused", f"{', '.join(bad[:5])} not finite (t={msg.stamp:.3f})")
            return
        unknown = [n for n in msg.names if n not in self.joint_limits]
        if unknown:
            self.reject("joint_targets: unknown joint, refused",
                        f"no joint {', '.join(map(repr, unknown[:5]))} in the model")
            return
        lo = np.array([self.joint_limits[n][0] for n in msg.names])
        hi = np.array([self.joint_limits[n][1] for n in msg.names])
        clipped = np.clip(q, lo, hi)
        outside = np.abs(clipped - q) > JOINT_LIMIT_TOLERANCE
        if np.any(outside):
            i = int(np.argmax(np.abs(clipped - q)))
            self.reject("joint_targets: outside the joint limits, saturated",
                        f"{msg.names[i]} {q[i]:.3f} rad clipped into [{lo[i]:.3f}, {hi[i]:.3f}]")
        try:
            self.sim.set_joint_targets(dict(zip(msg.names, clipped.tolist())))
        except Exception as e:  # noqa: BLE001 - a bad message must not stop the simulator
            self.reject("joint_targets: refused by the simulation", str(e))
            return
        self._targets_stamp = float(msg.stamp)

    def on_base_velocity(self, msg: m.VelocityCommand) -> None:
        """A body-frame velocity (kinematic mode): finite, saturated into BASE_VELOCITY_LIMITS."""
        v = (float(msg.vx), float(msg.vy), float(msg.wz))
        if not all(math.isfinite(x) for x in v):
            self.reject("base_velocity: non-finite, refused", f"({v[0]}, {v[1]}, {v[2]}): the previous command holds "
                        f"for cmd_timeout ({self.p.cmd_timeout:g} s), then the base stops")
            return
        sat = saturate_velocity(v, BASE_VELOCITY_LIMITS)
        if sat != v:
            self.reject("base_velocity: over the limits, saturated",
                        f"({v[0]:g}, {v[1]:g}, {v[2]:g}) scaled into |vx|, |vy|, |wz| <= {BASE_VELOCITY_LIMITS}")
        self.sim.set_base_velocity(*sat)
        self._last_cmd_time = self.sim.time

    def on_camera_ack(self, msg: m.ServoState) -> None:
        s = float(msg.image_stamp)
        if math.isfinite(s) and (self._ack_stamp is None or s > self._ack_stamp):
            self._ack_stamp = s

    def on_reset(self, req: m.ResetRequest) -> m.Reply:
        """Put the robot at (x, y, yaw): finite, inside the world's arena; else refused."""
        x, y, yaw = float(req.x), float(req.y), float(req.yaw)
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            self.reject("reset: non-finite pose, refused", f"({x}, {y}, {yaw})")
            return m.Reply(ok=False, text=f"reset: non-finite pose ({x}, {y}, {yaw})")
        W, H = self.sim.world.spec.size
        if not (0.0 <= x <= W and 0.0 <= y <= H):
            why = f"({x:g}, {y:g}) is outside the world {self.sim.world.name!r}, [0, {W:g}] x [0, {H:g}] m"
            self.reject("reset: outside the world, refused", why)
            return m.Reply(ok=False, text=f"reset: {why}")
        self.reset(x, y, yaw)
        return m.Reply(ok=True, text=f"reset to ({req.x:.3f}, {req.y:.3f}, {req.yaw:.3f})")

    def reset(self, x: float | None = None, y: float | None = None, yaw: float | None = None) -> None:
        t = self.sim.time
        self._offset = getattr(self, "_offset", 0.0) + t  # the session clock never runs backwards
        self.sim.reset(x, y, yaw)
        self._next_image = self._next_state = 0.0
        self._last_cmd_time = -math.inf
        self._was_fallen = False
        bx, by, byaw = self.sim.base_pose()
        self.publish("events", m.Event(kind="reset", text=f"robot reset to ({bx:.2f}, {by:.2f}, {byaw:.2f})",
                                       data={"x": bx, "y": by, "yaw": byaw}, stamp=self.now))

    @property
    def now(self) -> float:
        """Session clock (s): simulated time, continuing across resets."""
        return getattr(self, "_offset", 0.0) + self.sim.time

    # ------------------------------------------------------------------ loop
    def tick(self) -> None:
        """Advance one control period and publish what is due."""
        sim, p = self.sim, self.p
        if p.mode == "kinematic" and sim.time - self._last_cmd_time > p.cmd_timeout:
            sim.set_base_velocity(0.0, 0.0, 0.0)
        sim.step(p.control_period)
        t = self.now
        if self.clock is not None:
            self.clock(t)
        else:
            self.publish("clock", m.Clock(stamp=t, realtime_factor=self.realtime_factor()))
        if sim.time + 1e-9 >= self._next_state:
            self._next_state += 1.0 / p.state_hz
            names, q, dq = sim.joint_state()
            self.publish("joint_states", m.JointState(names=names, position=q, velocity=dq,
                                                      effort=sim.joint_efforts(), stamp=t))
            self.publish("torso_pose", m.Pose.from_matrix(sim.T_world_torso(), child_frame_id="torso", stamp=t))
            self.publish("camera_pose", m.Pose.from_matrix(sim.T_world_camera(),
                                                           child_frame_id="camera_top", stamp=t))
        if p.camera_hz > 0 and sim.time + 1e-9 >= self._next_image:
            self._next_image += 1.0 / p.camera_hz
            img = sim.render_camera()
            self.publish("image", m.Image.from_array(img, self.K, frame_id="camera_top", stamp=t))
            self._image_stamp = t
            self.frames += 1
        fallen = sim.fallen()
        if fallen and not self._was_fallen:
            T = sim.T_world_torso()
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, T[2, 2]))))
            self.publish("events", m.Event(kind="fall", text=f"robot fell at t={t:.2f} s (torso z {T[2, 3]:.2f} m, "
                                           f"tilt {tilt:.0f} deg)", data={"z": float(T[2, 3]), "tilt_deg": tilt},
                                           stamp=t))
            self.log.warning("robot fell at t=%.2f s", t)
            if p.reset_on_fall:
                self.reset(*(p.start or self.sim.world.start))
                fallen = False
        self._was_fallen = fallen
        if p.mode == "kinematic":
            coll = sim.in_collision()
            if coll and not self._was_colliding:
                x, y, _ = sim.base_pose()
                self.publish("events", m.Event(kind="collision", data={"x": x, "y": y}, stamp=t,
                                               text=f"base at ({x:.2f}, {y:.2f}) is inside an obstacle"))
            self._was_colliding = coll
        if self.viewer is not None:
            if self.viewer.is_running():
                self.viewer.sync()
            else:
                self.viewer = None

    def realtime_factor(self) -> float:
        """Simulated s per wall s over about the last second."""
        now = time.perf_counter()
        self._rtf_window.append((now, self.sim.time))
        while len(self._rtf_window) > 2 and now - self._rtf_window[0][0] > 1.0:
            self._rtf_window.pop(0)
        (w0, s0), (w1, s1) = self._rtf_window[0], self._rtf_window[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 and s1 >= s0 else 0.0

    def pace(self) -> None:
        """Sleep so that simulated time runs at ``realtime_factor`` x wall time (0: no sleep)."""
        if self.p.realtime_factor <= 0:
            return
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._sim0 = now, self.now
            return
        ahead = (self.now - self._sim0) / self.p.realtime_factor - (now - self._wall0)
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -0.5:  # far behind (slow machine): do not try to catch up in a burst
            self._wall0, self._sim0 = now, self.now

    def run(self, poll: Callable[[], bool] | None = None) -> None:
        """Tick until ``duration`` (if set) or until ``poll()`` returns False."""
        self.publish("events", m.Event(kind="started", text=f"sim {self.p.mode} in {self.p.world}", stamp=self.now))
        while True:
            if poll is not None and not poll():
                break
            if self.p.duration and self.now >= self.p.duration - 1e-9:
                break
            if not self._wait_lockstep(poll) or not self._wait_camera(poll):
                break
            self.tick()
            self.pace()

    def _wait_lockstep(self, poll: Callable[[], bool] | None) -> bool:
        """Lockstep (dynamic mode): wait for targets computed from the latest published state.

        With a controller period P (``lockstep_period``) and tick period p, targets stamped
        at or after ``now - (P - p)`` are due: for P = p, the targets for the state just
        published.

        Returns False if ``poll`` asked to stop. Waits at most ``lockstep_timeout`` wall s,
        then carries on with the latest targets (and says so once).
        """
        p = self.p
        if not (p.lockstep and p.mode == "dynamic" and poll is not None and self._targets_stamp is not None):
            return True
        period = p.lockstep_period or p.control_period
        due = self.now - max(0.0, period - p.control_period) - 1e-6
        deadline = time.perf_counter() + p.lockstep_timeout
        while self._targets_stamp < due:
            if not poll():
                return False
            if time.perf_counter() > deadline:
                if not self._lockstep_warned:
                    self.log.warning("lockstep: no joint targets for t=%.3f within %.1f s, stepping on",
                                     due, p.lockstep_timeout)
                    self._lockstep_warned = True
                break
            time.sleep(0.0002)
        return True

    def _wait_camera(self, poll: Callable[[], bool] | None) -> bool:
        """Camera lockstep: before the tick that renders the next image, wait until the
        previous image was handled (``camera_ack`` stamped with it), at most
        ``camera_lockstep_timeout`` wall s. It waits only while acknowledgements flow: not
        before the first one (a session starts), and after a timeout not until a newer one
        arrives (a restarted vision node resumes the lockstep). False if ``poll`` asked to stop."""
        p = self.p
        if not (p.camera_lockstep and poll is not None and p.camera_hz > 0 and self._image_stamp is not None
                and self._ack_stamp is not None):
            return True
        if self.sim.time + p.control_period + 1e-9 < self._next_image:
            return True  # this tick renders no image
        if self._ack_lost is not None:
            if self._ack_stamp <= self._ack_lost:
                return True  # the vision loop is gone: the camera runs free
            self._ack_lost = None
            self.log.info("camera lockstep: acknowledgements again (image t=%.2f)", self._ack_stamp)
        deadline = time.perf_counter() + p.camera_lockstep_timeout
        while self._ack_stamp < self._image_stamp - 1e-9:
            if not poll():
                return False
            if time.perf_counter() > deadline:
                self.log.warning("camera lockstep: image t=%.2f not handled within %.1f s; the camera runs free "
                                 "until the vision loop answers again", self._image_stamp, p.camera_lockstep_timeout)
                self._ack_lost = self._ack_stamp
                return True
            time.sleep(0.0002)
        return True

    # ------------------------------------------------------------------ viewer
    def _open_viewer(self) -> None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            self.log.warning("viewer requested but no display (DISPLAY unset): running headless")
            return
        try:
            import mujoco.viewer

            self.viewer = mujoco.viewer.launch_passive(self.sim.model, self.sim.data)
        except Exception as e:  # noqa: BLE001 - a missing GLFW must not stop the simulator
            self.log.warning("cannot open the MuJoCo viewer (%s): running headless", e)
            self.viewer = None

    def close(self) -> None:
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None
        self.sim.close()
