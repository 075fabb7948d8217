"""The walking Nao in MuJoCo (dynamic: contacts, position servos), driven directly by the
WalkingController (no Zenoh), for both pattern generators: the Herdt MPC ("mpc", default)
and PlaCo's walk ("placo").

Commands within the generators' limits; the measured trunk pose gives the distances.
"""

from __future__ import annotations

import numpy as np
import pytest

from vmrt_plugins import walking_mpc, walking_placo
from vmrt_sim.walk import MujocoWalk

KINDS = ["mpc", "placo"]


@pytest.fixture(scope="module", params=KINDS)
def walk(request):
    mod = {"mpc": walking_mpc, "placo": walking_placo}[request.param]
    return MujocoWalk(mod.make_controller(mod.run.params()))


def _run(walk: MujocoWalk, cmd, seconds: float, settle: float = 2.0):
    walk.reset()
    log = walk.run(lambda t: cmd if t < seconds else (0.0, 0.0, 0.0), seconds + settle)
    assert log.fell_at is None, f"fell at {log.fell_at:.2f} s"
    P = log.poses
    return P - P[0]


def _in_start_frame(P):
    """Displacements already relative to the start; the start heading is 0 (home keyframe)."""
    return P


def test_straight_3m(walk):
    P = _run(walk, (0.1, 0.0, 0.0), 30.0)
    assert P[-1, 0] >= 0.9 * 3.0, P[-1]
    assert P[-1, 0] <= 1.15 * 3.0, P[-1]


def test_sideways_1m(walk):
    P = _run(walk, (0.0, 0.05, 0.0), 20.0)
    assert abs(P[-1, 1] - 1.0) <= 0.15, P[-1]


def test_turn_90_in_place(walk):
    P = _run(walk, (0.0, 0.0, 0.3), np.pi / 2 / 0.3)
    assert abs(P[-1, 2] - np.pi / 2) <= 0.15 * np.pi / 2, P[-1]
    assert np.hypot(*P[-1, :2]) < 0.15  # in place


def test_arc_radius_1m(walk):
    # vx = 0.1 m/s, wz = 0.1 rad/s: a 1 m radius, a quarter circle in 15.7 s
    P = _run(walk, (0.1, 0.0, 0.1), np.pi / 2 / 0.1)
    radius = np.hypot(P[:, 0], P[:, 1] - 1.0)
    moving = np.hypot(P[:, 0], P[:, 1]) > 0.2
    assert np.all(np.abs(radius[moving] - 1.0) <= 0.15), radius[moving].min()
    end = np.array([1.0, 1.0])
    assert np.linalg.norm(P[-1, :2] - end) <= 0.15 * np.pi / 2, P[-1]
    assert abs(P[-1, 2] - np.pi / 2) <= 0.15 * np.pi / 2, P[-1]


def _random_sequence(seed: int, duration: float = 20.0):
    """Piecewise-constant commands (2-5 s each) within the generator limits, some zeros."""
    rng = np.random.default_rng(seed)
    seq, t = [], 0.0
    while t < duration:
        cmd = (rng.uniform(-0.05, 0.12), rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3))
        if rng.random() < 0.15:
            cmd = (0.0, 0.0, 0.0)
        seq.append((t, cmd))
        t += rng.uniform(2.0, 5.0)
    return seq


def test_random_command_sequences_no_fall(walk):
    falls = []
    for seed in range(10):
        seq = _random_sequence(seed)

        def command(t, seq=seq):
            cur = seq[0][1]
            for t0, c in seq:
                if t >= t0:
                    cur = c
            return cur

        walk.reset()
        log = walk.run(command, 20.0)
        if log.fell_at is not None:
            falls.append((seed, log.fell_at))
    assert not falls, f"fell (seed, time): {falls}"


def test_stops_then_stands(walk):
    walk.reset()
    log = walk.run(lambda t: (0.1, 0.0, 0.1) if t < 3.0 else (0.0, 0.0, 0.0), 7.0)
    assert log.fell_at is None
    assert walk.controller.gait.mode == "stand"
    P = log.poses
    # still for the last second
    assert np.hypot(*(P[-1, :2] - P[-10, :2])) < 0.01
