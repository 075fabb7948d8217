"""The walking MPC on its own (no MuJoCo): LIPM matrices, ZMP in the support polygon,
reachable footsteps, QP backends agreeing, start/stop, swing feet."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.locomotion.gait import MpcGait
from vmrt.locomotion.lipm import LipmPrediction, integrate_jerk
from vmrt.locomotion.mpc import LEFT, RIGHT, MpcParams, convex_hull_halfplanes, foot_corners
from vmrt.locomotion.qp import available_backends, make_backend
from vmrt.locomotion.swing import SwingFoot
from vmrt.transforms import rot_z

TOL = 1e-5


def test_lipm_prediction_matches_integration():
    rng = np.random.default_rng(0)
    pred = LipmPrediction.build(0.1, 16, 0.26)
    x0 = rng.normal(size=3)
    u = rng.normal(size=16)
    x = x0.copy()
    for j in range(16):
        x = integrate_jerk(x, u[j], 0.1)
        assert np.isclose(x[0], pred.Pps[j] @ x0 + pred.Ppu[j] @ u)
        assert np.isclose(x[1], pred.Pvs[j] @ x0 + pred.Pvu[j] @ u)
        assert np.isclose(x[0] - 0.26 / 9.81 * x[2], pred.Pzs[j] @ x0 + pred.Pzu[j] @ u)


def _inside(params: MpcParams, z, foot) -> bool:
    d = rot_z(foot[2])[:2, :2].T @ (np.asarray(z) - foot[:2])
    return (params.zmp_x[0] - TOL <= d[0] <= params.zmp_x[1] + TOL
            and params.zmp_y[0] - TOL <= d[1] <= params.zmp_y[1] + TOL)


def _inside_hull(params: MpcParams, z, feet) -> bool:
    pts = np.vstack([foot_corners(params, f[:2], f[2]) for f in feet])
    A, b = convex_hull_halfplanes(pts)
    return bool(np.all(A @ z <= b + TOL))


def _walk(commands, seconds_each=3.0, backend="piqp"):
    """Run the gait through a list of commands; check ZMP and reachability every tick."""
    g = MpcGait(backend=backend)
    p = g.mpc_params
    ticks = int(seconds_each / g.params.dt)
    n_checked = 0
    for cmd in commands:
        g.set_command(*cmd)
        for _ in range(ticks):
            s = g.step()
            sol, plan = g.last_solution, g.last_plan
            # every predicted sample of the last QP: in its support polygon
            for j, i in enumerate(plan.sample_step):
                if i < 0:
                    assert np.all(plan.ds_A @ sol.zmp[j] <= plan.ds_b + TOL)
                else:
                    foot = np.array([*sol.footsteps[i], plan.steps[i].yaw])
                    assert _inside(p, sol.zmp[j], foot), (j, i, sol.zmp[j], foot)
            # the executed ZMP at the control rate
            if s.support == "both":
                assert _inside_hull(p, s.zmp, [g.feet[LEFT], g.feet[RIGHT]])
            else:
                assert _inside(p, s.zmp, g.feet[LEFT if s.support == "left" else RIGHT])
            n_checked += 1
    return g, n_checked


def _assert_reachable(g: MpcGait):
    p = g.mpc_params
    steps = g.history_steps
    assert len(steps) > 4
    # reachability of every landed step from the foot it was placed relative to
    feet = {LEFT: None, RIGHT: None}
    for side, xy_yaw in steps:
        other = feet[-side]
        if other is not None:
            d = rot_z(other[2])[:2, :2].T @ (xy_yaw[:2] - other[:2])
            ry = p.reach_y if side == LEFT else (-p.reach_y[1], -p.reach_y[0])
            assert p.reach_x[0] - TOL <= d[0] <= p.reach_x[1] + TOL, d
            assert ry[0] - TOL <= d[1] <= ry[1] + TOL, d
        feet[side] = xy_yaw


@pytest.mark.parametrize(
    "commands",
    [
        [(0.1, 0.0, 0.0), (0.15, 0.0, 0.0)],
        [(0.0, 0.05, 0.0), (0.0, -0.05, 0.0)],
        [(0.0, 0.0, 0.3), (0.1, 0.0, -0.3)],
        [(-0.05, 0.03, 0.2), (0.12, -0.04, 0.1)],
    ],
)
def test_zmp_inside_support_and_steps_reachable(commands):
    g, n = _walk(commands + [(0.0, 0.0, 0.0)])
    assert n > 500
    _assert_reachable(g)


def test_velocity_tracking_and_stop():
    g = MpcGait()
    g.set_command(0.1, 0.0, 0.0)
    x0 = g.sample().com[0]
    for _ in range(800):
        g.step()
    x1 = g.sample().com[0]
    g.set_command(0.0, 0.0, 0.0)
    for _ in range(400):
        s = g.step()
    assert 0.9 * 0.1 * 8 < x1 - x0 < 1.1 * 0.1 * 8
    assert s.mode == "stand"
    assert np.linalg.norm(s.com_vel) < 0.01
    # feet side by side at the nominal spacing after stopping
    d = rot_z(g.feet[RIGHT][2])[:2, :2].T @ (g.feet[LEFT][:2] - g.feet[RIGHT][:2])
    assert abs(d[0]) < 1e-6 and abs(d[1] - g.params.feet_spacing) < 1e-6


def test_turning_heading():
    g = MpcGait()
    g.set_command(0.0, 0.0, 0.3)
    for _ in range(1000):
        g.step()
    # 10 s at 0.3 rad/s, minus the start (0.3 s) and the reaction of the yaw plan
    assert 0.85 * 3.0 < g.heading < 1.05 * 3.0


@pytest.mark.parametrize("other", ["qpsolvers:quadprog", "qpsolvers:daqp"])
def test_backends_agree(other):
    g = MpcGait()
    alt = make_backend(other)
    rng = np.random.default_rng(1)
    n = 0
    for cmd in [(0.1, 0.0, 0.0), (0.0, 0.05, 0.2), (0.08, -0.03, -0.3)]:
        g.set_command(*cmd)
        for _ in range(150):
            g.step()
            if g.tick == 1:  # a replan just happened
                P, q, G, lo, hi, free = g.mpc.build(g.x_hat, g.y_hat, g.last_plan)
                w_ref = g.mpc.backend.solve(P, q, None, None, G, lo, hi)
                w_alt = alt.solve(P, q, None, None, G, lo, hi)
                N, m = g.mpc_params.N, len(free)
                steps_ref = np.r_[w_ref[N:N + m], w_ref[2 * N + m:]]
                steps_alt = np.r_[w_alt[N:N + m], w_alt[2 * N + m:]]
                assert np.allclose(steps_ref, steps_alt, atol=1e-4), (steps_ref, steps_alt)
                assert np.allclose(w_ref[:N], w_alt[:N], atol=1e-2 * max(1, np.abs(w_ref[:N]).max()))
                n += 1
    assert n >= 40
    assert rng is not None


def test_unknown_backend_lists_available():
    with pytest.raises(VmrtError, match="available: piqp"):
        make_backend("cplex")
    with pytest.raises(VmrtError, match="not installed"):
        make_backend("qpsolvers:nosuchsolver")
    assert "piqp" in available_backends()


def test_swing_foot_reaches_target_and_lands():
    sw = SwingFoot(np.array([0.0, 0.06, 0.0]), 0.3, 0.02)
    sw.retarget(0.0, np.array([0.08, 0.06, 0.1]))
    heights = [sw.pose(t)[0][2] for t in np.linspace(0, 0.3, 31)]
    assert heights[0] == pytest.approx(0.0) and heights[-1] == pytest.approx(0.0)
    assert max(heights) == pytest.approx(0.02)
    sw.retarget(0.15, np.array([0.1, 0.07, 0.1]))  # the MPC moves the footstep mid-swing
    p, v, _a = sw.state(0.3 - 1e-9)
    assert np.allclose(p, [0.1, 0.07, 0.1], atol=1e-6) and np.allclose(v, 0, atol=1e-4)
    pos, yaw = sw.pose(0.3)
    assert np.allclose(pos, [0.1, 0.07, 0.0]) and yaw == pytest.approx(0.1)


def test_infeasible_qp_keeps_the_previous_plan():
    g = MpcGait()
    g.set_command(0.1, 0.0, 0.0)
    for _ in range(150):
        g.step()

    class Failing:
        name = "failing"

        def solve(self, *a):
            raise VmrtError("qp backend failing: infeasible")

    good = g.mpc.backend
    g.mpc.backend = Failing()
    for _ in range(30):  # three replans fail: the gait goes on with the shifted old plan
        s = g.step()
    assert g.failed_solves == 3 and np.all(np.isfinite(s.com))
    g.mpc.backend = good
    for _ in range(100):
        s = g.step()
    assert np.all(np.isfinite(s.com)) and s.com_vel[0] > 0.05
