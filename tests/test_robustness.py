"""The robustness bench's pieces that a user meets: the session config of the targets'
condition (the plain office, noise and blur on) and the bench's route geometry. The bench
itself runs in tests/test_benchmarks.py (its quick mode)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_robustness", ROOT / "tools" / "bench_robustness.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop(spec.name, None)


def test_robust_plain_world_config_is_the_targets_condition(bench):
    from vmrt.config import check_config
    from vmrt.registry import discover
    from vmrt_sim.params import CameraParams, SimParams

    path = ROOT / "configs" / "robust_plain_world.yaml"
    cfg = check_config(path, discover())  # schema, plugins, params and inputs, as `vmrt check` does
    sim = SimParams.model_validate(next(n for n in cfg.nodes if n.name == "sim").params)
    assert sim.world == "plain_office" and sim.mode == "kinematic"
    assert sim.camera == CameraParams(noise={"enabled": True}, blur={"enabled": True})
    cond = next(c for c in bench.CONDITIONS if c.name == bench.TARGETS["nav_arrived"][0])
    config, sets = bench.nav_config(cond)
    assert config == path and sets == []  # the bench navigates with the config a user starts
    assert CameraParams.model_validate(cond.repeat) == sim.camera
    other = next(c for c in bench.CONDITIONS if c.name == "clean")
    assert bench.nav_config(other)[1] == ["sim.params.camera=null"]


@pytest.mark.parametrize("radius", [0.5, 1.0])
def test_rounded_route_is_tangent_arcs_of_the_radius(bench, radius):
    pts = np.asarray(bench.rounded([(1.5, 1.5), (10.5, 1.5), (10.5, 6.0)], radius, step=0.02))
    assert np.allclose(pts[0], (1.5, 1.5)) and np.allclose(pts[-1], (10.5, 6.0))
    seg = np.diff(pts, axis=0)
    assert np.hypot(*seg.T).max() < 9.0 and np.hypot(*seg.T)[1:-1].max() < 0.03  # the arc is sampled
    arc = pts[(pts[:, 0] > 10.5 - radius + 1e-6) & (pts[:, 1] < 1.5 + radius - 1e-6)]
    assert len(arc) > 5
    assert np.allclose(np.hypot(arc[:, 0] - (10.5 - radius), arc[:, 1] - (1.5 + radius)), radius, atol=1e-9)
    heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    assert heading[0] == pytest.approx(0.0) and heading[-1] == pytest.approx(math.pi / 2)
    assert np.abs(np.diff(heading)).max() < 0.05  # no kink: the arc meets both legs tangentially


def test_route_cut_at_a_length_keeps_its_start(bench):
    from vmrt_sim.worlds import build_world

    full, cut = bench.world_spec("plain", None), bench.world_spec("plain", None, length=3.0)
    assert cut["routes"]["teach"]["points"][0] == full["routes"]["teach"]["points"][0]
    poses, s = bench.route_poses(build_world(cut, seed=0))
    assert s[-1] == pytest.approx(3.0, abs=bench.TEACH_STEP)
