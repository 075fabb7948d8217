"""Visual path following (Algorithm 3): a small state machine stepped once per camera frame.

Each ``step(features, head_angles)``: match the current features with the current key
image (``estimate``, default ``vmrt.vision.relative_pose`` with ``previous=`` the last
decomposition of this subtask), scale the translation into metres, compute h(t) (eq. 7),
the law's camera twist nu_c, the CoM velocity (eq. 3-4, saturated), epsilon (eq. 8) and
the switching / arrival decision. The iteration's output always comes from the key image
it was measured against; a switch takes effect at the next step (Algorithm 3, lines 9-12).
h(t) counts the servo iterations (good frames) of the subtask; it starts at h0, or with
``h0_match`` (default) at the ratio that continues the last command, never below h0.
With ``look_ahead`` (off by default: the paper has no such rule) a frame that does not
see the current key image but sees the next one with ``look_ahead_matches`` matches
switches to it at once.

Status: ``idle`` (no path) | ``following`` | ``holding`` (a bad frame: the last output
decays by ``hold_decay`` per frame) | ``arrived`` (zero) | ``lost`` (more than
``hold_iterations`` bad frames in a row: zero). A bad frame is: no features, fewer than
mu verified matches, a failed decomposition, no metric scale, or a non-finite law output.
From ``lost`` the next good frame resumes the same key image with h restarted at h0 (the
plugin may instead re-localize and call ``set_path`` again). Nothing non-finite is ever
returned: bad measurements hold or stop; caller errors (no path data, bad head angles)
raise VmrtError.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from vmrt.errors import VmrtError
from vmrt.servoing.kinematics import LIMITS, CameraMount, saturate
from vmrt.servoing.law import LawInput, ServoLaw
from vmrt.servoing.laws import make_law
from vmrt.servoing.scale import SCENE_DEPTH, metric_scale
from vmrt.servoing.switching import (
    ARRIVE_ANGLE,
    ARRIVE_DISTANCE,
    ARRIVE_ITERATIONS,
    SWITCH_ITERATIONS,
    T_EPS,
    ArrivalTest,
    SwitchRule,
    mean_pixel_error,
)
from vmrt.servoing.transition import DURATION, H0, check_transition, transition
from vmrt.vision import Features, RelativePose, relative_pose

STATUSES = ("idle", "following", "holding", "arrived", "lost")
ARRIVALS = ("pose", "eq8")
MU = 8  # minimum verified matches (Sec. IV: mu)
HOLD_ITERATIONS = 5
HOLD_DECAY = 0.7
LOOK_AHEAD_MATCHES = 40

Estimator = Callable[..., "RelativePose | None"]
KeyFeatures = Mapping[int, Features] | Callable[[int], Features]


@dataclass(frozen=True)
class FollowerParams:
    """Parameters of Algorithm 3 (docs/servoing.md has the table)."""

    h0: float = H0  # h(t) at a switch, eq. (7); 1 turns the transition off
    h0_match: bool = True  # start h at the ratio that continues the last command (>= h0)
    transition_iterations: int = DURATION  # tf - t0 of h(t), servo iterations
    t_eps: float = T_EPS  # T_eps of eq. (8), pixels
    switch_iterations: int = SWITCH_ITERATIONS  # K of eq. (8)
    min_matches: int = MU  # mu: fewer verified matches is a bad frame
    hold_iterations: int = HOLD_ITERATIONS  # bad frames held before `lost`
    hold_decay: float = HOLD_DECAY  # factor per held frame on the last output, in [0, 1)
    arrival: str = "pose"  # last key image: "pose" test, or "eq8" (the paper)
    pose_switch: bool = True  # an intermediate key image is also reached when the pose test holds there
    arrive_distance: float = ARRIVE_DISTANCE  # m
    arrive_angle: float = ARRIVE_ANGLE  # rad
    arrive_iterations: int = ARRIVE_ITERATIONS
    limits: tuple[float, float, float] = LIMITS  # |vx| m/s, |vy| m/s, |wz| rad/s
    scene_depth: float = SCENE_DEPTH  # Z_s of the metric scale, m
    look_ahead: bool = False  # switch early when the key image is lost and the next is seen
    look_ahead_matches: int = LOOK_AHEAD_MATCHES  # matches the next key image needs for that

    def __post_init__(self) -> None:
        check_transition(self.h0, self.transition_iterations)
        SwitchRule(self.t_eps, self.switch_iterations)
        ArrivalTest(self.arrive_distance, self.arrive_angle, self.arrive_iterations)
        if self.arrival not in ARRIVALS:
            raise VmrtError(f"FollowerParams.arrival must be one of {ARRIVALS}, got {self.arrival!r}")
        if int(self.min_matches) != self.min_matches or self.min_matches < 1:
            raise VmrtError(f"FollowerParams.min_matches must be an integer >= 1, got {self.min_matches}")
        if int(self.hold_iterations) != self.hold_iterations or self.hold_iterations < 0:
            raise VmrtError(f"FollowerParams.hold_iterations must be an integer >= 0, got {self.hold_iterations}")
        if not 0.0 <= self.hold_decay < 1.0:
            raise VmrtError(f"FollowerParams.hold_decay must be in [0, 1), got {self.hold_decay}")
        if len(self.limits) != 3 or not all(v > 0 for v in self.limits):
            raise VmrtError(f"FollowerParams.limits must be three values > 0, got {self.limits}")
        if not self.scene_depth > 0:
            raise VmrtError(f"FollowerParams.scene_depth must be > 0 m, got {self.scene_depth}")
        if self.look_ahead_matches < self.min_matches:
            raise VmrtError(f"FollowerParams.look_ahead_matches ({self.look_ahead_matches}) must be >= "
                            f"min_matches ({self.min_matches})")

    @classmethod
    def paper(cls, **overrides) -> FollowerParams:
        """The paper's Algorithm 3: K = 100, fixed h0, eq. (8) also at the last key image (Sec. VI-B)."""
        return replace(cls(switch_iterations=100, arrival="eq8", h0_match=False, pose_switch=False), **overrides)


@dataclass(frozen=True)
class FollowerState:
    """What one step did (mirrors vmrt.messages.ServoState).

    key_image, path_index: the key image this iteration was measured against (-1, 0 if none).
    epsilon_px: eq. (8) (nan on a bad frame). h: eq. (7) value used (0 when no law ran).
    n_points: verified matches. below_threshold_count: consecutive iterations under T_eps
    (or inside the arrival test at the last key image). iteration: servo iterations in this
    subtask before this one (t - t0 of h). t_norm: ||t|| in metres (scaled). theta_deg: rotation
    angle of R_a_b. scale: metres per unit of d_a. bad_frames: consecutive bad frames.
    event: "" | "switch" (eq. 8 fired: next step uses path_index + 1) | "pose_switch" (the same,
    because the pose test held at an intermediate key image) | "look_ahead" (this step switched to
    path_index because the previous key image was not seen) | "arrived" | "lost" | "resumed".
    """

    status: str = "idle"
    key_image: int = -1
    path_index: int = 0
    path_length: int = 0
    epsilon_px: float = math.nan
    h: float = 0.0
    n_points: int = 0
    below_threshold_count: int = 0
    iteration: int = 0
    t_norm: float = math.nan
    theta_deg: float = math.nan
    scale: float = math.nan
    bad_frames: int = 0
    law: str = ""
    event: str = ""


@dataclass(frozen=True)
class FollowerOutput:
    """nu_c: (6,) camera twist (v, omega) in the optical frame; com_velocity: (3,) (vx, vy, wz) in the
    robot frame, saturated (nu_c scaled by the same factor, so com = S ^rT_c nu_c holds)."""

    nu_c: np.ndarray
    com_velocity: np.ndarray
    state: FollowerState


def _check_K(K) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or abs(np.linalg.det(K)) < 1e-12:
        raise VmrtError(f"PathFollower: K must be a finite invertible 3x3 intrinsics matrix, got {K.tolist()}")
    return K


class PathFollower:
    """Algorithm 3 (pathFollower). ``set_path`` then ``step`` once per frame.

    mount: the CameraMount (eq. 3-4); law: a ServoLaw or a registered name (vmrt.servoing.LAWS);
    params: FollowerParams; estimate: ``estimate(current, key, K, previous=...) -> RelativePose | None``
    (default vmrt.vision.relative_pose; pass a functools.partial to set its options).
    """

    def __init__(
        self,
        mount: CameraMount,
        law: ServoLaw | str = "pbvs",
        params: FollowerParams | None = None,
        *,
        estimate: Estimator = relative_pose,
    ) -> None:
        self.mount = mount
        self.law = make_law(law) if isinstance(law, str) else law
        if not isinstance(self.law, ServoLaw):
            raise VmrtError(f"PathFollower: law {self.law!r} is not a ServoLaw (a name and a __call__)")
        self.params = params if params is not None else FollowerParams()
        self.estimate = estimate
        self.path: list[int] = []
        self._key_source: Callable[[int], Features] | None = None
        self._K: np.ndarray | None = None
        self._status = "idle"
        self._state = FollowerState(law=self.law.name)
        self._last_nu_c: np.ndarray | None = None  # the last good output, held on bad frames
        self._last_com: np.ndarray | None = None
        self._bad = 0  # consecutive bad frames
        self._reset_subtask(0)

    # ------------------------------------------------------------------ path

    def set_path(self, path: Sequence[int], key_features: KeyFeatures, K) -> None:
        """Follow ``path`` (key-image ids) from its first key image; key_features: id -> Features.

        An empty path is ``stop()``. A Mapping must hold every id of the path.
        """
        path = [int(i) for i in path]
        if not path:
            self.stop()
            return
        if isinstance(key_features, Mapping):
            missing = [i for i in path if i not in key_features]
            if missing:
                raise VmrtError(f"PathFollower.set_path: no key-image features for ids {missing}")
            source: Callable[[int], Features] = key_features.__getitem__
        elif callable(key_features):
            source = key_features
        else:
            raise VmrtError("PathFollower.set_path: key_features must be a Mapping or a callable id -> Features, "
                            f"got {type(key_features).__name__}")
        self._K = _check_K(K)
        self._key_source = source
        self.path = path
        self._status = "following"
        self._last_nu_c = None
        self._last_com = None
        self._bad = 0
        self._reset_subtask(0)
        self._state = FollowerState("following", path[0], 0, len(path), law=self.law.name)

    def stop(self) -> None:
        """No path: zero velocity until the next set_path."""
        self.path = []
        self._status = "idle"
        self._reset_subtask(0)
        self._state = FollowerState(law=self.law.name)

    @property
    def state(self) -> FollowerState:
        """The state of the last step (or of set_path / stop)."""
        return self._state

    # ------------------------------------------------------------------ step

    def step(self, features: Features | None, head_angles) -> FollowerOutput:
        """One iteration of Algorithm 3 with the current features (None: no image) at head angles (yaw, pitch)."""
        self.mount.T_robot_camera(head_angles)  # validates the head angles (caller error: raises)
        if self._status in ("idle", "arrived"):
            return self._zero(replace(self._state, status=self._status, event="", bad_frames=0))
        event = ""
        pose = self._measure(features, self.path[self._index], self._previous)
        if pose is None and self.params.look_ahead and self._index + 1 < len(self.path):
            nxt = self._measure(features, self.path[self._index + 1], None)
            if nxt is not None and nxt.n_matches >= self.params.look_ahead_matches:
                self._reset_subtask(self._index + 1)
                pose, event = nxt, "look_ahead"
        if pose is None:
            return self._bad_frame(head_angles)
        scale = metric_scale(pose, self._K, self.params.scene_depth)
        if scale is None:
            return self._bad_frame(head_angles)
        J = self.mount.planar_jacobian(head_angles)
        if self._iteration == 0:
            self._h0 = self._matched_h0(LawInput(pose, self._K, scale.scale, 1.0, J), head_angles)
        h = transition(self._iteration, self._h0, self.params.transition_iterations)  # eq. (7)
        inp = LawInput(pose, self._K, scale.scale, h, J)
        nu_c = np.asarray(self.law(inp), dtype=float).reshape(6)
        if not np.all(np.isfinite(nu_c)):
            return self._bad_frame(head_angles)
        com_raw = self.mount.com_velocity(nu_c, head_angles)  # eq. (3)-(4)
        com = saturate(com_raw, self.params.limits)
        if np.any(com != com_raw):
            nu_c = nu_c * (float(np.max(np.abs(com))) / float(np.max(np.abs(com_raw))))

        if self._status == "lost":
            event = "resumed"
        self._status = "following"
        self._bad = 0
        self._last_nu_c = nu_c
        self._last_com = com
        self._previous = pose.decomposition  # continuity within the subtask (vision docs)
        epsilon = mean_pixel_error(pose.matches.pts_a, pose.matches.pts_b)  # eq. (8) on the inliers
        t_norm = float(np.linalg.norm(inp.t))
        angle = float(np.linalg.norm(pose.theta_u))
        state = FollowerState(
            "following", self.path[self._index], self._index, len(self.path), epsilon, h, pose.n_matches,
            0, self._iteration, t_norm, math.degrees(angle), scale.scale, 0, self.law.name, event,
        )
        self._iteration += 1
        last = self._index == len(self.path) - 1
        if last and self.params.arrival == "pose":
            done = self._arrival.update(*self._planar_error(inp.t, pose.theta_u, head_angles))
            count = self._arrival.count
        else:
            done = self._switch.update(epsilon)  # eq. (8), K consecutive iterations
            count = self._switch.count
        switch = "switch"
        if self.params.pose_switch and not last:  # beyond the paper: standing at the key image
            at_pose = self._arrival.update(*self._planar_error(inp.t, pose.theta_u, head_angles))
            if at_pose and not done:
                done, switch = True, "pose_switch"
        state = replace(state, below_threshold_count=count)
        if done and last:
            self._status = "arrived"
            self._state = replace(state, status="arrived", event="arrived")
            return self._zero(self._state)
        if done:
            self._reset_subtask(self._index + 1)
            state = replace(state, event=switch)
        self._state = state
        return FollowerOutput(nu_c, com, state)

    # ------------------------------------------------------------------ internals

    def _planar_error(self, t: np.ndarray, theta_u: np.ndarray, head_angles) -> tuple[np.ndarray, np.ndarray]:
        """What a planar motion can correct of the error to the key image, in the robot frame:
        the key camera's offset on the floor plane (x, y) and the rotation about the vertical."""
        R = self.mount.T_robot_camera(head_angles)[:3, :3]
        t_r = R @ np.asarray(t, dtype=float)  # the key camera's centre, robot axes
        w_r = R @ np.asarray(theta_u, dtype=float)  # axis-angle of R_a_b, robot axes (R w: the same rotation)
        return np.array([t_r[0], t_r[1], 0.0]), np.array([0.0, 0.0, w_r[2]])

    def _matched_h0(self, inp1: LawInput, head_angles) -> float:
        """h0 of this subtask: params.h0, or with h0_match the ratio n(last command) / n(this one at h = 1)
        clipped to [h0, 1], n(v) = max_i |v_i| / limit_i, so the command continues across the switch."""
        h0 = self.params.h0
        if not self.params.h0_match or self._last_com is None or h0 >= 1.0:
            return h0
        nu1 = np.asarray(self.law(inp1), dtype=float).reshape(6)
        if not np.all(np.isfinite(nu1)):
            return h0
        lim = np.asarray(self.params.limits)
        n1 = float(np.max(np.abs(self.mount.com_velocity(nu1, head_angles)) / lim))
        n_last = float(np.max(np.abs(self._last_com) / lim))
        return h0 if n1 <= 0.0 else min(1.0, max(h0, n_last / n1))

    def _reset_subtask(self, index: int) -> None:
        """Start subtask ``index``: h from h0, eq. (8) count and arrival test cleared, no previous."""
        self._index = index
        self._iteration = 0
        self._h0 = self.params.h0
        self._previous = None
        self._switch = SwitchRule(self.params.t_eps, self.params.switch_iterations)
        self._arrival = ArrivalTest(self.params.arrive_distance, self.params.arrive_angle,
                                    self.params.arrive_iterations)

    def _key(self, key_id: int) -> Features:
        try:
            f = self._key_source(key_id)
        except VmrtError:
            raise
        except Exception as exc:
            raise VmrtError(f"PathFollower: no features for key image {key_id}: {exc}") from None
        if not isinstance(f, Features):
            raise VmrtError(f"PathFollower: key image {key_id} gave {type(f).__name__}, not vmrt.vision.Features")
        return f

    def _measure(self, features: Features | None, key_id: int, previous) -> RelativePose | None:
        """The relative pose against one key image, or None for a bad frame."""
        if features is None or len(features) == 0:
            return None
        pose = self.estimate(features, self._key(key_id), self._K, previous=previous)
        if pose is None or pose.n_matches < self.params.min_matches:
            return None
        d = pose.decomposition
        if not (np.all(np.isfinite(d.t_a_b)) and np.all(np.isfinite(d.R_a_b)) and np.all(np.isfinite(d.theta_u))):
            return None
        return pose

    def _bad_frame(self, head_angles) -> FollowerOutput:
        """Hold the last output decaying (hold_iterations frames), then stop and report lost."""
        self._bad += 1
        self._switch.reset()  # eq. (8) needs consecutive good iterations
        self._arrival.reset()
        base = replace(FollowerState(law=self.law.name), key_image=self.path[self._index],
                       path_index=self._index, path_length=len(self.path), bad_frames=self._bad,
                       iteration=self._iteration)
        if self._bad <= self.params.hold_iterations and self._status != "lost":
            self._status = "holding"
            nu_c = np.zeros(6) if self._last_nu_c is None else self._last_nu_c * self.params.hold_decay ** self._bad
            self._state = replace(base, status="holding")
            com = saturate(self.mount.com_velocity(nu_c, head_angles), self.params.limits)
            return FollowerOutput(nu_c, com, self._state)
        event = "lost" if self._status != "lost" else ""
        self._status = "lost"
        self._previous = None
        self._iteration = 0  # h restarts when the key image is seen again
        self._last_nu_c = None
        self._last_com = None
        self._state = replace(base, status="lost", event=event, iteration=0)
        return self._zero(self._state)

    def _zero(self, state: FollowerState) -> FollowerOutput:
        return FollowerOutput(np.zeros(6), np.zeros(3), state)
