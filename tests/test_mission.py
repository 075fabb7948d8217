"""The mission (Algorithm 1) through a MockNode: scripted localization and planning
services, scripted servoing progress; outcomes, recoveries, a new goal mid-way."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt import messages as m
from vmrt.errors import VmrtError
from vmrt.memory import EdgeMeasurement, KeyImage, VisualMemory, make_planner, save_memory
from vmrt.testing import MockNode
from vmrt.transforms import planar_pose
from vmrt.vision.features import Features
from vmrt_plugins.mission import camera_pose_error
from vmrt_plugins.mission import run as mission

K = np.array([[544.0, 0, 320], [0, 544, 240], [0, 0, 1]])
OPTICAL = np.array([[0.0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # camera z = base x


def _feats(seed: int) -> Features:
    rng = np.random.default_rng(seed)
    return Features(rng.uniform(0, 600, (20, 2)).astype(np.float32), rng.integers(0, 256, (20, 32), np.uint8),
                    "gftt_orb", (640, 480))


@pytest.fixture(scope="module")
def memory_dir(tmp_path_factory):
    """Two branches: main 0..5 along x, and a spur 6..7 that nothing leads back from."""
    mem = VisualMemory("gftt_orb")
    for i in range(8):
        branch, j = ("main", i) if i < 6 else ("spur", i - 6)
        x, y = (0.5 * i, 0.0) if i < 6 else (1.0, 1.0 + 0.5 * j)
        mem.add_key_image(KeyImage(i, branch, j, _feats(i), K, T_world_camera=planar_pose(x, y, 0.0, 0.5) @ OPTICAL))
    for a, b in [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (6, 7)]:
        mem.add_edge(a, b, EdgeMeasurement(100, 0.0, "chain"))
    return save_memory(mem, tmp_path_factory.mktemp("mem") / "m")


class Robot:
    """The services as the localization and planning nodes answer them."""

    def __init__(self, memory_dir, localized: int | None = 1, confidences: list[float] | None = None) -> None:
        from vmrt.memory import load_memory

        self.mem = load_memory(memory_dir, load_images=False)
        self.localized = localized
        self.confidences = list(confidences or [])  # of the successive replies; then 0.95
        self.requests: list[m.Message] = []

    def localize(self, req: m.LocalizeRequest) -> m.LocalizeReply:
        self.requests.append(req)
        if self.localized is None:
            return m.LocalizeReply(ok=False, rule="not_localized", text="no key image with more than mu matches")
        conf = self.confidences.pop(0) if self.confidences else 0.95
        return m.LocalizeReply(ok=True, key_image=self.localized, rule="same_branch", confidence=conf)

    def plan(self, req: m.PlanRequest) -> m.Path:
        self.requests.append(req)
        p = make_planner("dijkstra", self.mem).plan(req.start, req.goal)
        return m.Path(ok=p.found, nodes=list(p.path), cost=p.cost if p.found else 0.0,
                      text="" if p.found else f"no path from {req.start} to {req.goal}")

    def services(self):
        return {"localization/localize": self.localize, "planning/plan": self.plan}


def _node(memory_dir, robot: Robot, **params) -> MockNode:
    node = MockNode(mission, params={"memory": str(memory_dir), "settle_s": 0.5, "retry_s": 0.2, **params},
                    services=robot.services())
    node.start()
    return node


def _states(node) -> list[m.MissionState]:
    return node.sent["state"]


def _settle(node) -> None:
    """The session time after arrival that the mission waits (settle_s = 0.5 here)."""
    for _ in range(6):
        node.advance(0.1)


def _servo(node, status: str, index: int, path: list[int], goal_id: int = 1) -> None:
    node.feed("servo_state", m.ServoState(status=status, path_index=index, key_image=path[index], path=path,
                                          goal_id=goal_id, path_length=len(path)))
    node.advance(0.1)


def test_goal_to_arrival_with_progress(memory_dir):
    robot = Robot(memory_dir, localized=1)
    node = _node(memory_dir, robot, target="main:end")
    node.advance(0.2)  # the timer starts the goal once the services answer
    sent = node.sent["path"]
    assert sent and sent[-1].path == [1, 2, 3, 4, 5] and sent[-1].goal_id == 1
    assert robot.requests[0].target == 5  # the branch rule of Algorithm 2 knows the target
    path = sent[-1].path
    for i in range(4):
        _servo(node, "following", i, path)
    st = _states(node)[-1]
    assert st.stage == "following" and st.path_index == 3 and st.distance_left_images == 1
    assert st.distance_left_cost > 0
    _servo(node, "arrived", 4, path)
    assert _states(node)[-1].stage == "arriving" and _states(node)[-1].outcome == ""  # the robot settles
    _settle(node)
    node.join()
    st = _states(node)[-1]
    assert st.stage == "done" and st.outcome == "arrived" and st.distance_left_images == 0
    assert [e.kind for e in node.sent["events"]][-1] == "arrived"


@pytest.mark.parametrize("confidences, tries", [([0.55, 0.9], 2), ([0.55, 0.6, 0.6], 3)])
def test_a_marginal_localization_is_tried_again_and_the_last_try_taken(memory_dir, confidences, tries):
    """Below min_confidence (0.7) the mission asks again on a later frame; the last of its
    localize_attempts (3) is taken whatever its confidence, so a marginal place never fails a goal."""
    robot = Robot(memory_dir, localized=1, confidences=confidences)
    node = _node(memory_dir, robot, target="main:end")
    for _ in range(10):
        node.advance(0.1)
    assert sum(isinstance(r, m.LocalizeRequest) for r in robot.requests) == tries
    assert node.sent["path"] and node.sent["path"][-1].path == [1, 2, 3, 4, 5]
    ev = [e for e in node.sent["events"] if e.kind == "localized"]
    assert len(ev) == 1 and f"confidence {confidences[-1]:.2f}" in ev[0].text


def test_a_target_not_in_the_memory_fails_at_once(memory_dir):
    robot = Robot(memory_dir)
    node = _node(memory_dir, robot)
    node.request("goto", m.GotoRequest(target="kitchen"))
    node.advance(0.1)
    node.join()
    assert node.replies[0].ok is False and "no key image or place 'kitchen'" in node.replies[0].text
    st = _states(node)[-1]
    assert st.outcome == "failed" and "kitchen" in st.text
    assert robot.requests == []  # nothing localized or planned for it


def test_an_unreachable_target_fails_at_once(memory_dir):
    robot = Robot(memory_dir, localized=3)
    node = _node(memory_dir, robot, target="spur:end")  # no edge from main to spur
    node.advance(0.2)
    node.join()
    st = _states(node)[-1]
    assert st.outcome == "failed" and "unreachable" in st.text
    assert node.sent["path"][-1].path == []  # the robot is told to stand


def test_lost_then_recovered_reports_the_cause(memory_dir):
    robot = Robot(memory_dir, localized=1)
    node = _node(memory_dir, robot, target="5", max_recoveries=2)
    node.advance(0.2)
    path = node.sent["path"][-1].path
    _servo(node, "following", 1, path)
    robot.localized = 2  # where it is after drifting off
    _servo(node, "lost", 1, path)
    assert node.sent["path"][-1].path == []  # stopped first
    assert _states(node)[-1].stage == "recovering"
    for _ in range(8):  # settle_s = 0.5 s, then relocalize and replan
        node.advance(0.1)
    new = node.sent["path"][-1]
    assert new.path == [2, 3, 4, 5] and new.goal_id == 1
    rec = [e for e in node.sent["events"] if e.kind == "recovery"]
    assert len(rec) == 1 and "servoing lost the key image 2" in rec[0].text and rec[0].data["recovery"] == 1
    _servo(node, "arrived", 3, new.path)
    _settle(node)
    node.join()
    st = _states(node)[-1]
    assert st.outcome == "arrived" and st.recoveries == 1


def test_recoveries_are_bounded(memory_dir):
    robot = Robot(memory_dir, localized=1)
    node = _node(memory_dir, robot, target="5", max_recoveries=1)
    node.advance(0.2)
    for _ in range(2):
        path = node.sent["path"][-1].path or [1, 2, 3, 4, 5]
        _servo(node, "lost", 0, path)
        for _ in range(8):
            node.advance(0.1)
    node.join()
    st = _states(node)[-1]
    assert st.outcome == "failed" and "gave up after 1 recoveries" in st.text


def test_a_fall_is_a_recovery(memory_dir):
    robot = Robot(memory_dir, localized=1)
    node = _node(memory_dir, robot, target="5")
    node.advance(0.2)
    node.feed("sim_events", m.Event(kind="fall", text="robot fell at t=3.0 s"))
    node.advance(0.1)
    node.feed("sim_events", m.Event(kind="reset", text="robot reset"))  # the same recovery, not a second one
    for _ in range(8):
        node.advance(0.1)
    node.join()
    rec = [e for e in node.sent["events"] if e.kind == "recovery"]
    assert len(rec) == 1 and "fell" in rec[0].text
    assert _states(node)[-1].stage == "following"


def test_a_new_goal_mid_way_replans_from_where_the_robot_is(memory_dir):
    robot = Robot(memory_dir, localized=0)
    node = _node(memory_dir, robot, target="main:end")
    node.advance(0.2)
    first = node.sent["path"][-1]
    _servo(node, "following", 2, first.path)
    robot.localized = 2
    node.request("goto", m.GotoRequest(target="main:3"))
    node.advance(0.1)
    assert node.replies[-1].ok and node.replies[-1].data["goal_id"] == 2
    second = node.sent["path"][-1]
    assert second.goal_id == 2 and second.path == [2, 3]
    _servo(node, "arrived", 4, first.path, goal_id=1)  # the old goal's last word: ignored
    assert _states(node)[-1].outcome == ""
    _servo(node, "arrived", 1, second.path, goal_id=2)
    _settle(node)
    node.join()
    st = _states(node)[-1]
    assert st.goal_id == 2 and st.outcome == "arrived" and st.target == "main:3"


def test_exit_on_outcome_fails_the_node_when_the_goal_fails(memory_dir):
    robot = Robot(memory_dir, localized=None)  # never localized
    node = MockNode(mission, params={"memory": str(memory_dir), "target": "5", "exit_on_outcome": True,
                                     "localize_attempts": 2, "retry_s": 0.2}, services=robot.services())
    node.start()
    for _ in range(6):
        node.advance(0.1)
    with pytest.raises(VmrtError, match="mission failed: not localized"):
        node.join()


def test_final_error_and_report(memory_dir, tmp_path):
    robot = Robot(memory_dir, localized=4)
    node = _node(memory_dir, robot, target="5", report_dir=str(tmp_path / "report"))
    node.advance(0.2)
    T = planar_pose(2.53, 0.04, np.radians(1.0), 0.5) @ OPTICAL  # 5 cm off key image 5, 1 degree
    for _ in range(5):
        node.feed("camera_pose", m.Pose.from_matrix(T, stamp=node.now()))
        node.advance(0.3)
    _servo(node, "arrived", 1, [4, 5])
    _settle(node)
    node.join()
    st = _states(node)[-1]
    assert st.outcome == "arrived" and "5.0 cm and 1.00 deg" in st.text
    import json

    doc = json.loads((tmp_path / "report" / "mission.json").read_text())
    assert doc["final_position_error_m"] == pytest.approx(0.05, abs=1e-6)
    assert doc["final_heading_error_deg"] == pytest.approx(1.0, abs=1e-6)
    assert (tmp_path / "report" / "mission.png").stat().st_size > 10_000


def test_an_unknown_target_after_a_walked_goal_is_reported_without_the_old_path(memory_dir, tmp_path):
    """A goal to a place not in the memory, sent after a goal the robot walked: the report of
    the failed goal holds no trajectory of the old one, and writing it never ends the node."""
    robot = Robot(memory_dir, localized=4)
    node = _node(memory_dir, robot, target="5", report_dir=str(tmp_path / "report"))
    node.advance(0.2)
    T = planar_pose(2.53, 0.04, np.radians(1.0), 0.5) @ OPTICAL
    for _ in range(3):
        node.feed("camera_pose", m.Pose.from_matrix(T, stamp=node.now()))
        node.advance(0.3)
    _servo(node, "arrived", 1, [4, 5])
    _settle(node)
    node.request("goto", m.GotoRequest(target="kitchen"))
    node.advance(0.2)
    assert node.replies[-1].ok is False
    import json

    doc = json.loads((tmp_path / "report" / "mission.json").read_text())
    assert doc["outcome"] == "failed" and doc["target_id"] == -1 and doc["trajectory"] == []
    node.request("goto", m.GotoRequest(target="main:end"))  # the node still takes goals
    node.advance(0.2)
    assert node.replies[-1].ok


def test_camera_pose_error():
    a = planar_pose(1.0, 2.0, 0.3, 0.5) @ OPTICAL
    b = planar_pose(1.03, 2.04, 0.3 + np.radians(2.0), 0.45) @ OPTICAL
    d, yaw = camera_pose_error(a, b)
    assert d == pytest.approx(0.05) and np.degrees(yaw) == pytest.approx(2.0)
