"""Robustness (issue 19): localization and navigation under what a real robot meets.

Run:  python tools/bench_robustness.py --starts 1   (every condition; 20 min for the renders the first time,
                                                   then ~5 min of localization and 2-4 min per navigation)
      python tools/bench_robustness.py --quick      (two conditions, 2.5 m of route, no navigation: ~40 s)
      python tools/bench_robustness.py --only plain+noise+blur,another_day --starts 5
      python tools/bench_robustness.py --no-nav     (localization only: a few minutes once cached)

World: the office floor (``vmrt_sim.worlds.builtin.office``: a 3 m wide corridor around a block of
offices), textured or plain, and its "another day" (``WorldSpec.another_day``: the lights changed,
a few objects moved). Route: 9 m along the south corridor and 4.5 m round the corner (corners
rounded, 1 m radius). The camera model (``vmrt_sim.params.CameraParams``) is the condition's, on
the teach drive and on the repeat, with different noise seeds.

Conditions (teach camera -> repeat camera; the memory is always taught on day 1):

- clean, noise (shot + read noise at gain 1), blur (the camera's motion over a 1/60 s exposure:
  the walk at 0.1-0.15 m/s, turning up to 0.2 rad/s, the gait's sway), exposure (auto-exposure,
  the repeat in a room at 40 % of the light): the textured office;
- plain (the plain office), plain+noise+blur (the targets' condition), another_day (taught on day
  1, repeated on day 2), all (plain, day 2, noise, blur, exposure together).

Localization, per condition, the paper's procedure (``LocalizerParams.paper()``: Algorithm 2 as
published: exhaustive, every homography, no acceptance test) and ours (``LocalizerParams()``) on
the same queries:

- grid: base points along the route, lateral offsets 0, 0.25, 0.5, 0.75, 1.0 m and headings
  0, 10, 20, 30 degrees off the route (each sign drawn at random; a pose that is not free is
  mirrored, else left out), seen while walking (blur); success = the chosen key image is within
  one (on the route's order) of the first key image ahead of the base point; "near" = the
  queries within 0.7 m and 15 degrees;
- outside: views of places outside the memory (the same layout under another seed, another
  world of the same appearance): refused = "not localized";
- why a query failed: ``too few matches`` (not localized, or no right key image with more than
  mu matches), ``retrieval miss`` (ours: no right key image in the verified shortlist), ``wrong
  decomposition`` (the chosen key image's estimated direction has the wrong sign), ``near miss``
  (another key image won, within 0.7 m along the route of the right one: in a dense memory,
  such as the plain world's, "within one key image" is a few decimetres), ``look-alike``
  (another place further away won: repeated structure).

Navigation, ours (the paper's procedure differs only in the first localization), on the
kinematic simulator (the base moved by the servoing's velocity, a gait-like sway): `vmrt up`
as a user starts it (vmrt.experiments.sessions.vmrt_up), configs/robust_plain_world.yaml for
plain+noise+blur (its own camera) and configs/kinematic.yaml with ``sim.params.camera`` for the
others, the condition's repeat world and the bench's memory set on the command line; from
starts along the first leg, 0.3 m and 10 degrees off it, to the key image 1.5 m ahead;
arrived = the mission's outcome ``arrived`` within 10 cm (its mission.json). ``--starts`` per
condition (plain+noise+blur: at least 5, the target's); each takes 2-4 min of wall time here
(the blurred camera renders about 5 times per image).

Renders are cached as features (``--cache``, default ``$VMRT_CACHE/bench_robustness``) keyed by
the sources of the camera, the simulator, the worlds, the features and this script's conditions;
memories also by the memory builder and the matcher. The last stdout line is one JSON object of
headline figures.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parent.parent
BENCH_VERSION = 1  # bump when conditions, route, grid or outcome rules change (invalidates the cache)
LATERAL = (0.0, 0.25, 0.5, 0.75, 1.0)  # m
HEADING = (0.0, 10.0, 20.0, 30.0)  # degrees
NEAR = (0.7, 15.0)  # the targets' "within 0.7 m and 15 degrees"
TEACH_STEP = 0.1  # m between teach frames
TEACH_SPEED, QUERY_SPEED, QUERY_TURN = 0.15, 0.1, 0.2  # m/s, m/s, rad/s (the walk during an exposure)
SIGN_AMBIGUOUS = 0.1  # m: |t_z| below this, either direction is right
NEAR_MISS_M = 0.7  # m along the route: a wrong key image this close is a near miss, not a look-alike
NAV_OFFSET, NAV_HEADING, NAV_AHEAD = 0.3, 10.0, 1.5  # m, degrees, m
ARRIVED_M = 0.10
TARGETS = {"nav_arrived": ("plain+noise+blur", 4, 5), "near_success": ("plain+noise+blur", 90.0),
           "another_day_success": ("another_day", 85.0)}

NOISE = {"noise": {"enabled": True}}
BLUR = {"blur": {"enabled": True}}
AE = {"exposure": {"enabled": True, "auto": True}}
DARK = {"exposure": {"enabled": True, "auto": True, "light": 0.4}}


def merged(*parts: dict) -> dict:
    out: dict = {}
    for p in parts:
        for k, v in p.items():
            out[k] = {**out.get(k, {}), **v}
    return out


@dataclass(frozen=True)
class Condition:
    name: str
    appearance: str  # "textured" | "plain"
    day: int | None  # the repeat's "another day" seed (the memory is taught on day 1)
    teach: dict  # CameraParams of the teach drive (empty: the ideal camera)
    repeat: dict  # and of the repeat
    note: str


CONDITIONS = (
    Condition("clean", "textured", None, {}, {}, "the simulator as it was"),
    Condition("noise", "textured", None, NOISE, NOISE, "shot + read noise, gain 1"),
    Condition("blur", "textured", None, BLUR, BLUR, "motion blur over 1/60 s"),
    Condition("exposure", "textured", None, AE, DARK, "auto-exposure; repeat at 40 % light"),
    Condition("plain", "plain", None, {}, {}, "the plain office"),
    Condition("plain+noise+blur", "plain", None, merged(NOISE, BLUR), merged(NOISE, BLUR), "the targets' condition"),
    Condition("another_day", "plain", 2, {}, {}, "taught day 1, repeated day 2"),
    Condition("all", "plain", 2, merged(NOISE, BLUR, AE), merged(NOISE, BLUR, DARK), "plain, day 2, noise, blur, "
              "exposure"),
)
QUICK = ("clean", "plain+noise+blur")
QUICK_LENGTH = 2.5  # m of route in --quick (the grid's one base point lies 0.6-1.3 m along it)


# -- the world and its route --------------------------------------------------------------
def rounded(points, radius: float, step: float = 0.05) -> list[tuple[float, float]]:
    """A polyline with its corners replaced by circular arcs of ``radius``."""
    P = [np.asarray(p, float) for p in points]
    out = [tuple(P[0])]
    for a, b, c in zip(P[:-2], P[1:-1], P[2:]):
        u, v = (b - a) / np.linalg.norm(b - a), (c - b) / np.linalg.norm(c - b)
        turn = math.atan2(u[0] * v[1] - u[1] * v[0], float(u @ v))
        d = radius * math.tan(abs(turn) / 2)
        p0 = b - u * d
        centre = p0 + radius * np.sign(turn) * np.array([-u[1], u[0]])
        a0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0]) if radius > 0 else 0.0
        n = max(2, int(math.ceil(radius * abs(turn) / step)))
        out.append(tuple(p0))
        out += [(centre[0] + radius * math.cos(a0 + turn * i / n), centre[1] + radius * math.sin(a0 + turn * i / n))
                for i in range(1, n + 1)]
    out.append(tuple(P[-1]))
    return [(float(x), float(y)) for x, y in out]


def world_spec(appearance: str, day: int | None, length: float | None = None) -> dict:
    """The office of ``appearance`` with the bench's route ``teach`` (cut at ``length`` m)."""
    from vmrt_sim.worlds.builtin import office

    spec = office(appearance)
    if day is not None:
        spec = spec.another_day(seed=day)
    d = spec.to_dict()
    pts = rounded([(1.5, 1.5), (10.5, 1.5), (10.5, 6.0)], 1.0)
    if length is not None:  # the first ``length`` m
        P = np.asarray(pts)
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(P, axis=0).T))]
        j = int(np.searchsorted(s, length))
        end = P[j - 1] + (P[j] - P[j - 1]) * (length - s[j - 1]) / (s[j] - s[j - 1])
        pts = [(float(x), float(y)) for x, y in [*P[:j], end]]
    d["routes"] = {**d["routes"], "teach": {"points": [[float(x), float(y)] for x, y in pts]}}
    return d


def route_poses(world) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) base poses every TEACH_STEP m along the route and their arc lengths."""
    P = np.asarray(world.routes["teach"].poses(TEACH_STEP))
    return P, np.r_[0.0, np.cumsum(np.hypot(*np.diff(P[:, :2], axis=0).T))]


# -- rendering, as features, cached -------------------------------------------------------
def _source_hash(modules, extra: str) -> str:
    h = hashlib.sha1(f"{BENCH_VERSION} {extra}".encode())
    for mod in modules:
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:10]


def cache_tags() -> tuple[str, str]:
    """(views, memories): views depend on the camera, the simulator, the worlds, the features;
    memories also on the builder and the matcher."""
    import vmrt.memory.build as mb
    import vmrt.vision.features as vf
    import vmrt.vision.matching as vm
    import vmrt_sim.camera as sc
    import vmrt_sim.core as co
    import vmrt_sim.params as sp
    import vmrt_sim.textures as tx
    import vmrt_sim.worlds.build as wb
    import vmrt_sim.worlds.builtin as wbi
    import vmrt_sim.worlds.spec as ws

    conds = repr(CONDITIONS)
    views = _source_hash((sc, co, sp, tx, wb, wbi, ws, vf), conds)
    return views, _source_hash((sc, co, sp, tx, wb, wbi, ws, vf, mb, vm), conds)


@dataclass
class Views:
    """Features of rendered views: keypoints, descriptors, T_world_camera, corners (uncapped
    Shi-Tomasi count) per view, and the exposure (time, gain) each was taken at."""

    kp: list
    desc: list
    T: np.ndarray
    corners: np.ndarray
    exposure: np.ndarray
    K: np.ndarray

    def features(self, i: int, method: str):
        from vmrt.vision.features import Features

        return Features(self.kp[i], self.desc[i], method, (640, 480))


def _save_views(path: Path, v: Views) -> None:
    arrays = {"n": np.array(len(v.kp)), "T": v.T, "corners": v.corners, "exposure": v.exposure, "K": v.K}
    for i, (k, d) in enumerate(zip(v.kp, v.desc)):
        arrays[f"kp{i}"], arrays[f"d{i}"] = k, d
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def _load_views(path: Path) -> Views | None:
    if not path.is_file():
        return None
    with np.load(path) as z:
        n = int(z["n"])
        return Views([z[f"kp{i}"] for i in range(n)], [z[f"d{i}"] for i in range(n)], z["T"], z["corners"],
                     z["exposure"], z["K"])


def render_views(path: Path, world, camera: dict, seed: int, shots: list[dict], method: str) -> Views:
    """Features of ``shots`` (render_at keyword arguments) in ``world`` through ``camera`` (a
    CameraParams dict, noise seeded with ``seed``), in order (auto-exposure runs along them)."""
    import cv2

    from vmrt.vision.features import GfttParams, make_extractor
    from vmrt_sim.core import Simulation
    from vmrt_sim.params import CameraParams

    have = _load_views(path)
    if have is not None and len(have.kp) == len(shots):
        return have
    cam = CameraParams.model_validate({**camera, "seed": seed}) if camera else None
    ext = make_extractor(method)
    g = GfttParams()
    kp, desc, Ts, corners, expo = [], [], [], [], []
    with Simulation(world, mode="kinematic", camera=cam) as sim:
        K = sim.camera_intrinsics()
        for shot in shots:
            t, gain = (sim.camera.state.time_s, sim.camera.state.gain) if sim.camera is not None else (1 / 60, 1.0)
            img, T = sim.render_at(**shot)
            f = ext.extract(img)
            gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
            c = cv2.goodFeaturesToTrack(gray, 20000, g.quality_level, g.min_distance, blockSize=g.block_size)
            kp.append(f.keypoints)
            desc.append(f.descriptors)
            Ts.append(T)
            corners.append(0 if c is None else len(c))
            expo.append((t, gain))
    v = Views(kp, desc, np.asarray(Ts), np.asarray(corners), np.asarray(expo), K)
    _save_views(path, v)
    return v


def walking(rng: np.random.Generator, pose, speed: float, wz: float, phase: float | None = None) -> dict:
    """render_at arguments of a view at ``pose`` seen while walking (speed, turning wz, the
    gait's sway at ``phase``, random when None)."""
    x, y, yaw = (float(v) for v in pose)
    ph = float(rng.uniform(0, 2 * math.pi)) if phase is None else float(phase)
    return {"x": x, "y": y, "yaw": yaw, "sway_phase": ph, "velocity": (speed, 0.0, wz)}


def teach_shots(poses: np.ndarray, s: np.ndarray) -> list[dict]:
    """The teach drive: every TEACH_STEP m at TEACH_SPEED, turning with the route, swaying."""
    from vmrt_sim.core import Sway

    dyaw = np.gradient(np.unwrap(poses[:, 2]), s, edge_order=1) if len(s) > 1 else np.zeros(len(s))
    period = Sway().step_period
    rng = np.random.default_rng(0)
    return [walking(rng, p, TEACH_SPEED, float(dyaw[i] * TEACH_SPEED), math.pi * s[i] / TEACH_SPEED / period)
            for i, p in enumerate(poses)]


@dataclass
class Query:
    kind: str  # "grid" | "outside"
    shot: dict
    lateral: float = 0.0
    heading: float = 0.0
    s: float = 0.0  # arc length of the base point
    source: str = ""


def grid_queries(world, poses, s, n_base: int, rng) -> list[Query]:
    keep = (s > 0.6) & (s < s[-1] - 1.2)
    idx = np.flatnonzero(keep)
    base = idx[np.linspace(0, len(idx) - 1, n_base).round().astype(int)]
    out = []
    for b in base:
        x0, y0, yaw0 = poses[b]
        for lat in LATERAL:
            for hd in HEADING:
                sl, sh = rng.choice([-1.0, 1.0]), rng.choice([-1.0, 1.0])
                for sign in (sl, -sl):
                    x, y = x0 - math.sin(yaw0) * sign * lat, y0 + math.cos(yaw0) * sign * lat
                    if world.is_free(x, y, 0.3):
                        wz = float(rng.uniform(-QUERY_TURN, QUERY_TURN))
                        out.append(Query("grid", walking(rng, (x, y, yaw0 + sh * math.radians(hd)), QUERY_SPEED, wz),
                                         lat, hd, float(s[b])))
                        break
    return out


def outside_queries(appearance: str, n: int, rng) -> list[tuple[dict | str, int, list[Query]]]:
    """Views outside the memory: n/2 in the same layout under another seed (near the route,
    route-like headings), n/2 in another world of the same appearance."""
    from vmrt_sim.worlds import build_world

    same = world_spec(appearance, None)
    w = build_world(same, seed=1000)
    poses, _ = route_poses(w)
    a = []
    for _ in range(n // 2):
        x, y, yaw = poses[rng.integers(len(poses))]
        lat, hd = rng.uniform(-0.8, 0.8), rng.uniform(-0.5, 0.5)
        x, y = x - math.sin(yaw) * lat, y + math.cos(yaw) * lat
        if w.is_free(x, y, 0.3):
            a.append(Query("outside", walking(rng, (x, y, yaw + hd), QUERY_SPEED, 0.0), source="same_layout"))
    other = "corridor" if appearance == "textured" else "plain_corridor"
    wo = build_world(other, seed=2000)
    b = [Query("outside", walking(rng, wo.sample_free_pose(rng), QUERY_SPEED, 0.0), source="other_world")
         for _ in range(n - n // 2)]
    return [(same, 1000, a), (other, 2000, b)]


# -- one condition -------------------------------------------------------------------------
@dataclass
class Case:
    cond: Condition
    memory: object
    memory_folder: Path
    key_s: dict  # key id -> arc length
    order: list  # key ids along the route
    queries: list = field(default_factory=list)
    features: list = field(default_factory=list)
    T: list = field(default_factory=list)
    world_file: Path | None = None
    teach_corners: np.ndarray | None = None
    query_corners: np.ndarray | None = None
    exposure: np.ndarray | None = None


def prepare(cond: Condition, cache: Path, tags, *, length: float | None, n_base: int, n_outside: int,
            method: str, log) -> Case:
    import yaml

    from vmrt.memory import load_memory, save_memory
    from vmrt.memory.build import build_memory
    from vmrt.memory.retrieval import BowIndex
    from vmrt_sim.worlds import build_world

    t0 = time.time()
    suffix = "" if length is None else f"_{length:g}m"
    vdir = cache / tags[0] / cond.name.replace("+", "_")
    day1 = world_spec(cond.appearance, None, length)
    w1 = build_world(day1, seed=0)
    poses, s = route_poses(w1)
    teach = render_views(vdir / f"teach{suffix}.npz", w1, cond.teach, 1, teach_shots(poses, s), method)
    folder = cache / tags[1] / f"memory_{cond.name.replace('+', '_')}{suffix}"
    if (folder / "memory.json").is_file():
        mem = load_memory(folder, load_images=False)
    else:
        @dataclass
        class _Frame:
            stamp: float
            image: object
            K: np.ndarray
            branch: str
            T_world_camera: np.ndarray
            features: object

        frames = [_Frame(i * TEACH_STEP / TEACH_SPEED, None, teach.K, "teach", teach.T[i], teach.features(i, method))
                  for i in range(len(teach.kp))]
        mem = build_memory(frames)
        save_memory(mem, folder, retrieval=BowIndex.build(mem), keep_images=False)
    key_s = {}
    for k in mem:
        i = int(np.argmin(np.linalg.norm(teach.T[:, :3, 3] - k.T_world_camera[:3, 3], axis=1)))
        key_s[k.id] = float(s[i])
    order = sorted(key_s, key=lambda k: (key_s[k], k))
    repeat = world_spec(cond.appearance, cond.day, length)
    w2 = build_world(repeat, seed=0) if cond.day is not None else w1
    world_file = cache / tags[0] / f"world_{cond.appearance}_day{cond.day or 1}{suffix}.yaml"
    world_file.parent.mkdir(parents=True, exist_ok=True)
    world_file.write_text(yaml.safe_dump(repeat, sort_keys=False))
    rng = np.random.default_rng([BENCH_VERSION, 19])
    grid = grid_queries(w2, poses, s, n_base, rng)
    case = Case(cond, mem, folder, key_s, order, world_file=world_file, teach_corners=teach.corners)
    gv = render_views(vdir / f"grid{suffix}_{n_base}.npz", w2, cond.repeat, 2, [q.shot for q in grid], method)
    case.queries += grid
    case.features += [gv.features(i, method) for i in range(len(grid))]
    case.T += list(gv.T)
    corners, exposure = [gv.corners], [gv.exposure]
    for j, (spec, seed, qs) in enumerate(outside_queries(cond.appearance, n_outside, rng)):
        if not qs:
            continue
        ov = render_views(vdir / f"outside{suffix}_{n_outside}_{j}.npz", build_world(spec, seed=seed), cond.repeat,
                          3 + j, [q.shot for q in qs], method)
        case.queries += qs
        case.features += [ov.features(i, method) for i in range(len(qs))]
        case.T += list(ov.T)
    case.query_corners = np.concatenate(corners)
    case.exposure = np.concatenate(exposure)
    log(f"  {cond.name}: memory {len(mem)} key images from {len(teach.kp)} frames, {len(grid)} grid + "
        f"{len(case.queries) - len(grid)} outside queries ({time.time() - t0:.0f} s)")
    return case


def paper_params():
    """Algorithm 2 as published: every key image, every homography, none of our additions."""
    from vmrt.memory import LocalizerParams

    return LocalizerParams.paper()


def true_tz(mem, key_id: int, T_query: np.ndarray) -> float:
    Tk = mem.key(key_id).T_world_camera
    return float((T_query[:3, :3].T @ (Tk[:3, 3] - T_query[:3, 3]))[2])


def judge(case: Case, i: int, r, mu: int) -> dict:
    q, T = case.queries[i], case.T[i]
    out = {"kind": q.kind, "lateral": q.lateral, "heading": q.heading, "ms": r.timings_ms["total"],
           "localized": r.localized}
    if q.kind == "outside":
        out["refused"], out["source"] = not r.localized, q.source
        return out
    order = case.order
    ahead = next((k for k in order if case.key_s[k] >= q.s), order[-1])
    ia = order.index(ahead)
    right = set(order[max(0, ia - 1): ia + 2])
    ok = r.localized and r.key_id in right
    out["success"] = bool(ok)
    if ok:
        return out
    pairs = {p.key_id: p for p in r.pairs}
    if not r.localized:
        cause = "too few matches"
    elif not right & set(pairs):
        cause = "retrieval miss"
    elif max(pairs[k].n_matches for k in right & set(pairs)) <= mu:
        cause = "too few matches"
    else:
        tz = true_tz(case.memory, r.key_id, T)
        d = pairs[r.key_id].direction if r.key_id in pairs else 0
        cause = "wrong decomposition" if abs(tz) >= SIGN_AMBIGUOUS and d != 0 and (tz > 0) != (d > 0) else "look-alike"
        if cause == "look-alike" and abs(case.key_s[r.key_id] - case.key_s[ahead]) <= NEAR_MISS_M:
            cause = "near miss"
    out["cause"] = cause
    return out


def localize(case: Case, params, index) -> list[dict]:
    from vmrt.memory import Localizer

    loc = Localizer(case.memory, params, index=index)
    return [judge(case, i, loc.localize(features=f), params.mu) for i, f in enumerate(case.features)]


def summary(rows: list[dict]) -> dict:
    grid = [r for r in rows if r["kind"] == "grid"]
    near = [r for r in grid if r["lateral"] <= NEAR[0] + 1e-9 and r["heading"] <= NEAR[1] + 1e-9]
    out = [r for r in rows if r["kind"] == "outside"]
    causes: dict[str, int] = {}
    for r in grid:
        if not r["success"]:
            causes[r["cause"]] = causes.get(r["cause"], 0) + 1

    def pct(xs, key):
        return 100.0 * sum(x[key] for x in xs) / len(xs) if xs else float("nan")

    by_lat = {lat: pct([r for r in grid if r["lateral"] == lat], "success") for lat in LATERAL}
    by_head = {hd: pct([r for r in grid if r["heading"] == hd], "success") for hd in HEADING}
    refused_by = {src: pct([r for r in out if r["source"] == src], "refused") for src in ("same_layout", "other_world")}
    return {"success": pct(grid, "success"), "near": pct(near, "success"), "refused": pct(out, "refused"),
            "refused_by": refused_by,
            "ms": float(np.median([r["ms"] for r in rows])), "causes": causes, "n_grid": len(grid),
            "n_near": len(near), "n_outside": len(out), "by_lateral": by_lat, "by_heading": by_head}


# -- navigation through `vmrt up` -----------------------------------------------------------
def nav_starts(case: Case, n: int, length: float) -> list[tuple[tuple[float, float, float], int]]:
    """n starts spread along the first leg, NAV_OFFSET m and NAV_HEADING degrees off (signs
    alternating), each with the key image NAV_AHEAD m ahead as its target."""
    from vmrt_sim.worlds import build_world

    w = build_world(world_spec(case.cond.appearance, None), seed=0)
    poses, s = route_poses(w)
    s0s = np.linspace(0.6, min(length, s[-1]) - NAV_AHEAD - 0.3, n) if n > 1 else np.array([0.6])
    out = []
    for j, s0 in enumerate(s0s):
        i = int(np.searchsorted(s, s0))
        x, y, yaw = poses[i]
        sg = 1.0 if j % 2 == 0 else -1.0
        start = (float(x - math.sin(yaw) * sg * NAV_OFFSET), float(y + math.cos(yaw) * sg * NAV_OFFSET),
                 float(yaw - sg * math.radians(NAV_HEADING)))
        target = next((k for k in case.order if case.key_s[k] >= s0 + NAV_AHEAD), case.order[-1])
        out.append((start, target))
    return out


def nav_config(cond: Condition) -> tuple[Path, list[str]]:
    """The session config a user would start for ``cond`` and the overrides that give it the
    condition's repeat camera: configs/robust_plain_world.yaml for the plain office with noise
    and blur (its own camera), else configs/kinematic.yaml with ``sim.params.camera`` set."""
    if cond.appearance == "plain" and cond.repeat == merged(NOISE, BLUR):
        return ROOT / "configs" / "robust_plain_world.yaml", []
    camera = json.dumps(cond.repeat) if cond.repeat else "null"
    return ROOT / "configs" / "kinematic.yaml", [f"sim.params.camera={camera}"]


def navigate(case: Case, start, target: int, run_dir: Path, timeout: float, tag: str) -> dict:
    """One `vmrt up` (vmrt.experiments.sessions.vmrt_up: its own namespace, process group and
    wall-clock timeout) from ``start`` to key image ``target`` of the case's memory, in the
    condition's repeat world and camera; judged from the mission's report."""
    from vmrt.experiments.sessions import vmrt_up

    config, sets = nav_config(case.cond)
    sets += [f"memory.path={case.memory_folder}", "memory.teach=null", f"sim.params.world={case.world_file}",
             f"sim.params.start=[{start[0]:.4f},{start[1]:.4f},{start[2]:.4f}]", f'mission.params.target="{target}"',
             f"mission.params.goal_timeout_s={timeout:g}"]
    (run_dir / "report" / "mission.json").unlink(missing_ok=True)
    # the goal's timeout is session time; a loaded machine runs it slower than the wall clock
    run = vmrt_up(config, sets, run_dir, namespace=tag, timeout_s=3 * timeout)
    if run.report is None:
        return {"outcome": "stopped (wall time)" if run.exit_code is None else "no report", "error_m": float("nan"),
                "wall_s": run.wall_s, "exit": run.exit_code}
    r = run.report
    err = r.get("final_position_error_m")
    return {"outcome": r.get("outcome"), "error_m": float("nan") if err is None else float(err),
            "heading_deg": r.get("final_heading_error_deg"), "recoveries": len(r.get("recoveries") or []),
            "wall_s": run.wall_s, "exit": run.exit_code}


# -- main -------------------------------------------------------------------------------------
def _fmt_causes(c: dict) -> str:
    return ", ".join(f"{v} {k}" for k, v in sorted(c.items(), key=lambda kv: -kv[1])) or "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"clean and plain+noise+blur, {QUICK_LENGTH:g} m of route, "
                    "no navigation")
    ap.add_argument("--only", default=None, help="comma-separated condition names")
    ap.add_argument("--base", type=int, default=None, help="grid base points along the route (default 6; quick 1)")
    ap.add_argument("--outside", type=int, default=None, help="views outside the memory (default 16; quick 2)")
    ap.add_argument("--starts", type=int, default=1, help="navigation starts per condition (the targets' "
                    "condition: at least 5)")
    ap.add_argument("--no-nav", action="store_true", help="localization only")
    ap.add_argument("--jobs", type=int, default=2, help="navigation sessions at a time")
    ap.add_argument("--nav-timeout", type=float, default=240.0, help="session seconds per navigation")
    ap.add_argument("--cache", default=str(Path(os.environ.get("VMRT_CACHE", Path.home() / ".cache" / "vmrt"))
                                           / "bench_robustness"))
    a = ap.parse_args()
    from vmrt.memory import LocalizerParams
    from vmrt.memory.build import BuildParams
    from vmrt.memory.storage import load_retrieval_index

    names = [c.name for c in CONDITIONS]
    want = a.only.split(",") if a.only else (list(QUICK) if a.quick else names)
    bad = [n for n in want if n not in names]
    if bad:
        raise SystemExit(f"bench_robustness: unknown conditions {bad} (known: {', '.join(names)})")
    conds = [c for c in CONDITIONS if c.name in want]
    length = QUICK_LENGTH if a.quick else None
    n_base = a.base or (1 if a.quick else 6)
    n_out = a.outside or (2 if a.quick else 16)
    nav = not (a.quick or a.no_nav)
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    tags = cache_tags()
    method = BuildParams().feature_method

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    t0 = time.time()
    paper, ours = paper_params(), LocalizerParams()
    results = {}
    for c in conds:
        case = prepare(c, cache, tags, length=length, n_base=n_base, n_outside=n_out, method=method, log=log)
        index = load_retrieval_index(case.memory_folder, case.memory)
        res = {"case": case, "paper": summary(localize(case, paper, None)),
               "ours": summary(localize(case, ours, index)), "nav": []}
        log(f"  {c.name}: localized ({time.time() - t0:.0f} s)")
        results[c.name] = res
    if nav:  # `vmrt up` sessions, ``--jobs`` at a time (each in its own namespace)
        from concurrent.futures import ThreadPoolExecutor

        tasks = []
        for name, res in results.items():
            n = max(a.starts, TARGETS["nav_arrived"][2]) if name == TARGETS["nav_arrived"][0] else a.starts
            tasks += [(name, j, n, start, target) for j, (start, target) in enumerate(nav_starts(res["case"], n, 9.0))]

        runs = cache / "runs"  # each session's log and mission report, kept until the next run

        def one(task):
            name, j, n, start, target = task
            r = navigate(results[name]["case"], start, target, runs / f"{name.replace('+', '_')}_{j}", a.nav_timeout,
                         f"rb{os.getpid()}c{list(results).index(name)}s{j}")
            r.update(start=start, target=target, j=j)
            log(f"  {name}: navigation {j + 1}/{n}: {r['outcome']}, {100 * r['error_m']:.1f} cm ({r['wall_s']:.0f} s "
                f"wall, {time.time() - t0:.0f} s)")
            return name, r

        with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
            for name, r in pool.map(one, tasks):
                results[name]["nav"].append(r)

    # the table
    route = f"{QUICK_LENGTH:g} m" if a.quick else "13.5 m, one turn"
    print(f"office floor, route {route}; grid: lateral {LATERAL} m x heading {HEADING} deg around {n_base} base "
          f"points; 'near' = within {NEAR[0]} m and {NEAR[1]:g} deg; navigation (kinematic simulator): "
          f"{NAV_OFFSET} m / {NAV_HEADING:g} deg off, to the key image {NAV_AHEAD} m ahead")
    hdr = (f"{'condition':<17} {'proc':<5} {'keys':>4} {'corners':>7} {'success%':>8} {'near%':>6} {'refused%':>8} "
           f"{'ms':>6} {'arrived':>7} {'err cm':>12}  failures (grid)")
    print(hdr)
    print("-" * len(hdr))
    head: dict = {}
    for name, res in results.items():
        case = res["case"]
        corners = f"{int(np.median(case.query_corners[: res['ours']['n_grid']]))}"
        for proc in ("paper", "ours"):
            sm = res[proc]
            navs = res["nav"] if proc == "ours" else []
            arrived = sum(1 for r in navs if r["outcome"] == "arrived" and r["error_m"] <= ARRIVED_M)
            errs = [100 * r["error_m"] for r in navs if math.isfinite(r["error_m"])]
            nav_txt = f"{arrived}/{len(navs)}" if navs else "-"
            err_txt = f"{np.median(errs):.1f} ({max(errs):.1f})" if errs else "-"
            print(f"{name:<17} {proc:<5} {len(case.memory):>4} {corners:>7} {sm['success']:>8.1f} {sm['near']:>6.1f} "
                  f"{sm['refused']:>8.1f} {sm['ms']:>6.1f} {nav_txt:>7} {err_txt:>12}  {_fmt_causes(sm['causes'])}")
            key = name.replace("+", "_")
            head[f"success_{key}_{proc}"] = round(sm["success"], 1)
            head[f"near_{key}_{proc}"] = round(sm["near"], 1)
            head[f"refused_{key}_{proc}"] = round(sm["refused"], 1)
            if navs:
                head[f"nav_arrived_{key}"] = arrived
                head[f"nav_starts_{key}"] = len(navs)
                head[f"nav_error_cm_median_{key}"] = round(float(np.median(errs)), 1) if errs else None
        head[f"corners_median_{name.replace('+', '_')}"] = int(np.median(case.teach_corners))
    print()
    print("success % (ours) by lateral offset (m) | by heading (deg):")
    print(f"{'condition':<17} " + " ".join(f"{lat:>5g}" for lat in LATERAL) + " | "
          + " ".join(f"{hd:>4g}" for hd in HEADING))
    for name, res in results.items():
        sm = res["ours"]
        print(f"{name:<17} " + " ".join(f"{sm['by_lateral'][lat]:>5.0f}" for lat in LATERAL) + " | "
              + " ".join(f"{sm['by_heading'][hd]:>4.0f}" for hd in HEADING))
    print()
    print("refused % of the views outside the memory, paper | ours: the same layout under another seed, another world")
    for name, res in results.items():
        p_, o_ = res["paper"]["refused_by"], res["ours"]["refused_by"]
        print(f"  {name:<17} {p_['same_layout']:>5.0f} {p_['other_world']:>5.0f} | {o_['same_layout']:>5.0f} "
              f"{o_['other_world']:>5.0f}   (n = {res['ours']['n_outside']})")
    print()
    print("Shi-Tomasi corners per view (uncapped, the extractor's settings): teach median [p10, p90]; the exposure "
          "(time ms x gain) at the repeat: median")
    for name, res in results.items():
        case = res["case"]
        tc = case.teach_corners
        e = case.exposure
        print(f"  {name:<17} {int(np.median(tc)):>5} [{int(np.percentile(tc, 10))}, {int(np.percentile(tc, 90))}]   "
              f"{1e3 * np.median(e[:, 0]):.1f} ms x {np.median(e[:, 1]):.2f}")
    # targets
    verdict = {}
    c, need, of = TARGETS["nav_arrived"]
    if c in results and results[c]["nav"]:
        navs = results[c]["nav"]
        k = sum(1 for r in navs if r["outcome"] == "arrived" and r["error_m"] <= ARRIVED_M)
        verdict["nav_arrived"] = bool(k >= need and len(navs) >= of)
    c, pct = TARGETS["near_success"]
    if c in results:
        verdict["near_success"] = bool(results[c]["ours"]["near"] >= pct)
    c, pct = TARGETS["another_day_success"]
    if c in results:
        verdict["another_day_success"] = bool(results[c]["ours"]["success"] >= pct)
        verdict["another_day_near_success"] = bool(results[c]["ours"]["near"] >= pct)
    print()
    texts = {"nav_arrived": "{0}: at least {1} of {2} navigations within 10 cm",
             "near_success": "{0}: localization success >= {1:g} % within 0.7 m and 15 deg (ours)",
             "another_day_success": "{0}: localization success >= {1:g} % (ours, the whole grid)",
             "another_day_near_success": "{0}: localization success >= {1:g} % within 0.7 m and 15 deg (ours)"}
    for k, ok in verdict.items():
        spec = TARGETS["another_day_success" if k == "another_day_near_success" else k]
        quick = " (--quick: one base point, indicative only)" if a.quick else ""
        print(f"target {'MET' if ok else 'MISSED'}{quick}: {texts[k].format(*spec)}")
    head["targets"] = verdict
    head["seconds"] = round(time.time() - t0, 1)
    print(json.dumps(head))


if __name__ == "__main__":
    main()
