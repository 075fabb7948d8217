"""Write nao.xml (MJCF) and nao.urdf from one Python description of a Nao-sized humanoid.

This file is the single source of truth of the robot's kinematics and inertia. The
numbers are the published Nao V5 (H25) figures (see ``/work/shared/nao-model-facts.md``
and ``README.md`` next to this file); the geometry is ours, made of primitives.

Run it after editing the description::

    python sim/vmrt_sim/model/build_model.py   # rewrites nao.xml and nao.urdf here

``tests/test_sim_model.py`` checks that the two files agree (joint names, limits and
forward kinematics of feet and camera at random configurations).

Conventions: metres, radians, kilograms; x forward, y left, z up. Every joint origin is
relative to the parent joint frame with no rotation, so in MJCF a body frame *is* its
joint frame and the URDF ``<origin rpy>`` of every revolute joint is zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from vmrt.transforms import R_BODY_OPTICAL, exp_so3, quat_from_matrix, rot_y, yaw_of

HERE = Path(__file__).resolve().parent

# Actuation settings that made this model stand and walk with PlaCo (nao-model-facts.md).
KP = 150.0
KV = 2.0
JOINT_DAMPING = 0.3
ARMATURE = 0.02
FRICTIONLOSS = 0.01
TIMESTEP = 0.002

SOLE_DROP = 0.04511  # ankle roll axis -> sole, m
SOLE_HALF = (0.08, 0.045, 0.005)  # sole box half-size, m
SOLE_AHEAD = 0.025  # sole box centre ahead of the ankle, m

CAMERA_TOP_POS = (0.05871, 0.0, 0.06364)  # in the Head frame, m
CAMERA_TOP_PITCH = 0.0209  # rad, looking down
CAMERA_FOVY_DEG = 47.64
CAMERA_WIDTH, CAMERA_HEIGHT = 640, 480


@dataclass(frozen=True)
class Geom:
    """A primitive shape in its link frame. kind: box | sphere | capsule.

    box: size = half extents, at pos; sphere: size = (r,), at pos; capsule: size = (r,),
    from ``a`` to ``b``. role: visual (drawn, no contact) | collision (contacts with the
    world only) | sole (the foot contact box).
    """

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    a: tuple[float, float, float] = (0.0, 0.0, 0.0)
    b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    role: str = "visual"
    material: str = "white"


@dataclass(frozen=True)
class Joint:
    name: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float
    velocity: float


@dataclass
class Link:
    name: str
    parent: str | None
    origin: tuple[float, float, float]  # joint origin in the parent frame
    joint: Joint | None  # None: the floating base (root)
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]  # principal diagonal ixx iyy izz (axes = link axes)
    geoms: list[Geom] = field(default_factory=list)


@dataclass(frozen=True)
class Frame:
    """A fixed frame (URDF fixed link, MJCF site): name, parent link, xyz, rotation matrix."""

    name: str
    parent: str
    xyz: tuple[float, float, float]
    R: tuple[tuple[float, ...], ...] = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def _R_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    p = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 0.999999:
        r = math.atan2(R[2, 1], R[2, 2])
        y = yaw_of(R)
    else:
        r = math.atan2(-R[1, 2], R[1, 1])
        y = 0.0
    return r, p, y


def _mj_quat(R: np.ndarray) -> tuple[float, float, float, float]:
    """MuJoCo's unit quaternion (w, x, y, z) of a rotation matrix (vmrt.transforms': x, y, z, w)."""
    x, y, z, w = quat_from_matrix(R)
    return (w, x, y, z)


def nao_description() -> tuple[list[Link], list[Frame]]:
    """The robot as links (tree order, parents first) and extra fixed frames."""
    J = Joint
    links: list[Link] = []

    def cap(a, b, r, role="visual", material="white"):
        return Geom("capsule", (r,), a=a, b=b, role=role, material=material)

    links.append(
        Link(
            "torso", None, (0, 0, 0), None, 1.04956, (-0.00413, 0, 0.04342), (3.084e-3, 2.884e-3, 1.592e-3),
            [
                Geom("box", (0.045, 0.06, 0.075), pos=(-0.008, 0, 0.035)),
                Geom("box", (0.03, 0.035, 0.02), pos=(-0.01, 0, -0.05), material="grey"),
                Geom("box", (0.01, 0.04, 0.03), pos=(0.036, 0, 0.05), material="accent"),
                Geom("box", (0.05, 0.065, 0.08), pos=(-0.008, 0, 0.03), role="collision"),
            ],
        )
    )
    links.append(
        Link(
            "Neck", "torso", (0, 0, 0.1265), J("HeadYaw", (0, 0, 1), -2.08567, 2.08567, 1.547, 8.268),
            0.07842, (-1e-5, 0, -0.02742), (1.603e-5, 1.704e-5, 5.534e-6),
            [cap((0, 0, -0.03), (0, 0, 0.0), 0.015, material="grey")],
        )
    )
    links.append(
        Link(
            "Head", "Neck", (0, 0, 0), J("HeadPitch", (0, 1, 0), -0.671952, 0.514872, 1.532, 7.194),
            0.60533, (-0.00112, 0, 0.05258), (9.578e-4, 8.168e-4, 9.850e-4),
            [
                Geom("sphere", (0.06,), pos=(0, 0, 0.055)),
                Geom("box", (0.012, 0.045, 0.012), pos=(0.052, 0, 0.035), material="dark"),
                Geom("sphere", (0.006,), pos=(0.0587, 0, 0.0636), material="dark"),
                Geom("sphere", (0.06,), pos=(0, 0, 0.055), role="collision"),
            ],
        )
    )

    for side, sy in (("L", 1.0), ("R", -1.0)):
        left = side == "L"
        hyp_axis = (0, 0.707106, -0.707106) if left else (0, 0.707106, 0.707106)
        hip_roll = (-0.379435, 0.79046) if left else (-0.79046, 0.379435)
        ankle_pitch = (-1.18944, 0.922581) if left else (-1.1863, 0.932006)
        ankle_roll = (-0.397761, 0.768992) if left else (-0.768992, 0.397761)
        links += [
            Link(
                f"{side}Pelvis", "torso", (0, sy * 0.05, -0.085),
                J(f"{side}HipYawPitch", hyp_axis, -1.14529, 0.740718, 3.348, 4.162),
                0.06981, (-0.00781, sy * 0.01114, 0.02661), (2.34e-5, 4.76e-5, 4.97e-5),
                [Geom("sphere", (0.022,), material="grey")],
            ),
            Link(
                f"{side}Hip", f"{side}Pelvis", (0, 0, 0),
                J(f"{side}HipRoll", (1, 0, 0), *hip_roll, 3.348, 4.162),
                0.14053, (-0.01549, sy * 0.00029, -0.00515), (2.384e-5, 6.082e-5, 5.437e-5),
                [cap((-0.015, 0, 0), (0.015, 0, 0), 0.02, material="grey")],
            ),
            Link(
                f"{side}Thigh", f"{side}Hip", (0, 0, 0),
                J(f"{side}HipPitch", (0, 1, 0), -1.53589, 0.48398, 3.023, 6.402),
                0.38968, (0.00138, sy * 0.00221, -0.05373), (5.098e-4, 4.654e-4, 3.011e-4),
                [
                    cap((0, 0, -0.01), (0, 0, -0.09), 0.032),
                    cap((0, 0, -0.015), (0, 0, -0.085), 0.03, role="collision"),
                ],
            ),
            Link(
                f"{side}Tibia", f"{side}Thigh", (0, 0, -0.1),
                J(f"{side}KneePitch", (0, 1, 0), -0.0923279, 2.11255, 3.023, 6.402),
                0.30142, (0.00453, sy * 0.00225, -0.04936), (4.462e-4, 3.881e-4, 1.855e-4),
                [
                    cap((0.005, 0, -0.01), (0.0, 0, -0.095), 0.028),
                    cap((0.005, 0, -0.015), (0.0, 0, -0.085), 0.026, role="collision"),
                ],
            ),
            Link(
                f"{side}AnklePitch", f"{side}Tibia", (0, 0, -0.1029),
                J(f"{side}AnklePitch", (0, 1, 0), *ankle_pitch, 3.023, 6.402),
                0.13416, (0.00045, sy * 0.00029, 0.00685), (3.220e-5, 6.794e-5, 5.483e-5),
                [cap((0, -0.018, 0), (0, 0.018, 0), 0.02, material="grey")],
            ),
            Link(
                f"{side}Foot", f"{side}AnklePitch", (0, 0, 0),
                J(f"{side}AnkleRoll", (1, 0, 0), *ankle_roll, 3.348, 4.162),
                0.17184, (0.02542, sy * 0.0033, -0.03239), (8.729e-5, 3.530e-4, 4.128e-4),
                [
                    Geom("box", (0.075, 0.04, 0.015), pos=(SOLE_AHEAD, 0, -SOLE_DROP + 0.025)),
                    Geom("box", (0.02, 0.02, 0.012), pos=(0, 0, -0.012), material="grey"),
                    Geom(
                        "box", SOLE_HALF, pos=(SOLE_AHEAD, 0, -SOLE_DROP + SOLE_HALF[2]),
                        role="sole", material="dark",
                    ),
                ],
            ),
        ]

    for side, sy in (("L", 1.0), ("R", -1.0)):
        left = side == "L"
        sh_roll = (-0.314159, 1.32645) if left else (-1.32645, 0.314159)
        el_roll = (-1.54462, -0.0349066) if left else (0.0349066, 1.54462)
        links += [
            Link(
                f"{side}Shoulder", "torso", (0, sy * 0.098, 0.1),
                J(f"{side}ShoulderPitch", (0, 1, 0), -2.08567, 2.08567, 1.329, 8.268),
                0.09304, (-0.00165, -sy * 0.02663, 0.00014), (1.830e-5, 1.390e-5, 2.019e-5),
                [Geom("sphere", (0.025,), material="grey")],
            ),
            Link(
                f"{side}Bicep", f"{side}Shoulder", (0, 0, 0),
                J(f"{side}ShoulderRoll", (0, 0, 1), *sh_roll, 1.784 if left else 1.783, 7.194),
                0.15777, (0.02455, sy * 0.00563, 0.0033), (8.72e-5, 2.747e-4, 2.418e-4),
                [
                    cap((0.01, 0, 0), (0.095, sy * 0.015, 0), 0.022),
                    cap((0.02, 0, 0), (0.085, sy * 0.013, 0), 0.02, role="collision"),
                ],
            ),
            Link(
                f"{side}Elbow", f"{side}Bicep", (0.105, sy * 0.015, 0),
                J(f"{side}ElbowYaw", (1, 0, 0), -2.08567, 2.08567, 1.547, 8.268),
                0.06483, (-0.02744, 0, -0.00014), (5.596e-6, 2.662e-5, 2.763e-5),
                [Geom("sphere", (0.02,), material="grey")],
            ),
            Link(
                f"{side}ForeArm", f"{side}Elbow", (0, 0, 0),
                J(f"{side}ElbowRoll", (0, 0, 1), *el_roll, 1.532, 7.194),
                0.07761, (0.02556, sy * 0.00281, 0.00076), (2.467e-5, 3.838e-5, 3.597e-5),
                [cap((0.0, 0, 0), (0.05, 0, 0), 0.02)],
            ),
            Link(
                f"{side}Wrist", f"{side}ForeArm", (0.05595, 0, 0),
                J(f"{side}WristYaw", (1, 0, 0), -1.82387, 1.82387, 0.4075, 24.62),
                0.18533, (0.03434, -sy * 0.00088, 0.00308), (6.865e-5, 1.358e-4, 1.332e-4),
                [
                    cap((0.0, 0, 0), (0.03, 0, 0), 0.02),
                    Geom("box", (0.025, 0.012, 0.02), pos=(0.05, 0, 0), material="grey"),
                    cap((0.0, 0, 0), (0.05, 0, 0), 0.02, role="collision"),
                ],
            ),
        ]

    R_head_camera = rot_y(CAMERA_TOP_PITCH)
    # the optical frame (z forward, x right, y down) in the camera frame (x forward, y left, z up)
    R_head_optical = R_head_camera @ R_BODY_OPTICAL
    frames = [
        Frame("trunk", "torso", (0, 0, 0)),
        Frame("left_foot", "LFoot", (0, 0, -SOLE_DROP)),
        Frame("right_foot", "RFoot", (0, 0, -SOLE_DROP)),
        Frame("CameraTop_frame", "Head", CAMERA_TOP_POS, tuple(map(tuple, R_head_camera))),
        Frame("CameraTop_optical_frame", "Head", CAMERA_TOP_POS, tuple(map(tuple, R_head_optical))),
        # the frames PlaCo's HumanoidRobot measures at load (leg spacing: trunk -> hip yaw;
        # head: pan -> tilt -> camera), under the names it looks for
        Frame("left_hip_yaw", "LPelvis", (0, 0, 0)),
        Frame("head_base", "Neck", (0, 0, 0)),
        Frame("head_pitch", "Head", (0, 0, 0)),
        Frame("camera", "Head", CAMERA_TOP_POS, tuple(map(tuple, R_head_optical))),
    ]
    return links, frames


def joint_names(links: list[Link]) -> list[str]:
    return [lk.joint.name for lk in links if lk.joint is not None]


# A standing posture with bent knees, trunk upright, feet flat; rad.
STAND_POSTURE: dict[str, float] = {
    "HeadYaw": 0.0,
    "HeadPitch": 0.0,
    "LHipYawPitch": 0.0,
    "LHipRoll": 0.0,
    "LHipPitch": -0.4,
    "LKneePitch": 0.8,
    "LAnklePitch": -0.4,
    "LAnkleRoll": 0.0,
    "RHipYawPitch": 0.0,
    "RHipRoll": 0.0,
    "RHipPitch": -0.4,
    "RKneePitch": 0.8,
    "RAnklePitch": -0.4,
    "RAnkleRoll": 0.0,
    "LShoulderPitch": 1.4,
    "LShoulderRoll": 0.2,
    "LElbowYaw": -1.2,
    "LElbowRoll": -0.5,
    "LWristYaw": 0.0,
    "RShoulderPitch": 1.4,
    "RShoulderRoll": -0.2,
    "RElbowYaw": 1.2,
    "RElbowRoll": 0.5,
    "RWristYaw": 0.0,
}

UNACTUATED = {"RHipYawPitch"}  # follows LHipYawPitch by a joint equality (one motor on the Nao)


def _f(*v: float) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def stand_height(links: list[Link]) -> float:
    """Height of the torso frame above the floor when the stand posture's soles touch it.

    Pure forward kinematics along the left leg (HipYawPitch = 0 in the stand posture).
    """
    by_name = {lk.name: lk for lk in links}
    chain = []
    name = "LFoot"
    while by_name[name].parent is not None:
        chain.append(by_name[name])
        name = by_name[name].parent
    R = np.eye(3)
    p = np.zeros(3)
    for lk in reversed(chain):
        p = p + R @ np.array(lk.origin)
        j = lk.joint
        axis = np.array(j.axis) / np.linalg.norm(j.axis)
        R = R @ exp_so3(STAND_POSTURE[j.name] * axis)
    p = p + R @ np.array([0, 0, -SOLE_DROP])
    return float(-p[2])


def write_mjcf(links: list[Link], frames: list[Frame]) -> str:
    """The robot alone, Menagerie style: default classes, childclass, a `home` keyframe."""
    children: dict[str | None, list[Link]] = {}
    for lk in links:
        children.setdefault(lk.parent, []).append(lk)
    frames_of: dict[str, list[Frame]] = {}
    for fr in frames:
        frames_of.setdefault(fr.parent, []).append(fr)

    out: list[str] = []
    w = out.append
    w("<!-- Generated by sim/vmrt_sim/model/build_model.py: edit that file, not this one. -->")
    w('<mujoco model="nao">')
    w('  <compiler angle="radian" autolimits="true"/>')
    w(f'  <option timestep="{TIMESTEP}" integrator="implicitfast"/>')
    w("  <default>")
    w('    <default class="nao">')
    w(f'      <joint type="hinge" damping="{JOINT_DAMPING}" armature="{ARMATURE}" frictionloss="{FRICTIONLOSS}"/>')
    w(f'      <position kp="{KP}" kv="{KV}"/>')
    w('      <site group="4" size="0.005" rgba="1 0 0 1"/>')
    w('      <default class="visual">')
    w('        <geom contype="0" conaffinity="0" group="2" density="0"/>')
    w("      </default>")
    w('      <default class="collision">')
    w('        <geom contype="2" conaffinity="1" group="3" density="0" rgba="0.8 0.3 0.3 0.4"/>')
    w('        <default class="sole">')
    w('          <geom friction="1.0 0.005 0.0001" condim="3"/>')
    w("        </default>")
    w("      </default>")
    w("    </default>")
    w("  </default>")
    w("  <asset>")
    w('    <material name="white" rgba="0.92 0.92 0.9 1"/>')
    w('    <material name="grey" rgba="0.55 0.56 0.58 1"/>')
    w('    <material name="dark" rgba="0.15 0.15 0.17 1"/>')
    w('    <material name="accent" rgba="0.2 0.45 0.8 1"/>')
    w("  </asset>")
    w("  <worldbody>")

    def geom_xml(g: Geom, ind: str) -> str:
        cls = {"visual": "visual", "collision": "collision", "sole": "sole"}[g.role]
        mat = f' material="{g.material}"' if g.role == "visual" else ""
        if g.role == "sole":
            name = ' name="l_sole"' if current[0] == "LFoot" else ' name="r_sole"'
        else:
            name = ""
        if g.kind == "capsule":
            return (f'{ind}<geom{name} class="{cls}" type="capsule" size="{_f(*g.size)}" '
                    f'fromto="{_f(*g.a, *g.b)}"{mat}/>')
        return f'{ind}<geom{name} class="{cls}" type="{g.kind}" size="{_f(*g.size)}" pos="{_f(*g.pos)}"{mat}/>'

    current = [""]

    def body(lk: Link, depth: int) -> None:
        ind = "  " * depth
        current[0] = lk.name
        if lk.parent is None:
            w(f'{ind}<body name="{lk.name}" pos="0 0 {stand_height(links):.5f}" childclass="nao">')
            w(f'{ind}  <freejoint name="root"/>')
        else:
            w(f'{ind}<body name="{lk.name}" pos="{_f(*lk.origin)}">')
            j = lk.joint
            w(f'{ind}  <joint name="{j.name}" axis="{_f(*j.axis)}" range="{_f(j.lower, j.upper)}"/>')
        w(f'{ind}  <inertial pos="{_f(*lk.com)}" mass="{lk.mass:.6g}" diaginertia="{_f(*lk.inertia)}"/>')
        for g in lk.geoms:
            w(geom_xml(g, ind + "  "))
        for fr in frames_of.get(lk.name, []):
            R = np.array(fr.R)
            if fr.name == "CameraTop_frame":
                # MuJoCo cameras look along -z with y up: x_cam = -y, y_cam = z of the Nao camera frame.
                xa = R @ np.array([0, -1, 0])
                ya = R @ np.array([0, 0, 1])
                w(
                    f'{ind}  <camera name="CameraTop" pos="{_f(*fr.xyz)}" xyaxes="{_f(*xa, *ya)}" '
                    f'fovy="{CAMERA_FOVY_DEG}" resolution="{CAMERA_WIDTH} {CAMERA_HEIGHT}"/>'
                )
            w(f'{ind}  <site name="{fr.name}" pos="{_f(*fr.xyz)}" quat="{_f(*_mj_quat(R))}"/>')
        for ch in children.get(lk.name, []):
            body(ch, depth + 1)
            current[0] = lk.name
        w(f"{ind}</body>")

    body(children[None][0], 2)
    w("  </worldbody>")
    w("  <equality>")
    w('    <joint name="hip_yaw_pitch_coupling" joint1="RHipYawPitch" joint2="LHipYawPitch" polycoef="0 1 0 0 0"/>')
    w("  </equality>")
    w("  <actuator>")
    for lk in links:
        j = lk.joint
        if j is None or j.name in UNACTUATED:
            continue
        w(
            f'    <position class="nao" name="{j.name}" joint="{j.name}" ctrlrange="{_f(j.lower, j.upper)}" '
            f'forcerange="{_f(-j.effort, j.effort)}"/>'
        )
    w("  </actuator>")
    names = joint_names(links)
    qpos = [0, 0, stand_height(links), 1, 0, 0, 0] + [STAND_POSTURE[n] for n in names]
    ctrl = [STAND_POSTURE[n] for n in names if n not in UNACTUATED]
    w("  <keyframe>")
    w(f'    <key name="home" qpos="{_f(*qpos)}" ctrl="{_f(*ctrl)}"/>')
    w("  </keyframe>")
    w("</mujoco>")
    return "\n".join(out) + "\n"


def write_urdf(links: list[Link], frames: list[Frame]) -> str:
    """The same tree for pinocchio/PlaCo: revolute joints, fixed frames, inertias, visuals."""
    out: list[str] = []
    w = out.append
    w('<?xml version="1.0"?>')
    w("<!-- Generated by sim/vmrt_sim/model/build_model.py: edit that file, not this one. -->")
    w('<robot name="nao">')
    for name, rgba in (("white", "0.92 0.92 0.9 1"), ("grey", "0.55 0.56 0.58 1"),
                       ("dark", "0.15 0.15 0.17 1"), ("accent", "0.2 0.45 0.8 1")):
        w(f'  <material name="{name}"><color rgba="{rgba}"/></material>')

    def shape(g: Geom) -> tuple[str, tuple[float, float, float], tuple[float, float, float]]:
        if g.kind == "box":
            return f'<box size="{_f(*(2 * s for s in g.size))}"/>', g.pos, (0, 0, 0)
        if g.kind == "sphere":
            return f'<sphere radius="{g.size[0]:.6g}"/>', g.pos, (0, 0, 0)
        a, b = np.array(g.a, float), np.array(g.b, float)
        d = b - a
        L = float(np.linalg.norm(d))
        z = d / L
        x = np.cross([0, 1, 0], z) if abs(z[1]) < 0.9 else np.cross(z, [1, 0, 0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        return f'<cylinder radius="{g.size[0]:.6g}" length="{L:.6g}"/>', tuple((a + b) / 2), _R_to_rpy(R)

    for lk in links:
        w(f'  <link name="{lk.name}">')
        w("    <inertial>")
        w(f'      <origin xyz="{_f(*lk.com)}" rpy="0 0 0"/>')
        w(f'      <mass value="{lk.mass:.6g}"/>')
        ixx, iyy, izz = lk.inertia
        w(f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>')
        w("    </inertial>")
        for g in lk.geoms:
            xml, xyz, rpy = shape(g)
            if g.role == "visual":
                w(f'    <visual><origin xyz="{_f(*xyz)}" rpy="{_f(*rpy)}"/><geometry>{xml}</geometry>'
                  f'<material name="{g.material}"/></visual>')
            elif g.role == "sole":
                w(f'    <collision><origin xyz="{_f(*xyz)}" rpy="{_f(*rpy)}"/><geometry>{xml}</geometry></collision>')
        w("  </link>")
        if lk.joint is not None:
            j = lk.joint
            w(f'  <joint name="{j.name}" type="revolute">')
            w(f'    <parent link="{lk.parent}"/><child link="{lk.name}"/>')
            w(f'    <origin xyz="{_f(*lk.origin)}" rpy="0 0 0"/>')
            w(f'    <axis xyz="{_f(*j.axis)}"/>')
            w(f'    <limit lower="{j.lower:.6g}" upper="{j.upper:.6g}" effort="{j.effort:.6g}" '
              f'velocity="{j.velocity:.6g}"/>')
            w("  </joint>")
    for fr in frames:
        w(f"  <link name={quoteattr(fr.name)}/>")
        w(f'  <joint name="{fr.name}_fixed" type="fixed">')
        w(f'    <parent link="{fr.parent}"/><child link="{fr.name}"/>')
        w(f'    <origin xyz="{_f(*fr.xyz)}" rpy="{_f(*_R_to_rpy(np.array(fr.R)))}"/>')
        w("  </joint>")
    w("</robot>")
    return "\n".join(out) + "\n"


SCENE_XML = """<!-- The Nao on a floor with a light and a sky (MuJoCo Menagerie style). -->
<mujoco model="nao scene">
  <include file="nao.xml"/>
  <statistic center="0 0 0.3" extent="1.0"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20" offwidth="1280" offheight="960"/>
    <map znear="0.01"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
      markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="1" conaffinity="1"/>
  </worldbody>
</mujoco>
"""


def main() -> None:
    links, frames = nao_description()
    (HERE / "nao.xml").write_text(write_mjcf(links, frames))
    (HERE / "nao.urdf").write_text(write_urdf(links, frames))
    (HERE / "scene.xml").write_text(SCENE_XML)
    print(f"wrote {HERE / 'nao.xml'}, {HERE / 'nao.urdf'}, {HERE / 'scene.xml'}")


if __name__ == "__main__":
    main()
