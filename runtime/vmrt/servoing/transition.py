"""The smooth transition function h(t) of Sec. V-C (the gain schedule of eq. 7).

``t`` counts servo iterations since the current subtask (key image) started, so
``t - t0 = k`` and ``tf - t0 = duration``: h rises from ``h0`` at the switch to 1 after
``duration`` iterations and stays there. ``h0 = 1`` turns the transition off.
"""

from __future__ import annotations

import math

from vmrt.errors import VmrtError

H0 = 0.2  # h0, the paper's minimum of h (Sec. VI-B)
DURATION = 40  # tf - t0 in servo iterations (Sec. VI-B)


def check_transition(h0: float, duration: int) -> None:
    """Raise VmrtError unless 0 < h0 <= 1 and duration >= 1."""
    if not (0.0 < h0 <= 1.0):
        raise VmrtError(f"servoing transition: h0 must be in (0, 1], got {h0}")
    if int(duration) != duration or duration < 1:
        raise VmrtError(f"servoing transition: duration must be an integer >= 1 iteration, got {duration}")


def transition(k: int, h0: float = H0, duration: int = DURATION) -> float:
    """h(t) at iteration ``k = t - t0`` of the subtask (k = 0 at the switch).

    h = h0 + (1 - h0) (1 - cos(pi k / duration)) / 2 for 0 <= k <= duration, 1 after
    (Sec. V-C, the transition function of eq. 7).
    """
    check_transition(h0, duration)
    if k < 0:
        raise VmrtError(f"servoing transition: iteration k must be >= 0, got {k}")
    if k >= duration:
        return 1.0
    return h0 + 0.5 * (1.0 - h0) * (1.0 - math.cos(math.pi * k / duration))  # h(t), Sec. V-C


def max_step(h0: float = H0, duration: int = DURATION) -> float:
    """The largest change of h between two consecutive iterations: (1 - h0) pi / (2 duration).

    |h(k+1) - h(k)| = (1 - h0)/2 |cos(a) - cos(a + pi/duration)| <= (1 - h0)/2 * pi/duration,
    since |d cos / da| <= 1 (mean value theorem).
    """
    check_transition(h0, duration)
    return (1.0 - h0) * math.pi / (2.0 * duration)
