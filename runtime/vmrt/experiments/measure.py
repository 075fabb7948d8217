"""Measuring functions shared by the experiments and the benchmarks in ``tools/`` (one
implementation of each measurement).

- :func:`mpc_backend_times`: the walking MPC's QP solved by every installed backend on the
  same problems (``tools/bench_locomotion.py`` and the ``timing`` experiment).
"""

from __future__ import annotations

import time

import numpy as np

#: the QP backends compared, in the order of the tables (piqp first: the others are compared with it)
WANTED_BACKENDS = ["piqp", "qpsolvers:quadprog", "qpsolvers:daqp", "qpsolvers:osqp"]


def installed_backends() -> tuple[list[str], list[str]]:
    """(the wanted backends installed here, the ones skipped because they are not)."""
    from vmrt.locomotion.qp import available_backends

    have = set(available_backends())
    return [b for b in WANTED_BACKENDS if b in have], [b for b in WANTED_BACKENDS if b not in have]


def mpc_backend_times(backends: list[str] | None = None) -> dict:
    """The same sequence of MPC problems (a kinematic walk through several commands, generated
    with piqp) solved by every backend: per backend the solve time (median, p99, ms), build +
    solve, and the largest footstep difference to the first backend; the QP build time."""
    from vmrt.locomotion.gait import MpcGait
    from vmrt.locomotion.qp import make_backend

    backends = installed_backends()[0] if backends is None else backends
    g = MpcGait(backend="piqp")
    solvers = {b: make_backend(b) for b in backends}
    times: dict[str, list[float]] = {b: [] for b in backends}
    build, dev = [], {b: 0.0 for b in backends}
    for cmd in [(0.1, 0, 0), (0.0, 0.05, 0.2), (0.08, -0.03, -0.3), (-0.05, 0.0, 0.0), (0, 0, 0)]:
        g.set_command(*cmd)
        for _ in range(300):
            g.step()
            if g.tick != 1:
                continue
            t0 = time.perf_counter()
            P, q, G, lo, hi, free = g.mpc.build(g.x_hat, g.y_hat, g.last_plan)
            build.append(time.perf_counter() - t0)
            N, m = g.mpc_params.N, len(free)
            ref = None
            for b, s in solvers.items():
                t0 = time.perf_counter()
                w = s.solve(P, q, None, None, G, lo, hi)
                times[b].append(time.perf_counter() - t0)
                steps = np.r_[w[N:N + m], w[2 * N + m:]]
                if ref is None:
                    ref = steps
                elif m:
                    dev[b] = max(dev[b], float(np.abs(steps - ref).max()))
    rows = {}
    for b in backends:
        t = np.array(times[b]) * 1e3
        rows[b] = {"median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
                   "total_median_ms": float(np.median(t) + np.median(build) * 1e3), "max_step_diff_m": dev[b]}
    return {"rows": rows, "build_median_ms": float(np.median(build) * 1e3), "n": len(build)}
