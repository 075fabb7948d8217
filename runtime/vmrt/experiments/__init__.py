"""vmrt.experiments: the paper's experiments (Delfin et al., Sec. VI), reproduced in the simulator.

One module per experiment, each a ``run(ctx) -> Result`` (:mod:`.common`):

| name | module | the paper's |
|---|---|---|
| ``localization`` | :mod:`.localization` | Fig. 3: Forward / Backward / Failure around three paths; working radius |
| ``graph`` | :mod:`.graph` | Fig. 4: a branching memory, the branch rule's three cases, planning with eq. (1) |
| ``navigation`` | :mod:`.navigation` | Fig. 5: the whole scheme through ``vmrt up``, final errors over random starts |
| ``timing`` | :mod:`.timing` | localization time against memory size (the paper's 7 s), servo latency, MPC QPs |

This is wiring on top of the algorithms, the simulator and the launcher (floor 4 with the
command line, ``vmrt experiment NAME``); no algorithm package imports it.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable

from .common import Context, Result, write_result

NAMES = ("localization", "graph", "navigation", "timing")


def runner(name: str) -> Callable[[Context], Result]:
    """The ``run`` function of experiment ``name`` (one of ``NAMES``)."""
    from vmrt.errors import VmrtError

    if name not in NAMES:
        raise VmrtError(f"experiment: unknown experiment {name!r} (valid: {', '.join(NAMES)}, all)")
    return importlib.import_module(f"{__name__}.{name}").run


def run_experiment(name: str, ctx: Context) -> Result:
    """Run one experiment into ``ctx.folder``: its figures, ``results.json`` and ``table.md``."""
    t0 = time.monotonic()
    res = runner(name)(ctx)
    res.seconds = time.monotonic() - t0
    write_result(res, ctx.folder, quick=ctx.quick, seed=ctx.seed)
    return res


__all__ = ["NAMES", "Context", "Result", "run_experiment", "runner"]
