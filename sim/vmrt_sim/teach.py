"""The supervised teaching phase: drive a route in kinematic mode and record camera images
with their ground-truth poses (what the visual memory is built from).

>>> run = teach_route("corridor", build_world("corridor").routes["first_leg"], speed=0.15, frame_hz=5)
>>> run.save("/tmp/teach_corridor"); run2 = TeachRun.load("/tmp/teach_corridor")

The robot follows the route with a pure-pursuit controller (velocity commands vx, wz in
the body frame, as a walking robot would get), so frames come at the speed and heading a
real teach drive would have. A :class:`~vmrt_sim.routes.RouteGraph` is driven branch by
branch; each frame records its branch name.

On disk: ``<folder>/frames.json`` (world, seed, route, and per frame: index, stamp (s),
image file, K (3x3), T_world_camera (4x4, optical frame), T_world_torso, branch) and
``<folder>/images/<index>.png`` (RGB written as PNG).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vmrt.errors import VmrtError

from .core import Simulation
from .params import CameraParams
from .routes import Route, RouteGraph
from .worlds import World, build_world


@dataclass
class TeachFrame:
    """One recorded image: ``stamp`` (s of teach time), RGB ``image``, ``K`` (3x3 px),
    ``T_world_camera`` (4x4, optical frame), ``branch`` name, ``T_world_torso`` (4x4)."""

    stamp: float
    image: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    branch: str = "main"
    T_world_torso: np.ndarray | None = None


@dataclass
class TeachRun:
    frames: list[TeachFrame] = field(default_factory=list)
    world: str = ""
    seed: int = 0
    route: dict[str, Any] = field(default_factory=dict)

    def branch(self, name: str) -> list[TeachFrame]:
        return [f for f in self.frames if f.branch == name]

    def save(self, folder: str | Path) -> Path:
        """Write images/<index>.png and frames.json into ``folder`` (created)."""
        root = Path(folder)
        (root / "images").mkdir(parents=True, exist_ok=True)
        rows = []
        for i, f in enumerate(self.frames):
            name = f"images/{i:06d}.png"
            if not cv2.imwrite(str(root / name), np.ascontiguousarray(f.image[:, :, ::-1])):
                raise VmrtError(f"{root / name}: cannot write image")
            rows.append({
                "index": i, "stamp": f.stamp, "image": name, "branch": f.branch,
                "K": np.asarray(f.K).tolist(), "T_world_camera": np.asarray(f.T_world_camera).tolist(),
                "T_world_torso": None if f.T_world_torso is None else np.asarray(f.T_world_torso).tolist(),
            })
        meta = {"format": "vmrt.teach/1", "world": self.world, "seed": self.seed, "route": self.route,
                "frames": rows}
        (root / "frames.json").write_text(json.dumps(meta, indent=1))
        return root

    @classmethod
    def load(cls, folder: str | Path) -> TeachRun:
        root = Path(folder)
        p = root / "frames.json"
        if not p.is_file():
            raise VmrtError(f"{p}: not found (not a teach run folder?)")
        try:
            meta = json.loads(p.read_text())
            rows = meta["frames"]
        except (ValueError, KeyError, TypeError) as e:
            raise VmrtError(f"{p}: corrupt teach run ({e})") from None
        frames = []
        for r in rows:
            try:
                img_path = root / r["image"]
                K = np.asarray(r["K"], float).reshape(3, 3)
                T = np.asarray(r["T_world_camera"], float).reshape(4, 4)
                Tt = None if r.get("T_world_torso") is None else np.asarray(r["T_world_torso"], float).reshape(4, 4)
                stamp, branch = float(r["stamp"]), str(r.get("branch", "main"))
            except (KeyError, TypeError, ValueError) as e:
                where = r.get("index", "?") if isinstance(r, dict) else "?"
                raise VmrtError(f"{p}: frame {where}: bad entry ({e})") from None
            bgr = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise VmrtError(f"{img_path}: missing or unreadable image")
            frames.append(TeachFrame(stamp, np.ascontiguousarray(bgr[:, :, ::-1]), K, T, branch, Tt))
        return cls(frames, str(meta.get("world", "")), int(meta.get("seed", 0)), meta.get("route", {}))


class PurePursuit:
    """Follow an (N, 3) path of (x, y, yaw) at ``speed`` m/s with look-ahead ``lookahead`` m.

    Pure pursuit: wz = 2 v sin(alpha) / L_d, alpha the bearing of the look-ahead point in
    the body frame. Turns in place when alpha exceeds ``turn_in_place`` rad. Progress is
    tracked along the path index so closed loops (start = end) finish after one lap.
    """

    def __init__(self, path: np.ndarray, speed: float, lookahead: float = 0.3, max_wz: float = 1.0,
                 turn_in_place: float = 1.2, goal_tol: float = 0.03) -> None:
        self.P = np.asarray(path, float)
        if self.P.ndim != 2 or self.P.shape[0] < 2:
            raise VmrtError("PurePursuit: the path needs at least two poses")
        self.speed, self.Ld, self.max_wz = float(speed), float(lookahead), float(max_wz)
        self.turn_in_place, self.goal_tol = float(turn_in_place), float(goal_tol)
        self.idx = 0
        ds = np.linalg.norm(np.diff(self.P[:, :2], axis=0), axis=1)
        self.s = np.r_[0.0, np.cumsum(ds)]
        self.done = False

    def command(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        P, s = self.P, self.s
        hi = int(np.searchsorted(s, s[self.idx] + 4 * self.Ld))
        win = P[self.idx : hi + 1, :2]
        self.idx += int(np.argmin(np.hypot(win[:, 0] - x, win[:, 1] - y)))
        end = P[-1, :2]
        d_end = math.hypot(end[0] - x, end[1] - y)
        if self.idx >= len(P) - 2 and d_end < max(self.goal_tol, 0.5 * (s[1] - s[0]) + 1e-3) or (
                self.idx >= len(P) - 1):
            self.done = True
            return 0.0, 0.0, 0.0
        j = int(np.searchsorted(s, s[self.idx] + self.Ld))
        tx, ty = P[min(j, len(P) - 1), :2]
        dx, dy = tx - x, ty - y
        c, sn = math.cos(yaw), math.sin(yaw)
        bx, by = c * dx + sn * dy, -sn * dx + c * dy
        alpha = math.atan2(by, bx)
        Ld = max(1e-6, math.hypot(bx, by))
        v = min(self.speed, 1.5 * (s[-1] - s[self.idx]) + 0.02)
        if abs(alpha) > self.turn_in_place:
            return 0.0, 0.0, math.copysign(self.max_wz, alpha)
        wz = float(np.clip(2.0 * v * math.sin(alpha) / Ld, -self.max_wz, self.max_wz))
        return v, 0.0, wz


def teach_route(world: World | str, route: Route | RouteGraph, speed: float = 0.15, frame_hz: float = 5.0,
                sway: bool = True, seed: int = 0, width: int = 640, height: int = 480,
                control_dt: float = 0.02, lookahead: float = 0.3, max_time: float | None = None,
                sim: Simulation | None = None, progress: Callable[[float], None] | None = None,
                camera: CameraParams | None = None) -> TeachRun:
    """Drive ``route`` (or every branch of a graph) in kinematic mode, recording frames.

    Frames every 1/``frame_hz`` s of simulated time; ``stamp`` runs on across branches.
    ``max_time`` (s per branch) defaults to 3 x the branch length / speed + 20 s.
    ``progress(fraction)`` is called with the share of the route's length driven so far.
    ``camera``: the camera model the frames are seen through (None: the ideal camera).
    """
    if speed <= 0 or frame_hz <= 0:
        raise VmrtError(f"teach_route: speed and frame_hz must be > 0 (got {speed}, {frame_hz})")
    w = world if isinstance(world, World) else build_world(world, seed=seed)
    own = sim is None
    if sim is None:
        sim = Simulation(w, mode="kinematic", sway=sway, seed=seed, width=width, height=height, camera=camera)
    elif sim.mode != "kinematic":
        raise VmrtError("teach_route: the simulation must be in kinematic mode")
    if isinstance(route, RouteGraph):
        branches = dict(route.branches)
        desc = {"graph": route.name, **route.to_dict()}
    else:
        branches = {route.name or "main": route}
        desc = {"name": route.name, **route.to_dict()}
    run = TeachRun(world=w.name, seed=w.seed, route=desc)
    K = sim.camera_intrinsics()
    offset = 0.0
    period = 1.0 / frame_hz
    total = sum(r.length for r in branches.values()) or 1.0
    driven = 0.0
    try:
        for bname, r in branches.items():
            P = r.poses(0.01)
            sim.reset(*P[0])
            ctl = PurePursuit(P, speed, lookahead)
            limit = max_time if max_time is not None else 3.0 * r.length / speed + 20.0
            next_frame = 0.0
            while True:
                if sim.time + 1e-9 >= next_frame:
                    img = sim.render_camera()
                    run.frames.append(TeachFrame(offset + sim.time, img, K.copy(), sim.T_world_camera(), bname,
                                                 sim.T_world_torso()))
                    next_frame += period
                    if progress is not None:
                        progress(min(1.0, (driven + ctl.s[ctl.idx] / max(ctl.s[-1], 1e-9) * r.length) / total))
                if ctl.done or sim.time > limit:
                    break
                sim.set_base_velocity(*ctl.command(*sim.base_pose()))
                sim.step(control_dt)
            if not ctl.done:
                raise VmrtError(f"teach_route: branch {bname!r} not finished after {limit:.0f} s")
            offset += sim.time + period
            driven += r.length
    finally:
        if own:
            sim.close()
    return run
