"""Worlds: deterministic generation, free-space sampling, corner-rich images in the textured
worlds and an office's worth of corners in the plain ones, lights in the spec, another day."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt_sim.worlds import WORLDS, WorldSpec, build_world
from vmrt_sim.worlds.builtin import BUILTIN

N_POSES = 20
MIN_CORNERS = 150
TEXTURED = sorted(n for n in WORLDS if BUILTIN[n]().appearance == "textured")
PLAIN = sorted(n for n in WORLDS if BUILTIN[n]().appearance == "plain")
OFFICE_CORNERS = (50, 300)  # median Shi-Tomasi corners of a view in a plain world


def shi_tomasi_count(img: np.ndarray) -> int:
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    c = cv2.goodFeaturesToTrack(gray, maxCorners=2000, qualityLevel=0.01, minDistance=8)
    return 0 if c is None else len(c)


def test_builtin_world_names():
    assert {"corridor", "open_room", "cluttered_room", "office"} <= set(TEXTURED)
    assert {"plain_office", "plain_corridor"} <= set(PLAIN)


def test_the_older_worlds_descriptions_are_unchanged():
    """Appearance, lighting and day are written only when set: the worlds described before keep
    their dict (and so their texture cache key)."""
    for name in ("corridor", "open_room", "cluttered_room"):
        assert set(BUILTIN[name]().to_dict()) == {"name", "size", "wall_height", "blocks", "clutter", "routes",
                                                 "graphs", "start"}


def test_generation_is_deterministic(tmp_path, monkeypatch):
    a = build_world("cluttered_room", seed=3)
    monkeypatch.setenv("VMRT_CACHE", str(tmp_path))  # fresh cache: regenerate the textures
    b = build_world("cluttered_room", seed=3)
    assert a.mjcf_xml == b.mjcf_xml
    assert a.assets == b.assets
    c = build_world("cluttered_room", seed=4)
    assert c.mjcf_xml != a.mjcf_xml


def test_world_from_dict_and_bad_input(tmp_path):
    d = {"name": "tiny", "size": [4, 3], "blocks": [{"min": [1, 1], "max": [1.5, 1.5], "height": 1}],
         "routes": {"l": {"shape": "line", "start": [0.5, 0.5], "yaw": 0, "length": 3}}}
    w = build_world(d, seed=1)
    assert w.routes["l"].length == pytest.approx(3.0, rel=1e-3)
    assert not w.is_free(1.25, 1.25) and w.is_free(3.0, 2.0, 0.3)
    w.model()
    with pytest.raises(VmrtError):
        build_world("no_such_world")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(VmrtError):
        build_world(bad)


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_routes_lie_in_free_space(name):
    w = build_world(name, seed=0)
    routes = list(w.routes.values()) + [b for g in w.route_graphs.values() for b in g.branches.values()]
    assert routes
    for r in routes:
        P = r.poses(0.05)
        assert min(w.clearance_at(x, y) for x, y, _ in P) > 0.4, r.name


@pytest.mark.parametrize("name", TEXTURED)
def test_images_have_many_corners(name):
    from vmrt_sim.core import Simulation

    w = build_world(name, seed=0)
    rng = np.random.default_rng(42)
    with Simulation(w, mode="kinematic") as sim:
        counts = []
        for _ in range(N_POSES):
            x, y, yaw = w.sample_free_pose(rng, clearance=0.5)
            img, T = sim.render_at(x, y, yaw)
            assert img.shape == (480, 640, 3) and img.dtype == np.uint8
            counts.append(shi_tomasi_count(img))
    assert min(counts) >= MIN_CORNERS, counts


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_every_world_steps_one_second_without_warnings(name):
    from vmrt_sim.core import Simulation

    sim = Simulation(build_world(name, seed=0), mode="dynamic")
    for _ in range(100):
        sim.step(0.01)
    assert all(w.number == 0 for w in sim.data.warning), [w.number for w in sim.data.warning]
    assert not sim.fallen()


@pytest.mark.parametrize("name", PLAIN)
def test_plain_worlds_have_an_offices_worth_of_corners(name):
    from vmrt_sim.core import Simulation

    w = build_world(name, seed=0)
    rng = np.random.default_rng(42)
    with Simulation(w, mode="kinematic") as sim:
        counts = [shi_tomasi_count(sim.render_at(*w.sample_free_pose(rng, clearance=0.5))[0]) for _ in range(N_POSES)]
    lo, hi = OFFICE_CORNERS
    assert lo <= np.median(counts) <= hi, counts
    kinds = {d.kind.split("_")[0] for d in w.geometry.decor}
    assert {"door", "frame", "handle", "skirting", "poster", "lamp"} <= kinds
    doors = [d for d in w.geometry.decor if d.kind == "door"]
    assert len(doors) >= 4 and len({(tuple(d.half[[0, 1]].round(3)), d.material) for d in doors}) <= 2  # identical


def _lit(intensity: float, colour=(1.0, 1.0, 1.0)) -> dict:
    return {"name": "lit", "size": [4, 3], "appearance": "plain",
            "routes": {"l": {"shape": "line", "start": [0.6, 1.5], "yaw": 0, "length": 2.5}},
            "lighting": {"headlight": [0.05, 0.0],
                         "lights": [{"pos": [2, 1.5, 2.4], "colour": list(colour), "intensity": intensity},
                                    {"pos": [0, 0, 3], "dir": [0.3, 0.2, -1], "directional": True,
                                     "intensity": 0.1}]}}


def test_lights_of_a_world_spec_load_and_render(tmp_path):
    import yaml

    from vmrt_sim.core import Simulation

    f = tmp_path / "lit.yaml"
    f.write_text(yaml.safe_dump(_lit(0.6)))
    spec = WorldSpec.from_file(f)
    assert len(spec.lighting.lights) == 2 and spec.lighting.lights[1].directional
    assert WorldSpec.from_dict(spec.to_dict()).lighting == spec.lighting
    means = {}
    for key, d in (("dim", _lit(0.2)), ("bright", _lit(0.8)), ("red", _lit(0.8, (1.0, 0.2, 0.2)))):
        w = build_world(d)
        assert w.mjcf_xml.count("<light ") == 2 and w.model().nlight == 2
        with Simulation(w, mode="kinematic") as sim:
            img = sim.render_at(0.6, 1.5, 0.0)[0].astype(float)
        means[key] = img.reshape(-1, 3).mean(axis=0)
    assert means["bright"].mean() > 1.3 * means["dim"].mean()
    assert means["red"][0] > 1.3 * means["red"][2]
    with pytest.raises(VmrtError, match="at most 7"):
        WorldSpec.from_dict({**_lit(0.5), "lighting": {"lights": [{"pos": [1, 1, 2]}] * 8}})
    with pytest.raises(VmrtError, match="unknown light keys"):
        WorldSpec.from_dict({**_lit(0.5), "lighting": {"lights": [{"pos": [1, 1, 2], "power": 3}]}})


def test_another_day_keeps_the_geometry_changes_the_lights_and_moves_a_few_things():
    from vmrt_sim.core import Simulation

    spec = BUILTIN["plain_office"]()
    day1, day2 = build_world(spec, seed=0), build_world(spec.another_day(seed=2, moved=3), seed=0)
    again = build_world(WorldSpec.from_dict(spec.another_day(seed=2, moved=3).to_dict()), seed=0)
    assert again.mjcf_xml == day2.mjcf_xml  # deterministic, and the day survives a dict round trip
    assert build_world(spec.another_day(seed=3), seed=0).mjcf_xml != day2.mjcf_xml
    g1, g2 = day1.geometry, day2.geometry
    assert g1.blocks == g2.blocks and all(np.array_equal(a[0], b[0]) for a, b in zip(g1.panels, g2.panels))
    assert day1.assets == day2.assets  # the same textures
    assert 1 <= len(g2.moved) <= 3
    moved_furniture = [i for i, (a, b) in enumerate(zip(g1.furniture, g2.furniture)) if a != b]
    assert [f"furniture_{i:03d}" for i in moved_furniture] == [m for m in g2.moved if m.startswith("furniture")]
    assert day2.spec.day is not None and day1.spec.lighting == day2.spec.lighting  # the spec keeps day 1's lights
    assert day1.mjcf_xml.split("<light")[1:] != day2.mjcf_xml.split("<light")[1:]  # ... the world has other ones
    routes = [r for r in day2.routes.values()]
    assert all(min(day2.clearance_at(x, y) for x, y, _ in r.poses(0.05)) > 0.4 for r in routes)
    with Simulation(day1, mode="kinematic") as a, Simulation(day2, mode="kinematic") as b:
        ia, ib = a.render_at(6.0, 1.5, 0.0)[0], b.render_at(6.0, 1.5, 0.0)[0]
    assert ia.shape == ib.shape and not np.array_equal(ia, ib)
