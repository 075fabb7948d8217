"""Localization benchmark: the paper's Algorithm 2 against ours, over growing memories.

Run:  python tools/bench_localization.py [--sizes 90,500,5000] [--queries 40]
          [--paper-queries-large 10] [--cache DIR]
      python tools/bench_localization.py --quick    (90 and 120 key images, 8 queries; about 30 s)

The two procedures compared (``vs_baseline`` = ours / paper, median time per query at the
largest size):

- paper: Algorithm 2 as published: every key image is matched and every homography with
  more than mu matches is computed and decomposed (``mode="exhaustive"``, ``lazy=False``),
  and none of our acceptance extras (``coincident_distance=0``: a key image at the robot's
  own pose is not counted forward whatever the sign of t_z);
- ours: ``LocalizerParams()`` as shipped: a bag-of-words shortlist (8, plus the graph
  successors of the 2 best), homographies only as far as the decision needs, the extras.

Memories:

1. The core: the corridor's "serpentine" route (world seed 0) rendered every 0.1 m, plus
   the open room's "s_curve" when needed to reach the smallest size (about 80 key images).
2. Padding up to each size, in equal shares while they last, chosen to be hard to reject:
   - ``return``: the serpentine walked back (same world, same textures): the key images of
     a memory taught in both directions, as a chained branch;
   - ``same_world``: random poses in the same corridor (same textures) whose heading is at
     least 60 deg from the route's within 1.5 m: the same wall panels seen from elsewhere;
   - ``same_layout``: random poses in corridors of other seeds (the same walls, other
     textures);
   - ``other_world``: random poses in the open and cluttered rooms of other seeds.
   The memories and the padding features are cached on disk (``--cache``, keyed by the
   sources of the feature extractor, the world generator and the camera, and for the
   memories of key-image selection and matching), so only the first run renders them.
3. Queries: random base poses within 0.5 m of the serpentine (yaw +-0.15 rad), rendered;
   success = the chosen key image is the nearest core key image (ground truth) or its
   forward neighbour on the same branch, as in the tests. Failures are told apart by
   what was chosen (nothing, a wrong core key image, or which padding).
4. Per size and procedure: median and p90 time per query (feature extraction included),
   success rate, and how often ours chose the paper's key image. The paper's procedure at
   sizes above 1,000 runs only ``--paper-queries-large`` queries (seconds per query).

The last stdout line is a JSON object of headline figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

KINDS = ("return", "same_world", "same_layout", "other_world")
CHUNK = 250  # padding views rendered per world instance (and per cached chunk)
PADDING_VERSION = 1  # bump when the way padding is made changes (invalidates the cache)
ROUTE = ("corridor", "serpentine")


def paper_params():
    """Algorithm 2 as published: every key image, every homography, none of our additions
    (``LocalizerParams.paper()``: one definition for every benchmark and experiment)."""
    from vmrt.memory import LocalizerParams

    return LocalizerParams.paper()


@dataclass
class View:
    """A padding key image: its features, intrinsics, branch name and ground-truth pose."""

    features: object
    K: np.ndarray
    branch: str
    T_world_camera: np.ndarray


def _sim(world: str, seed: int):
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    w = build_world(world, seed=seed)
    return w, Simulation(w, mode="kinematic")


def _frames(sim, poses, branch: str, t0: float = 0.0):
    from vmrt.memory.build import Frame

    K = sim.camera_intrinsics()
    out = []
    for i, p in enumerate(poses):
        img, T = sim.render_at(*p)
        out.append(Frame(t0 + 0.2 * i, img, K, branch, T))
    return out


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def core_memory(cache: Path, tag: str, min_size: int):
    """The serpentine's memory (+ the open room's s_curve below ``min_size``), cached."""
    from vmrt.memory import load_memory, save_memory
    from vmrt.memory.build import build_memory

    folder = cache / f"core_{min_size}_{tag}"
    if (folder / "memory.json").exists():
        return load_memory(folder, load_images=False)
    w, sim = _sim(ROUTE[0], 0)
    frames = _frames(sim, w.routes[ROUTE[1]].poses(0.1), "/".join(ROUTE))
    sim.close()
    mem = build_memory(frames)
    if len(mem) < min_size:
        w2, sim2 = _sim("open_room", 0)
        frames += _frames(sim2, w2.routes["s_curve"].poses(0.1), "open_room/s_curve", t0=1000.0)
        sim2.close()
        mem = build_memory(frames)
    save_memory(mem, folder, keep_images=False)
    return mem


def cache_tags(method: str) -> tuple[str, str]:
    """Cache keys: renders are valid for the same extractor, world generator and camera
    code; memories built from them also for the same key-image selection and matching."""
    import vmrt.memory.build as mb
    import vmrt.vision.features as vf
    import vmrt.vision.matching as vm
    import vmrt_sim.core as sc
    import vmrt_sim.textures as tx
    import vmrt_sim.worlds.build as wb

    h = hashlib.sha1(f"{method} {PADDING_VERSION}".encode())
    for mod in (vf, wb, tx, sc):
        h.update(Path(mod.__file__).read_bytes())
    render = h.hexdigest()[:10]
    for mod in (mb, vm):
        h.update(Path(mod.__file__).read_bytes())
    return render, h.hexdigest()[:10]


def return_route(cache: Path, tag: str):
    """The serpentine walked back, as a memory of its own (cached in the memory format)."""
    from vmrt.memory import load_memory, save_memory
    from vmrt.memory.build import build_memory

    folder = cache / f"return_{tag}"
    if (folder / "memory.json").exists():
        return load_memory(folder, load_images=False)
    w, sim = _sim(ROUTE[0], 0)
    poses = np.asarray(w.routes[ROUTE[1]].poses(0.1))[::-1].copy()
    poses[:, 2] = _wrap(poses[:, 2] + math.pi)
    mem = build_memory(_frames(sim, poses, f"{'/'.join(ROUTE)}_back"))
    sim.close()
    save_memory(mem, folder, keep_images=False)
    return mem


def _chunk_world(kind: str, c: int) -> tuple[str, int]:
    if kind == "same_world":
        return ROUTE[0], 0
    if kind == "same_layout":
        return ROUTE[0], 1 + c
    return ("open_room", "cluttered_room")[c % 2], 1 + c // 2


def _chunk_poses(kind: str, c: int, world) -> list[tuple[float, float, float]]:
    """The CHUNK poses of chunk c (deterministic: a chunk renders the same views whatever
    was cached before)."""
    rng = np.random.default_rng([KINDS.index(kind), c])
    route = np.asarray(world.routes[ROUTE[1]].poses(0.1)) if kind == "same_world" else None
    out: list[tuple[float, float, float]] = []
    while len(out) < CHUNK:
        x, y, yaw = world.sample_free_pose(rng)
        if route is not None:
            near = np.hypot(route[:, 0] - x, route[:, 1] - y) < 1.5
            if np.any(np.abs(_wrap(route[near, 2] - yaw)) < math.radians(60)):
                continue  # a view the route (or a query) could take: not padding
        out.append((x, y, yaw))
    return out


def random_views(cache: Path, tag: str, kind: str, n: int, method: str) -> list[View]:
    """The first n padding views of ``kind`` (rendered once, then read from the cache)."""
    from vmrt.vision.features import Features, make_extractor

    path = cache / f"{kind}_{method}_{tag}.npz"
    have: list[View] = []
    if path.exists():
        with np.load(path) as z:
            have = [View(Features(z[f"kp{i}"], z[f"d{i}"], method, (640, 480)), z["K"], str(z[f"b{i}"]), z[f"T{i}"])
                    for i in range(int(z["n"]))]
    if len(have) >= n:
        return have[:n]
    ext = make_extractor(method)
    t0 = time.time()
    while len(have) < n:
        c, j = divmod(len(have), CHUNK)
        name, seed = _chunk_world(kind, c)
        w, sim = _sim(name, seed)
        K = sim.camera_intrinsics()
        for pose in _chunk_poses(kind, c, w)[j: j + n - len(have)]:
            img, T = sim.render_at(*pose)
            have.append(View(ext.extract(img), K, f"padding/{kind}/{name}/{seed}", T))
        sim.close()
        print(f"  padding {kind}: {len(have)}/{n} ({time.time() - t0:.0f} s)", file=sys.stderr)
    arrays = {"n": np.array(len(have)), "K": have[0].K}
    for i, v in enumerate(have):
        arrays[f"kp{i}"], arrays[f"d{i}"] = v.features.keypoints, v.features.descriptors
        arrays[f"b{i}"], arrays[f"T{i}"] = np.array(v.branch), v.T_world_camera
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)
    return have


def shares(total: int, available: dict[str, int | None]) -> dict[str, int]:
    """Split ``total`` over the kinds in equal shares, a kind with a limit giving up the rest."""
    out = {k: 0 for k in available}
    left = total
    while left > 0:
        open_kinds = [k for k in available if available[k] is None or out[k] < available[k]]
        if not open_kinds:
            raise SystemExit(f"bench_localization: not enough padding for {total} key images")
        for k in open_kinds:
            if left and (available[k] is None or out[k] < available[k]):
                out[k] += 1
                left -= 1
    return out


def padded(core, back, back_n: int, views: list[View]):
    """core + the first back_n key images of the return route (with their chain edges) + views."""
    from vmrt.memory import KeyImage, VisualMemory

    mem = VisualMemory(core.feature_method, meta={"bench": True})
    for k in core:
        mem.add_key_image(k)
    for a, b, m in core.edges():
        mem.add_edge(a, b, m)
    ids = {}
    for k in list(back or [])[:back_n]:
        ids[k.id] = mem.next_id()
        mem.add_key_image(dataclasses.replace(k, id=ids[k.id]))
    for a, b, m in back.edges() if back is not None else []:
        if a in ids and b in ids:
            mem.add_edge(ids[a], ids[b], m)
    counts: dict[str, int] = {}
    for v in views:
        i = counts[v.branch] = counts.get(v.branch, -1) + 1
        mem.add_key_image(KeyImage(mem.next_id(), v.branch, i, v.features, v.K, T_world_camera=v.T_world_camera))
    return mem


def queries(n: int, seed: int = 11):
    w, sim = _sim(ROUTE[0], 0)
    poses = np.asarray(w.routes[ROUTE[1]].poses(0.1))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x, y, yaw = poses[rng.integers(0, len(poses) - 3)]
        off = rng.uniform(-0.5, 0.5)
        out.append(sim.render_at(x - np.sin(yaw) * off, y + np.cos(yaw) * off, yaw + rng.uniform(-0.15, 0.15)))
    sim.close()
    return out


def outcome(mem, core_ids, core_pos, key_id, T) -> str:
    """'ok', or what was chosen instead: 'none', 'core', or the padding's kind."""
    near = core_ids[int(np.argmin(np.linalg.norm(core_pos - T[:2, 3], axis=1)))]
    if key_id is None:
        return "none"
    b = mem.key(key_id).branch
    if key_id in (near, near + 1) and b == mem.key(near).branch:
        return "ok"
    if b.startswith("padding/"):
        return b.split("/")[1]
    return "return" if b.endswith("_back") else "core"


def run(mem, qs, core_ids, core_pos, params, index=None) -> dict:
    from vmrt.memory import Localizer

    loc = Localizer(mem, params, index=index)
    times, chosen, outs = [], [], []
    for img, T in qs:
        r = loc.localize(img)
        times.append(r.timings_ms["total"])
        chosen.append(r.key_id)
        outs.append(outcome(mem, core_ids, core_pos, r.key_id, T))
    fails: dict[str, int] = {}
    for o in outs:
        if o != "ok":
            fails[o] = fails.get(o, 0) + 1
    return {"median": float(np.median(times)), "p90": float(np.percentile(times, 90)),
            "success": 100.0 * outs.count("ok") / len(qs), "chosen": chosen, "fails": fails, "n": len(qs)}


def _failures(r: dict) -> str:
    return ", ".join(f"{v} {k}" for k, v in sorted(r["fails"].items())) or "none"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="90 and 120 key images, 8 queries")
    ap.add_argument("--sizes", default=None, help="memory sizes (default 90,500,5000; quick 90,120)")
    ap.add_argument("--queries", type=int, default=None, help="default 40; quick 8")
    ap.add_argument("--paper-queries-large", type=int, default=10,
                    help="queries for the paper's procedure above 1,000 key images")
    ap.add_argument("--cache", default=str(Path(os.environ.get("VMRT_CACHE", Path.home() / ".cache" / "vmrt"))
                                           / "bench_localization"),
                    help="folder of the rendered memories and padding (default $VMRT_CACHE/bench_localization)")
    a = ap.parse_args()
    from vmrt.memory import LocalizerParams
    from vmrt.memory.retrieval import BowIndex

    sizes = [int(s) for s in (a.sizes or ("90,120" if a.quick else "90,500,5000")).split(",")]
    n_q = a.queries or (8 if a.quick else 40)
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    from vmrt.memory.build import BuildParams

    method = BuildParams().feature_method
    render_tag, build_tag = cache_tags(method)
    core = core_memory(cache, build_tag, min(sizes))
    core_ids = core.branches()["/".join(ROUTE)]  # ground truth for the queries' route
    core_pos = np.array([core.key(i).T_world_camera[:2, 3] for i in core_ids])
    need = max(0, max(sizes) - len(core))
    back = return_route(cache, build_tag) if need else None
    split = shares(need, {"return": len(back) if back else 0, "same_world": None, "same_layout": None,
                          "other_world": None})
    pool = {k: random_views(cache, render_tag, k, split[k], method) for k in KINDS[1:] if split[k]}
    qs = queries(n_q)
    print(f"setup {time.time() - t0:.0f} s: core memory {len(core)} key images, padding {split}, "
          f"{len(qs)} queries", file=sys.stderr)
    paper, ours = paper_params(), LocalizerParams()
    rows, head = [], {}
    for n in sizes:
        s = shares(max(0, n - len(core)), {"return": split["return"], **{k: split[k] for k in KINDS[1:]}})
        mem = padded(core, back, s["return"], [v for k in KINDS[1:] for v in pool.get(k, [])[: s[k]]])
        tb = time.time()
        index = BowIndex.build(mem)
        t_index = time.time() - tb
        q_paper = qs if n <= 1000 else qs[: a.paper_queries_large]
        rp = run(mem, q_paper, core_ids, core_pos, paper)
        ro = run(mem, qs, core_ids, core_pos, ours, index)
        agree = 100.0 * np.mean([x == y for x, y in zip(rp["chosen"], ro["chosen"][: len(q_paper)])])
        rows.append((len(mem), "paper", rp, f"failures: {_failures(rp)}"))
        rows.append((len(mem), "ours", ro, f"failures: {_failures(ro)}; same key image as the paper {agree:.0f} %, "
                                           f"index built in {t_index:.1f} s"))
        head[f"median_ms_{n}_paper"] = round(rp["median"], 1)
        head[f"median_ms_{n}_ours"] = round(ro["median"], 1)
        head[f"success_{n}_paper"] = round(rp["success"], 1)
        head[f"success_{n}_ours"] = round(ro["success"], 1)
        head[f"agreement_{n}"] = round(float(agree), 1)
        print(f"  size {len(mem)} done ({time.time() - t0:.0f} s)", file=sys.stderr)
    print(f"padding per size: return route, same world, same layout, other worlds in equal shares "
          f"(at {max(sizes)}: {split})")
    print(f"{'key images':>10} {'procedure':>9} {'queries':>7} {'median ms':>10} {'p90 ms':>8} {'success %':>9}  note")
    for n, name, r, note in rows:
        print(f"{n:>10} {name:>9} {r['n']:>7} {r['median']:>10.1f} {r['p90']:>8.1f} {r['success']:>9.1f}  {note}")
    big = max(sizes)
    head["vs_baseline"] = round(head[f"median_ms_{big}_ours"] / head[f"median_ms_{big}_paper"], 4)
    head["vs_baseline_size"] = big
    print(json.dumps(head))


if __name__ == "__main__":
    main()
