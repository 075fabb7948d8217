"""When to go to the next key image (eq. 8), and when the last one is reached.

Eq. (8): epsilon = (1/l) sum_j ||p_j - p*_j|| (pixels) over the l inlier matches of the
current image with the current key image; the switch fires at the K-th consecutive
iteration with epsilon < T_eps (never earlier), and the count restarts when epsilon
goes back over T_eps (or the frame is bad).

At the last key image eq. (8) fires far too early (0.32-0.38 m short in
servoing-facts.md): the last key image has its own test on the pose. A walking robot's
camera sways with every step (a few centimetres and about a degree at the Nao's gait), so
the test is on the MEAN of the last ``iterations`` measurements (about one gait cycle at
10 Hz): the mean translation under ``distance`` (metres) and the mean rotation under
``angle``; instantaneous values never hold still long enough on a walking robot. The
follower gives it only what the robot can correct, expressed in the robot frame: the
floor-plane translation and the rotation about the vertical (the camera's height and its
roll and pitch differ between a taught and a walking robot and no planar motion removes them).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from vmrt.errors import VmrtError

T_EPS = 18.0  # pixels, the paper's threshold (Sec. VI-B)
SWITCH_ITERATIONS = 3  # K (the paper's 100 was at a much higher frame rate)
ARRIVE_DISTANCE = 0.02  # m
ARRIVE_ANGLE = math.radians(1.0)  # rad
ARRIVE_ITERATIONS = 10  # 1 s at 10 Hz: a gait cycle of the Nao's walk (0.8 s) and some


def mean_pixel_error(pts_a: np.ndarray, pts_b: np.ndarray) -> float:
    """epsilon of eq. (8): the mean distance in pixels between matched points (nan if none)."""
    pts_a = np.asarray(pts_a, dtype=float).reshape(-1, 2)
    pts_b = np.asarray(pts_b, dtype=float).reshape(-1, 2)
    if len(pts_a) != len(pts_b):
        raise VmrtError(f"mean_pixel_error: {len(pts_a)} current points but {len(pts_b)} key points")
    if len(pts_a) == 0:
        return math.nan
    return float(np.mean(np.linalg.norm(pts_a - pts_b, axis=1)))  # eq. (8)


@dataclass
class SwitchRule:
    """Eq. (8) over K consecutive iterations. ``update(epsilon)`` is True on the iteration it fires."""

    t_eps: float = T_EPS
    k: int = SWITCH_ITERATIONS
    count: int = field(default=0, init=False)  # consecutive iterations under t_eps

    def __post_init__(self) -> None:
        if not self.t_eps > 0:
            raise VmrtError(f"switching: t_eps must be > 0 px, got {self.t_eps}")
        if int(self.k) != self.k or self.k < 1:
            raise VmrtError(f"switching: K must be an integer >= 1 iteration, got {self.k}")

    def update(self, epsilon: float) -> bool:
        """Count one iteration; nan (a bad frame) counts as over the threshold."""
        self.count = self.count + 1 if epsilon < self.t_eps else 0  # eq. (8); nan < x is False
        return self.count >= self.k

    def reset(self) -> None:
        self.count = 0


@dataclass
class ArrivalTest:
    """The last key image: over the last ``iterations`` measurements, ||mean t|| < distance (m)
    and ||mean theta u|| < angle (rad) (the sway of a walking camera averages out)."""

    distance: float = ARRIVE_DISTANCE
    angle: float = ARRIVE_ANGLE
    iterations: int = ARRIVE_ITERATIONS
    count: int = field(default=0, init=False)  # measurements in the window while its mean is close, else 0
    _window: deque = field(default_factory=deque, init=False, repr=False)

    def __post_init__(self) -> None:
        if not (self.distance > 0 and self.angle > 0):
            raise VmrtError(f"arrival test: distance and angle must be > 0, got {self.distance} m, {self.angle} rad")
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise VmrtError(f"arrival test: iterations must be an integer >= 1, got {self.iterations}")

    def update(self, t: np.ndarray, theta_u: np.ndarray) -> bool:
        """Add one measurement, t (3,) metres and theta u (3,) of R_a_b; True once the window is
        full and its mean is close. A non-finite measurement empties the window."""
        t, theta_u = np.asarray(t, dtype=float).reshape(3), np.asarray(theta_u, dtype=float).reshape(3)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(theta_u))):
            self.reset()
            return False
        self._window.append((t, theta_u))
        while len(self._window) > self.iterations:
            self._window.popleft()
        mean_t = np.mean([w[0] for w in self._window], axis=0)
        mean_r = np.mean([w[1] for w in self._window], axis=0)
        close = float(np.linalg.norm(mean_t)) < self.distance and float(np.linalg.norm(mean_r)) < self.angle
        self.count = len(self._window) if close else 0
        return close and len(self._window) >= self.iterations

    def reset(self) -> None:
        self.count = 0
        self._window.clear()
