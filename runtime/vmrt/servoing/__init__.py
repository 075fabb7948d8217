"""vmrt.servoing: visual path following (Algorithm 3) as pure algorithms.

PBVS and IBVS laws (eq. 5-7) in vmrt.vision's frame convention, the smooth transition h(t),
key-image switching (eq. 8) and an arrival test for the last key image, the camera-to-CoM
velocity transform at the current head angles (eq. 3-4) with saturation, the metric scale
of the translation, a registry of laws, and the PathFollower state machine a plugin steps
once per frame. numpy + pinocchio + vmrt.vision only; docs/servoing.md is the reference.
"""

from vmrt.servoing.follower import (
    STATUSES,
    FollowerOutput,
    FollowerParams,
    FollowerState,
    PathFollower,
)
from vmrt.servoing.ibvs import IBVS, ibvs_planar_velocity, interaction_matrix
from vmrt.servoing.kinematics import CameraMount, saturate, twist_transform
from vmrt.servoing.law import LawInput, ServoLaw
from vmrt.servoing.laws import LAWS, make_law, register_law
from vmrt.servoing.pbvs import PBVS, pbvs_twist
from vmrt.servoing.scale import MetricScale, metric_scale, triangulate
from vmrt.servoing.switching import ArrivalTest, SwitchRule, mean_pixel_error
from vmrt.servoing.transition import transition

__all__ = [
    "IBVS",
    "LAWS",
    "PBVS",
    "STATUSES",
    "ArrivalTest",
    "CameraMount",
    "FollowerOutput",
    "FollowerParams",
    "FollowerState",
    "LawInput",
    "MetricScale",
    "PathFollower",
    "ServoLaw",
    "SwitchRule",
    "ibvs_planar_velocity",
    "interaction_matrix",
    "make_law",
    "mean_pixel_error",
    "metric_scale",
    "pbvs_twist",
    "register_law",
    "saturate",
    "transition",
    "triangulate",
    "twist_transform",
]
