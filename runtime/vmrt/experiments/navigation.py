"""Experiment 3, the paper's Fig. 5: the complete scheme, through ``vmrt up`` (every stage its
own process), judged from the mission's report and the recording.

The memory is the main job's (``configs/default.yaml``: the corridor's ``one_turn``, taught
once and cached). Runs, each one session of ``vmrt up`` with its own namespace:

1. **Fig. 5**: dynamic walking (our MPC), PBVS, from 0.4 m left of the path and 10 degrees
   off, about 6 m and one turn from the target: the camera's and the CoM's trajectories
   against the key-image poses, the velocity references over time with the switches, the
   final error.
2. **The stacks on one leg**: the last leg (about 2.5 m) from the same start, 0.4 m off,
   with PBVS + our MPC, IBVS + our MPC and PBVS + PlaCo's walk (dynamic walking).
3. **Random starts**: 0.3-0.7 m off the path on either side, heading within 10 degrees,
   each about 2.5 m from its target, on the kinematic simulator (the base moved by the
   servoing node, with the gait's sway): PBVS, and IBVS on the first few. Dynamic walking
   costs 1-3 min of wall time per run here, the kinematic base 0.5-1.5 min: the
   distribution comes from the kinematic runs, said so in the table.

``--quick``: one kinematic PBVS run on the open room's ``line`` (the memory of experiment
1), 0.4 m off, about 2.5 m to go. Falls are the simulator's ``fall`` events in the
recording; recoveries and the final errors (camera against the target key image's taught
pose, after the robot settled) are the mission's; time to goal is session (simulated) time
from the goal to the end of the report.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from .common import PAPER, REPO, Context, Result, figure, md_table, save_png
from .localization import PathGeometry, camera_offset

CONFIGS = REPO / "configs"
#: stack name -> (config, label, simulator)
STACKS = {
    "pbvs+mpc": ("default.yaml", "PBVS + our MPC", "dynamic"),
    "ibvs+mpc": ("ibvs.yaml", "IBVS + our MPC", "dynamic"),
    "pbvs+placo": ("walking_placo.yaml", "PBVS + PlaCo's walk", "dynamic"),
    "pbvs kinematic": ("kinematic.yaml", "PBVS, kinematic base", "kinematic"),
    "ibvs kinematic": ("kinematic.yaml", "IBVS, kinematic base", "kinematic"),
}
FIG5_LENGTH_M = 6.0  # the paper's "close to 6 m"
LEG_M = 2.5
OFFSET_M = (0.3, 0.7)
HEADING_DEG = 10.0
RANDOM_PBVS, RANDOM_IBVS = 8, 3
TIMEOUT_S = {"dynamic": 900.0, "kinematic": 420.0}


@dataclass
class Plan:
    """One run to make: which stack, from where, to which key image."""

    name: str
    stack: str
    start: tuple[float, float, float]  # base pose
    target: int
    offset_m: float
    heading_deg: float
    group: str  # the table row it belongs to
    extra: list[str] = field(default_factory=list)  # more --set overrides


def _start_near(geo: PathGeometry, i: int, lateral: float, heading_deg: float, cam: np.ndarray):
    """The base pose whose camera is ``lateral`` m left (> 0) of key image i, turned by ``heading_deg``."""
    h = float(geo.heading[i])
    c = geo.xy[i] + lateral * np.array([-math.sin(h), math.cos(h)])
    yaw = h + math.radians(heading_deg)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (float(c[0] - (cy * cam[0] - sy * cam[1])), float(c[1] - (sy * cam[0] + cy * cam[1])), float(yaw))


def _index_at_remaining(geo: PathGeometry, metres: float) -> int:
    """The key image from which about ``metres`` of the path are left."""
    left = geo.length - geo.s
    return int(np.argmin(np.abs(left - metres)))


def _target_after(geo: PathGeometry, i: int, metres: float) -> int:
    j = int(np.searchsorted(geo.s, geo.s[i] + metres))
    return geo.ids[min(j, len(geo.ids) - 1)]


def plans(ctx: Context, geo: PathGeometry, world, cam: np.ndarray) -> list[Plan]:
    """The runs of the experiment (deterministic for ``ctx.seed``)."""
    end = geo.ids[-1]
    if ctx.quick:
        i = _index_at_remaining(geo, LEG_M)
        return [Plan("quick", "pbvs kinematic", _start_near(geo, i, 0.4, -10.0, cam), end, 0.4, -10.0,
                     "pbvs kinematic")]
    out = []
    i5 = _index_at_remaining(geo, FIG5_LENGTH_M)
    out.append(Plan("fig5", "pbvs+mpc", _start_near(geo, i5, 0.4, -10.0, cam), end, 0.4, -10.0, "fig5"))
    i_leg = _index_at_remaining(geo, LEG_M)
    leg = _start_near(geo, i_leg, -0.4, 10.0, cam)
    for stack in ("pbvs+mpc", "ibvs+mpc", "pbvs+placo"):
        out.append(Plan(f"leg {stack}", stack, leg, end, 0.4, 10.0, f"leg {stack}"))
    rng = np.random.default_rng(ctx.seed)
    last = int(np.searchsorted(geo.s, geo.length - LEG_M))  # a start leaves at least LEG_M to go
    starts = []
    while len(starts) < RANDOM_PBVS:
        i = int(rng.integers(0, max(1, last)))
        lateral = float(rng.uniform(*OFFSET_M)) * (1 if rng.random() < 0.5 else -1)
        dh = float(rng.uniform(-HEADING_DEG, HEADING_DEG))
        pose = _start_near(geo, i, lateral, dh, cam)
        if world.is_free(pose[0], pose[1], 0.3):
            starts.append((pose, _target_after(geo, i, LEG_M), abs(lateral), dh))
    for k, (pose, target, lateral, dh) in enumerate(starts):
        out.append(Plan(f"random {k + 1} pbvs", "pbvs kinematic", pose, target, lateral, dh, "pbvs kinematic"))
    for k, (pose, target, lateral, dh) in enumerate(starts[:RANDOM_IBVS]):
        out.append(Plan(f"random {k + 1} ibvs", "ibvs kinematic", pose, target, lateral, dh, "ibvs kinematic",
                        ["servoing.plugin=ibvs"]))
    return out


def _memory(ctx: Context):
    """The memory folder, the extra overrides that point a session at it, and the world name."""
    from vmrt.config import load_config
    from vmrt_sim.taught_memory import ensure_memory

    if ctx.quick:
        from .common import taught_memory
        from .localization import WORLD

        folder = taught_memory(WORLD, "line", console=ctx.console)
        return folder, [f"memory.path={folder}", f"memory.teach.world={WORLD}", "memory.teach.route=line",
                        f"sim.params.world={WORLD}"], WORLD
    cfg = load_config(CONFIGS / "default.yaml").memory
    folder = ensure_memory(cfg, console=ctx.console)
    assert folder is not None and cfg.teach is not None
    return folder, [f"memory.path={folder}"], cfg.teach.world


def run(ctx: Context) -> Result:
    from vmrt.memory import load_memory
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    from .sessions import vmrt_up

    folder, memory_sets, world_name = _memory(ctx)
    mem = load_memory(folder, load_images=False)
    geo = PathGeometry.from_memory(mem)
    world = build_world(world_name)
    with Simulation(world, mode="kinematic") as sim:
        cam = camera_offset(sim)
    todo = plans(ctx, geo, world, cam)
    rows = []
    with ctx.progress() as bar:
        task = bar.add_task("navigation", total=len(todo))
        for k, p in enumerate(todo):
            config, _label, sim_mode = STACKS[p.stack]
            sets = [*memory_sets, f"sim.params.start=[{p.start[0]:.4f},{p.start[1]:.4f},{p.start[2]:.4f}]",
                    f'mission.params.target="{p.target}"', *p.extra]
            if any(e.startswith("servoing.plugin=") for e in p.extra):  # another plugin: its params anew
                sets.append(f"servoing.params.memory={folder}")
            desc = f"navigation: {p.name} ({sim_mode}) {k + 1}/{len(todo)}"
            bar.update(task, description=desc)
            run_ = vmrt_up(CONFIGS / config, sets, ctx.work / p.name.replace(" ", "_").replace("+", "-"),
                           namespace=f"exp{os.getpid()}n{k}", timeout_s=TIMEOUT_S[sim_mode],
                           tick=lambda t, d=desc: bar.update(task, description=f"{d}, {t:.0f} s"))
            rows.append(_row(p, run_, mem, geo))
            bar.advance(task)
    return _result(ctx, rows, mem, geo, todo)


def _row(p: Plan, r, mem, geo: PathGeometry) -> dict:
    from vmrt.recording.reader import Recording

    rep = r.report or {}
    path = list(rep.get("path") or [])
    falls = 0
    if r.recording.is_file():
        try:
            falls = sum(msg.kind == "fall" for _r, msg in Recording(r.recording).decoded(["sim/events"]))
        except Exception:  # noqa: BLE001 - a recording cut short still leaves the report
            falls = -1
    length = float(sum(np.linalg.norm(mem.key(a).T_world_camera[:2, 3] - mem.key(b).T_world_camera[:2, 3])
                       for a, b in zip(path, path[1:])))
    return {"name": p.name, "stack": p.stack, "group": p.group, "sim": STACKS[p.stack][2],
            "start": [round(v, 4) for v in p.start], "offset_m": p.offset_m, "heading_deg": p.heading_deg,
            "target": p.target, "outcome": rep.get("outcome") or ("timeout" if r.exit_code is None else "no report"),
            "text": rep.get("text") or "",
            "exit_code": r.exit_code, "final_position_error_m": rep.get("final_position_error_m"),
            "final_heading_error_deg": rep.get("final_heading_error_deg"), "path": path, "key_images": len(path),
            "path_length_m": length, "recoveries": len(rep.get("recoveries") or []), "falls": falls,
            "time_to_goal_s": rep.get("duration_s"), "wall_s": r.wall_s, "folder": str(r.folder)}


# ------------------------------------------------------------------------------ the recording

def com_trajectory(recording, every_s: float = 0.1) -> np.ndarray:
    """(t, x, y) of the centre of mass: the URDF's mass model (pinocchio, free-flyer root =
    the torso) at the recorded torso pose and joint angles, every ``every_s`` of session time."""
    import pinocchio as pin

    from vmrt.recording.reader import Recording
    from vmrt_sim.model import NAO_URDF

    model = pin.buildModelFromUrdf(str(NAO_URDF), pin.JointModelFreeFlyer())
    data = model.createData()
    rec = Recording(recording)
    torso: dict[float, object] = {}
    out = []
    next_t = -math.inf
    q = pin.neutral(model)
    for r_, msg in rec.decoded(["ground_truth/torso_pose", "joint_states"]):
        if r_.suffix == "ground_truth/torso_pose":
            torso = {"t": msg.stamp, "p": msg.position, "q": msg.orientation}
            continue
        if not torso or msg.stamp < next_t:
            continue
        q[:3], q[3:7] = torso["p"], torso["q"]
        for name, v in zip(msg.names, msg.position):
            if model.existJointName(name):
                q[model.joints[model.getJointId(name)].idx_q] = v
        c = pin.centerOfMass(model, data, q)
        out.append((msg.stamp, float(c[0]), float(c[1])))
        next_t = msg.stamp + every_s
    return np.array(out).reshape(-1, 3)


def velocity_references(recording) -> dict[str, np.ndarray]:
    """The velocity reference (t, vx, vy, wz), h(t) (t, h) and the switch times from the recording."""
    from vmrt.recording.reader import Recording

    rec = Recording(recording)
    keys = set(rec.keys())
    cmd_key = "cmd/com_velocity" if "cmd/com_velocity" in keys else "cmd/base_velocity"
    cmd = np.array([(m.stamp, m.vx, m.vy, m.wz) for _r, m in rec.decoded([cmd_key])]).reshape(-1, 4)
    h, switches = [], []
    last, prev_path = None, None
    for _r, st in rec.decoded(["servo/state"]):
        if st.status in ("following", "holding"):
            h.append((st.stamp, st.h))
        if last is not None and st.path_index > last and st.path == prev_path:
            switches.append(st.stamp)
        last, prev_path = st.path_index, st.path
    return {"cmd": cmd, "h": np.array(h).reshape(-1, 2), "switches": np.array(switches), "key": cmd_key}


# ------------------------------------------------------------------------------ report

def _stats(xs):
    xs = [x for x in xs if x is not None]
    return (float(np.median(xs)), float(np.max(xs))) if xs else (math.nan, math.nan)


def _result(ctx: Context, rows: list[dict], mem, geo, todo) -> Result:
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["group"], []).append(r)
    label = {"fig5": "PBVS + our MPC, Fig. 5 path", **{f"leg {s}": f"{STACKS[s][1]}, last leg" for s in STACKS},
             "pbvs kinematic": STACKS["pbvs kinematic"][1], "ibvs kinematic": STACKS["ibvs kinematic"][1]}
    table_rows, head = [], {"runs": rows, "groups": {}}
    failures = []
    for g, rs in groups.items():
        ok = [r for r in rs if r["outcome"] == "arrived"]  # the errors and times of the runs that arrived
        pos, head_err = _stats([r["final_position_error_m"] for r in ok]), _stats([r["final_heading_error_deg"]
                                                                                    for r in ok])
        arrived = len(ok)
        t_goal = _stats([r["time_to_goal_s"] for r in ok])[0]
        kis = [r["key_images"] for r in ok] or [0]
        lens = [r["path_length_m"] for r in ok] or [0.0]
        failures += [r for r in rs if r["outcome"] != "arrived"]
        within = sum((r["final_position_error_m"] or math.inf) < PAPER["navigation_final_error_m"] for r in rs)
        head["groups"][g] = {"runs": len(rs), "arrived": arrived, "within_10cm": within,
                             "position_error_m_median": pos[0], "position_error_m_max": pos[1],
                             "heading_error_deg_median": head_err[0], "heading_error_deg_max": head_err[1],
                             "falls": sum(max(0, r["falls"]) for r in rs),
                             "recoveries": sum(r["recoveries"] for r in rs),
                             "time_to_goal_s_median": t_goal, "wall_s": sum(r["wall_s"] for r in rs)}
        off = sorted({round(r["offset_m"], 2) for r in rs})
        table_rows.append([label.get(g, g), rs[0]["sim"], len(rs),
                           f"{min(off):.2f}-{max(off):.2f}" if len(off) > 1 else f"{off[0]:.2f}",
                           f"{int(np.median(kis))} / {np.median(lens):.1f}", f"{arrived}/{len(rs)}",
                           f"{100 * pos[0]:.1f} / {100 * pos[1]:.1f}" if ok else "-",
                           f"{head_err[0]:.2f} / {head_err[1]:.2f}" if ok else "-",
                           head["groups"][g]["falls"], head["groups"][g]["recoveries"], t_goal,
                           head["groups"][g]["wall_s"] / 60])
    table_rows.append(["paper: PBVS, Nao, real corridor", "real robot", 1, "-", f"{PAPER['navigation_key_images']} / "
                       f"~{PAPER['navigation_length_m']:g}", "1/1", "< 10", "-", "-", "-", "-", "-"])
    table = md_table(["run", "simulator", "starts", "off the path m", "key images / m (median)", "arrived",
                      "final position error cm (median / max)", "heading error deg (median / max)", "falls",
                      "recoveries", "time to goal s (median)", "wall min"], table_rows, "llrrrrrrrrrr")
    if failures:
        table += "\n\nNot arrived: " + "; ".join(f"{r['name']} ({r['outcome']}: {r['text'] or 'no report'})"
                                                  for r in failures) + "."
    head["failures"] = [{"name": r["name"], "outcome": r["outcome"], "text": r["text"]} for r in failures]
    note = ("Every run is `vmrt up` with all stages as processes. Dynamic walking costs 1-3 min of wall time per "
            "run on this machine, so the distribution over random starts is measured on the kinematic base "
            "(holonomic, with the gait sway), and dynamic walking on the Fig. 5 path and on one leg per stack.")
    figs = []
    fig5 = next((r for r in rows if r["group"] in ("fig5", "pbvs kinematic")), None)
    if fig5 is not None:
        figs += _fig5(ctx, fig5, mem, geo, rows)
    arrived = [r for r in rows if r["outcome"] == "arrived"]
    head.update({"arrived": len(arrived), "runs_total": len(rows),
                 "all_within_10cm": all((r["final_position_error_m"] or math.inf) < 0.10 for r in rows)})
    checks = {}
    if ctx.quick:
        checks["one start arrives within 10 cm"] = any(
            r["outcome"] == "arrived" and (r["final_position_error_m"] or math.inf) < 0.10 for r in rows)
    return Result("navigation", head, f"{note}\n\n{table}\n", figs, checks)


def _fig5(ctx: Context, r: dict, mem, geo: PathGeometry, rows: list[dict]):
    """Fig. 5: trajectories of the camera and the CoM over the key images; the velocity
    references over time with the switches; and, with several runs, every run's path and error."""
    import json
    from pathlib import Path

    from matplotlib.markers import MarkerStyle

    folder = Path(r["folder"])
    report = folder / "report" / "mission.json"
    rep = json.loads(report.read_text()) if report.is_file() else {}
    rec = folder / "run.mcap"
    cam = np.asarray(rep.get("trajectory") or [], float).reshape(-1, 2)
    com = com_trajectory(rec) if rec.is_file() else np.zeros((0, 3))
    vel = velocity_references(rec) if rec.is_file() else None
    path = r["path"]
    import matplotlib.gridspec as gridspec

    fig, _ = figure(figsize=(12, 6.2))
    fig.clf()
    gs = gridspec.GridSpec(4, 2, figure=fig, width_ratios=[1.15, 1.0], hspace=0.35)
    ax = fig.add_subplot(gs[:, 0])
    for i, (x, y) in enumerate(geo.xy):
        kid = geo.ids[i]
        col = "tab:green" if kid in path else "0.75"
        ax.scatter([x], [y], s=40, c=col, marker=MarkerStyle(">").rotated(rad=geo.heading[i]), edgecolors="k",
                   linewidths=0.4, zorder=3)
    ax.scatter([], [], c="tab:green", marker=">", edgecolors="k", label=f"key images of the path ({len(path)})")
    if len(cam):
        ax.plot(cam[:, 0], cam[:, 1], c="m", lw=2.2, alpha=0.7, zorder=4, label="camera (ground truth)")
    if len(com):
        ax.plot(com[:, 1], com[:, 2], c="tab:blue", lw=0.8, zorder=5, label="CoM (URDF mass model)")
    x0, y0, yaw0 = r["start"]
    ax.scatter([x0], [y0], s=120, c="r", marker=MarkerStyle(">").rotated(rad=yaw0), edgecolors="k", zorder=6,
               label="start")
    if path:
        for kid, col, lab in ((path[0], "0.45", "localized (I1*)"), (path[-1], "c", "target (In*)")):
            i = geo.ids.index(kid) if kid in geo.ids else None
            if i is not None:
                ax.scatter([geo.xy[i, 0]], [geo.xy[i, 1]], s=150, c=col, marker=MarkerStyle(">").rotated(
                    rad=geo.heading[i]), edgecolors="k", zorder=5, label=lab)
    if len(cam):
        ax.scatter([cam[-1, 0]], [cam[-1, 1]], s=90, c="orange", marker="o", edgecolors="k", zorder=7, label="end")
    err = r["final_position_error_m"]
    ax.set_title(f"{STACKS[r['stack']][1]}: {r['outcome']}, final error "
                 + (f"{100 * err:.1f} cm, {r['final_heading_error_deg']:.2f} deg" if err is not None else "-"),
                 fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if vel is not None and len(vel["cmd"]):
        t0 = vel["cmd"][0, 0]
        names = (("vx m/s", 1), ("vy m/s", 2), ("wz rad/s", 3))
        for k, (name, col) in enumerate(names):
            a = fig.add_subplot(gs[k, 1])
            a.plot(vel["cmd"][:, 0] - t0, vel["cmd"][:, col], lw=0.9, c="k")
            for s in vel["switches"]:
                a.axvline(s - t0, c="tab:orange", lw=0.5, alpha=0.6)
            a.set_ylabel(name, fontsize=8)
            a.tick_params(labelsize=7, labelbottom=False)
            a.grid(alpha=0.3)
            if k == 0:
                a.set_title(f"velocity reference ({vel['key']}); orange: key-image switches (eq. 8)", fontsize=9)
        a = fig.add_subplot(gs[3, 1])
        if len(vel["h"]):
            a.plot(vel["h"][:, 0] - t0, vel["h"][:, 1], lw=0.9, c="tab:purple")
        for s in vel["switches"]:
            a.axvline(s - t0, c="tab:orange", lw=0.5, alpha=0.6)
        a.set_ylabel("h(t), eq. (7)", fontsize=8)
        a.set_xlabel("session time (s)", fontsize=8)
        a.tick_params(labelsize=7)
        a.grid(alpha=0.3)
    fig.suptitle("Fig. 5: the complete navigation scheme", fontsize=10)
    out = [save_png(fig, ctx.folder / "fig5_navigation.png", width=1300)]
    if len(rows) > 1:
        out.append(_fig_errors(ctx, rows, geo))
    return out


def _fig_errors(ctx: Context, rows: list[dict], geo: PathGeometry):
    """Every run's walked path over the key images, and its final errors."""
    import json
    from pathlib import Path

    fig, (ax, bx) = figure(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1.2, 1.0]})
    ax.plot(geo.xy[:, 0], geo.xy[:, 1], c="tab:green", lw=4, alpha=0.35, label="key images (taught path)")
    colours = {"fig5": "m", "leg pbvs+mpc": "tab:blue", "leg ibvs+mpc": "tab:purple", "leg pbvs+placo": "tab:brown",
               "pbvs kinematic": "tab:gray", "ibvs kinematic": "tab:olive"}
    seen = set()
    for r in rows:
        f = Path(r["folder"]) / "report" / "mission.json"
        tr = np.asarray(json.loads(f.read_text()).get("trajectory") or [], float).reshape(-1, 2) if f.is_file() \
            else np.zeros((0, 2))
        c = colours.get(r["group"], "k")
        lab = None if r["group"] in seen else r["group"]
        seen.add(r["group"])
        if len(tr):
            ax.plot(tr[:, 0], tr[:, 1], c=c, lw=1.0, label=lab)
            ax.scatter([tr[0, 0]], [tr[0, 1]], c=c, s=14, marker="o")
        if r["outcome"] == "arrived" and r["final_position_error_m"] is not None:
            bx.scatter([100 * r["final_position_error_m"]], [r["final_heading_error_deg"]], c=c, s=28, label=lab,
                       edgecolors="k", linewidths=0.3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("every run: the camera's walked path (dots: starts)", fontsize=9)
    bx.axvline(100 * PAPER["navigation_final_error_m"], c="r", ls="--", lw=0.8, label="the paper: < 10 cm")
    bx.set_xlabel("final camera position error (cm)")
    bx.set_ylabel("final heading error (deg)")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=7)
    failed = sum(r["outcome"] != "arrived" for r in rows)
    bx.set_title("final errors against the target key image's taught pose"
                 + (f"\n(arrived runs; {failed} not arrived, not drawn)" if failed else ""), fontsize=9)
    fig.tight_layout()
    return save_png(fig, ctx.folder / "fig5_runs.png", width=1200)
