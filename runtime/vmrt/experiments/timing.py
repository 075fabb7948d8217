"""Experiment 4: how long things take. The paper: "the localization takes approximately 7
seconds to compare all key images in the graph" (90 key images).

1. **Localization time against memory size** (log-log), the paper's procedure (exhaustive,
   every homography) and ours (retrieval shortlist), time per query with feature
   extraction. The memories and queries are ``tools/bench_localization.py``'s (one
   implementation): the corridor's serpentine (+ the open room's S-curve) as the core,
   padded with hard distractor key images up to 5,000 (rendered once, cached), queries within
   0.5 m of the serpentine; sizes below the core are evenly spaced subsets of it (their
   success is not comparable: most queries have no key image near them). ``--quick``: the
   memory of experiment 2 (93 key images) and subsets of it, 4 queries per size.
2. **Servo loop latency** across the real processes (camera image -> ``cmd/com_velocity``),
   PBVS and IBVS at 10 and 30 Hz: ``tools/bench_servo.py``'s measurement, 10 s per run,
   2 rounds against the same pipeline in one process (full run only).
3. **MPC solve time per QP backend**, the same problems for each:
   :func:`vmrt.experiments.measure.mpc_backend_times` (also ``tools/bench_locomotion.py``'s;
   full run only).
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from pathlib import Path

import numpy as np

from .common import PAPER, Context, Result, cache_dir, figure, md_table, paper_localizer_params, save_png, tool

SIZES = (10, 30, 90, 300, 1000, 5000)
QUICK_SIZES = (10, 30, 93)
QUERIES, QUICK_QUERIES = 20, 4
PAPER_QUERIES_LARGE = 5  # the paper's procedure takes seconds per query above 1,000 key images
SERVO = {"rates": (10.0, 30.0), "laws": ("pbvs", "ibvs"), "seconds": 10.0, "rounds": 2}


def subset(memory, ids):
    """A memory of some of ``memory``'s key images (no edges: localization without a target needs none)."""
    from vmrt.memory import VisualMemory

    out = VisualMemory(memory.feature_method, meta={"subset_of": len(memory)})
    for i in ids:
        out.add_key_image(memory.key(i))
    return out


def _even(ids, n: int) -> list[int]:
    return [ids[int(i)] for i in np.unique(np.linspace(0, len(ids) - 1, n).round().astype(int))]


def localization_sizes(ctx: Context, bar) -> list[dict]:
    """Median time per query (and success where defined) per memory size and procedure."""
    from vmrt.memory import LocalizerParams
    from vmrt.memory.build import BuildParams
    from vmrt.memory.retrieval import BowIndex

    b = tool("bench_localization")
    sizes = QUICK_SIZES if ctx.quick else SIZES
    n_q = QUICK_QUERIES if ctx.quick else QUERIES
    if ctx.quick:
        core, qs, core_ids, core_pos = _quick_setup(ctx, n_q)
        back, split, pool = None, None, {}
    else:
        cache = cache_dir() / "bench_localization"
        cache.mkdir(parents=True, exist_ok=True)
        render_tag, build_tag = b.cache_tags(BuildParams().feature_method)
        ctx.say("timing: the benchmark's memories (rendered once into " f"{cache}; the first time takes minutes)")
        core = b.core_memory(cache, build_tag, 90)
        core_ids = core.branches()["/".join(b.ROUTE)]
        core_pos = np.array([core.key(i).T_world_camera[:2, 3] for i in core_ids])
        need = max(0, max(sizes) - len(core))
        back = b.return_route(cache, build_tag)
        split = b.shares(need, {"return": len(back), "same_world": None, "same_layout": None, "other_world": None})
        pool = {k: b.random_views(cache, render_tag, k, split[k], BuildParams().feature_method)
                for k in b.KINDS[1:] if split[k]}
        qs = b.queries(n_q)
    rows = []
    task = bar.add_task("timing: localization per memory size", total=len(sizes))
    for n in sizes:
        if n < len(core):
            mem, comparable = subset(core, _even(core.ids if ctx.quick else core_ids, n)), False
        elif ctx.quick or n == len(core):
            mem, comparable = core, True
        else:
            s = b.shares(n - len(core), {"return": split["return"], **{k: split[k] for k in b.KINDS[1:]}})
            mem = b.padded(core, back, s["return"], [v for k in b.KINDS[1:] for v in pool.get(k, [])[: s[k]]])
            comparable = True
        bar.update(task, description=f"timing: localization, {len(mem)} key images")
        t0 = time.perf_counter()
        index = BowIndex.build(mem)
        t_index = time.perf_counter() - t0
        q_paper = qs if n <= 1000 else qs[:PAPER_QUERIES_LARGE]
        ids = core_ids if comparable else [i for i in core_ids if i in mem]
        pos = core_pos if comparable else np.array([core.key(i).T_world_camera[:2, 3] for i in ids])
        rp = b.run(mem, q_paper, ids, pos, paper_localizer_params())
        ro = b.run(mem, qs, ids, pos, LocalizerParams(), index)
        rows.append({"key_images": len(mem), "paper_median_ms": rp["median"], "paper_p90_ms": rp["p90"],
                     "paper_queries": rp["n"], "ours_median_ms": ro["median"], "ours_p90_ms": ro["p90"],
                     "ours_queries": ro["n"], "index_s": t_index,
                     "paper_success_pct": rp["success"] if comparable else None,
                     "ours_success_pct": ro["success"] if comparable else None})
        bar.advance(task)
    return rows


def _quick_setup(ctx: Context, n_q: int):
    """Experiment 2's memory and ``n_q`` views within 0.3 m of its key images."""
    from vmrt.memory import load_memory
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    from .graph import WORLD_FILE, memory_folder

    mem = load_memory(memory_folder(ctx), load_images=False)
    rng = np.random.default_rng(ctx.seed)
    qs = []
    with Simulation(build_world(str(WORLD_FILE)), mode="kinematic") as sim:
        for _ in range(n_q):
            T = mem.key(int(rng.choice(mem.ids))).T_world_camera
            yaw = math.atan2(T[1, 2], T[0, 2])
            off = rng.uniform(-0.3, 0.3)
            qs.append(sim.render_at(T[0, 3] - 0.06 * math.cos(yaw) - math.sin(yaw) * off,
                                    T[1, 3] - 0.06 * math.sin(yaw) + math.cos(yaw) * off, yaw))
    ids = mem.ids
    return mem, qs, ids, np.array([mem.key(i).T_world_camera[:2, 3] for i in ids])


def servo_latency(ctx: Context, bar) -> dict:
    """``tools/bench_servo.py``'s measurement (its output goes to ``servo_latency.log``)."""
    import shutil
    import tempfile

    from rich.console import Console

    from vmrt.memory import load_memory
    from vmrt.memory.storage import load_manifest
    from vmrt.registry import discover

    bs = tool("bench_servo")
    task = bar.add_task("timing: servo loop latency (bus vs in-process)", total=1 + len(SERVO["laws"]) *
                        len(SERVO["rates"]))
    tmp = Path(tempfile.mkdtemp(prefix="vmrt-exp-servo-"))
    ctx.work.mkdir(parents=True, exist_ok=True)
    log_path = ctx.work / "servo_latency.log"
    load = os.getloadavg()
    t0 = time.perf_counter()
    try:
        with open(log_path, "w") as log, contextlib.redirect_stdout(log):
            console = Console(file=log, highlight=False, width=160)
            registry = discover()
            folder = bs.memory_folder(False, tmp, console)
            mem = load_memory(folder, load_images=False)
            teach = load_manifest(folder)["meta"]["teach"]
            _key, start, path = bs.start_and_path(mem, None)
            top = max(SERVO["rates"])
            seq = bs.follow_sequence(teach["world"], int(teach.get("seed") or 0), registry, folder, mem, path,
                                     start, top, int(round(SERVO["seconds"] * top)) + 1)
            bar.advance(task)
            pairs = []
            for law in SERVO["laws"]:
                for hz in SERVO["rates"]:
                    pairs.append(bs.measure(seq, hz, law, SERVO["rounds"], path, registry, folder, mem, 100.0,
                                            console))
                    bar.advance(task)
            console.print(bs.latency_table(pairs))
            head = bs.headline(pairs, seq, folder, path, time.perf_counter() - t0, load)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return head


def run(ctx: Context) -> Result:
    from .measure import installed_backends, mpc_backend_times

    with ctx.progress() as bar:
        loc = localization_sizes(ctx, bar)
        servo = mpc = None
        if not ctx.quick:
            servo = servo_latency(ctx, bar)
            task = bar.add_task("timing: MPC solve time per QP backend", total=1)
            mpc = mpc_backend_times()
            mpc["skipped"] = installed_backends()[1]
            bar.advance(task)
    return _result(ctx, loc, servo, mpc)


def _slope(rows: list[dict], key: str) -> float:
    """The log-log slope of time against size (1: linear, 0: flat), over the sizes from 90 up."""
    pts = [(r["key_images"], r[key]) for r in rows if r["key_images"] >= 90 and r[key] and r[key] > 0]
    if len(pts) < 2:
        pts = [(r["key_images"], r[key]) for r in rows if r[key] and r[key] > 0]
    if len(pts) < 2:
        return math.nan
    x, y = np.log10([p[0] for p in pts]), np.log10([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def _result(ctx: Context, loc: list[dict], servo: dict | None, mpc: dict | None) -> Result:
    head: dict = {"localization": loc, "slope_paper": _slope(loc, "paper_median_ms"),
                  "slope_ours": _slope(loc, "ours_median_ms"), "paper_s_at_90": PAPER["localization_s_at_90"]}
    at90 = min(loc, key=lambda r: abs(r["key_images"] - 90))
    head["at_90"] = {"key_images": at90["key_images"], "paper_ms": at90["paper_median_ms"],
                     "ours_ms": at90["ours_median_ms"],
                     "speedup_vs_paper_7s": 1000 * PAPER["localization_s_at_90"] / at90["ours_median_ms"]}
    rows = [[r["key_images"], f"{r['paper_median_ms']:.0f} ({r['paper_queries']})",
             f"{r['ours_median_ms']:.1f} ({r['ours_queries']})",
             "-" if r["paper_success_pct"] is None else f"{r['paper_success_pct']:.0f}",
             "-" if r["ours_success_pct"] is None else f"{r['ours_success_pct']:.0f}", f"{r['index_s']:.1f}"]
            for r in loc]
    rows.append(["90 (the paper, Nao)", f"~{1000 * PAPER['localization_s_at_90']:.0f}", "-", "-", "-", "-"])
    parts = ["Localization, time per query with feature extraction (median ms, queries in brackets); success: "
             "the nearest key image or the one after it (sizes below the core: subsets, not comparable):\n",
             md_table(["key images", "paper's procedure ms", "ours ms", "paper success %", "ours success %",
                       "index build s"], rows),
             f"\nlog-log slope from 90 key images up: paper's procedure {head['slope_paper']:.2f}, ours "
             f"{head['slope_ours']:.2f} (1 = linear in the memory size)."]
    if servo is not None:
        head["servo"] = servo
        srows = [[k, f"{v['median_ms']:.1f}", f"{v['p99_ms']:.1f}", f"{100 * v['answered']:.0f}",
                  f"{v['inproc_median_ms']:.1f}", f"{v['vs_baseline']:.2f}"] for k, v in servo["runs"].items()]
        parts += ["\nServo loop, camera image -> cmd/com_velocity across the processes (ms):\n",
                  md_table(["law@Hz", "median", "p99", "answered %", "in one process median", "bus / in-process"],
                           srows)]
    if mpc is not None:
        head["mpc"] = mpc
        mrows = [[k, f"{v['median_ms']:.3f}", f"{v['p99_ms']:.3f}", f"{v['total_median_ms']:.3f}",
                  f"{v['max_step_diff_m']:.1e}"] for k, v in mpc["rows"].items()]
        parts += [f"\nMPC QP per replan ({mpc['n']} problems; build {mpc['build_median_ms']:.2f} ms median), ms:\n",
                  md_table(["backend", "solve median", "solve p99", "build + solve", "max footstep diff m"], mrows)]
        if mpc.get("skipped"):
            parts.append(f"\nNot installed here: {', '.join(mpc['skipped'])}.")
    fig = _figure(ctx, loc, servo, mpc)
    checks = {"the plot was written": fig.is_file() and fig.stat().st_size > 0} if ctx.quick else {}
    return Result("timing", head, "\n".join(parts) + "\n", [fig], checks)


def _figure(ctx: Context, loc, servo, mpc) -> Path:
    fig, axes = figure(1, 3, figsize=(14, 4.4), gridspec_kw={"width_ratios": [1.3, 1.0, 1.0]})
    ax = axes[0]
    n = [r["key_images"] for r in loc]
    ax.loglog(n, [r["paper_median_ms"] / 1000 for r in loc], "o-", c="tab:red", label="the paper's procedure")
    ax.loglog(n, [r["ours_median_ms"] / 1000 for r in loc], "s-", c="tab:blue", label="ours (retrieval)")
    ax.loglog([90], [PAPER["localization_s_at_90"]], "*", ms=14, c="k", label="the paper: 7 s at 90 (Nao)")
    ax.set_xlabel("key images in the memory")
    ax.set_ylabel("s per localization (median)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("localization time against memory size", fontsize=9)
    for a, data, title in ((axes[1], servo, "servo loop latency (ms)"), (axes[2], mpc, "MPC QP solve time (ms)")):
        a.set_title(title, fontsize=9)
        a.grid(alpha=0.3, axis="y")
        if data is None:
            a.text(0.5, 0.5, "full run only\n(vmrt experiment timing)", ha="center", va="center",
                   transform=a.transAxes, fontsize=9)
            a.set_xticks([])
            a.set_yticks([])
            continue
        if data is servo:
            keys = list(servo["runs"])
            x = np.arange(len(keys))
            a.bar(x - 0.2, [servo["runs"][k]["median_ms"] for k in keys], 0.4, label="bus median", color="tab:blue")
            a.bar(x + 0.2, [servo["runs"][k]["p99_ms"] for k in keys], 0.4, label="bus p99", color="tab:cyan")
            a.plot(x, [servo["runs"][k]["inproc_median_ms"] for k in keys], "k_", ms=18, mew=2,
                   label="one process, median")
        else:
            keys = list(mpc["rows"])
            x = np.arange(len(keys))
            a.bar(x - 0.2, [mpc["rows"][k]["median_ms"] for k in keys], 0.4, label="median", color="tab:green")
            a.bar(x + 0.2, [mpc["rows"][k]["p99_ms"] for k in keys], 0.4, label="p99", color="tab:olive")
            keys = [k.split(":")[-1] for k in keys]
        a.set_xticks(x, keys, fontsize=8)
        a.legend(fontsize=7)
    fig.tight_layout()
    return save_png(fig, ctx.folder / "fig_timing.png", width=1300)
