"""The ``mission`` plugin: the navigation of Algorithm 1, goal to outcome.

``captureCurrentImage -> localizeRobot -> getShortestPath -> pathFollower``: on a goal (the
``target`` parameter at start, or a ``mission/goto`` request, e.g. from ``vmrt goto``) it
asks the ``localization/localize`` service where the robot is (the latest camera image),
the ``planning/plan`` service for the visual path to the target, hands the path to the
servoing node (``servo/path``, latched: a servoing node that starts or restarts later still
gets it) and follows its progress (``servo/state``) to an outcome, ``arrived`` or
``failed`` with the reason.

Beyond the paper: when the servoing node reports ``lost``, or the robot falls (the
simulator's ``fall``/``reset`` events), the mission stops the robot, waits ``settle_s``,
relocalizes and replans, at most ``max_recoveries`` times; every recovery is reported
with its cause. A target that is not in the memory, or not reachable from where the robot
is, fails at once. A new goal while moving replans from where the robot is.

Published: ``mission/state`` (vmrt.MissionState, latched, on every change and at
``state_hz``) and ``mission/events`` (vmrt.Event: ``goal``, ``localized``, ``planned``,
``recovery``, ``arrived``, ``failed``). With ``exit_on_outcome`` the node ends when its goal
ends, exit status 0 for ``arrived`` and 1 for ``failed``: with ``ends_session`` in the
config, that is the session's end and status (the main job).

Evaluation (simulation): with ``ground_truth/camera_pose`` connected, the final position
and heading error of the camera against the target key image's taught pose are logged and
written with the walked path into ``report_dir`` (``mission.json`` and a PNG as the paper's
Fig. 5). A real robot has no such input; the mission works without it.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import Field

from vmrt import messages as m
from vmrt.errors import VmrtError
from vmrt.plugin import Input, Output, Service, plugin
from vmrt_plugins.memory_params import MemoryParams

STAGES = ("idle", "localizing", "planning", "following", "arriving", "recovering", "done")


class MissionParams(MemoryParams):
    """Parameters of the ``mission`` plugin."""

    target: str | None = Field(None, description="goal at start: a key-image id, a named place "
                               "(<branch>:start|end, places of the memory) or <branch>:<index>; none: wait for "
                               "`vmrt goto`")
    max_recoveries: int = Field(3, ge=0, le=100, description="relocalize-and-replan recoveries per goal")
    localize_attempts: int = Field(3, ge=1, le=100, description="tries before `not localized` fails the goal")
    retry_s: float = Field(1.0, gt=0, le=60, description="session s between localization tries")
    min_confidence: float = Field(0.7, ge=0.0, le=1.0, description="a localization below this confidence is "
                                  "tried again on a later frame; the last try takes it (0: take the first)")
    settle_s: float = Field(2.0, ge=0, le=60, description="session s the robot stands before relocalizing "
                            "(recovery) and before the outcome is taken (arrival: the final error is the standing one)")
    service_timeout_s: float = Field(60.0, gt=0, le=3600, description="wall s to wait for the services to "
                                     "answer at all (they load the memory)")
    goal_timeout_s: float = Field(1800.0, gt=0, le=86400, description="session s a goal may take")
    state_hz: float = Field(2.0, gt=0, le=100, description="mission/state publications per session second")
    exit_on_outcome: bool = Field(False, description="end the node when the goal ends: exit 0 arrived, 1 failed")
    report_dir: str | None = Field(None, description="write mission.json and the walked path's PNG here")


@dataclass
class Goal:
    """One goal and how it is going."""

    goal_id: int
    target: str
    target_id: int
    started: float  # session s
    path: list[int] = field(default_factory=list)
    path_index: int = 0
    key_image: int = -1
    recoveries: int = 0
    recovery_log: list[dict] = field(default_factory=list)
    outcome: str = ""
    text: str = ""


def camera_pose_error(T_world_camera: np.ndarray, T_world_key: np.ndarray) -> tuple[float, float]:
    """Position error (m, on the floor plane) and heading error (rad, of the optical axis
    projected on the floor) of a camera against a key image's camera."""
    d = float(np.hypot(*(T_world_camera[:2, 3] - T_world_key[:2, 3])))
    za, zb = T_world_camera[:3, 2], T_world_key[:3, 2]  # optical axes in the world
    dyaw = math.atan2(za[1], za[0]) - math.atan2(zb[1], zb[0])
    return d, abs(math.atan2(math.sin(dyaw), math.cos(dyaw)))


class Mission:
    """Algorithm 1 without the bus: ``query(key, request) -> reply`` calls the services,
    ``publish(port, message)`` sends; the plugin feeds inputs and ticks it."""

    def __init__(self, memory, params: MissionParams, query: Callable, publish: Callable, log) -> None:
        from vmrt.memory import edge_costs

        self.mem = memory
        self.p = params
        self.query = query
        self.publish = publish
        self.log = log
        self.costs = edge_costs(memory)
        self.stage = "idle"
        self.goal: Goal | None = None
        self.n_goals = 0
        self.servo: m.ServoState | None = None
        self.wait_until: float | None = None  # session time the current wait ends
        self.waiting_for = ""  # what the wait is for: "settle" | "retry"
        self.attempts = 0
        self.trajectory: list[tuple[float, float, float]] = []  # (t, x, y) of the camera
        self.camera_T: np.ndarray | None = None
        self.last_state = 0.0
        self.finished: Goal | None = None  # set when a goal ends (the plugin may exit)

    # -- goals -------------------------------------------------------------------------
    def start(self, target: str, now: float) -> m.Reply:
        """A new goal (replacing any current one); refused at once if the target is unknown."""
        self.n_goals += 1
        self.trajectory = []  # the walked path of this goal (a long session holds many)
        try:
            tid = self.mem.resolve_place(target)
        except VmrtError as e:
            g = Goal(self.n_goals, str(target), -1, now)
            self.goal = g
            self._finish("failed", str(e), now)
            return m.Reply(ok=False, text=str(e), data={"goal_id": g.goal_id})
        self.goal = Goal(self.n_goals, str(target), tid, now)
        self.attempts = 0
        self._event("goal", f"goal {self.goal.goal_id}: {target} (key image {tid})")
        self._set_stage("localizing", now)
        self._wait(0.0, "start", now)  # localized and planned at the next tick: the request is answered now
        return m.Reply(ok=True, text=f"goal {self.goal.goal_id}: {target} -> key image {tid}",
                       data={"goal_id": self.goal.goal_id, "target_id": tid})

    def _acquire(self, now: float) -> None:
        """Localize, plan, hand the path over (Algorithm 1, lines 1-4)."""
        g = self.goal
        assert g is not None
        self._set_stage("localizing", now)
        try:
            loc = self.query("localization/localize", m.LocalizeRequest(target=g.target_id))
        except VmrtError as e:
            return self._retry(f"localization service: {e}", now)
        if not isinstance(loc, m.LocalizeReply) or not loc.ok or loc.key_image is None:
            return self._retry(f"not localized: {getattr(loc, 'text', '') or 'no reply'}", now)
        if loc.confidence < self.p.min_confidence and self.attempts + 1 < self.p.localize_attempts:
            # a marginal answer (it passed the localizer's own test): another frame may do better
            self.attempts += 1
            self.log.info("mission: key image %s at confidence %.2f < %.2f; trying again in %.1f s",
                          loc.key_image, loc.confidence, self.p.min_confidence, self.p.retry_s)
            return self._wait(self.p.retry_s, "retry", now)
        self._event("localized", f"localized at key image {loc.key_image} ({loc.rule}, confidence "
                                 f"{loc.confidence:.2f})",
                    {"key_image": loc.key_image, "rule": loc.rule, "confidence": loc.confidence})
        self._set_stage("planning", now)
        try:
            plan = self.query("planning/plan", m.PlanRequest(start=int(loc.key_image), goal=g.target_id))
        except VmrtError as e:
            return self._finish("failed", f"planning service: {e}", now)
        if not isinstance(plan, m.Path) or not plan.ok or not plan.nodes:
            return self._finish("failed", f"target {g.target} (key image {g.target_id}) unreachable from key "
                                          f"image {loc.key_image}: {getattr(plan, 'text', '')}", now)
        g.path, g.path_index, g.key_image = list(plan.nodes), 0, plan.nodes[0]
        self._event("planned", f"{len(plan.nodes)} key images, eq. (1) cost {plan.cost:.3f}",
                    {"path": g.path, "cost": plan.cost})
        self.publish("path", m.FollowRequest(path=g.path, memory=self.p.memory, goal_id=g.goal_id))
        self.attempts = 0
        self._set_stage("following", now)

    def _retry(self, why: str, now: float) -> None:
        self.attempts += 1
        if self.attempts >= self.p.localize_attempts:
            return self._finish("failed", f"{why} ({self.attempts} tries)", now)
        self.log.info("mission: %s; trying again in %.1f s", why, self.p.retry_s)
        self._wait(self.p.retry_s, "retry", now)

    def _recover(self, cause: str, now: float) -> None:
        g = self.goal
        assert g is not None
        g.recoveries += 1
        g.recovery_log.append({"t": now, "cause": cause, "key_image": g.key_image, "path_index": g.path_index})
        if g.recoveries > self.p.max_recoveries:
            return self._finish("failed", f"{cause}: gave up after {self.p.max_recoveries} recoveries", now)
        self.publish("path", m.FollowRequest(path=[], memory=self.p.memory, goal_id=g.goal_id))  # stop
        self._event("recovery", f"recovery {g.recoveries}/{self.p.max_recoveries}: {cause}; stopping, then "
                                f"relocalizing", {"cause": cause, "recovery": g.recoveries})
        self._set_stage("recovering", now)
        self._wait(self.p.settle_s, "settle", now)

    def _finish(self, outcome: str, text: str, now: float) -> None:
        g = self.goal
        assert g is not None
        g.outcome, g.text = outcome, text
        if outcome == "failed":
            self.publish("path", m.FollowRequest(path=[], memory=self.p.memory, goal_id=g.goal_id))
        self.wait_until = None
        self._set_stage("done", now)
        self._event(outcome, f"goal {g.goal_id} {outcome}" + (f": {text}" if text else ""))
        self.finished = g

    def _wait(self, seconds: float, what: str, now: float) -> None:
        self.wait_until, self.waiting_for = now + seconds, what

    # -- inputs ------------------------------------------------------------------------
    def on_servo(self, st: m.ServoState, now: float) -> None:
        self.servo = st
        g = self.goal
        if g is None or self.stage != "following" or st.goal_id != g.goal_id or list(st.path) != g.path:
            return  # another goal's, or a servoing node that has not got this path yet
        if 0 <= st.path_index < len(g.path) and st.path_index != g.path_index:
            g.path_index, g.key_image = st.path_index, st.key_image
            self.publish_state(now)  # progress: key image k of N
        if st.status == "arrived":
            g.path_index, g.key_image = len(g.path) - 1, g.path[-1]
            # the servoing node stopped the robot; the outcome once it stands still (a walking
            # robot steps in place before it stands), so that the final error is the standing one
            self._wait(self.p.settle_s, "arrived", now)
            self._set_stage("arriving", now)
        elif st.status == "lost":
            self._recover(f"servoing lost the key image {st.key_image} ({st.text or 'too few matches'})", now)

    def on_event(self, ev: m.Event, now: float) -> None:
        if self.goal is None or self.stage in ("idle", "arriving", "done"):
            return
        if ev.kind == "fall":
            self._recover(f"the robot fell ({ev.text})", now)
        elif ev.kind == "reset" and self.stage != "recovering":
            self._recover(f"the robot was reset ({ev.text})", now)

    def on_camera_pose(self, pose: m.Pose) -> None:
        self.camera_T = pose.matrix()
        if not self.trajectory or pose.stamp - self.trajectory[-1][0] >= 0.2:
            self.trajectory.append((float(pose.stamp), float(pose.position[0]), float(pose.position[1])))

    def tick(self, now: float) -> None:
        g = self.goal
        if g is not None and self.stage not in ("idle", "done") and now - g.started > self.p.goal_timeout_s:
            self._finish("failed", f"not arrived after {self.p.goal_timeout_s:g} s", now)
        if self.wait_until is not None and now >= self.wait_until:
            self.wait_until = None
            if self.waiting_for == "arrived":
                self._finish("arrived", self._arrival_text(), now)
            else:
                self._acquire(now)
        if now - self.last_state >= 1.0 / self.p.state_hz:
            self.publish_state(now)

    # -- reporting ---------------------------------------------------------------------
    def final_error(self) -> tuple[float, float] | None:
        g = self.goal
        if g is None or self.camera_T is None or g.target_id < 0:
            return None
        T_key = self.mem.key(g.target_id).T_world_camera
        return None if T_key is None else camera_pose_error(self.camera_T, np.asarray(T_key))

    def _arrival_text(self) -> str:
        err = self.final_error()
        return "" if err is None else f"camera {err[0] * 100:.1f} cm and {math.degrees(err[1]):.2f} deg from the target"

    def state(self) -> m.MissionState:
        g = self.goal
        if g is None:
            return m.MissionState(stage=self.stage)
        i = min(g.path_index, max(0, len(g.path) - 1))
        left = sum(self.costs.get((a, b), 0.0) for a, b in zip(g.path[i:], g.path[i + 1:]))
        return m.MissionState(goal_id=g.goal_id, stage=self.stage, target=g.target, target_id=g.target_id,
                              path=list(g.path), key_image=g.key_image, path_index=g.path_index,
                              distance_left_images=max(0, len(g.path) - 1 - g.path_index) if g.path else 0,
                              distance_left_cost=float(left), recoveries=g.recoveries, outcome=g.outcome,
                              text=g.text)

    def publish_state(self, now: float) -> None:
        self.last_state = now
        self.publish("state", self.state())

    def _set_stage(self, stage: str, now: float) -> None:
        if stage != self.stage:
            self.stage = stage
            self.log.info("mission: %s", stage + (f" (goal {self.goal.goal_id})" if self.goal else ""))
        self.publish_state(now)

    def _event(self, kind: str, text: str, data: dict | None = None) -> None:
        self.log.info("mission: %s", text)
        self.publish("events", m.Event(kind=kind, text=text, data={**(data or {}),
                                                                   "goal_id": self.goal.goal_id if self.goal else 0}))

    def report(self, folder: Path) -> list[Path]:
        """mission.json and mission.png (the walked path over the key images) in ``folder``."""
        from vmrt.memory.plot import plot_memory

        g = self.goal
        assert g is not None
        folder.mkdir(parents=True, exist_ok=True)
        err = self.final_error()
        doc = {"goal_id": g.goal_id, "target": g.target, "target_id": g.target_id, "outcome": g.outcome,
               "text": g.text, "path": g.path, "recoveries": g.recovery_log,
               "duration_s": (self.trajectory[-1][0] - g.started) if self.trajectory else None,
               "final_position_error_m": None if err is None else err[0],
               "final_heading_error_deg": None if err is None else math.degrees(err[1]),
               "trajectory": [[round(x, 4), round(y, 4)] for _, x, y in self.trajectory]}
        js = folder / "mission.json"
        js.write_text(json.dumps(doc, indent=1))
        out = [js]
        if self.trajectory:
            xy = np.array([[x, y] for _, x, y in self.trajectory])
            start = (xy[0, 0], xy[0, 1], _yaw_at(xy, 0))
            end = (xy[-1, 0], xy[-1, 1], _yaw_at(xy, -1)) if self.camera_T is None else (
                xy[-1, 0], xy[-1, 1], math.atan2(self.camera_T[1, 2], self.camera_T[0, 2]))
            out.append(plot_memory(self.mem, folder / "mission.png", path=g.path,
                                   target=g.target_id if g.target_id in self.mem.graph else None,
                                   localized=g.path[0] if g.path else None, trajectory=xy, query_pose=start,
                                   end_pose=end, title=f"goal {g.target}: {g.outcome}"
                                   + (f", final error {err[0] * 100:.1f} cm, {math.degrees(err[1]):.1f} deg"
                                      if err else ""), label_ids=False))
        return out


def _yaw_at(xy: np.ndarray, i: int) -> float:
    """Heading of the walked path at its start (i = 0) or end (i = -1)."""
    if len(xy) < 2:
        return 0.0
    a, b = (xy[0], xy[min(5, len(xy) - 1)]) if i == 0 else (xy[max(-6, -len(xy))], xy[-1])
    return math.atan2(b[1] - a[1], b[0] - a[0])


@plugin(
    name="mission",
    inputs={
        "servo_state": Input("servo/state", m.ServoState, queue=1, doc="path-following progress"),
        "sim_events": Input("sim/events", m.Event, required=False, doc="fall / reset -> recovery"),
        "camera_pose": Input("ground_truth/camera_pose", m.Pose, queue=1, required=False, wake=False,
                             doc="evaluation only: the final error and the walked path (read at each tick)"),
    },
    outputs={
        "path": Output("servo/path", m.FollowRequest, latched=True, doc="the path the servoing node follows"),
        "state": Output("mission/state", m.MissionState, latched=True, doc="stage, path, progress, outcome"),
        "events": Output("mission/events", m.Event, doc="goal, localized, planned, recovery, arrived, failed"),
    },
    services={"goto": Service("mission/goto", m.GotoRequest, m.Reply, doc="a new goal (vmrt goto TARGET)")},
    params=MissionParams,
)
def run(node, params: MissionParams) -> None:
    """Algorithm 1: localize, plan, follow, to an outcome (with recoveries)."""
    from vmrt.memory import load_memory

    mem = load_memory(params.memory, load_images=False)
    mission = Mission(mem, params, query=lambda key, req: node.query(key, req, timeout=30.0),
                      publish=node.send, log=node.log)
    node.log.info("mission: memory %s, %d key images; places %s", params.memory, len(mem),
                  ", ".join(sorted(mission.mem.places())))
    node.every(0.1, "tick")
    pending = params.target
    t_wall0 = time.monotonic()
    for ev in node.events():
        now = node.now()
        if ev.kind == "request":
            ev.reply(mission.start(ev.value.target, now))
        elif ev.kind == "input":
            {"servo_state": mission.on_servo, "sim_events": mission.on_event}[ev.name](ev.value, now)
        elif ev.kind == "timer":
            if (pose := node.latest("camera_pose")) is not None:
                mission.on_camera_pose(pose)
            if pending is not None and _services_up(node, t_wall0, params):
                mission.start(pending, now)
                pending = None
            mission.tick(now)
        if mission.finished is not None:
            g, mission.finished = mission.finished, None
            mission.publish_state(now)
            _conclude(node, mission, g, params)
            if params.exit_on_outcome:
                if g.outcome != "arrived":
                    raise VmrtError(f"mission failed: {g.text}")
                return


def _services_up(node, t_wall0: float, params: MissionParams) -> bool:
    """Whether localization and planning answer (they load the memory first)."""
    for key in ("localization/localize", "planning/plan"):
        if not node.service_available(key):
            if time.monotonic() - t_wall0 > params.service_timeout_s:
                raise VmrtError(f"mission: service {key} did not come up within {params.service_timeout_s:g} s "
                                "(is its node in the config and running?)")
            return False
    return True


def _conclude(node, mission: Mission, g: Goal, params: MissionParams) -> None:
    """Log the outcome (and the evaluation, if ground truth is connected); write the report."""
    err = mission.final_error()
    node.log.info("mission: goal %d %s%s; path %s; %d recoveries", g.goal_id, g.outcome,
                  f" ({g.text})" if g.text else "", " -> ".join(map(str, g.path)) or "-", g.recoveries)
    if err is not None:
        node.log.info("mission: final camera error %.1f cm, %.2f deg (against key image %d's taught pose)",
                      err[0] * 100, math.degrees(err[1]), g.target_id)
    if params.report_dir:
        try:
            for p in mission.report(Path(params.report_dir).expanduser()):
                node.log.info("mission: wrote %s", p)
        except (OSError, VmrtError) as e:  # a report that cannot be written never ends the mission
            node.log.warning("mission: no report written to %s: %s", params.report_dir, e)
