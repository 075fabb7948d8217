"""Image-based visual servoing with point features, projected onto the robot's planar motion.

Features: the normalized image points x = (X/Z, Y/Z) of the inlier matches in the current
image, their desired values x* the matched points of the key image; e = x - x*. Each point
moves as dx/dt = L_x nu_c (Chaumette and Hutchinson 2006, eq. 11), with nu_c the camera
twist in its optical frame and

    L_x = [[-1/Z,    0, x/Z,     x y, -(1 + x^2),  y],
           [   0, -1/Z, y/Z, 1 + y^2,      -x y,  -x]].

The robot can only realize nu_c = J q_dot with q_dot = (vx, vy, wz) (CameraMount.planar_jacobian),
so de/dt = L J q_dot and the law is the pseudo-inverse one on those three DOF:

    q_dot = -lambda h(t) (L J)^+ e,      nu_c = J q_dot.

Depths Z, in metres through the same metric scale as PBVS (vmrt.servoing.scale): the
triangulated depth of each match (``depths="triangulated"``, the default), or the
homography's plane along each ray, Z / d_a = 1 / (n_a . m) (``depths="plane"``; also the
fallback when fewer than MIN_DEPTHS matches have parallax, as at convergence). A depth the
source cannot give (no parallax, ray off the plane) takes the median of the others; all
are clipped to [median / 4, 4 median], so one wild point cannot dominate L. The plane's
depths are those of ONE virtual plane through three points: on a scene of two walls they
put the other wall at the wrong depth, which mixes up sideways motion and turning. In the
synthetic corridor, plane depths once commanded the wrong lateral direction and stalled at
the second key image (key images 0.3 m apart, 10 Hz) and reached the end 4 cm off in 128 s
in the closed-loop test's setting (triangulated: 1.1 cm, 88 s); with exact features a 15 cm
sideways offset is traded for a 2 degree turn and leaves very slowly (tests/test_servoing_laws.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from vmrt.errors import VmrtError
from vmrt.servoing.law import LawInput
from vmrt.servoing.scale import MIN_DEPTHS, normalized, plane_depths, triangulate

LAMBDA = 0.3  # 1/s, one gain for the three planar DOF (the PBVS lambda_t)
DEPTH_SOURCES = ("plane", "triangulated")
DEPTH_CLIP = 4.0  # depths are clipped to [median / DEPTH_CLIP, DEPTH_CLIP * median]


def interaction_matrix(x: np.ndarray, y: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(2N, 6) stacked L_x of N normalized points (rows 2i, 2i+1 for point i), Chaumette-Hutchinson eq. 11."""
    x, y, Z = (np.asarray(a, dtype=float).reshape(-1) for a in (x, y, Z))
    n = len(x)
    L = np.empty((n, 2, 6))
    iz = 1.0 / Z
    L[:, 0] = np.stack([-iz, np.zeros(n), x * iz, x * y, -(1.0 + x * x), y], 1)
    L[:, 1] = np.stack([np.zeros(n), -iz, y * iz, 1.0 + y * y, -x * y, -x], 1)
    return L.reshape(2 * n, 6)


def ibvs_planar_velocity(
    x: np.ndarray, x_star: np.ndarray, Z: np.ndarray, J_c_r: np.ndarray, gain: float
) -> np.ndarray:
    """q_dot = -gain (L J)^+ (x - x*) (module doc); x, x_star: (N, 2) normalized; Z: (N,) m; gain = lambda h."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    x_star = np.asarray(x_star, dtype=float).reshape(-1, 2)
    L = interaction_matrix(x[:, 0], x[:, 1], Z)
    e = (x - x_star).reshape(-1)  # e = s - s*, interleaved (x0, y0, x1, y1, ...)
    G = L @ np.asarray(J_c_r, dtype=float)
    return -gain * (np.linalg.pinv(G) @ e)


def _fill_and_clip(z: np.ndarray) -> np.ndarray:
    ok = np.isfinite(z) & (z > 0)
    if not ok.any():
        return np.full(len(z), np.nan)  # no usable depth: a nan twist, the follower holds
    med = float(np.median(z[ok]))
    z = np.where(ok, z, med)
    return np.clip(z, med / DEPTH_CLIP, med * DEPTH_CLIP)


@dataclass(frozen=True)
class IBVS:
    """Point-feature IBVS on (vx, vy, wz) (module doc)."""

    lambda_: float = LAMBDA
    depths: str = "triangulated"
    name: ClassVar[str] = "ibvs"

    def __post_init__(self) -> None:
        if not self.lambda_ > 0:
            raise VmrtError(f"ibvs: lambda_ must be > 0, got {self.lambda_}")
        if self.depths not in DEPTH_SOURCES:
            raise VmrtError(f"ibvs: depths must be one of {DEPTH_SOURCES}, got {self.depths!r}")

    def point_depths(self, inp: LawInput) -> np.ndarray:
        """(N,) metric depth in C of each inlier match (all nan if none is usable)."""
        z = None
        if self.depths == "triangulated":
            d = triangulate(inp.pose, inp.K)
            if int(d.valid.sum()) >= MIN_DEPTHS:
                z = d.z_a
        if z is None:  # "plane", or too little parallax to triangulate (t ~ 0 at convergence)
            z = plane_depths(inp.pose, inp.K)  # Z / d_a = 1 / (n_a . m)
        return inp.scale * _fill_and_clip(z)

    def __call__(self, inp: LawInput) -> np.ndarray:
        m = inp.pose.matches
        x = normalized(m.pts_a, inp.K)[:, :2]
        x_star = normalized(m.pts_b, inp.K)[:, :2]
        Z = self.point_depths(inp)
        if len(Z) == 0 or not np.all(np.isfinite(Z)):
            return np.full(6, np.nan)  # not measurable this frame: the follower holds
        q_dot = ibvs_planar_velocity(x, x_star, Z, inp.J_c_r, self.lambda_ * inp.h)
        return np.asarray(inp.J_c_r, dtype=float) @ q_dot  # nu_c = J q_dot
