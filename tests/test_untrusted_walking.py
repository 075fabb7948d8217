"""The walking node's inputs are untrusted: a reference that is not finite is refused (the
previous one holds until the timeout), one beyond the gait's limits is clipped into them,
non-finite joint states and trunk poses are refused; each counted, none silently zeroed."""

from __future__ import annotations

import collections

import numpy as np
import pytest

from vmrt import messages as m
from vmrt.testing import MockNode
from vmrt_plugins import walking_mpc
from vmrt_plugins.walking import WalkingNode
from vmrt_sim.model import STAND_POSTURE


@pytest.fixture(scope="module")
def controller():
    return walking_mpc.make_controller(walking_mpc.run.params.model_validate({}))


def _walker(controller):
    rejected = collections.Counter()
    controller.reset()
    w = WalkingNode(controller, walking_mpc.run.params.model_validate({}),
                    reject=lambda what, detail="": rejected.update([what]))
    return w, rejected


def test_a_non_finite_reference_is_refused_and_the_timeout_stops_the_robot(controller):
    w, rejected = _walker(controller)
    w.on_command(m.VelocityCommand(vx=0.1), now=0.0)
    w.on_command(m.VelocityCommand(vx=float("nan")), now=0.1)
    w.on_command(m.VelocityCommand(wz=float("-inf")), now=0.2)
    assert w.reference(0.3).tolist() == [0.1, 0.0, 0.0]  # not zeroed: the last good reference holds
    assert rejected == {"cmd: non-finite, refused": 2}
    assert w.reference(0.6).tolist() == [0.0, 0.0, 0.0] and w.stopped_by_timeout  # 0.5 s after the good one


def test_a_reference_beyond_the_gait_is_clipped_and_counted(controller):
    w, rejected = _walker(controller)
    lim = controller.gait.params
    w.on_command(m.VelocityCommand(vx=1000.0, vy=-5.0, wz=0.1), now=0.0)
    assert w.reference(0.0).tolist() == [lim.vx_limits[1], -lim.vy_max, 0.1]
    w.on_command(m.VelocityCommand(vx=0.05), now=0.1)  # inside: not counted
    assert rejected == {"cmd: over the gait's limits, saturated": 1}
    q = w.tick(0.01).position
    assert np.all(np.isfinite(q))


def test_non_finite_measurements_are_refused(controller):
    w, rejected = _walker(controller)
    names = list(STAND_POSTURE)
    good = np.array(list(STAND_POSTURE.values()))
    w.on_joint_states(m.JointState(names=names, position=good))
    w.on_joint_states(m.JointState(names=names, position=np.full(len(names), np.nan)))
    assert w.q is not None and all(np.isfinite(list(w.q.values())))
    w.on_torso_pose(m.Pose(position=[0.0, float("inf"), 0.3]))
    w.on_torso_pose(m.Pose(orientation=[0.0, 0.0, 0.0, 0.0]))  # not a rotation
    assert w.T_world_trunk is None
    assert rejected == {"joint_states: not finite, or not one position per name, refused": 1,
                        "torso_pose: not a finite pose with a unit quaternion, refused": 2}


def test_the_walking_node_counts_what_it_rejects_in_its_status():
    node = MockNode(walking_mpc.run, params={"rate_hz": 100.0})
    node.feed("joint_states", m.JointState(names=list(STAND_POSTURE), position=np.array(list(STAND_POSTURE.values()))))
    node.start()
    for cmd in (m.VelocityCommand(vx=float("nan")), m.VelocityCommand(vx=0.5)):  # queue=1: one at a time
        node.feed("cmd", cmd)
        for _ in range(3):
            node.advance(0.01)
    node.run_until_idle(timeout=30)
    assert node.status().rejected == {"cmd: non-finite, refused": 1, "cmd: over the gait's limits, saturated": 1}
    assert all(np.all(np.isfinite(t.position)) for t in node.sent["joint_targets"])
