"""Algorithm 2 end to end on synthetic landmark worlds (projected features, no rendering)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from vmrt.memory import Localizer, LocalizerParams, load_memory, save_memory
from vmrt.memory.build import BuildParams, build_memory
from vmrt.memory.synthetic import LandmarkWorld, T_world_camera_at, teach_frames


@pytest.fixture(scope="module")
def corridor():
    w = LandmarkWorld.corridor(seed=0)
    mem = build_memory(teach_frames(w, [(0, 0, 0), (8, 0, 0)], branch="a", step=0.1),
                       BuildParams(keyframe_fraction=0.7))
    return w, mem


@pytest.fixture(scope="module")
def two_branches():
    """Two parallel branches 1.2 m apart, junction-linked at both ends."""
    w = LandmarkWorld.corridor(seed=1, width=4.0)
    fr = teach_frames(w, [(0, -0.6, 0), (8, -0.6, 0)], branch="A", step=0.1, seed=1)
    fr += teach_frames(w, [(0, 0.6, 0), (8, 0.6, 0)], branch="B", step=0.1, seed=2, t0=100)
    mem = build_memory(fr, BuildParams(keyframe_fraction=0.7, junction_min_matches=60))
    return w, mem


def _pos(mem):
    return np.array([k.T_world_camera[:2, 3] for k in mem])


def test_build_chains_key_images(corridor):
    _, mem = corridor
    assert 6 <= len(mem) <= 30
    ids = mem.branches()["a"]
    assert [(a, b) for a, b, _ in mem.edges()] == list(zip(ids, ids[1:]))
    assert all(m.n_matches > 100 and abs(m.theta_u_y) < 0.05 for _, _, m in mem.edges())


@pytest.mark.parametrize("mode", ["exhaustive", "retrieval"])
def test_exact_key_pose_localizes_to_it(corridor, mode):
    w, mem = corridor
    loc = Localizer(mem, LocalizerParams(mode=mode, shortlist=6))
    rng = np.random.default_rng(5)
    for k in mem:
        r = loc.localize(features=w.features(k.T_world_camera, rng=rng))
        assert r.key_id == k.id, (k.id, r.rule, r.candidates)


def test_random_poses_near_path(corridor):
    w, mem = corridor
    pos = _pos(mem)
    loc = Localizer(mem, LocalizerParams(mode="retrieval", shortlist=6))
    rng = np.random.default_rng(7)
    ok = 0
    for _ in range(50):
        x, y, yaw = rng.uniform(0, 7.6), rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2)
        r = loc.localize(features=w.features(T_world_camera_at(x, y, yaw), rng=rng))
        near = int(np.argmin(np.linalg.norm(pos - [x, y], axis=1)))
        ok += r.key_id in (near, near + 1)
        assert r.timings_ms["total"] > 0 and r.shortlist is not None
    assert ok >= 45


def test_not_localized_is_a_result(corridor):
    w, mem = corridor
    far = LandmarkWorld.room(seed=9)
    r = Localizer(mem).localize(features=far.features(T_world_camera_at(0, 0, 0), rng=np.random.default_rng(0)))
    assert not r.localized and r.rule == "not_localized" and r.key_id is None
    assert r.to_dict()["localized"] is False
    import json

    json.dumps(r.to_dict(), allow_nan=False)  # strict JSON


def test_branch_rule_picks_shorter_path(two_branches):
    w, mem = two_branches
    br = mem.branches()
    A, B = br["A"], br["B"]
    assert len(mem.junction_nodes()) >= 2
    loc = Localizer(mem, LocalizerParams(mode="exhaustive"))
    rng = np.random.default_rng(3)
    seen = 0
    for x in np.linspace(1.0, 6.0, 11):
        f = w.features(T_world_camera_at(x, 0.0, 0.0), rng=rng)
        for target in (A[-2], B[-2]):
            r = loc.localize(features=f, target=target)
            if r.rule != "different_branch_shortest_path":
                continue
            seen += 1
            c1, c2 = r.candidates
            assert not mem.same_branch(c1, c2)
            costs = r.path_costs
            assert r.key_id == min((c1, c2), key=lambda c: (costs[c], c != c1))
            # the target's own branch has the finite path here
            assert mem.key(r.key_id).branch == mem.key(target).branch
    assert seen >= 4


def test_cli_info_plan_plot(two_branches, tmp_path):
    import typer

    from vmrt.cli.memory import memory_app, plan

    _, mem = two_branches
    save_memory(mem, tmp_path / "m")
    assert load_memory(tmp_path / "m").ids == mem.ids
    app = typer.Typer()
    app.add_typer(memory_app, name="memory")
    app.command("plan")(plan)
    run = CliRunner().invoke
    r = run(app, ["memory", "info", str(tmp_path / "m")])
    assert r.exit_code == 0 and "key_images" in r.output
    A = mem.branches()["A"]
    r = run(app, ["plan", str(tmp_path / "m"), str(A[0]), str(A[-1])])
    assert r.exit_code == 0 and " -> ".join(map(str, A)) in r.output
    r = run(app, ["memory", "plot", str(tmp_path / "m"), str(tmp_path / "g.png"), "--path", f"{A[0]},{A[-1]}"])
    assert r.exit_code == 0 and (tmp_path / "g.png").stat().st_size > 10000
