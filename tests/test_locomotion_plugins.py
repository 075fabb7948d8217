"""The walking plugins: wiring through MockNode, the reference timeout, and a closed loop
of messages with MuJoCo (joint states and torso pose in, joint targets out)."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt import messages as m
from vmrt.testing import MockNode
from vmrt_plugins import walking_mpc, walking_placo
from vmrt_plugins.walking import WalkingNode
from vmrt_sim.model import JOINT_NAMES, STAND_POSTURE

PLUGINS = {"mpc": walking_mpc, "placo": walking_placo}


def _node(kind: str, **params) -> WalkingNode:
    mod = PLUGINS[kind]
    p = mod.run.params.model_validate(params)
    return WalkingNode(mod.make_controller(p), p)


@pytest.mark.parametrize("module", ["walking_mpc", "walking_placo"])
def test_plugin_publishes_joint_targets(module):
    import importlib

    spec = importlib.import_module(f"vmrt_plugins.{module}").run
    assert spec.inputs["cmd"].key == "cmd/com_velocity"
    assert spec.outputs["joint_targets"].key == "joint_targets"
    node = MockNode(spec, params={"rate_hz": 100.0})
    node.feed("joint_states", m.JointState(names=list(STAND_POSTURE),
                                           position=np.array(list(STAND_POSTURE.values()))))
    node.feed("cmd", m.VelocityCommand(vx=0.1))
    node.start()
    for _ in range(30):
        node.advance(0.01)
    node.run_until_idle(timeout=30)
    sent = node.sent["joint_targets"]
    assert len(sent) >= 25
    last = sent[-1]
    assert set(last.names) == set(JOINT_NAMES)
    assert np.all(np.isfinite(last.position))


def test_unknown_qp_backend_is_a_params_error_naming_the_valid_ones():
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="'gurobi': not available .*piqp"):
        walking_mpc.run.params.model_validate({"qp_backend": "gurobi"})


def test_walking_placo_has_no_qp_backend():
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="qp_backend"):
        walking_placo.run.params.model_validate({"qp_backend": "piqp"})
    assert walking_placo.run.params.model_validate({"n_steps": 4}).n_steps == 4


def test_rate_must_give_whole_ticks_per_gait_sample():
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="multiple of 10 Hz"):
        walking_mpc.run.params.model_validate({"rate_hz": 33})


def test_reference_timeout_steps_in_place_then_stands():
    w = _node("mpc")
    w.on_command(m.VelocityCommand(vx=0.1, wz=0.1), now=0.0)
    t = 0.0
    for _ in range(40):
        t += 0.01
        w.tick(t)
    assert not w.stopped_by_timeout and w.controller.gait.cmd[0] > 0.05
    for _ in range(30):  # t = 0.7: the reference is 0.7 s old
        t += 0.01
        w.tick(t)
    assert w.stopped_by_timeout and np.all(w.controller.gait.cmd == 0.0)
    modes = []
    for _ in range(400):
        t += 0.01
        w.tick(t)
        modes.append(w.controller.gait.mode)
    assert "walk" in modes[:50]  # steps in place first
    assert modes[-1] == "stand"


@pytest.mark.parametrize("kind", ["mpc", "placo"])
def test_closed_loop_over_messages_in_mujoco(kind):
    """Messages as the bus would carry them; the reference stops after 4 s."""
    from vmrt_sim.walk import MujocoWalk

    sim = MujocoWalk(_node(kind).controller)  # the simulator side only
    w = _node(kind)
    d = sim.data
    names = [n for n, _ in sim.joints]
    for k in range(800):
        t = k * 0.01
        if t < 4.0:
            w.on_command(m.VelocityCommand(vx=0.1), now=t)
        q, T = sim.measured().q, sim.T_world_trunk()
        w.on_joint_states(m.JointState(names=names, position=np.array([q[n] for n in names])))
        w.on_torso_pose(m.Pose.from_matrix(T))
        msg = w.tick(t)
        targets = dict(zip(msg.names, msg.position))
        d.ctrl[:] = [targets[n] for n in sim.act_names]
        for _ in range(sim.substeps):
            sim.mj.mj_step(sim.model, d)
        assert not sim.fallen(), f"fell at {t:.2f} s"
    x = sim.T_world_trunk()[0, 3]
    assert 0.3 < x < 0.5  # ~4 s at 0.1 m/s (minus the start), then stopped
    assert w.controller.gait.mode == "stand"
