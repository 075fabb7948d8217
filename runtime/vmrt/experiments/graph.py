"""Experiment 2, the paper's Fig. 4: localization aided by a graph, and planning with eq. (1).

The memory: the open room's layout (``graph_room.yaml``) taught along five branches (a
trunk forking into north, middle and south, and a weave that leaves the fork and merges
into the middle branch near its end): about 95 key images and 110 edges, junctions where
the branches meet (the builder's rule, docs/memory.md). Our localizer (``LocalizerParams()``)
and the paper's procedure, as in experiment 1.

- **The paper's three cases.** (a) a start beside one branch, away from the others: the
  two candidates are on that branch and the constant-plane distance decides
  (``same_branch_closest``); (b) and (c) a start between the north and middle branches:
  the candidates are on both, and the target decides (``different_branch_shortest_path``):
  the candidate with the shorter eq. (1) path to ``north:end`` in (b), to ``middle:end`` in
  (c). The starts are found by a search over a grid of poses (the first that shows the case).
- **200 random starts** within 0.7 m of a key image (the paper's working radius), heading
  within 30 degrees, each with a random target reachable from the nearest key image and at
  least 4 key images after it (the memory's edges are directed: a target just behind the
  key image the robot localizes on cannot be reached).
  Success: localized on a key image that is forward or backward along its own branch
  (experiment 1's criterion) with the start within 1.7 m of that branch (1 m + the radius),
  and a path to the target.
- **Planning**: every ordered pair of key images planned with eq. (1) (alpha = beta = 1) and
  with beta = 0 (``matches``), on the branching memory and on a memory of its own
  (``planning_room.yaml``, taught the same way): a straight corridor between two blocks and a
  detour around one of them, with the same start and end. In a taught memory a turn costs key
  images as well as rotation (the key-image rule keeps every pair at about the same matched
  fraction, so beta = 0 about counts key images): on the branching memory the two costs choose
  the same path for every pair. The corridor's close side walls make it dense in key images,
  the detour's open view sparse: beta = 0 takes the detour (fewer key images), eq. (1) the
  corridor (a tenth of the rotation). The pairs where the two differ are counted and the one
  with the largest rotation difference drawn.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from .common import (
    PAPER,
    Context,
    Result,
    figure,
    file_digest,
    md_table,
    paper_localizer_params,
    pct,
    save_png,
    taught_memory,
)
from .localization import REACH_M, PathGeometry, camera_offset, classify

WORLD_FILE = Path(__file__).with_name("graph_room.yaml")
BRANCHES = "trunk,north,middle,south,weave"
PLANNING_WORLD_FILE = Path(__file__).with_name("planning_room.yaml")  # the planning case (eq. (1) vs beta = 0)
PLANNING_BRANCHES = "corridor,detour"
N_RANDOM = 200
RANDOM_RADIUS_M = 0.7
HEADING_DEG = 30.0
MIN_TARGET_HOPS = 4  # a random start's target: at least this many key images after the nearest one


def memory_folder(ctx: Context) -> Path:
    """The branching memory, taught once and cached (the cache name holds the world file's digest)."""
    return taught_memory(str(WORLD_FILE), BRANCHES, console=ctx.console,
                         name=f"graph_room-{file_digest(WORLD_FILE)}")


def _pose_for_camera(c, yaw: float, cam: np.ndarray) -> tuple[float, float, float]:
    cy, sy = math.cos(yaw), math.sin(yaw)
    return float(c[0] - (cy * cam[0] - sy * cam[1])), float(c[1] - (sy * cam[0] + cy * cam[1])), float(yaw)


def run(ctx: Context) -> Result:
    from vmrt.memory import Localizer, LocalizerParams, load_memory
    from vmrt.memory.storage import load_retrieval_index
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    folder = memory_folder(ctx)
    mem = load_memory(folder, load_images=False)
    p_folder = planning_memory_folder(ctx)  # taught before the simulation below opens (one renderer at a time)
    p_mem = load_memory(p_folder, load_images=False)
    world = build_world(str(WORLD_FILE))
    locs = {"ours": Localizer(mem, LocalizerParams(), index=load_retrieval_index(folder, mem)),
            "paper": Localizer(mem, paper_localizer_params())}
    geos = {b: PathGeometry.from_memory(mem, b) for b in mem.branches()}
    head: dict = {"memory": mem.summary() | {"path": str(folder)}}
    with Simulation(world, mode="kinematic") as sim:
        cam = camera_offset(sim)
        with ctx.progress() as bar:
            n_random = 0 if ctx.quick else N_RANDOM
            task = bar.add_task("graph: the paper's three cases", total=3 + n_random)
            cases = find_cases(mem, locs["ours"], sim, cam, geos, lambda: bar.advance(task, 0))
            bar.advance(task, 3)
            bar.update(task, description=f"graph: {n_random} random starts")
            randoms = random_starts(ctx, mem, locs, sim, cam, world, geos, n_random, lambda: bar.advance(task))
    ctx.say("graph: planning every pair with eq. (1) and with beta = 0")
    branching = compare_planners(mem)
    planning = compare_planners(p_mem) | {
        "memory": p_mem.summary() | {"path": str(p_folder), "world": PLANNING_WORLD_FILE.name},
        "blocks": [[b.x0, b.y0, b.x1, b.y1] for b in build_world(str(PLANNING_WORLD_FILE)).spec.blocks],
        "branching_memory": {k: branching[k] for k in ("pairs", "differ", "differing_pairs")}}
    return _result(ctx, mem, p_mem, geos, cases, randoms, planning, head)


# ------------------------------------------------------------------------------ the three cases

def _localize_at(loc, sim, pose, target):
    img, T = sim.render_at(*pose)
    return loc.localize(img, target=target), T


def find_cases(mem, loc, sim, cam, geos, tick) -> dict:
    """Case (a): beside the south branch; cases (b), (c): between north and middle, two targets."""
    places = mem.places()
    out: dict = {}
    south = geos["south"]
    mid = int(0.7 * len(south.ids))  # the straight part, away from the fork and the far wall first
    for i in sorted(range(1, len(south.ids) - 1), key=lambda i: abs(i - mid)):
        h = float(south.heading[i])
        for lateral, dh in ((0.3, 0.0), (-0.3, 0.0), (0.45, -8.0), (-0.45, 8.0)):
            c = south.xy[i] + lateral * np.array([-math.sin(h), math.cos(h)])
            pose = _pose_for_camera(c, h + math.radians(dh), cam)
            r, _ = _localize_at(loc, sim, pose, places["south:end"])
            if r.rule == "same_branch_closest":
                out["a"] = {"pose": pose, "target": places["south:end"], "result": r}
                break
        if "a" in out:
            break
    tick()
    targets = {"b": places["north:end"], "c": places["middle:end"]}
    for x in np.arange(8.0, 5.9, -0.25):
        for y in (5.7, 5.6, 5.8, 5.5, 5.9):
            for dh in (0.0, 6.0, -6.0):
                pose = _pose_for_camera((float(x), y), math.radians(dh), cam)
                rs = {k: _localize_at(loc, sim, pose, t)[0] for k, t in targets.items()}
                if all(r.rule == "different_branch_shortest_path" for r in rs.values()) and \
                        rs["b"].key_id != rs["c"].key_id:
                    for k, r in rs.items():
                        out[k] = {"pose": pose, "target": targets[k], "result": r}
                    return out
    return out


def branch_rule_ok(case: dict, mem) -> bool:
    """The chosen candidate has the shorter eq. (1) path to the target, of the two candidates on
    different branches (lines 25-28 of Algorithm 2)."""
    r = case["result"]
    if r.rule != "different_branch_shortest_path" or not r.path_costs or len(r.candidates) != 2:
        return False
    other = next(c for c in r.candidates if c != r.key_id)
    return (mem.key(r.key_id).branch != mem.key(other).branch
            and r.path_costs[r.key_id] <= r.path_costs[other] and math.isfinite(r.path_costs[r.key_id]))


# ------------------------------------------------------------------------------ random starts

def random_starts(ctx: Context, mem, locs, sim, cam, world, geos, n: int, tick) -> list[dict]:
    import networkx as nx

    from vmrt.memory.planning import make_planner

    rng = np.random.default_rng(ctx.seed + 1)
    planner = make_planner("dijkstra", mem)
    ids = mem.ids
    xy = np.array([mem.key(i).T_world_camera[:2, 3] for i in ids])
    heading = np.array([math.atan2(mem.key(i).T_world_camera[1, 2], mem.key(i).T_world_camera[0, 2]) for i in ids])
    rows: list[dict] = []
    while len(rows) < n:
        j = int(rng.integers(len(ids)))
        d = float(rng.uniform(0.0, RANDOM_RADIUS_M))
        phi = float(rng.uniform(-math.pi, math.pi))
        c = xy[j] + d * np.array([math.cos(phi), math.sin(phi)])
        yaw = float(heading[j] + math.radians(rng.uniform(-HEADING_DEG, HEADING_DEG)))
        pose = _pose_for_camera(c, yaw, cam)
        if not world.is_free(pose[0], pose[1], 0.35):
            continue
        near = ids[int(np.argmin(np.linalg.norm(xy - c, axis=1)))]
        hops = nx.single_source_shortest_path_length(mem.graph, near)
        reach = sorted(k for k, h in hops.items() if h >= MIN_TARGET_HOPS)
        if not reach:
            continue  # at the end of a branch: no target ahead
        target = int(reach[int(rng.integers(len(reach)))])
        img, T = sim.render_at(*pose)
        row = {"pose": pose, "target": target, "nearest": near}
        for name, loc in locs.items():
            r = loc.localize(img, target=target)
            why = "not localized"
            if r.key_id is not None:
                geo = geos[mem.key(r.key_id).branch]
                q = T[:2, 3]
                near_branch = float(np.min(np.linalg.norm(geo.xy - q, axis=1))) <= REACH_M + RANDOM_RADIUS_M
                if not near_branch or classify(geo, geo.project(q), r.key_id) == "failure":
                    why = "wrong key image"
                elif not planner.plan(r.key_id, target).found:
                    other = mem.key(r.key_id).branch != mem.key(near).branch
                    why = "on another branch, no path to the target" if other else "no path to the target"
                else:
                    why = ""
            row[name] = {"key": r.key_id, "rule": r.rule, "ok": not why, "why": why, "ms": r.timings_ms["total"]}
        rows.append(row)
        tick()
    return rows


# ------------------------------------------------------------------------------ planning

def planning_memory_folder(ctx: Context) -> Path:
    """The planning case's memory (``planning_room.yaml``: a corridor and a detour), taught once
    and cached like the branching memory."""
    return taught_memory(str(PLANNING_WORLD_FILE), PLANNING_BRANCHES, console=ctx.console,
                         name=f"planning_room-{file_digest(PLANNING_WORLD_FILE)}")


def path_rotation_deg(mem, path) -> float:
    """Total rotation of a visual path: the sum of |theta_u_y| over its edges (degrees)."""
    return float(sum(abs(math.degrees(mem.edge(u, v).theta_u_y)) for u, v in zip(path, path[1:])))


def path_branches(mem, path) -> list[str]:
    """The branches a visual path runs along, in order: those of its chain edges (a junction
    edge only changes branch), each once per visit."""
    out: list[str] = []
    for u, v in zip(path, path[1:]):
        b = mem.key(u).branch
        if mem.key(v).branch == b and (not out or out[-1] != b):
            out.append(b)
    return out


def compare_planners(mem) -> dict:
    """eq. (1) (alpha = beta = 1) against beta = 0 (``matches``) over every ordered pair of key
    images with a path: how many pairs the two choose different paths for, and the one with the
    largest rotation difference (its two paths, their eq. (1) and beta = 0 costs, key images,
    rotation and branches)."""
    from vmrt.memory.costs import CostParams, edge_costs
    from vmrt.memory.planning import make_planner

    eq1, blind = make_planner("dijkstra", mem), make_planner("matches", mem)
    pairs, differ = 0, []
    for a in mem.ids:
        for b in mem.ids:
            if a == b:
                continue
            p = eq1.plan(a, b)
            if not p.found:
                continue
            pairs += 1
            q = blind.plan(a, b)
            if q.path != p.path:
                differ.append((a, b, p.path, q.path))
    out: dict = {"pairs": pairs, "differ": len(differ), "differing_pairs": [[a, b] for a, b, _, _ in differ]}
    if not differ:
        return out | {"case": "agree"}
    a, b, p1, p0 = max(differ, key=lambda t: (path_rotation_deg(mem, t[3]) - path_rotation_deg(mem, t[2]), -t[0]))
    cost1, cost0 = edge_costs(mem), edge_costs(mem, CostParams(beta=0))
    out.update({"case": "differ", "start": a, "goal": b})
    for k, path in (("eq1", p1), ("blind", p0)):
        out[k] = list(path)
        out[f"{k}_key_images"] = len(path)
        out[f"{k}_branches"] = path_branches(mem, path)
        out[f"{k}_cost_eq1"] = float(sum(cost1[(u, v)] for u, v in zip(path, path[1:])))  # eq. (1)
        out[f"{k}_cost_beta0"] = float(sum(cost0[(u, v)] for u, v in zip(path, path[1:])))
        out[f"{k}_rotation_deg"] = path_rotation_deg(mem, path)
    return out


# ------------------------------------------------------------------------------ report

def _result(ctx: Context, mem, p_mem, geos, cases, randoms, planning, head) -> Result:
    s = mem.summary()
    head["key_images"], head["edges"] = s["key_images"], s["edges"]
    head["junction_edges"], head["branches"] = s["junction_edges"], s["branches"]
    head["cases"] = {}
    for k, c in cases.items():
        r = c["result"]
        head["cases"][k] = {"pose": [round(v, 3) for v in c["pose"]], "target": c["target"], "rule": r.rule,
                            "candidates": list(r.candidates), "chosen": r.key_id,
                            "chosen_branch": mem.key(r.key_id).branch if r.key_id is not None else None,
                            "path_costs": r.path_costs, "constant_plane_distances": r.constant_plane_distances}
    rule_ok = {k: branch_rule_ok(cases[k], mem) for k in ("b", "c") if k in cases}
    picks_differ = "b" in cases and "c" in cases and cases["b"]["result"].key_id != cases["c"]["result"].key_id
    head["branch_rule_shorter_path"] = rule_ok
    rows = [["key images / edges", f"{s['key_images']} / {s['edges']} ({s['junction_edges']} junction)",
             f"{PAPER['graph_key_images']} / {PAPER['graph_edges']}"],
            ["branches", ", ".join(f"{b} {n}" for b, n in s["branches"].items()), "several (Fig. 4)"]]
    names = {"a": "(a) candidates on one branch", "b": "(b) two branches, target north:end",
             "c": "(c) two branches, target middle:end"}
    for k in ("a", "b", "c"):
        c = head["cases"].get(k)
        if c is None:
            rows.append([names[k], "no start found on the grid", "shown"])
            continue
        extra = (f", path costs {', '.join(f'{a}: {b:.2f}' for a, b in (c['path_costs'] or {}).items())}"
                 if c["path_costs"] else "")
        rows.append([names[k], f"{c['rule']}: candidates {c['candidates']}, chose {c['chosen']} "
                               f"({c['chosen_branch']}){extra}", "shown"])
    if randoms:
        for name in ("ours", "paper"):
            ok = sum(r[name]["ok"] for r in randoms)
            head[f"random_success_pct_{name}"] = pct(ok, len(randoms))
            head[f"random_rules_{name}"] = dict(Counter(r[name]["rule"] for r in randoms))
            head[f"random_median_ms_{name}"] = float(np.median([r[name]["ms"] for r in randoms]))
            why = Counter(r[name]["why"] for r in randoms if r[name]["why"])
            head[f"random_failures_{name}"] = dict(why)
            rows.append([f"{len(randoms)} random starts < {RANDOM_RADIUS_M:g} m, {name}",
                         f"{pct(ok, len(randoms)):.1f} % success (failures: "
                         f"{', '.join(f'{n} {w}' for w, n in why.most_common()) or 'none'}), median "
                         f"{head[f'random_median_ms_{name}']:.0f} ms; rules {head[f'random_rules_{name}']}", "-"])
    head["planning"] = planning
    plan_text = planning_text(planning)
    rows.append(["planning, eq. (1) vs beta = 0", plan_text, "rotation term favours less rotation"])
    table = md_table(["", "ours", "paper"], rows, "lll")
    figs = [_figure_cases(ctx, mem, cases), _figure_planning(ctx, p_mem, planning)]
    checks = {}
    if ctx.quick:
        checks["case (b): the branch rule picks the shorter-path branch"] = rule_ok.get("b", False)
        checks["case (c): the branch rule picks the shorter-path branch"] = rule_ok.get("c", False)
        checks["cases (b) and (c) pick different key images"] = picks_differ
        checks["planning: eq. (1) and beta = 0 differ on a pair, eq. (1)'s path rotates less"] = (
            planning["case"] == "differ" and planning["eq1_rotation_deg"] < planning["blind_rotation_deg"])
    return Result("graph", head, table + "\n", figs, checks)


def planning_text(planning: dict) -> str:
    """The planning row of the table: how many pairs differ, the drawn pair's two paths."""
    br = planning["branching_memory"]
    m = planning["memory"]
    memory = (f"{planning['memory']['world']} ({m['key_images']} key images: "
              f"{', '.join(f'{b} {n}' for b, n in m['branches'].items())})")
    agree = f"; the branching memory: {br['differ']} of {br['pairs']} pairs differ"
    if planning["case"] != "differ":
        return f"{memory}: the same path on all {planning['pairs']} pairs{agree}"

    def one(k: str) -> str:
        return (f"{' + '.join(planning[f'{k}_branches'])}, {planning[f'{k}_key_images']} key images, "
                f"eq. (1) {planning[f'{k}_cost_eq1']:.2f}, beta = 0 {planning[f'{k}_cost_beta0']:.2f}, "
                f"rotation {planning[f'{k}_rotation_deg']:.0f} deg")

    return (f"{memory}: differ on {planning['differ']} of {planning['pairs']} pairs; drawn "
            f"{planning['start']} -> {planning['goal']}: eq. (1) picks {one('eq1')}; beta = 0 picks {one('blind')}"
            f"{agree}")


def _draw_memory(ax, mem, *, label_ids: bool = False) -> None:
    """The memory on ``ax`` as ``vmrt.memory.plot.plot_memory`` draws it: triangles at the key
    images' poses, one colour per branch, junction nodes magenta, junction edges dashed."""
    from matplotlib.markers import MarkerStyle

    palette = ["tab:blue", "tab:green", "tab:brown", "tab:olive", "navy", "tab:purple"]  # not the highlights
    junctions = set(mem.junction_nodes())
    pos = {k.id: k.T_world_camera[:2, 3] for k in mem}
    for a, b, m in mem.edges():
        (xa, ya), (xb, yb) = pos[a], pos[b]
        ax.plot([xa, xb], [ya, yb], ls="--" if m.kind == "junction" else "-",
                c="m" if m.kind == "junction" else "0.6", lw=0.8, zorder=1)
    for i, (bname, ids) in enumerate(mem.branches().items()):
        col = palette[i % len(palette)]
        for n in ids:
            T = mem.key(n).T_world_camera
            mk = MarkerStyle(">").rotated(rad=math.atan2(T[1, 2], T[0, 2]))
            ax.scatter(*pos[n], s=22, c="m" if n in junctions else col, marker=mk, edgecolors="k", linewidths=0.3,
                       zorder=3)
        ax.scatter([], [], c=col, marker=">", label=f"{bname} ({len(ids)})")
        if label_ids:
            for n in ids:
                ax.annotate(str(n), pos[n], fontsize=5, xytext=(2, 2), textcoords="offset points")
    ax.scatter([], [], c="m", marker=">", label="junction nodes")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)


def _mark(ax, mem, kid, colour, size=90, label=None):
    from matplotlib.markers import MarkerStyle

    T = mem.key(kid).T_world_camera
    ax.scatter([T[0, 3]], [T[1, 3]], s=size, c=colour, marker=MarkerStyle(">").rotated(rad=math.atan2(T[1, 2],
               T[0, 2])), edgecolors="k", linewidths=0.6, zorder=6, label=label)


def _path(ax, mem, path, colour="c", label=None, lw=3.0):
    pts = np.array([mem.key(n).T_world_camera[:2, 3] for n in path])
    if len(pts):
        ax.plot(pts[:, 0], pts[:, 1], c=colour, lw=lw, alpha=0.55, zorder=2, label=label)


def _figure_cases(ctx: Context, mem, cases) -> Path:
    from matplotlib.markers import MarkerStyle

    from vmrt.memory.planning import get_shortest_path

    fig, axes = figure(2, 2, figsize=(11, 8.6))
    ax0 = axes[0][0]
    _draw_memory(ax0, mem)
    s = mem.summary()
    ax0.set_title(f"the memory: {s['key_images']} key images, {s['edges']} edges", fontsize=9)
    ax0.legend(fontsize=6, loc="lower left")
    titles = {"a": "(a) candidates on one branch", "b": "(b) two branches: target north:end",
              "c": "(c) two branches: target middle:end"}
    for ax, k in zip((axes[0][1], axes[1][0], axes[1][1]), ("a", "b", "c")):
        _draw_memory(ax, mem)
        c = cases.get(k)
        if c is None:
            ax.set_title(f"{titles[k]}: not found", fontsize=9)
            continue
        r = c["result"]
        if r.key_id is not None:
            _path(ax, mem, get_shortest_path(mem, r.key_id, c["target"]).path, label="planned path")
        for kid in r.candidates:
            _mark(ax, mem, kid, "orange" if kid == r.key_id else "0.5", label="chosen" if kid == r.key_id
                  else "other candidate")
        _mark(ax, mem, c["target"], "c", label="target")
        x, y, yaw = c["pose"]
        ax.scatter([x], [y], s=110, c="r", marker=MarkerStyle(">").rotated(rad=yaw), edgecolors="k", zorder=7,
                   label="start")
        ax.set_title(f"{titles[k]}\n{r.rule}", fontsize=9)
        ax.legend(fontsize=6, loc="lower left")
    fig.suptitle("Fig. 4: localization in a graph (orange: chosen, gray: the other candidate, cyan: target)",
                 fontsize=10)
    fig.tight_layout()
    return save_png(fig, ctx.folder / "fig4_graph.png", width=1200)


def _figure_planning(ctx: Context, mem, planning) -> Path:
    from matplotlib.patches import Rectangle

    fig, ax = figure(figsize=(8, 5.5))
    for x0, y0, x1, y1 in planning["blocks"]:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.85", zorder=0))
    _draw_memory(ax, mem)
    if planning["case"] == "differ":
        for k, colour, name, lw in (("eq1", "c", "eq. (1)", 6), ("blind", "r", "beta = 0", 2.5)):
            _path(ax, mem, planning[k], colour, f"{name}: {planning[f'{k}_key_images']} key images, eq. (1) "
                  f"{planning[f'{k}_cost_eq1']:.2f}, beta = 0 {planning[f'{k}_cost_beta0']:.2f}, rotation "
                  f"{planning[f'{k}_rotation_deg']:.0f} deg", lw=lw)
        _mark(ax, mem, planning["start"], "r", label="start")
        _mark(ax, mem, planning["goal"], "c", label="goal")
        title = (f"planning: eq. (1) and beta = 0 choose different paths on {planning['differ']} of "
                 f"{planning['pairs']} pairs\n(the branching memory: {planning['branching_memory']['differ']} of "
                 f"{planning['branching_memory']['pairs']})")
    else:
        title = f"planning: eq. (1) and beta = 0 agree on all {planning['pairs']} pairs"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    return save_png(fig, ctx.folder / "fig4_planning.png", width=1000)
