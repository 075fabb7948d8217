"""What a servoing law is given and returns (the contract every registered law follows).

A law maps one measurement of the current image against the current key image to the
camera twist nu_c = (v_c, omega_c) in the current camera's optical frame (z forward, x
right, y down), m/s and rad/s, h(t) already applied (eq. 7). The follower turns nu_c into
the CoM velocity (eq. 3-4), saturates it and handles switching and bad frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from vmrt.vision import RelativePose


@dataclass(frozen=True)
class LawInput:
    """One servo iteration's measurement.

    pose: the current image (a) against the key image (b), vmrt.vision conventions.
    K: (3, 3) intrinsics of both images.
    scale: metres per unit of d_a (vmrt.servoing.scale.metric_scale), > 0.
    h: the transition function's value this iteration (eq. 7).
    J_c_r: (6, 3) camera twist (optical frame) per planar robot velocity (vx, vy, wz) at the
        current head angles (CameraMount.planar_jacobian); what the robot can do.
    """

    pose: RelativePose
    K: np.ndarray
    scale: float
    h: float
    J_c_r: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """(3,) the key camera's centre in the current camera frame, metres (scaled t_a_b)."""
        return self.scale * self.pose.t_a_b


@runtime_checkable
class ServoLaw(Protocol):
    """A visual servoing law: ``law(inp) -> nu_c`` (6,) camera twist (module doc).

    A law does not raise on a bad measurement: it returns a non-finite twist, and the
    follower treats the frame as a bad one (holds, then reports lost).
    """

    name: str

    def __call__(self, inp: LawInput) -> np.ndarray: ...
