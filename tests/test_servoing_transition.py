"""The smooth transition h(t) (Sec. V-C, eq. 7) and the switching rule of eq. (8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.servoing import ArrivalTest, SwitchRule, mean_pixel_error, transition
from vmrt.servoing.transition import max_step


@pytest.mark.parametrize("h0,duration", [(0.2, 40), (0.5, 10), (0.05, 3)])
def test_h_ends_and_midpoint(h0, duration):
    assert transition(0, h0, duration) == pytest.approx(h0)
    assert transition(duration, h0, duration) == 1.0
    assert transition(duration + 7, h0, duration) == 1.0
    if duration % 2 == 0:
        assert transition(duration // 2, h0, duration) == pytest.approx((1 + h0) / 2)
    h = [transition(k, h0, duration) for k in range(duration + 5)]
    assert all(b >= a for a, b in zip(h, h[1:]))  # rises monotonically


@pytest.mark.parametrize("h0,duration", [(0.2, 40), (0.2, 5), (0.0001, 2), (0.9, 40)])
def test_h_has_no_jump_larger_than_the_derived_bound(h0, duration):
    h = np.array([transition(k, h0, duration) for k in range(duration + 3)])
    steps = np.abs(np.diff(h))
    bound = max_step(h0, duration)  # (1 - h0) pi / (2 duration)
    assert bound == pytest.approx((1 - h0) * math.pi / (2 * duration))
    assert steps.max() <= bound + 1e-12
    if duration >= 5:  # and it is nearly attained (the bound is the right one, not a loose one)
        assert steps.max() >= 0.9 * bound


def test_h0_one_turns_the_transition_off():
    assert all(transition(k, 1.0, 40) == 1.0 for k in range(50))


@pytest.mark.parametrize("h0,duration,k", [(0.0, 40, 0), (1.2, 40, 0), (0.2, 0, 0), (0.2, 2.5, 0), (0.2, 40, -1)])
def test_bad_transition_arguments_raise(h0, duration, k):
    with pytest.raises(VmrtError):
        transition(k, h0, duration)


def test_mean_pixel_error_is_eq8():
    a = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 5.0]])
    b = np.array([[3.0, 4.0], [10.0, 0.0], [0.0, 0.0]])
    assert mean_pixel_error(a, b) == pytest.approx((5.0 + 0.0 + 5.0) / 3)
    assert math.isnan(mean_pixel_error(np.zeros((0, 2)), np.zeros((0, 2))))
    with pytest.raises(VmrtError):
        mean_pixel_error(a, b[:2])


@pytest.mark.parametrize("k", [1, 3, 5])
def test_switch_fires_exactly_after_k_iterations_under_threshold(k):
    rule = SwitchRule(t_eps=18.0, k=k)
    fired = [rule.update(10.0) for _ in range(k)]
    assert fired == [False] * (k - 1) + [True]  # the K-th, never before


def test_switch_count_resets_when_epsilon_goes_back_over():
    rule = SwitchRule(t_eps=18.0, k=3)
    seq = [30, 17, 17, 18, 17, 17, float("nan"), 17, 17, 17.99]
    out = [(rule.update(e), rule.count) for e in seq]
    assert out == [(False, 0), (False, 1), (False, 2), (False, 0),  # 18 is not under 18
                   (False, 1), (False, 2), (False, 0),  # a bad frame (nan) resets too
                   (False, 1), (False, 2), (True, 3)]
    rule.reset()
    assert rule.count == 0 and not rule.update(1.0)


def test_switch_rule_rejects_bad_parameters():
    for kw in ({"t_eps": 0.0}, {"k": 0}, {"k": 2.5}):
        with pytest.raises(VmrtError):
            SwitchRule(**kw)


def _m(tx: float, ry: float = 0.0):
    return np.array([tx, 0.0, 0.0]), np.array([0.0, ry, 0.0])


def test_arrival_needs_the_window_mean_of_distance_and_angle():
    test = ArrivalTest(distance=0.02, angle=math.radians(1.0), iterations=3)
    assert [test.update(*_m(0.01)) for _ in range(3)] == [False, False, True]  # full window, close
    test.reset()
    seq = [_m(0.01), _m(0.01), _m(0.07)]  # mean 0.03: too far
    assert [test.update(*m) for m in seq] == [False, False, False] and test.count == 0
    test.reset()
    seq = [_m(0.01), _m(0.01, math.radians(3.5))]  # the mean rotation 1.75 deg: turned
    assert [test.update(*m) for m in seq] == [False, False]
    # a swaying camera: +-3 cm and +-1.5 deg about the key image, each sample out, the mean in
    test = ArrivalTest(distance=0.02, angle=math.radians(1.0), iterations=4)
    sway = [_m(0.03, math.radians(1.5)), _m(-0.03, math.radians(-1.5))] * 2
    assert [test.update(*m) for m in sway] == [False, False, False, True]
    assert not ArrivalTest().update(np.array([np.nan, 0, 0]), np.zeros(3))
    with pytest.raises(VmrtError):
        ArrivalTest(distance=-1.0)
