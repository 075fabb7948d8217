"""Position-based visual servoing, eq. (5)-(7), in vmrt.vision's convention.

The paper writes s = (t, theta u) with t and R "expressed with respect to C*" (s* = 0) and
nu_c = -lambda h(t) (t, theta u) (eq. 6-7). That is the law of Chaumette and Hutchinson
(2006) for s = (c*t_c, theta u(c*R_c)): the CURRENT camera's centre in the KEY frame and
the rotation from C* to C. vmrt.vision returns the opposite pair: ``t_a_b`` (the KEY
camera's centre in the CURRENT frame, over d_a) and ``R_a_b`` (from C* into C). With
``c*R_c = R_b_a = R_a_b^T`` and ``c*t_c = t_b_a = -R_a_b^T t_a_b``:

    v_c = -lambda R^T c*t_c = +lambda t_a_b            (camera frame, exact)
    omega_c = -lambda theta u(R_b_a) = +lambda theta u(R_a_b)

so in our convention both signs are PLUS: move towards the key camera, turn the way it
looks (servoing-facts.md: the minus sign turned the robot away and lost every match).
The paper's -lambda t with t = c*t_c read literally differs from +lambda t_a_b only by
the rotation R_a_b (t_a_b = -R_a_b c*t_c), which vanishes as the error does.

The translation is used in metres (``LawInput.t``: t_a_b times the metric scale of
vmrt.servoing.scale) unless ``metric=False``, which uses t_a_b / d_a as the paper did.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from vmrt.errors import VmrtError
from vmrt.servoing.law import LawInput

LAMBDA_T = 0.3  # 1/s on metric t: 0.05-0.1 m/s cruise when the robot trails 0.2-0.5 m
LAMBDA_R = 0.3  # 1/s, the paper's rotation gain (Sec. VI-B)
PAPER_LAMBDA_T = 0.065  # the paper's translation gain, on t / d (Sec. VI-B)


def pbvs_twist(t: np.ndarray, theta_u: np.ndarray, h: float, lambda_t: float, lambda_r: float) -> np.ndarray:
    """nu_c = (+lambda_t h t, +lambda_r h theta_u), eq. (7) in vmrt.vision's convention (module doc).

    t: (3,) key camera centre in the current camera frame (t_a_b, metric or over d_a);
    theta_u: (3,) axis-angle of R_a_b. Returns (6,) (v_c, omega_c) in the current optical frame.
    """
    t = np.asarray(t, dtype=float).reshape(3)
    theta_u = np.asarray(theta_u, dtype=float).reshape(3)
    return np.concatenate([lambda_t * h * t, lambda_r * h * theta_u])  # eq. (7), signs: module doc


@dataclass(frozen=True)
class PBVS:
    """The PBVS law (eq. 5-7). ``metric=False`` with ``PBVS.paper()`` is the paper's exact law."""

    lambda_t: float = LAMBDA_T
    lambda_r: float = LAMBDA_R
    metric: bool = True
    name: ClassVar[str] = "pbvs"

    def __post_init__(self) -> None:
        if not (self.lambda_t > 0 and self.lambda_r > 0):
            raise VmrtError(f"pbvs: gains must be > 0, got lambda_t={self.lambda_t}, lambda_r={self.lambda_r}")

    @classmethod
    def paper(cls) -> PBVS:
        """lambda_t = 0.065 on t / d_a, lambda_r = 0.3 (Sec. VI-B): about 1 cm/s here."""
        return cls(PAPER_LAMBDA_T, LAMBDA_R, metric=False)

    def __call__(self, inp: LawInput) -> np.ndarray:
        t = inp.t if self.metric else inp.pose.t_a_b  # s = (t, theta u), eq. (5)
        return pbvs_twist(t, inp.pose.theta_u, inp.h, self.lambda_t, self.lambda_r)
