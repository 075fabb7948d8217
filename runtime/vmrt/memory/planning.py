"""Visual path planning: getShortestPath of Algorithms 1 and 2 (paper Sec. IV).

A planner turns (from key image, to key image) into a visual path I* = {I_1*, ..., I_n*}
(the sequence of key-image ids, both ends included) and its cost. Planners are a registry
selected by name (``make_planner``; a package adds one with :func:`register_planner`, or
through the ``vmrt_planners`` hook):

- ``dijkstra`` (default, the paper's): Dijkstra over the eq. (1) edge costs.
- ``astar``: A* over the same eq. (1) costs with the admissible heuristic
  h(n) = c_min * hops(n -> target), c_min the smallest edge cost of the memory and hops
  the fewest edges from n to the target (a BFS on the reversed graph): every path from n
  has at least that many edges, each costing at least c_min. Same optimal paths as
  Dijkstra, fewer expansions on long memories.
- ``hops``: fewest key images (every edge costs 1), ignoring eq. (1): the swap example.
- ``matches``: eq. (1) with beta = 0 (visual term only, no rotation penalty).

Costs are recomputed from the memory's edge measurements with the planner's
:class:`CostParams`, so changing alpha/beta needs no rebuild.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import networkx as nx

from vmrt.errors import VmrtError

from .costs import CostParams, weighted_graph
from .graph import VisualMemory


@dataclass(frozen=True)
class Plan:
    """A visual path.

    Attributes:
        start, goal: key-image ids asked for.
        path: key-image ids from start to goal inclusive; empty when not reachable.
        cost: the path's cost in the planner's metric (inf when not reachable).
        cost_eq1: the path's cost in eq. (1) costs with the planner's CostParams.
        planner: the planner's name.
    """

    start: int
    goal: int
    path: tuple[int, ...]
    cost: float
    cost_eq1: float
    planner: str

    @property
    def found(self) -> bool:
        return bool(self.path)


class Planner:
    """getShortestPath over a visual memory (one instance per memory and cost setting)."""

    name = "dijkstra"

    def __init__(self, memory: VisualMemory, params: CostParams | None = None) -> None:
        self.memory = memory
        self.params = params or CostParams()
        self._g = self._metric_graph()
        self._g_eq1 = weighted_graph(memory, self.params)

    def _metric_graph(self) -> nx.DiGraph:
        """The graph the planner searches, its edges' ``cost`` in the planner's metric."""
        return weighted_graph(self.memory, self.params)

    def _check(self, n: int) -> int:
        if n not in self.memory:
            raise VmrtError(f"plan: no key image {n!r} in the memory ({len(self.memory)} key images)")
        return int(n)

    def _search(self, a: int, b: int) -> list[int]:
        return nx.dijkstra_path(self._g, a, b, weight="cost")

    def plan(self, start: int, goal: int) -> Plan:
        """The minimum-cost visual path start -> goal (empty Plan if unreachable)."""
        a, b = self._check(start), self._check(goal)
        try:
            path = self._search(a, b)
        except nx.NetworkXNoPath:
            return Plan(a, b, (), math.inf, math.inf, self.name)
        cost = sum(self._g.edges[u, v]["cost"] for u, v in zip(path, path[1:]))
        cost_eq1 = sum(self._g_eq1.edges[u, v]["cost"] for u, v in zip(path, path[1:]))
        return Plan(a, b, tuple(path), float(cost), float(cost_eq1), self.name)

    def costs_to(self, goal: int) -> dict[int, float]:
        """Cost of the best path from every node that can reach ``goal`` (goal -> 0).

        One reversed Dijkstra; used by the different-branch rule of Algorithm 2
        (lines 26-28), which compares the path costs of two candidates.
        """
        b = self._check(goal)
        return nx.single_source_dijkstra_path_length(self._g.reverse(copy=False), b, weight="cost")


class DijkstraPlanner(Planner):
    """getShortestPath of the paper: Dijkstra over eq. (1) costs."""

    name = "dijkstra"


class AStarPlanner(Planner):
    """A* over eq. (1) costs, heuristic c_min * hops-to-goal (admissible, see module doc)."""

    name = "astar"

    def _search(self, a: int, b: int) -> list[int]:
        costs = [d["cost"] for _, _, d in self._g.edges(data=True)]
        c_min = min(costs, default=0.0)
        hops = nx.single_source_shortest_path_length(self._g.reverse(copy=False), b)

        def h(n: int, _goal: int) -> float:
            return c_min * hops.get(n, 0)

        return nx.astar_path(self._g, a, b, heuristic=h, weight="cost")


class HopsPlanner(Planner):
    """Fewest key images: every edge costs 1."""

    name = "hops"

    def _metric_graph(self) -> nx.DiGraph:
        g = weighted_graph(self.memory, self.params)
        for _, _, d in g.edges(data=True):
            d["cost"] = 1.0
        return g


class MatchesPlanner(Planner):
    """eq. (1) with beta = 0: the visual term only."""

    name = "matches"

    def _metric_graph(self) -> nx.DiGraph:
        return weighted_graph(self.memory, replace(self.params, beta=0.0))


#: name -> factory(memory, cost params) of a planner
PLANNERS: dict[str, Callable[[VisualMemory, CostParams | None], Planner]] = {
    "dijkstra": DijkstraPlanner,
    "astar": AStarPlanner,
    "hops": HopsPlanner,
    "matches": MatchesPlanner,
}


def register_planner(name: str, factory: Callable[[VisualMemory, CostParams | None], Planner]) -> None:
    """Make ``make_planner(name, ...)`` return ``factory(memory, params)``."""
    PLANNERS[name] = factory


def available_planners() -> list[str]:
    return list(PLANNERS)


def check_planner_name(name: str) -> None:
    """VmrtError naming the valid planners if ``name`` is not one."""
    if name not in PLANNERS:
        raise VmrtError(f"unknown planner {name!r} (valid: {', '.join(PLANNERS)})")


def make_planner(name: str, memory: VisualMemory, params: CostParams | None = None) -> Planner:
    """The planner called ``name`` (a key of PLANNERS) over ``memory``."""
    check_planner_name(name)
    return PLANNERS[name](memory, params)


def get_shortest_path(memory: VisualMemory, start: int, goal: int,
                      params: CostParams | None = None, planner: str = "dijkstra") -> Plan:
    """getShortestPath(I_1*, I_n*, G) of Algorithm 1: the visual path and its cost."""
    return make_planner(planner, memory, params).plan(start, goal)
