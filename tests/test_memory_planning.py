"""Planning over eq. (1) costs on hand-made graphs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.memory import CostParams, EdgeMeasurement, KeyImage, VisualMemory, edge_cost, make_planner
from vmrt.memory.costs import edge_costs
from vmrt.vision.features import Features

K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])


def feats(n: int = 5) -> Features:
    rng = np.random.default_rng(n)
    return Features(rng.uniform(0, 600, (n, 2)).astype(np.float32),
                    rng.integers(0, 256, (n, 32), dtype=np.uint8), "gftt_orb", (640, 480))


def graph(edges: list[tuple[int, int, int, float]], n: int, branch_of=lambda i: "a") -> VisualMemory:
    mem = VisualMemory("gftt_orb")
    for i in range(n):
        mem.add_key_image(KeyImage(i, branch_of(i), i, feats(), K))
    for a, b, nm, th in edges:
        mem.add_edge(a, b, EdgeMeasurement(nm, th, "chain" if branch_of(a) == branch_of(b) else "junction"))
    return mem


def test_eq1_cost_values():
    p = CostParams(alpha=2.0, beta=3.0, s_ref=100, theta_ref=1.0, min_cost=0.0)
    assert edge_cost(EdgeMeasurement(100, 0.0), 100, p) == pytest.approx(0.0)
    assert edge_cost(EdgeMeasurement(50, 0.5), 100, p) == pytest.approx(2 * 0.5 + 3 * 0.5)
    assert edge_cost(EdgeMeasurement(0, -2.0), 100, p) == pytest.approx(2 + 3)  # clipped, |theta|
    mem = graph([(0, 1, 200, 0.0), (1, 2, 100, 0.0)], 3)
    c = edge_costs(mem, CostParams(min_cost=0.0))  # s_ref = max edge matches = 200
    assert c[(0, 1)] == pytest.approx(0.0) and c[(1, 2)] == pytest.approx(0.5)


def test_dijkstra_known_answer():
    # 0 -> 1 -> 3 costs 0.5+0.5; 0 -> 2 -> 3 costs 0.1+0.1 (matches only): expect 0-2-3
    e = [(0, 1, 50, 0.0), (1, 3, 50, 0.0), (0, 2, 90, 0.0), (2, 3, 90, 0.0), (3, 4, 100, 0.0)]
    mem = graph(e, 5)
    p = make_planner("dijkstra", mem, CostParams(min_cost=0.0)).plan(0, 4)
    assert p.path == (0, 2, 3, 4)
    assert p.cost == pytest.approx(0.1 + 0.1 + 0.0)
    assert p.cost_eq1 == pytest.approx(p.cost)
    # directed: no way back
    assert not make_planner("dijkstra", mem).plan(4, 0).found
    assert math.isinf(make_planner("dijkstra", mem).plan(4, 0).cost)


def test_beta_switches_to_lower_rotation_detour():
    # direct 0 -> 1 -> 4: many matches, big turns; detour 0 -> 2 -> 3 -> 4: fewer matches, straight
    e = [(0, 1, 100, 0.8), (1, 4, 100, 0.8), (0, 2, 70, 0.0), (2, 3, 70, 0.0), (3, 4, 70, 0.0)]
    mem = graph(e, 5)
    low = make_planner("dijkstra", mem, CostParams(alpha=1.0, beta=0.0)).plan(0, 4)
    high = make_planner("dijkstra", mem, CostParams(alpha=1.0, beta=1.0)).plan(0, 4)
    assert low.path == (0, 1, 4)
    assert high.path == (0, 2, 3, 4)
    assert make_planner("matches", mem, CostParams(beta=1.0)).plan(0, 4).path == (0, 1, 4)


@pytest.mark.parametrize("seed", range(5))
def test_astar_equals_dijkstra_on_random_graphs(seed):
    rng = np.random.default_rng(seed)
    n = 40
    e = []
    for _ in range(150):
        a, b = rng.integers(n, size=2)
        if a != b:
            e.append((int(a), int(b), int(rng.integers(10, 200)), float(rng.uniform(-1, 1))))
    mem = graph(e, n)
    dj, ast = make_planner("dijkstra", mem), make_planner("astar", mem)
    for _ in range(10):
        a, b = (int(x) for x in rng.integers(n, size=2))
        p1, p2 = dj.plan(a, b), ast.plan(a, b)
        assert p1.found == p2.found
        if p1.found:
            assert p2.cost == pytest.approx(p1.cost)
            assert dj.costs_to(b)[a] == pytest.approx(p1.cost)


def test_hops_planner_and_errors():
    e = [(0, 1, 100, 0.0), (1, 2, 100, 0.0), (2, 3, 100, 0.0), (0, 3, 10, 1.5)]
    mem = graph(e, 4)
    assert make_planner("dijkstra", mem).plan(0, 3).path == (0, 1, 2, 3)
    h = make_planner("hops", mem).plan(0, 3)
    assert h.path == (0, 3) and h.cost == 1.0
    with pytest.raises(VmrtError, match="unknown planner 'bfs'"):
        make_planner("bfs", mem)
    with pytest.raises(VmrtError, match="no key image 9"):
        make_planner("dijkstra", mem).plan(0, 9)
    assert make_planner("dijkstra", mem).plan(2, 2).path == (2,)


def test_graph_branches_and_junctions():
    mem = graph([(0, 1, 100, 0.0), (1, 2, 100, 0.0), (1, 3, 50, 0.3), (3, 4, 100, 0.0)], 5,
                branch_of=lambda i: "a" if i < 3 else "b")
    assert mem.branches() == {"a": [0, 1, 2], "b": [3, 4]}
    assert mem.junction_nodes() == [1, 3]
    assert mem.same_branch(0, 2) and not mem.same_branch(2, 3)
    s = mem.summary()
    assert s["junction_edges"] == 1 and s["chain_edges"] == 3
    with pytest.raises(VmrtError, match="already exists"):
        mem.add_key_image(KeyImage(0, "a", 0, feats(), K))
    with pytest.raises(VmrtError, match="no key image 7"):
        mem.add_edge(0, 7, EdgeMeasurement(1, 0.0))
