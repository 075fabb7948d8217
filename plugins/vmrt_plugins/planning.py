"""Planning plugin: getShortestPath over a visual memory, as a Zenoh queryable.

Service ``planning/plan`` (PlanRequest -> Path): the visual path from ``start`` to
``goal`` (key-image ids) with the configured planner (or the request's ``planner``) over
eq. (1) costs with the configured alpha/beta. An unknown id or an unreachable goal gives
``ok=False`` with the reason in ``text``.
"""

from __future__ import annotations

import math

from vmrt import messages as m
from vmrt.plugin import Service, plugin
from vmrt_plugins.memory_params import MemoryParams, PlannerParams


class Params(MemoryParams, PlannerParams):
    """The memory, the planner and its eq. (1) weights."""


@plugin(name="planning",
        services={"plan": Service("planning/plan", m.PlanRequest, m.Path)},
        params=Params)
def run(node, params: Params) -> None:
    """Plan visual paths between key images on request."""
    from vmrt.errors import VmrtError
    from vmrt.memory import load_memory, make_planner

    mem = load_memory(params.memory, load_images=False)
    cost = params.cost()
    planners = {params.planner: make_planner(params.planner, mem, cost)}
    node.log.info("planning: memory %s, %d key images, planner %s", params.memory, len(mem), params.planner)
    for ev in node.events():
        if ev.kind != "request":
            continue
        req: m.PlanRequest = ev.value
        name = req.planner or params.planner
        try:
            if name not in planners:
                planners[name] = make_planner(name, mem, cost)
            p = planners[name].plan(req.start, req.goal)
        except VmrtError as e:
            ev.reply(m.Path(ok=False, planner=name, text=str(e)))
            continue
        if not p.found:
            ev.reply(m.Path(ok=False, planner=name, cost=math.inf,
                            text=f"no path from {req.start} to {req.goal}"))
            continue
        ev.reply(m.Path(ok=True, nodes=list(p.path), cost=p.cost, planner=name,
                        text=f"{len(p.path)} key images, eq. (1) cost {p.cost_eq1:.4f}"))
