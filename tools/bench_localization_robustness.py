"""Localization robustness: off the path, turned away from it, and outside the memory.

Run:  python tools/bench_localization_robustness.py                 (the test set; 10-15 min the first time)
      python tools/bench_localization_robustness.py --quick         (one test world, a short route; ~25 s CPU)
      python tools/bench_localization_robustness.py --split tuning  (the seeds the parameters were chosen on)
      python tools/bench_localization_robustness.py --split tuning --calibrate [--stride 2]
                                                                        (refit the acceptance model)
      python tools/bench_localization_robustness.py --split tuning --sweep "min_confidence=0.3;walk_steps=0"
                                                    (compare settings of ours: tuning worlds only)

Worlds: a family of generated worlds, one per seed (``world_spec``): a ring corridor 3 m wide
around a central block (route: most of the way around, rounded 90-degree turns), an open room with
pillars (an S-curve or an ellipse) or a room with furniture (a zig-zag out and another
back, rounded turns, or most of an ellipse; no route comes back to where it started); the
seed draws the sizes, the shape, the pillars, the
furniture and every texture. The family is split ONCE: ``TUNING_SEEDS`` (0-5) are the worlds
every parameter of the localizer was chosen on (the acceptance model is fitted on them with
``--calibrate``), ``TEST_SEEDS`` (6-11) are never used to choose anything; this script reports
on the test set unless told otherwise.

Per world: a memory built with the default ``BuildParams`` from frames rendered every 0.1 m
along the route (kinematic ``render_at``, no sway); queries on a grid around base points
spread along the route: lateral offsets 0, 0.25, 0.5, 0.75, 1.0 m and heading offsets 0, 10,
20, 30 degrees, each sign drawn at random (a pose that is not free is mirrored, else left
out); views outside the memory: the same layout under another seed (the same walls, other
textures and furniture) from poses near the route, and the built-in worlds under other
seeds from random poses; and views on the path facing backwards (reported, no target).

Scores:
- success: the chosen key image is within one (on its branch) of the first key image ahead
  of the query along the route (by arc length of the projection on the route);
- refused: out-of-memory views answered "not localized" (precision of the acceptance);
- sign: the direction of the chosen key image (forward / backward) agrees with the sign of
  t_z of the true pose of the key camera in the query camera (|t_z| < 0.1 m counts either way);
- time per query (feature extraction included), median and p90.
Procedures, side by side on the same queries: ``paper`` (Algorithm 2 as written:
exhaustive, every homography, no extras), ``landed`` (the localizer as it was before issue
15: retrieval, no acceptance, forward set first), ``ours`` (``LocalizerParams()``).

Renders are cached (gray images, ``--cache``, default ``$VMRT_CACHE/bench_localization_robustness``)
keyed by the world generator, the renderer and this script's world family; memories also by
the memory builder, the features and the matcher. The last stdout line is one JSON object of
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

FAMILY_VERSION = 1  # bump when world_spec / the query grid change (invalidates the cache)
TUNING_SEEDS = (0, 1, 2, 3, 4, 5)
TEST_SEEDS = (6, 7, 8, 9, 10, 11)
LATERAL = (0.0, 0.25, 0.5, 0.75, 1.0)  # m
HEADING = (0.0, 10.0, 20.0, 30.0)  # degrees
TEACH_STEP = 0.1  # m between teach frames
SIGN_AMBIGUOUS = 0.1  # m: |t_z| below this, either sign is right


# -- the world family --------------------------------------------------------------------
def rounded(points, radius: float, step: float = 0.05) -> list[tuple[float, float]]:
    """A polyline with its corners replaced by circular arcs of ``radius`` (dense points)."""
    P = [np.asarray(p, float) for p in points]
    out = [tuple(P[0])]
    for a, b, c in zip(P[:-2], P[1:-1], P[2:]):
        u, v = (b - a) / np.linalg.norm(b - a), (c - b) / np.linalg.norm(c - b)
        turn = math.atan2(u[0] * v[1] - u[1] * v[0], float(u @ v))
        if abs(turn) < 1e-6:
            out.append(tuple(b))
            continue
        d = radius * math.tan(abs(turn) / 2)  # tangent length
        p0 = b - u * d
        out.append(tuple(p0))
        n = max(2, int(math.ceil(radius * abs(turn) / step)))
        centre = p0 + radius * np.sign(turn) * np.array([-u[1], u[0]])
        a0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0])
        for i in range(1, n + 1):
            ang = a0 + turn * i / n
            out.append((centre[0] + radius * math.cos(ang), centre[1] + radius * math.sin(ang)))
    out.append(tuple(P[-1]))
    return [(float(x), float(y)) for x, y in out]


def world_spec(seed: int) -> dict:
    """The world of ``seed`` in the family, as a WorldSpec dict with one route, ``main``."""
    rng = np.random.default_rng([15, FAMILY_VERSION, seed])
    kind = ("ring", "room", "furniture")[seed % 3]
    name = f"family_{kind}_{seed}"
    if kind == "ring":
        W, H, c = float(rng.uniform(11.0, 13.0)), float(rng.uniform(9.0, 11.0)), 3.0
        corners = [(c / 2, c / 2), (W - c / 2, c / 2), (W - c / 2, H - c / 2), (c / 2, H - c / 2)]
        k, d = int(rng.integers(4)), int(rng.choice([-1, 1]))
        pts = [corners[(k + d * i) % 4] for i in range(4)]
        pts.append(tuple(0.4 * np.asarray(pts[-1]) + 0.6 * np.asarray(pts[0])))  # not back to the start
        return {"name": name, "size": [W, H], "blocks": [{"min": [c, c], "max": [W - c, H - c]}],
                "routes": {"main": {"points": rounded(pts, 1.0)}}}
    if kind == "room":
        W, H = float(rng.uniform(9.0, 11.0)), float(rng.uniform(9.0, 11.0))
        if rng.random() < 0.5:
            route = {"shape": "s_curve", "start": [1.6, H / 2], "yaw": 0.0, "length": W - 3.2,
                     "amplitude": float(rng.uniform(0.8, 1.4)), "periods": float(rng.uniform(1.0, 1.5))}
        else:
            route = {"shape": "ellipse", "center": [W / 2, H / 2], "a": W / 2 - 1.8, "b": H / 2 - 1.8,
                     "phase": float(rng.uniform(-math.pi, math.pi)), "turns": 0.85}
        from vmrt_sim.routes import Route

        path = Route.from_dict(dict(route), "main").poses(0.05)[:, :2]
        blocks = []
        for _ in range(200):  # pillars 0.5-0.8 m wide, at least 1.4 m from the route
            if len(blocks) >= int(rng.integers(2, 5)):
                break
            s = float(rng.uniform(0.5, 0.8))
            x, y = float(rng.uniform(0.5, W - 0.5 - s)), float(rng.uniform(0.5, H - 0.5 - s))
            qx, qy = np.clip(path[:, 0], x, x + s), np.clip(path[:, 1], y, y + s)
            if np.hypot(path[:, 0] - qx, path[:, 1] - qy).min() >= 1.4:
                blocks.append({"min": [x, y], "max": [x + s, y + s]})
        return {"name": name, "size": [W, H], "blocks": blocks, "routes": {"main": route}}
    W, H = float(rng.uniform(9.5, 11.0)), float(rng.uniform(9.5, 11.0))
    if rng.random() < 0.6:  # a zig-zag out along the bottom half, back along the top half
        n = int(rng.integers(3, 5))
        xs = np.linspace(1.6, W - 1.6, n)
        lo = [1.6 + (H / 2 - 2.4) * rng.random() for _ in range(n)]
        hi = [H - 1.6 - (H / 2 - 2.4) * rng.random() for _ in range(n)]
        route = {"points": rounded(list(zip(xs, lo)) + list(zip(xs[::-1], hi)), 1.0)}
    else:
        route = {"shape": "ellipse", "center": [W / 2, H / 2], "a": W / 2 - 1.8, "b": H / 2 - 1.8,
                 "phase": float(rng.uniform(-math.pi, math.pi)), "turns": 0.85}
    return {"name": name, "size": [W, H], "clutter": {"count": int(rng.integers(12, 20)), "keepout": 1.4},
            "routes": {"main": route}}


def route_poses(world, step: float = TEACH_STEP) -> np.ndarray:
    """(N, 3) base poses every ``step`` m along the world's route ``main``, and their arc length."""
    return np.asarray(world.routes["main"].poses(step))


def arc_length(poses: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))]


# -- rendering, cached ----------------------------------------------------------------------
class Renderer:
    """The world in use and, once something must be rendered, its simulator; gray images (what
    the extractor uses)."""

    def __init__(self) -> None:
        self._key = None
        self._sim = None
        self.world = None

    def use(self, spec, seed: int):
        from vmrt_sim.worlds import build_world

        key = (json.dumps(spec, sort_keys=True, default=str), seed)
        if key != self._key:
            self.close()
            self.world = build_world(spec, seed=seed)
            self._key = key
        return self.world

    @property
    def sim(self):
        if self._sim is None:
            from vmrt_sim.core import Simulation

            self._sim = Simulation(self.world, mode="kinematic")
        return self._sim

    @property
    def K(self) -> np.ndarray:
        return self.sim.camera_intrinsics()

    def gray(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        import cv2

        img, T = self.sim.render_at(x, y, yaw)
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), T

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
        self._sim = None


def _source_hash(*modules, extra: str = "") -> str:
    h = hashlib.sha1(f"{FAMILY_VERSION} {extra}".encode())
    for mod in modules:
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:10]


def world_key(world) -> str:
    """What a world renders from: its MJCF and every asset (textures, the robot)."""
    h = hashlib.sha1(world.mjcf_xml.encode())
    for name in sorted(world.assets):
        h.update(name.encode())
        h.update(world.assets[name])
    return h.hexdigest()[:12]


def cache_tags(rend: Renderer) -> tuple[str, str]:
    """(renders, memories). Renders are keyed by content, not by source files others edit:
    each world by its MJCF and assets (``world_key``), the renderer and camera by a probe image
    (one fixed view of the family's first world), the query grid by FAMILY_VERSION. Memories
    also by the sources of the memory builder, the features and the matcher."""
    import cv2

    import vmrt.memory.build as mb
    import vmrt.vision.features as vf
    import vmrt.vision.matching as vm

    rend.use(world_spec(0), 0)
    x, y, yaw = route_poses(rend.world)[0]
    probe, T = rend.gray(x, y, yaw)
    h = hashlib.sha1(f"{FAMILY_VERSION}".encode())
    for a in (cv2.resize(probe, (160, 120), interpolation=cv2.INTER_AREA), np.round(T, 6), np.round(rend.K, 6)):
        h.update(np.ascontiguousarray(a).tobytes())
    render = h.hexdigest()[:10]
    return render, _source_hash(mb, vf, vm, extra=render)


def _load_views(path: Path) -> dict | None:
    if not path.is_file():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _save_views(path: Path, **arrays) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def rendered(cache: Path, name: str, spec, seed: int, poses, rend: Renderer) -> dict:
    """Gray images + T_world_camera of ``poses`` in world (spec, seed), cached as ``name``."""
    path = cache / f"{name}_{world_key(rend.use(spec, seed))}.npz"
    have = _load_views(path)
    poses = np.asarray(poses, float).reshape(-1, 3)
    if have is not None and have["poses"].shape == poses.shape and np.allclose(have["poses"], poses):
        return have
    imgs, Ts = [], []
    for p in poses:
        g, T = rend.gray(*p)
        imgs.append(g)
        Ts.append(T)
    out = {"poses": poses, "images": np.stack(imgs), "T": np.stack(Ts), "K": rend.K}
    _save_views(path, **out)
    return out


# -- one world: memory, queries, views outside the memory ------------------------------------
@dataclass
class Query:
    image: np.ndarray
    T: np.ndarray  # T_world_camera
    kind: str  # "grid", "outside", "reverse"
    lateral: float = 0.0
    heading: float = 0.0
    s: float = 0.0  # arc length of the base point along the route
    world: int = 0
    source: str = ""


@dataclass
class WorldCase:
    seed: int
    memory: object
    key_s: dict = field(default_factory=dict)  # key id -> arc length along the route
    queries: list = field(default_factory=list)


def teach_memory(cache: Path, tags, seed: int, rend: Renderer, max_length: float | None = None):
    from vmrt.memory import load_memory, save_memory
    from vmrt.memory.build import Frame, build_memory

    spec = world_spec(seed)
    w = rend.use(spec, seed)
    poses = route_poses(w)
    s = arc_length(poses)
    if max_length is not None:
        poses, s = poses[s <= max_length], s[s <= max_length]
    suffix = "" if max_length is None else f"_{max_length:g}m"
    views = rendered(cache / tags[0], f"teach_{seed}{suffix}", spec, seed, poses, rend)
    folder = cache / tags[1] / f"memory_{seed}{suffix}"
    if (folder / "memory.json").is_file():
        mem = load_memory(folder, load_images=False)
    else:
        K = views["K"]
        frames = [Frame(0.2 * i, views["images"][i], K, "main", views["T"][i]) for i in range(len(poses))]
        mem = build_memory(frames)
        save_memory(mem, folder, keep_images=False)
    # the arc length of each key image: the teach frame it was taken at (same pose)
    key_s = {}
    for k in mem:
        i = int(np.argmin(np.linalg.norm(views["T"][:, :3, 3] - k.T_world_camera[:3, 3], axis=1)))
        key_s[k.id] = float(s[i])
    return spec, poses, s, mem, key_s


def grid_poses(world, poses, s, n_base: int, rng) -> list[tuple]:
    """(x, y, yaw, lateral, heading, s) on the grid around n_base points along the route."""
    keep = (s > 0.6) & (s < s[-1] - 1.2)
    idx = np.flatnonzero(keep)
    base = idx[np.linspace(0, len(idx) - 1, n_base).round().astype(int)]
    out = []
    for b in base:
        x0, y0, yaw0 = poses[b]
        for lat in LATERAL:
            for hd in HEADING:
                sl = rng.choice([-1.0, 1.0])
                sh = rng.choice([-1.0, 1.0])
                for sign in (sl, -sl):
                    x, y = x0 - math.sin(yaw0) * sign * lat, y0 + math.cos(yaw0) * sign * lat
                    if world.is_free(x, y, 0.3):
                        out.append((x, y, yaw0 + sh * math.radians(hd), lat, hd, s[b]))
                        break
    return out


def outside_poses(spec, seed: int, n: int, rng, rend: Renderer):
    """Views of places outside the memory of world ``seed``: n/2 in the same layout under another
    seed (near the route, route-like headings), n/2 in built-in worlds of other seeds."""
    out = []
    other = 1000 + seed
    w = rend.use(spec, other)
    poses = route_poses(w)
    for _ in range(n // 2):
        x, y, yaw = poses[rng.integers(len(poses))]
        lat, hd = rng.uniform(-0.8, 0.8), rng.uniform(-0.5, 0.5)
        x, y = x - math.sin(yaw) * lat, y + math.cos(yaw) * lat
        if w.is_free(x, y, 0.3):
            out.append(("same_layout", spec, other, (x, y, yaw + hd)))
    names = ("corridor", "open_room", "cluttered_room")
    for i in range(n - n // 2):
        name = names[(seed + i) % 3]
        out.append(("other_world", name, 2000 + seed, None))
    return out


def world_case(cache: Path, tags, seed: int, rend: Renderer, *, n_base: int, n_outside: int, n_reverse: int,
               max_length: float | None = None) -> WorldCase:
    spec, poses, s, mem, key_s = teach_memory(cache, tags, seed, rend, max_length)
    w = rend.use(spec, seed)
    rng = np.random.default_rng([FAMILY_VERSION, seed, 7])
    suffix = "" if max_length is None else f"_{max_length:g}m"
    grid = grid_poses(w, poses, s, n_base, rng)
    v = rendered(cache / tags[0], f"grid_{seed}{suffix}_{n_base}", spec, seed, [g[:3] for g in grid], rend)
    case = WorldCase(seed, mem, key_s)
    for i, g in enumerate(grid):
        case.queries.append(Query(v["images"][i], v["T"][i], "grid", g[3], g[4], g[5], seed))
    # backwards on the path
    if n_reverse:
        idx = np.linspace(len(poses) * 0.2, len(poses) * 0.8, n_reverse).round().astype(int)
        rev = [(poses[i, 0], poses[i, 1], poses[i, 2] + math.pi) for i in idx]
        v = rendered(cache / tags[0], f"reverse_{seed}{suffix}_{n_reverse}", spec, seed, rev, rend)
        for i in range(len(rev)):
            case.queries.append(Query(v["images"][i], v["T"][i], "reverse", s=float(s[idx[i]]), world=seed))
    # outside the memory
    if n_outside:
        specs = outside_poses(spec, seed, n_outside, rng, rend)
        same = [p for kind, _, _, p in specs if kind == "same_layout"]
        if same:
            v = rendered(cache / tags[0], f"outside_same_{seed}_{n_outside}", spec, 1000 + seed, same, rend)
            for i in range(len(same)):
                case.queries.append(Query(v["images"][i], v["T"][i], "outside", world=seed, source="same_layout"))
        others = [(name, sd) for kind, name, sd, _ in specs if kind == "other_world"]
        for name in sorted({n for n, _ in others}):
            cnt = sum(1 for n, _ in others if n == name)
            from vmrt_sim.worlds import build_world

            wo = build_world(name, seed=2000 + seed)
            prng = np.random.default_rng([FAMILY_VERSION, seed, 8, len(name)])
            ps = [wo.sample_free_pose(prng) for _ in range(cnt)]
            v = rendered(cache / tags[0], f"outside_{name}_{seed}_{cnt}", name, 2000 + seed, ps, rend)
            for i in range(cnt):
                case.queries.append(Query(v["images"][i], v["T"][i], "outside", world=seed, source="other_world"))
    return case


def padded_memory(case: WorldCase, others: list[WorldCase], size: int):
    """The world's memory plus key images of the other worlds of its split (their own branches,
    with their chain edges), in turns, up to ``size`` key images: distractors of a memory of
    several places."""
    from dataclasses import replace

    from vmrt.memory import VisualMemory

    mem = VisualMemory(case.memory.feature_method, meta={"bench": "robustness", "world": case.seed})
    for k in case.memory:
        mem.add_key_image(k)
    for a, b, m in case.memory.edges():
        mem.add_edge(a, b, m)
    pools = [[k for k in o.memory] for o in others]
    ids: dict[tuple[int, int], int] = {}
    i = 0
    while len(mem) < size and any(pools):
        pool = pools[i % len(pools)]
        i += 1
        if not pool:
            continue
        k = pool.pop(0)
        o = others[(i - 1) % len(others)]
        new = mem.next_id()
        ids[(o.seed, k.id)] = new
        mem.add_key_image(replace(k, id=new, branch=f"world_{o.seed}"))
    for o in others:
        for a, b, m in o.memory.edges():
            if (o.seed, a) in ids and (o.seed, b) in ids:
                mem.add_edge(ids[(o.seed, a)], ids[(o.seed, b)], m)
    return mem


def truth(case: WorldCase, mem, q: Query) -> dict:
    """The first key image ahead of a grid query (id), the main branch's order, and every key
    image's true t_z in the query camera."""
    order = sorted(case.key_s, key=lambda k: (case.key_s[k], k))
    ahead = next((k for k in order if case.key_s[k] >= q.s), order[-1])
    return {"order": order, "ahead": ahead}


def true_tz(mem, key_id: int, T_query: np.ndarray) -> float:
    Tk = mem.key(key_id).T_world_camera
    return float((T_query[:3, :3].T @ (Tk[:3, 3] - T_query[:3, 3]))[2])


def judge(case: WorldCase, mem, q: Query, r) -> dict:
    """One query's outcome under one procedure."""
    out = {"world": q.world, "kind": q.kind, "lateral": q.lateral, "heading": q.heading, "source": q.source,
           "key_id": r.key_id, "rule": r.rule, "ms": r.timings_ms["total"], "localized": r.localized,
           "confidence": getattr(r, "confidence", None)}
    if r.localized:
        pair = next(p for p in r.pairs if p.key_id == r.key_id)
        tz = true_tz(mem, r.key_id, q.T)
        out["sign_ok"] = abs(tz) < SIGN_AMBIGUOUS or (tz > 0) == (pair.direction > 0)
        out["distance_m"] = float(np.linalg.norm(mem.key(r.key_id).T_world_camera[:2, 3] - q.T[:2, 3]))
    if q.kind == "grid":
        t = truth(case, mem, q)
        order = t["order"]
        ok = r.localized and r.key_id in case.key_s and abs(order.index(r.key_id) - order.index(t["ahead"])) <= 1
        out["success"] = bool(ok)
    elif q.kind == "outside":
        out["refused"] = not r.localized
    return out


# -- procedures, runs, tables -----------------------------------------------------------------
def procedures() -> dict:
    """The procedures compared, by name."""
    from vmrt.memory import LocalizerParams

    return {
        "paper": LocalizerParams.paper(),  # Algorithm 2 as written
        # the localizer before issue 15: retrieval on whole images, lazy, coincident key images
        # forward, no acceptance test, the forward set first whatever its strength, no walk
        "landed": LocalizerParams(min_confidence=0.0, forward_ratio=0.0, walk_steps=0, views=1),
        "ours": LocalizerParams(),
    }


def sweep_procedures(spec: str) -> dict:
    """``ours`` with other decision parameters, for ``--sweep`` on the tuning worlds: ``spec`` is
    ``;``-separated settings of ``name=value,name=value`` (LocalizerParams fields)."""
    from vmrt.memory import LocalizerParams

    kinds = {k: type(v) for k, v in vars(LocalizerParams()).items() if isinstance(v, (bool, int, float))}
    out = {}
    for setting in filter(None, (x.strip() for x in spec.split(";"))):
        kw = {}
        for item in setting.split(","):
            k, v = (x.strip() for x in item.split("="))
            if k not in kinds:
                raise SystemExit(f"--sweep: {k!r} is not a number or flag of LocalizerParams ({', '.join(kinds)})")
            kw[k] = v.lower() in ("1", "true", "on") if kinds[k] is bool else kinds[k](v)
        name = setting.replace(",", " ").replace("min_confidence", "c").replace("forward_ratio", "fr")
        out[name.replace("walk_steps", "w").replace("ahead_of_closest", "ahead")
            .replace("ahead_when_passed", "passed")] = LocalizerParams(**kw)
    return out


def run(cases: list[WorldCase], procs: dict, size: int, extra_features: int = 0, log=None) -> list[dict]:
    """Every query of every world under every procedure, taking turns query by query (so load
    changes hit them alike); each world's memory padded to ``size`` key images. With
    ``extra_features``, "ours" also runs on features of that many corners per query (as the
    perception node sends), as procedure ``ours_<n>``."""
    from vmrt.memory import Localizer
    from vmrt.memory.retrieval import BowIndex
    from vmrt.vision.features import make_extractor

    rows = []
    many = make_extractor("gftt_orb", max_features=extra_features) if extra_features else None
    for case in cases:
        mem = padded_memory(case, [o for o in cases if o is not case], size)
        index = BowIndex.build(mem)
        locs = {name: Localizer(mem, p, index=index if p.mode == "retrieval" else None) for name, p in procs.items()}
        t0 = time.time()
        for q in case.queries:
            for name, loc in locs.items():
                r = loc.localize(q.image)
                rows.append({**judge(case, mem, q, r), "proc": name, "memory": len(mem)})
            if many is not None:
                f = many.extract(q.image)
                r = locs["ours"].localize(features=f)
                rows.append({**judge(case, mem, q, r), "proc": f"ours_{extra_features}", "memory": len(mem)})
        if log:
            log(f"  world {case.seed}: {len(case.queries)} queries, memory {len(mem)} key images "
                f"({time.time() - t0:.0f} s)")
    return rows


def _pct(xs) -> float:
    xs = list(xs)
    return 100.0 * sum(bool(x) for x in xs) / len(xs) if xs else float("nan")


def summary(rows: list[dict], proc: str) -> dict:
    R = [r for r in rows if r["proc"] == proc]
    grid = [r for r in R if r["kind"] == "grid"]
    out = [r for r in R if r["kind"] == "outside"]
    rev = [r for r in R if r["kind"] == "reverse"]
    loc = [r for r in grid if r["localized"]]
    ms = [r["ms"] for r in R]
    return {
        "success": _pct(r["success"] for r in grid),
        "success_30deg": _pct(r["success"] for r in grid if r["heading"] == 30),
        "success_1m_30deg": _pct(r["success"] for r in grid if r["heading"] == 30 and r["lateral"] == 1.0),
        "refused": _pct(r["refused"] for r in out),
        "refused_same_layout": _pct(r["refused"] for r in out if r["source"] == "same_layout"),
        "refused_other_world": _pct(r["refused"] for r in out if r["source"] == "other_world"),
        "sign": _pct(r["sign_ok"] for r in loc),
        "reverse_refused": _pct(not r["localized"] for r in rev),
        "reverse_within_1_5m": _pct(r["localized"] and r["distance_m"] <= 1.5 for r in rev),
        "median_ms": float(np.median(ms)) if ms else float("nan"),
        "p90_ms": float(np.percentile(ms, 90)) if ms else float("nan"),
        "n_grid": len(grid), "n_outside": len(out), "n_reverse": len(rev),
    }


def tables(rows: list[dict], procs: list[str]) -> list[str]:
    L = []
    for proc in procs:
        grid = [r for r in rows if r["proc"] == proc and r["kind"] == "grid"]
        if not grid:
            continue
        L.append(f"success % of {proc} by lateral offset (rows, m) and heading offset (columns, deg), "
                 f"{len(grid)} queries")
        L.append(f"{'':>8}" + "".join(f"{h:>8.0f}" for h in HEADING) + f"{'all':>8}")
        for lat in LATERAL:
            cells = [_pct(r["success"] for r in grid if r["lateral"] == lat and r["heading"] == h) for h in HEADING]
            L.append(f"{lat:>8.2f}" + "".join(f"{c:>8.1f}" for c in cells)
                     + f"{_pct(r['success'] for r in grid if r['lateral'] == lat):>8.1f}")
        L.append(f"{'all':>8}" + "".join(f"{_pct(r['success'] for r in grid if r['heading'] == h):>8.1f}"
                                         for h in HEADING) + f"{_pct(r['success'] for r in grid):>8.1f}")
        L.append("")
    cols = [("success", "success %"), ("success_30deg", "at 30 deg"), ("success_1m_30deg", "1 m 30 deg"),
            ("refused", "outside refused %"), ("refused_same_layout", "same layout"),
            ("refused_other_world", "other worlds"), ("sign", "sign %"), ("reverse_refused", "reverse refused %"),
            ("reverse_within_1_5m", "rev. within 1.5 m"), ("median_ms", "median ms"), ("p90_ms", "p90 ms")]
    wn = max([10] + [len(p) for p in procs])
    L.append(f"{'procedure':>{wn}}" + "".join(f"{c[1]:>19}" for c in cols))
    for proc in procs:
        s = summary(rows, proc)
        if s["n_grid"] or s["n_outside"]:
            L.append(f"{proc:>{wn}}" + "".join(f"{s[c[0]]:>19.1f}" for c in cols))
    return L


# -- calibration of the acceptance model --------------------------------------------------------
def calibration_pairs(cases: list[WorldCase], size: int, feature_counts=(300, 500), stride: int = 1,
                      log=None) -> tuple[np.ndarray, np.ndarray]:
    """(X, y): acceptance features of every pair that passed mu, for every ``stride``-th query
    extracted with each of ``feature_counts`` corners; y = 1 for a key image of the query's own route within 1.5 m
    and 45 degrees of heading, 0 for key images of other worlds and for every pair of a view
    outside the memory; other pairs (the same route, further or turned) are left out."""
    from vmrt.memory.localization import AcceptanceModel, Localizer, LocalizerParams
    from vmrt.vision.features import make_extractor

    X, y = [], []
    for case in cases:
        mem = padded_memory(case, [o for o in cases if o is not case], size)
        loc = Localizer(mem, LocalizerParams.paper())
        for nf in feature_counts:
            ext = make_extractor("gftt_orb", max_features=nf)
            for q in case.queries[::stride]:
                if q.kind == "reverse":
                    continue
                r = loc.localize(features=ext.extract(q.image))
                for p in r.pairs:
                    if p.evidence is None:
                        continue
                    k = mem.key(p.key_id)
                    if q.kind == "outside" or k.branch != "main":
                        label = 0
                    else:
                        d = float(np.linalg.norm(k.T_world_camera[:2, 3] - q.T[:2, 3]))
                        zk, zq = k.T_world_camera[:2, 2], q.T[:2, 2]
                        dyaw = math.degrees(abs(math.atan2(zq[0] * zk[1] - zq[1] * zk[0], float(zq @ zk))))
                        if d >= 1.5 or dyaw >= 45:
                            continue
                        label = 1
                    f = AcceptanceModel.features(p.n_matches, p.evidence)
                    X.append([f[n] for n in AcceptanceModel.FEATURES])
                    y.append(label)
        if log:
            log(f"  world {case.seed}: {len(y)} pairs so far")
    return np.asarray(X, float), np.asarray(y, float)


def fit_logistic(X: np.ndarray, y: np.ndarray, l2: float = 100.0) -> tuple[np.ndarray, float]:
    """Class-balanced logistic regression (Newton steps) on standardized features with an L2
    penalty ``l2``; (weights, bias) in the raw units of X."""
    mu_, sd = X.mean(0), X.std(0) + 1e-12
    Z = np.c_[np.ones(len(X)), (X - mu_) / sd]
    cw = np.where(y == 1, 0.5 / y.mean(), 0.5 / (1 - y.mean()))
    w = np.zeros(Z.shape[1])
    reg = l2 * np.r_[0.0, np.ones(Z.shape[1] - 1)]
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-Z @ w))
        g = Z.T @ (cw * (p - y)) + reg * w
        Hm = (Z * (cw * p * (1 - p))[:, None]).T @ Z + np.diag(reg)
        step = np.linalg.solve(Hm, g)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    return w[1:] / sd, float(w[0] - (w[1:] * mu_ / sd).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one test world, its first 7 m, 40 queries; about a minute")
    ap.add_argument("--split", choices=("test", "tuning"), default="test",
                    help="the worlds: test (default, never used to choose parameters) or tuning")
    ap.add_argument("--calibrate", action="store_true",
                    help="fit the acceptance model on the tuning worlds and print it (with --split tuning)")
    ap.add_argument("--stride", type=int, default=1, help="--calibrate: fit on every n-th query (a lighter fit)")
    ap.add_argument("--sweep", default="",
                    help="tuning only: compare settings of ours, "
                         "e.g. 'min_confidence=0.3;min_confidence=0.5,walk_steps=0'")
    ap.add_argument("--base", type=int, default=12, help="base points per world (each 20 grid queries)")
    ap.add_argument("--outside", type=int, default=20, help="views outside the memory per world")
    ap.add_argument("--reverse", type=int, default=6, help="views facing backwards on the path per world")
    ap.add_argument("--size", type=int, default=90, help="key images per memory (padded with the other worlds')")
    ap.add_argument("--perception", type=int, default=500,
                    help="also run ours on features of this many corners per query (0: not)")
    ap.add_argument("--cache", default=str(Path(os.environ.get("VMRT_CACHE", Path.home() / ".cache" / "vmrt"))
                                           / "bench_localization_robustness"),
                    help="folder of the rendered views and memories "
                         "(default $VMRT_CACHE/bench_localization_robustness)")
    a = ap.parse_args()
    if a.calibrate and a.split != "tuning":
        raise SystemExit("bench_localization_robustness: --calibrate fits on the tuning worlds only: "
                         "add --split tuning")
    cache = Path(a.cache)
    t0 = time.time()

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    rend = Renderer()
    tags = cache_tags(rend)
    seeds = TUNING_SEEDS if a.split == "tuning" else TEST_SEEDS
    if a.quick:
        cases = [world_case(cache, tags, seeds[0], rend, n_base=2, n_outside=6, n_reverse=0, max_length=7.0)]
    else:
        cases = [world_case(cache, tags, s, rend, n_base=a.base, n_outside=a.outside, n_reverse=a.reverse)
                 for s in seeds]
    rend.close()
    say(f"setup {time.time() - t0:.0f} s: {a.split} worlds {[c.seed for c in cases]}, memories "
        f"{[len(c.memory) for c in cases]} key images, {sum(len(c.queries) for c in cases)} queries")
    if a.calibrate:
        X, y = calibration_pairs(cases, a.size, stride=max(a.stride, 1), log=say)
        w, b = fit_logistic(X, y)
        from vmrt.memory.localization import AcceptanceModel

        model = AcceptanceModel(tuple((n, round(float(v), 4)) for n, v in zip(AcceptanceModel.FEATURES, w)),
                                round(b, 4), f"tuning seeds {TUNING_SEEDS[0]}-{TUNING_SEEDS[-1]}, "
                                f"every {max(a.stride, 1)} query, {time.strftime('%Y-%m-%d')}")
        conf = np.array([model_conf(model, x) for x in X])
        for th in (0.3, 0.5, 0.7):
            print(f"threshold {th}: pairs kept, right key images {_pct(conf[y == 1] >= th):.2f} % of {int(y.sum())}, "
                  f"wrong {_pct(conf[y == 0] >= th):.2f} % of {int((1 - y).sum())}")
        print(f"ACCEPTANCE = {model!r}")
        print(json.dumps({"pairs": len(y), "right": int(y.sum()),
                          "wrong_kept_at_0_5": round(_pct(conf[y == 0] >= 0.5), 3)}))
        return
    if a.sweep:
        if a.split != "tuning":
            raise SystemExit("bench_localization_robustness: --sweep chooses parameters: on the tuning worlds only "
                             "(add --split tuning)")
        procs = {"landed": procedures()["landed"], **sweep_procedures(a.sweep)}
        rows = run(cases, procs, a.size, 0, log=say)
        print(f"tuning sweep (seeds {', '.join(str(c.seed) for c in cases)}): {a.sweep}")
        for line in tables(rows, list(procs))[-(len(procs) + 1):]:
            print(line)
        print(json.dumps({name: {k: round(v, 2) for k, v in summary(rows, name).items()
                                 if k in ("success", "success_30deg", "refused", "sign", "median_ms")}
                          for name in procs}))
        return
    procs = procedures()
    rows = run(cases, procs, a.size, 0 if a.quick else a.perception, log=say)
    names = list(procs) + ([] if a.quick or not a.perception else [f"ours_{a.perception}"])
    print(f"{a.split} worlds (seeds {', '.join(str(c.seed) for c in cases)}), memories padded to {a.size} key images "
          f"with the other worlds' (world sizes {', '.join(str(len(c.memory)) for c in cases)})")
    for line in tables(rows, names):
        print(line)
    head = {"split": a.split, "quick": a.quick}
    for proc in names:
        s = summary(rows, proc)
        for k in ("success", "success_30deg", "success_1m_30deg", "refused", "sign", "median_ms"):
            head[f"{k}_{proc}"] = round(s[k], 2) if math.isfinite(s[k]) else None
    head["vs_landed_median"] = round(head["median_ms_ours"] / head["median_ms_landed"], 3)
    say(f"total {time.time() - t0:.0f} s")
    print(json.dumps(head))


def model_conf(model, x) -> float:
    from vmrt.memory.localization import AcceptanceModel

    z = model.bias + sum(w * v for (n, w), v in zip(model.weights, x) if n in AcceptanceModel.FEATURES)
    return 1.0 / (1.0 + math.exp(-z)) if z > -700 else 0.0


if __name__ == "__main__":
    main()
