"""The PathFollower state machine (Algorithm 3) with a scripted estimator: switching, h(t) restarts,
hold-then-lost, look-ahead, arrival, and that nothing non-finite ever comes out."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from vmrt.errors import VmrtError
from vmrt.servoing import CameraMount, FollowerParams, PathFollower, transition
from vmrt.servoing.kinematics import LIMITS
from vmrt.servoing.synthetic import exact_pose
from vmrt.vision import Decomposition, Features, RelativePose
from vmrt.vision.synthetic import NAO_K, points_in_view
from vmrt_sim.model import NAO_URDF

K = NAO_K
HEAD = (0.0, 0.0)
CURRENT = Features(np.zeros((5, 2), np.float32), np.zeros((5, 32), np.uint8), "gftt_orb", (640, 480))
X_A = points_in_view(np.random.default_rng(0), 120, K, (1.5, 5.0))


@pytest.fixture(scope="module")
def mount():
    return CameraMount(NAO_URDF)


def key_features(ids):
    """Key-image features that carry their id (the scripted estimator reads it back)."""
    return {i: Features(np.full((1, 2), i, np.float32), np.zeros((1, 32), np.uint8), "gftt_orb", (640, 480))
            for i in ids}


def pose(dist=0.3, lateral=0.0, turn=0.0, n=None):
    """An exact measurement of a key image ``dist`` m ahead, ``lateral`` m right, turned ``turn`` rad right."""
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.array([0.0, turn, 0.0]))
    T[:3, 3] = (lateral, 0.0, dist)
    X = X_A if n is None else X_A[:n]
    return exact_pose(X, T, K)[0]


FAR, NEAR = pose(0.5, 0.05, 0.05), pose(0.02, 0.0, 0.001)
EPS_FAR = float(np.mean(np.linalg.norm(FAR.matches.pts_a - FAR.matches.pts_b, axis=1)))
EPS_NEAR = float(np.mean(np.linalg.norm(NEAR.matches.pts_a - NEAR.matches.pts_b, axis=1)))
T_EPS = 0.5 * (EPS_FAR + EPS_NEAR)


class Script:
    """estimate(current, key, K, previous=...) returning, per key id, the next scripted result."""

    def __init__(self, plan):
        self.plan = {k: list(v) for k, v in plan.items()}
        self.calls = []

    def __call__(self, current, key, K, previous=None):
        kid = int(key.keypoints[0, 0])
        self.calls.append((kid, previous))
        seq = self.plan[kid]
        return seq.pop(0) if len(seq) > 1 else seq[0]


def follower(mount, plan, path=(0, 1, 2), **params):
    params.setdefault("t_eps", T_EPS)
    f = PathFollower(mount, "pbvs", FollowerParams(**params), estimate=Script(plan))
    f.set_path(list(path), key_features(path), K)
    return f


def test_eq8_switch_fires_at_the_kth_iteration_and_h_restarts(mount):
    assert EPS_NEAR < T_EPS < EPS_FAR
    f = follower(mount, {0: [FAR, NEAR, NEAR, FAR, NEAR, NEAR, NEAR], 1: [FAR]},
                 switch_iterations=3, h0=0.2, h0_match=False)
    states = [f.step(CURRENT, HEAD).state for _ in range(7)]
    assert [s.below_threshold_count for s in states] == [0, 1, 2, 0, 1, 2, 3]
    assert [s.event for s in states] == [""] * 6 + ["switch"]
    assert all(s.key_image == 0 and s.path_index == 0 for s in states)
    assert [s.h for s in states] == pytest.approx([transition(k, 0.2, 40) for k in range(7)])
    nxt = f.step(CURRENT, HEAD).state
    assert (nxt.key_image, nxt.path_index, nxt.iteration, nxt.below_threshold_count) == (1, 1, 0, 0)
    assert nxt.h == pytest.approx(0.2)  # h(t) restarted at the switch
    calls = f.estimate.calls
    assert calls[0][1] is None and calls[1][1] is FAR.decomposition  # previous= within a subtask
    assert calls[7] == (1, None)  # and reset at the switch


def test_matched_h0_continues_the_command_across_a_switch(mount):
    """The robot trails: eq. (8) fires 0.25 m before the key image, the next one is 0.9 m away."""
    mid = pose(0.25, 0.02, 0.02)
    t_eps = 0.5 * (EPS_FAR + float(np.mean(np.linalg.norm(mid.matches.pts_a - mid.matches.pts_b, axis=1))))
    plan = {0: [FAR] * 45 + [mid] * 3, 1: [pose(0.9, 0.06, 0.06)]}
    f = follower(mount, plan, switch_iterations=3, t_eps=t_eps)
    outs = [f.step(CURRENT, HEAD) for _ in range(49)]
    assert outs[-2].state.event == "switch"
    before, after = outs[-2].com_velocity, outs[-1].com_velocity
    lim = np.array(LIMITS)
    assert np.max(np.abs(after) / lim) == pytest.approx(np.max(np.abs(before) / lim), rel=1e-9)
    assert 0.2 < outs[-1].state.h < 1.0
    # without matching the first command after the switch is h0 = 0.2 of the new error
    g = follower(mount, plan, switch_iterations=3, t_eps=t_eps, h0_match=False)
    outs_g = [g.step(CURRENT, HEAD) for _ in range(49)]
    assert outs_g[-1].state.h == pytest.approx(0.2)
    jump = lambda o: np.max(np.abs(o[-1].com_velocity - o[-2].com_velocity) / lim)  # noqa: E731
    assert jump(outs) < jump(outs_g)


def test_hold_decays_then_lost_then_resumes(mount):
    f = follower(mount, {0: [FAR, FAR] + [None] * 5 + [FAR]}, hold_iterations=3, hold_decay=0.5)
    good = [f.step(CURRENT, HEAD) for _ in range(2)][-1]
    held = [f.step(CURRENT, HEAD) for _ in range(3)]
    for i, out in enumerate(held, start=1):
        assert out.state.status == "holding" and out.state.bad_frames == i
        np.testing.assert_allclose(out.nu_c, good.nu_c * 0.5**i)
        np.testing.assert_allclose(out.com_velocity, good.com_velocity * 0.5**i)
    lost = [f.step(CURRENT, HEAD) for _ in range(2)]
    assert [o.state.status for o in lost] == ["lost", "lost"]
    assert [o.state.event for o in lost] == ["lost", ""]
    assert all(not o.nu_c.any() and not o.com_velocity.any() for o in lost)
    back = f.step(CURRENT, HEAD).state
    assert (back.status, back.event, back.iteration, back.key_image) == ("following", "resumed", 0, 0)
    assert back.h == pytest.approx(0.2)  # from rest: h starts again at h0
    assert f.estimate.calls[-1][1] is None  # previous was dropped when lost


def _nan_pose():
    d = FAR.decomposition
    return replace(FAR, decomposition=Decomposition(d.R_a_b, np.array([np.nan, 0, 0.1]), d.n_a, d.theta_u))


@pytest.mark.parametrize("bad", ["none", "few", "nan_t", "no_features"])
def test_bad_measurements_hold(mount, bad):
    result = {"none": None, "few": pose(n=20), "nan_t": _nan_pose(), "no_features": FAR}[bad]
    if bad == "few":
        assert 0 < result.n_matches < 30
    f = follower(mount, {0: [FAR, result]}, min_matches=30)
    f.step(CURRENT, HEAD)
    current = None if bad == "no_features" else CURRENT
    out = f.step(current, HEAD)
    assert out.state.status == "holding" and np.isnan(out.state.epsilon_px)
    assert np.all(np.isfinite(out.nu_c)) and np.all(np.isfinite(out.com_velocity))


def test_a_law_that_returns_inf_is_a_bad_frame(mount):
    class Broken:
        name = "broken"

        def __call__(self, inp):
            return np.array([np.inf, 0, 0, 0, 0, 0])

    f = PathFollower(mount, Broken(), FollowerParams(hold_iterations=1), estimate=Script({0: [FAR]}))
    f.set_path([0], key_features([0]), K)
    assert [f.step(CURRENT, HEAD).state.status for _ in range(3)] == ["holding", "lost", "lost"]


def test_nothing_non_finite_ever_comes_out(mount):
    rng = np.random.default_rng(7)
    choices = [FAR, NEAR, None, _nan_pose(), pose(n=5), pose(2.0, 1.0, 0.5), pose(0.01)]
    plan = {k: [choices[i] for i in rng.integers(0, len(choices), 400)] for k in range(4)}
    f = follower(mount, plan, path=(0, 1, 2, 3), hold_iterations=2, look_ahead=True, look_ahead_matches=50)
    for _ in range(400):
        out = f.step(CURRENT if rng.random() > 0.05 else None, (rng.uniform(-1, 1), rng.uniform(-0.5, 0.4)))
        assert np.all(np.isfinite(out.nu_c)) and np.all(np.isfinite(out.com_velocity))
        assert np.all(np.abs(out.com_velocity) <= np.array(LIMITS) + 1e-12)
        assert out.state.status in ("following", "holding", "lost", "arrived")


def test_outputs_are_saturated_and_consistent(mount):
    f = follower(mount, {0: [pose(1.5, 0.4, 0.2)]}, h0=1.0)
    out = f.step(CURRENT, (0.3, -0.2))
    lim = np.array(LIMITS)
    assert np.max(np.abs(out.com_velocity) / lim) == pytest.approx(1.0)  # on the limit
    np.testing.assert_allclose(mount.com_velocity(out.nu_c, (0.3, -0.2)), out.com_velocity, atol=1e-12)
    raw = mount.com_velocity(f.law(_law_input(f, mount, pose(1.5, 0.4, 0.2))), (0.3, -0.2))
    np.testing.assert_allclose(np.cross(raw, out.com_velocity), 0, atol=1e-12)  # direction kept


def _law_input(f, mount, rp):
    from vmrt.servoing import LawInput, metric_scale

    return LawInput(rp, K, metric_scale(rp, K).scale, 1.0, mount.planar_jacobian((0.3, -0.2)))


@pytest.mark.parametrize("look_ahead,next_matches,expected", [(True, None, "look_ahead"), (False, None, "holding"),
                                                              (True, 20, "holding")])
def test_look_ahead_switches_when_the_key_image_is_lost_and_the_next_is_seen(mount, look_ahead, next_matches,
                                                                             expected):
    f = follower(mount, {0: [FAR, None], 1: [pose(0.6, n=next_matches)]}, look_ahead=look_ahead,
                 look_ahead_matches=40)
    f.step(CURRENT, HEAD)
    s = f.step(CURRENT, HEAD).state
    assert (s.event if expected == "look_ahead" else s.status) == expected
    if expected == "look_ahead":
        assert (s.status, s.key_image, s.path_index, s.iteration) == ("following", 1, 1, 0)
        assert f.estimate.calls[-1] == (1, None)


def test_last_key_image_arrives_on_the_pose_test_not_on_eq8(mount):
    close = pose(0.004, 0.0, 0.001)
    f = follower(mount, {0: [FAR, NEAR, NEAR, NEAR, NEAR, close, close, close, FAR]}, path=(0,),
                 switch_iterations=3, arrive_distance=0.01, arrive_angle=math.radians(0.5), arrive_iterations=3)
    states = [f.step(CURRENT, HEAD).state for _ in range(8)]
    assert NEAR.matches.count and states[1].t_norm > 0.01 and states[5].t_norm < 0.01
    # eq. (8) held under T_eps 4 times, no switch; the window mean of the last 3 is close at the
    # 7th iteration (0.02, 0.004, 0.004 m: 0.0093 < 0.01), not before (0.02, 0.02, 0.004: 0.0147)
    assert [s.status for s in states] == ["following"] * 6 + ["arrived"] * 2
    assert [s.below_threshold_count for s in states[4:7]] == [0, 0, 3]
    after = f.step(CURRENT, HEAD)  # stays arrived, zero, whatever the camera sees
    assert after.state.status == "arrived" and not after.com_velocity.any() and not after.nu_c.any()


def test_standing_at_an_intermediate_key_image_switches_even_when_eq8_does_not_fire(mount):
    """The pose has converged (2 mm, 0.06 deg) but epsilon stays over T_eps (few, badly spread
    features in a plain world): the pose test moves on to the next key image, eq. (8) alone
    (the paper's mode) waits for ever."""
    close = pose(0.002, 0.0, 0.001)
    eps_close = float(np.mean(np.linalg.norm(close.matches.pts_a - close.matches.pts_b, axis=1)))
    t_eps = 0.5 * eps_close  # epsilon never under it
    plan = {0: [FAR] + [close] * 20, 1: [FAR]}
    f = follower(mount, plan, t_eps=t_eps, arrive_iterations=3)
    states = [f.step(CURRENT, HEAD).state for _ in range(4)]
    assert [s.event for s in states] == ["", "", "", "pose_switch"]
    assert all(s.below_threshold_count == 0 for s in states)  # eq. (8) never counted
    assert f.step(CURRENT, HEAD).state.key_image == 1
    g = follower(mount, plan, t_eps=t_eps, arrive_iterations=3, pose_switch=False)
    assert all(g.step(CURRENT, HEAD).state.key_image == 0 for _ in range(15))
    assert not FollowerParams.paper().pose_switch


def test_paper_mode_stops_on_eq8_at_the_last_key_image(mount):
    params = FollowerParams.paper(t_eps=T_EPS, switch_iterations=2)
    assert (params.arrival, params.h0_match) == ("eq8", False) and FollowerParams.paper().switch_iterations == 100
    f = PathFollower(mount, "pbvs", params, estimate=Script({0: [FAR, NEAR, NEAR]}))
    f.set_path([0], key_features([0]), K)
    assert [f.step(CURRENT, HEAD).state.status for _ in range(3)] == ["following", "following", "arrived"]


def test_idle_stop_and_caller_errors(mount):
    f = PathFollower(mount, estimate=Script({0: [FAR]}))
    out = f.step(CURRENT, HEAD)
    assert out.state.status == "idle" and not out.com_velocity.any()
    f.set_path([0], key_features([0]), K)
    assert f.step(CURRENT, HEAD).state.status == "following"
    f.set_path([], {}, K)
    assert f.step(CURRENT, HEAD).state.status == "idle"
    with pytest.raises(VmrtError, match=r"no key-image features for ids \[3\]"):
        f.set_path([0, 3], key_features([0]), K)
    with pytest.raises(VmrtError, match="intrinsics"):
        f.set_path([0], key_features([0]), np.zeros((3, 3)))
    with pytest.raises(VmrtError, match="Mapping or a callable"):
        f.set_path([0], [1, 2], K)

    def missing(i):
        raise KeyError(i)

    f.set_path([5], missing, K)
    with pytest.raises(VmrtError, match="no features for key image 5"):
        f.step(CURRENT, HEAD)
    with pytest.raises(VmrtError, match="head_angles"):
        f.step(CURRENT, (np.nan, 0.0))
    for bad in ({"h0": 0.0}, {"arrival": "never"}, {"hold_decay": 1.0}, {"limits": (0.1, 0.0, 0.3)},
                {"look_ahead_matches": 3}, {"switch_iterations": 0}):
        with pytest.raises(VmrtError):
            FollowerParams(**bad)


def test_state_reports_the_measurement(mount):
    f = follower(mount, {0: [FAR]})
    s = f.step(CURRENT, HEAD).state
    assert (s.status, s.key_image, s.path_index, s.path_length, s.law) == ("following", 0, 0, 3, "pbvs")
    assert s.n_points == FAR.n_matches and s.epsilon_px == pytest.approx(EPS_FAR)
    assert s.theta_deg == pytest.approx(math.degrees(0.05))
    assert s.t_norm == pytest.approx(s.scale * FAR.decomposition.distance)
    assert isinstance(FAR, RelativePose)
