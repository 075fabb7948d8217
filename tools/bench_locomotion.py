"""Benchmark of the locomotion stack: MPC solve time per QP backend, the control tick
(MPC + IK) time, and the walk's tracking error in MuJoCo.

Run:  python tools/bench_locomotion.py            (about 1 minute)
      python tools/bench_locomotion.py --quick    (shorter walks)

1. The same sequence of MPC problems (a kinematic walk through several commands,
   generated with piqp) is solved by every QP backend: build time, solve time (median,
   p99) and the largest footstep difference to piqp.
2. Walks in MuJoCo (dynamic) with each generator (Herdt MPC "mpc", PlaCo "placo"):
   straight, sideways, turning in place and a 1 m arc; relative error of the covered
   distance / angle and wall time of each 10 ms control tick (median, p99).

The last line of stdout is one JSON object with the headline figures.
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np

from vmrt.experiments.measure import installed_backends
from vmrt.experiments.measure import mpc_backend_times as bench_backends  # shared with `vmrt experiment timing`

warnings.filterwarnings("ignore")

BACKENDS, SKIPPED = installed_backends()


SCENARIOS = [
    # name, command, duration, which component is commanded, commanded amount
    ("straight", (0.1, 0.0, 0.0), 15.0),
    ("sideways", (0.0, 0.05, 0.0), 12.0),
    ("turn", (0.0, 0.0, 0.3), np.pi / 2 / 0.3),
    ("arc_1m", (0.1, 0.0, 0.1), np.pi / 2 / 0.1),
]


def bench_walk(kind: str, quick: bool) -> dict:
    from vmrt_plugins import walking_mpc, walking_placo
    from vmrt_sim.walk import MujocoWalk

    mod = {"mpc": walking_mpc, "placo": walking_placo}[kind]
    walk = MujocoWalk(mod.make_controller(mod.run.params()))
    out = {}
    ticks: list[float] = []
    replan: list[float] = []
    for name, cmd, T in SCENARIOS:
        if quick:
            T = min(T, 6.0)
        walk.reset()
        log = walk.run(lambda t, c=cmd, T=T: c if t < T else (0.0, 0.0, 0.0), T + 2.0)
        d = log.poses[-1] - log.poses[0]
        if name == "straight":
            err = abs(d[0] - cmd[0] * T) / (cmd[0] * T)
        elif name == "sideways":
            err = abs(d[1] - cmd[1] * T) / (cmd[1] * T)
        elif name == "turn":
            err = abs(d[2] - cmd[2] * T) / (cmd[2] * T)
        else:
            th = cmd[2] * T
            end = np.array([np.sin(th), 1 - np.cos(th)]) * cmd[0] / cmd[2]
            err = float(np.linalg.norm(d[:2] - end)) / (cmd[0] * T)
        out[name] = {"err_pct": 100 * float(err), "fell": log.fell_at is not None}
        ticks += log.tick_s[1:]  # the first tick warms up (imports, allocations)
        replan += walk.controller.gait.solve_times
        walk.controller.gait.solve_times.clear()
    t = np.array(ticks) * 1e3
    out["tick_median_ms"] = float(np.median(t))
    out["tick_p99_ms"] = float(np.percentile(t, 99))
    out["plan_median_ms"] = float(np.median(replan) * 1e3)
    out["plan_p99_ms"] = float(np.percentile(replan, 99) * 1e3)
    return out


def main() -> None:
    quick = "--quick" in sys.argv
    bb = bench_backends()
    print(f"MPC QP per replan ({bb['n']} problems, N = 16 samples of 0.1 s; QP build "
          f"{bb['build_median_ms']:.2f} ms median, shared by all backends)")
    print(f"{'backend':<22}{'solve median ms':>16}{'solve p99 ms':>14}{'build+solve ms':>16}{'max step diff m':>17}")
    for b, r in bb["rows"].items():
        print(f"{b:<22}{r['median_ms']:>16.3f}{r['p99_ms']:>14.3f}{r['total_median_ms']:>16.3f}{r['max_step_diff_m']:>17.2e}")
    for b in SKIPPED:
        print(f"{b:<22}skipped: not installed here (pip install it to add the row)")
    walks = {k: bench_walk(k, quick) for k in ("mpc", "placo")}
    print()
    print("Walks in MuJoCo (dynamic), tracking error of the covered distance / angle (%)")
    print(f"{'generator':<10}" + "".join(f"{n:>12}" for n, _, _ in SCENARIOS)
          + f"{'tick med ms':>13}{'tick p99 ms':>13}{'plan med ms':>13}{'plan p99 ms':>13}")
    for k, w in walks.items():
        cells = "".join(f"{(w[n]['err_pct']):>11.1f}{'F' if w[n]['fell'] else ' '}" for n, _, _ in SCENARIOS)
        print(f"{k:<10}{cells}{w['tick_median_ms']:>13.2f}{w['tick_p99_ms']:>13.2f}"
              f"{w['plan_median_ms']:>13.2f}{w['plan_p99_ms']:>13.2f}")
    print("(F = fell; a tick = gait + IK + forward kinematics of the measured joints + gravity feed-forward,")
    print(" 10 ms budget at 100 Hz; plan = one replan inside a tick: MPC build + solve every 0.1 s, or")
    print(" PlaCo's replan_supports + replan when it allows)")
    head = {
        "piqp_median_ms": round(bb["rows"]["piqp"]["median_ms"], 3),
        "piqp_p99_ms": round(bb["rows"]["piqp"]["p99_ms"], 3),
        "piqp_build_solve_median_ms": round(bb["rows"]["piqp"]["total_median_ms"], 3),
        **{f"{b.split(':')[-1]}_median_ms": round(bb["rows"][b]["median_ms"], 3) for b in BACKENDS if b != "piqp"},
        "max_step_diff_m": max(r["max_step_diff_m"] for b, r in bb["rows"].items() if b != "qpsolvers:osqp"),
        "vs_baseline": round(min(bb["rows"][b]["median_ms"] for b in BACKENDS if b != "piqp")
                             / bb["rows"]["piqp"]["median_ms"], 3) if len(BACKENDS) > 1 else None,
        "mpc_tick_median_ms": round(walks["mpc"]["tick_median_ms"], 3),
        "mpc_tick_p99_ms": round(walks["mpc"]["tick_p99_ms"], 3),
        "mpc_plan_median_ms": round(walks["mpc"]["plan_median_ms"], 3),
        "placo_plan_median_ms": round(walks["placo"]["plan_median_ms"], 3),
    }
    for k, w in walks.items():
        for n, _, _ in SCENARIOS:
            head[f"{k}_{n}_err_pct"] = round(w[n]["err_pct"], 2)
    print(json.dumps(head))


if __name__ == "__main__":
    main()
