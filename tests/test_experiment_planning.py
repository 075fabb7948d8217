"""Experiment 2's planning case (issue 18): eq. (1) against the rotation-blind cost (beta = 0).

- ``compare_planners`` on a hand-made memory with a known answer: which pairs differ, which
  one is drawn, its costs, key images, rotation and branches;
- the experiment's own planning memory (``planning_room.yaml``, taught in the simulator) is
  checked in tests/test_experiments.py, beside the graph experiment that teaches it (the
  same worker's cache: taught once).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vmrt.experiments.graph import compare_planners
from vmrt.memory import EdgeMeasurement, KeyImage, VisualMemory
from vmrt.vision.features import Features

K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])


def _memory(branch_of: dict[int, str], edges: list[tuple[int, int, int, float]]) -> VisualMemory:
    rng = np.random.default_rng(0)
    mem = VisualMemory("gftt_orb")
    for i, name in branch_of.items():
        f = Features(rng.uniform(0, 600, (5, 2)).astype(np.float32), rng.integers(0, 256, (5, 32), dtype=np.uint8),
                     "gftt_orb", (640, 480))
        mem.add_key_image(KeyImage(i, name, i, f, K))
    for a, b, n, th in edges:
        mem.add_edge(a, b, EdgeMeasurement(n, th, "chain" if branch_of[a] == branch_of[b] else "junction"))
    return mem


def test_compare_planners_known_answer():
    # 0 -> 1 -> 2 -> 3 -> 4 straight, s = 0.5 a hop (beta = 0: 2.0; eq. (1) 2.0);
    # 0 -> 5 -> 6 -> 4 turning 30 degrees a hop, s = 0.6 (beta = 0: 1.2; eq. (1) 1.2 + 3 x 30 / 90 = 2.2);
    # 7 -> 8 apart, its 100 matches the normalization n_ref
    br = {0: "a", 1: "a", 2: "a", 3: "a", 4: "a", 5: "b", 6: "b", 7: "c", 8: "c"}
    t = math.radians(30)
    mem = _memory(br, [(0, 1, 50, 0.0), (1, 2, 50, 0.0), (2, 3, 50, 0.0), (3, 4, 50, 0.0),
                       (0, 5, 60, t), (5, 6, 60, -t), (6, 4, 60, t), (7, 8, 100, 0.0)])
    out = compare_planners(mem)
    # pairs with a path: from 0: 6, 1: 3, 2: 2, 3: 1, 5: 2, 6: 1, 7: 1; only 0 -> 4 has two ways
    assert out["pairs"] == 16 and out["differ"] == 1 and out["differing_pairs"] == [[0, 4]]
    assert out["case"] == "differ"
    assert out["start"] == 0 and out["goal"] == 4
    assert out["eq1"] == [0, 1, 2, 3, 4] and out["blind"] == [0, 5, 6, 4]
    assert out["eq1_key_images"] == 5 and out["blind_key_images"] == 4
    assert out["eq1_branches"] == ["a"] and out["blind_branches"] == ["b"]
    assert out["eq1_rotation_deg"] == pytest.approx(0.0) and out["blind_rotation_deg"] == pytest.approx(90.0)
    assert out["blind_cost_beta0"] < out["eq1_cost_beta0"] and out["eq1_cost_eq1"] < out["blind_cost_eq1"]
    assert out["eq1_cost_beta0"] == pytest.approx(4 * 0.5 + 4e-3)
    assert out["blind_cost_eq1"] == pytest.approx(3 * 0.4 + 3 * (30 / 90) + 3e-3)


def test_compare_planners_all_agree():
    mem = _memory({0: "a", 1: "a", 2: "a"}, [(0, 1, 80, 0.1), (1, 2, 90, 0.0)])
    out = compare_planners(mem)
    assert out == {"pairs": 3, "differ": 0, "differing_pairs": [], "case": "agree"}
