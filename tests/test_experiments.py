"""``vmrt experiment NAME --quick``: each of the paper's experiments on a small sample, checking
its own headline (issue 18):

- localization: no failure and at least 80 % forward within 0.5 m on the line path, for the
  paper's procedure and for ours;
- graph: the branch rule picks the shorter-path branch in both target cases (b) and (c), and
  the two targets give different key images (through the command line); on the planning
  memory eq. (1) and beta = 0 choose different paths, eq. (1)'s with less rotation;
- navigation: one start, on the kinematic simulator (the open room's line, about 2.5 m, through
  ``vmrt up``), arrives within 10 cm;
- timing: it produces its plot.

Plus the pure parts: the Forward / Backward / Failure classification along a path (open and
closed), the working radius, the small PNGs. About 2-3 minutes (the memories are taught once
into ``$VMRT_CACHE/memories``; reused after).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from vmrt.experiments import Context, run_experiment
from vmrt.experiments.common import MAX_PNG_BYTES
from vmrt.experiments.graph import compare_planners, path_rotation_deg, planning_memory_folder
from vmrt.experiments.localization import PathGeometry, classify, working_radius
from vmrt.memory import load_memory


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("experiments")


def _written(res, folder) -> dict:
    """results.json, table.md and the figures are there; the figures are small PNGs."""
    doc = json.loads((folder / "results.json").read_text())
    assert doc["experiment"] == res.name and doc["quick"] is True
    assert (folder / "table.md").read_text().count("|") > 10
    assert res.figures
    for f in res.figures:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and 0 < f.stat().st_size <= MAX_PNG_BYTES, f
    return doc


# ------------------------------------------------------------------------------ pure parts

def _line(n=6, step=0.5, closed=False) -> PathGeometry:
    if closed:
        th = np.linspace(0, 2 * math.pi, n, endpoint=True)
        xy = np.stack([2 * np.cos(th), 2 * np.sin(th)], 1)
    else:
        xy = np.stack([np.arange(n) * step, np.zeros(n)], 1)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    return PathGeometry(tuple(range(10, 10 + n)), xy, s, np.zeros(n), closed)


def test_classification_along_the_path():
    g = _line()  # key images 10..15 at x = 0, 0.5, ..., 2.5
    s_q = g.project((0.6, 0.8))  # between key images 11 and 12, 0.8 m off: the right key image is 12
    assert s_q == pytest.approx(0.6) and g.right_index(s_q) == 2
    assert classify(g, s_q, 12) == "forward" and classify(g, s_q, 13) == "forward"  # right, and the one after
    assert classify(g, s_q, 11) == "backward"
    assert classify(g, s_q, 15) == "failure"  # 1.9 m ahead: not in the neighbourhood
    assert classify(g, s_q, None) == "failure" and classify(g, s_q, 99) == "failure"
    assert g.right_index(g.project((3.0, 0.0))) is None  # past the end of an open path: no key image ahead
    c = _line(9, closed=True)  # a loop: key images 10..18, the last on the first
    s_end = c.s[-2] + 0.1  # just past the second-to-last: the right one is the last (= the first)
    assert classify(c, s_end, 18) == "forward"
    assert classify(c, s_end, 11) == "forward"  # across the seam: the first key image after the loop closes


def test_working_radius_is_the_last_band_that_holds():
    rows = [{"distance": d, "class": c} for d, c in
            [(0.1, "forward"), (0.2, "backward"), (0.3, "forward"), (0.4, "forward"), (0.6, "failure"),
             (0.65, "forward")]]
    assert working_radius(rows, (0.0, 0.25, 0.5, 0.7)) == 0.5
    assert working_radius(rows[:4], (0.0, 0.25, 0.5)) == 0.5
    assert working_radius([{"distance": 0.1, "class": "failure"}], (0.0, 0.25)) == 0.0


# ------------------------------------------------------------------------------ the experiments

@pytest.fixture(scope="module")
def localization(out):
    res = run_experiment("localization", Context(out / "localization", quick=True))
    _written(res, out / "localization")
    return res


def test_localization_paper_procedure_within_half_a_metre(localization):
    c = localization.checks
    assert c["paper: no failure within 0.5 m"] and c["paper: at least 80 % forward within 0.5 m"], \
        localization.table
    assert localization.headline["paper"]["starts"] >= 20


def test_localization_ours_no_failure_within_half_a_metre(localization):
    assert localization.checks["ours: no failure within 0.5 m"], localization.table


def test_localization_ours_forward_within_half_a_metre(localization):
    assert localization.checks["ours: at least 80 % forward within 0.5 m"], localization.table


def test_graph_branch_rule_picks_the_shorter_path_through_the_command_line(out):
    folder = out / "cli"
    proc = subprocess.run([sys.executable, "-m", "vmrt", "experiment", "graph", "--quick", "--out", str(folder)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    doc = json.loads((folder / "graph" / "results.json").read_text())
    assert doc["checks"] and all(doc["checks"].values()), doc["checks"]
    cases = doc["headline"]["cases"]
    assert cases["a"]["rule"] == "same_branch_closest"
    assert cases["b"]["chosen_branch"] != cases["c"]["chosen_branch"]
    assert {"fig4_graph.png", "fig4_planning.png"} <= {p.name for p in (folder / "graph").iterdir()}
    assert "check passed" in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "vmrt", "experiment", "kitchen"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "unknown experiment 'kitchen'" in bad.stdout + bad.stderr


@pytest.fixture(scope="module")
def planning_memory(tmp_path_factory):
    ctx = Context(tmp_path_factory.mktemp("planning"), quick=True)
    return load_memory(planning_memory_folder(ctx), load_images=False)


def test_the_planning_memory_has_a_pair_where_eq1_and_beta0_differ(planning_memory):
    mem = planning_memory
    out = compare_planners(mem)
    assert out["case"] == "differ" and out["differ"] >= 1, out
    assert set(mem.branches()) == {"corridor", "detour"}
    # on every differing pair eq. (1)'s path rotates less than beta = 0's
    from vmrt.memory.planning import make_planner

    eq1, blind = make_planner("dijkstra", mem), make_planner("matches", mem)
    for a, b in out["differing_pairs"]:
        p, q = eq1.plan(a, b), blind.plan(a, b)
        assert p.path != q.path
        assert path_rotation_deg(mem, p.path) < path_rotation_deg(mem, q.path), (a, b)
    # the drawn pair: eq. (1) through the corridor, beta = 0 around the detour with fewer key images
    assert out["eq1_branches"] == ["corridor"] and out["blind_branches"] == ["detour"], out
    assert out["blind_key_images"] < out["eq1_key_images"]
    assert out["eq1_rotation_deg"] < 0.5 * out["blind_rotation_deg"]
    assert out["eq1_cost_eq1"] < out["blind_cost_eq1"] and out["blind_cost_beta0"] < out["eq1_cost_beta0"]


def test_navigation_one_start_arrives_within_10_cm(out):
    res = run_experiment("navigation", Context(out / "navigation", quick=True))
    _written(res, out / "navigation")
    assert res.checks == {"one start arrives within 10 cm": True}, res.table
    run = res.headline["runs"][0]
    assert run["sim"] == "kinematic" and run["key_images"] >= 5 and run["recoveries"] == 0
    assert (out / "navigation" / "fig5_navigation.png").is_file()


def test_timing_produces_its_plot(out):
    res = run_experiment("timing", Context(out / "timing", quick=True))
    _written(res, out / "timing")
    assert res.checks == {"the plot was written": True}
    sizes = [r["key_images"] for r in res.headline["localization"]]
    assert sizes == sorted(sizes) and len(sizes) >= 3
    assert all(r["paper_median_ms"] > 0 and r["ours_median_ms"] > 0 for r in res.headline["localization"])
