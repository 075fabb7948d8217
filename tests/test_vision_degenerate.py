"""Degenerate input never raises: too few, collinear or identical points give None / no matches."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt.vision import (
    Features,
    estimate_homography,
    estimate_with_constant_plane,
    match_features,
    relative_pose,
)
from vmrt.vision.matching import well_spread

K = np.array([[550.0, 0.0, 320.0], [0.0, 550.0, 240.0], [0.0, 0.0, 1.0]])


def _points(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "random":
        return rng.uniform([20, 20], [620, 460], (n, 2))
    if kind == "collinear":
        s = np.linspace(0.0, 1.0, n)[:, None]
        return np.hstack([40 + 550 * s, 60 + 350 * s])
    return np.tile([[123.0, 321.0]], (n, 1))  # identical


def _features(pts: np.ndarray, desc: np.ndarray) -> Features:
    return Features(pts.astype(np.float32).reshape(-1, 2), desc, "gftt_orb", (640, 480))


KINDS = ("random", "collinear", "identical")
COUNTS = (0, 3, 7, 9, 30)


@pytest.mark.parametrize("n", COUNTS)
@pytest.mark.parametrize("kind", KINDS)
def test_degenerate_input_never_raises(kind: str, n: int) -> None:
    rng = np.random.default_rng(n)
    pa = _points(kind, n, rng)
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    for j, pb in enumerate((pa + [6.0, -2.0], pa.copy(), np.tile([[300.0, 100.0]], (n, 1)))):
        flat = kind != "random" or j == 2  # collinear or identical in a or b
        fa, fb = _features(pa, desc), _features(pb, desc.copy())
        m = match_features(fa, fb)
        if flat and n >= 8:
            assert m.count == 0  # nothing can verify them
        for method, minimum in (("virtual_plane", 9), ("planar", 4)):
            est = estimate_homography(pa, pb, K, method=method, rng=0)
            if flat or n < minimum:
                assert est is None
            if flat or n <= 8:
                assert relative_pose(fa, fb, K, method=method) is None
        if flat or n <= 8:
            assert estimate_with_constant_plane(fa, fb, fb, K) is None


def test_mixed_degenerate_subset_never_raises() -> None:
    # two real points among many copies of a third: 3 distinct points, below any minimum
    rng = np.random.default_rng(7)
    pa = np.vstack([rng.uniform(0, 400, (2, 2)), np.tile([[50.0, 60.0]], (20, 1))])
    desc = rng.integers(0, 256, (len(pa), 32), dtype=np.uint8)
    fa, fb = _features(pa, desc), _features(pa + 4.0, desc.copy())
    assert match_features(fa, fb).count == 0
    assert estimate_homography(pa, pa + 4.0, K, rng=0) is None
    assert relative_pose(fa, fb, K) is None
    assert estimate_with_constant_plane(fa, fb, fb, K) is None


def test_well_spread() -> None:
    rng = np.random.default_rng(1)
    assert well_spread(rng.uniform(0, 100, (8, 2)), 8)
    assert not well_spread(rng.uniform(0, 100, (7, 2)), 8)
    assert not well_spread(_points("collinear", 50, rng), 4)
    assert not well_spread(_points("identical", 50, rng), 4)
    assert not well_spread(np.zeros((0, 2)), 4)
