"""Algorithm 3 in closed loop without rendering: projected landmark features (vmrt.memory.synthetic),
the real vision core (relative_pose), the PathFollower, a kinematic planar robot.

A corridor, 11 key images 0.4 m apart on a 4 m path that drifts 0.6 m sideways (headings up
to 13 degrees); the robot starts 0.3 m to the left of key image 0's pose and 10 degrees off.
Each 5 Hz iteration: features of the current camera (0.5 px noise), step, integrate the
commanded (vx, vy, wz) with 5 % tracking noise. Seeded, deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from vmrt.memory.synthetic import DEFAULT_K, LandmarkWorld
from vmrt.servoing import CameraMount, FollowerParams, PathFollower
from vmrt.servoing.kinematics import LIMITS
from vmrt.transforms import planar_pose
from vmrt_sim.model import NAO_URDF

K = DEFAULT_K
DT = 0.2  # s per servo iteration
HEAD = (0.0, 0.0)
START = (-0.1, 0.3, math.radians(10.0))  # 0.32 m from key image 0, 10 degrees off
SPACING, LENGTH, SHIFT = 0.4, 4.0, 0.6


def key_poses():
    """(x, y, yaw) of the key images: an S-curve from (0, 0) to (LENGTH, SHIFT), tangent headings."""
    out = []
    for i in range(int(round(LENGTH / SPACING)) + 1):
        x = i * SPACING
        y = SHIFT / 2 * (1 - math.cos(math.pi * x / LENGTH))
        out.append((x, y, math.atan(SHIFT / 2 * math.pi / LENGTH * math.sin(math.pi * x / LENGTH))))
    return out


@dataclass
class Run:
    status: str
    visited: list[int]
    final_error_m: float
    final_yaw_error_deg: float
    time_s: float
    cruise_mps: float
    max_path_error_m: float
    largest_switch_jump: float  # max over switches of max_i |delta com_i| / limit_i
    com: np.ndarray


def _distance_to_path(x, y, keys):
    best = math.inf
    for (ax, ay, _), (bx, by, _) in zip(keys, keys[1:]):
        d = np.array([bx - ax, by - ay])
        s = np.clip(np.dot([x - ax, y - ay], d) / (d @ d), 0, 1)
        best = min(best, math.hypot(x - ax - s * d[0], y - ay - s * d[1]))
    return best


def simulate(law="pbvs", params=None, seed=0, max_steps=900) -> Run:
    rng = np.random.default_rng(seed)
    world = LandmarkWorld.corridor(seed=0)
    mount = CameraMount(NAO_URDF)
    T_rc = mount.T_robot_camera(HEAD)
    cam = lambda x, y, yaw: planar_pose(x, y, yaw) @ T_rc  # noqa: E731
    keys = key_poses()
    kf = {i: world.features(cam(*p), K, rng=rng, max_features=500, noise_px=0.3, flip_bits=0)
          for i, p in enumerate(keys)}
    follower = PathFollower(mount, law, params or FollowerParams())
    follower.set_path(list(kf), kf, K)
    x, y, yaw = START
    com, visited, switches, path_err = [], [], [], []
    for k in range(max_steps):
        feats = world.features(cam(x, y, yaw), K, rng=rng, max_features=500, noise_px=0.5, flip_bits=0)
        out = follower.step(feats, HEAD)
        s = out.state
        assert np.all(np.isfinite(out.com_velocity)) and np.all(np.abs(out.com_velocity) <= np.array(LIMITS) + 1e-12)
        com.append(out.com_velocity)
        if not visited or visited[-1] != s.key_image:
            visited.append(s.key_image)
        if s.event == "switch":
            switches.append(k)
        if s.key_image >= 1:
            path_err.append(_distance_to_path(x, y, keys))
        if s.status in ("arrived", "lost"):
            break
        vx, vy, wz = out.com_velocity * (1.0 + rng.normal(0, 0.05, 3))  # the walk tracks within ~5 %
        c, sn = math.cos(yaw), math.sin(yaw)
        x, y, yaw = x + (c * vx - sn * vy) * DT, y + (sn * vx + c * vy) * DT, yaw + wz * DT
    com = np.array(com)
    gx, gy, gyaw = keys[-1]
    speed = np.hypot(com[:, 0], com[:, 1])
    n = len(speed)
    lim = np.array(LIMITS)
    jumps = [np.max(np.abs(com[i + 1] - com[i]) / lim) for i in switches if i + 1 < n]
    return Run(s.status, visited, math.hypot(x - gx, y - gy), math.degrees(yaw - gyaw), n * DT,
               float(np.median(speed[n // 5: 4 * n // 5])), max(path_err), max(jumps), com)


@pytest.fixture(scope="module")
def runs():
    return {"pbvs": simulate("pbvs"), "ibvs": simulate("ibvs"), "pbvs_h_off": simulate("pbvs", FollowerParams(h0=1.0))}


@pytest.mark.parametrize("law", ["pbvs", "ibvs"])
def test_reaches_the_last_key_image(runs, law):
    r = runs[law]
    assert r.status == "arrived"
    assert r.visited == list(range(len(key_poses())))  # every key image, in order
    assert r.final_error_m < 0.05 and abs(r.final_yaw_error_deg) < 2.0
    assert 0.045 <= r.cruise_mps <= 0.1  # a useful walking speed with the default gains


def test_ibvs_follows_the_same_path_as_pbvs(runs):
    p, i = runs["pbvs"], runs["ibvs"]
    assert p.max_path_error_m < 0.12 and i.max_path_error_m < 0.12
    assert abs(p.final_error_m - i.final_error_m) < 0.03


def test_smooth_transition_cuts_the_velocity_jump_at_switches(runs):
    on, off = runs["pbvs"], runs["pbvs_h_off"]
    assert off.status == "arrived"
    assert 3.0 * on.largest_switch_jump <= off.largest_switch_jump
