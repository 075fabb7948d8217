"""Degenerate correspondences in a key-image comparison give a result, never an exception."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt.memory.localization import compare_features
from vmrt.vision import Features

K = np.array([[550.0, 0.0, 320.0], [0.0, 550.0, 240.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("kind", ["collinear", "identical", "few"])
def test_compare_features_degenerate(kind: str) -> None:
    rng = np.random.default_rng(3)
    n = 5 if kind == "few" else 40
    if kind == "collinear":
        s = np.linspace(0.0, 1.0, n)[:, None]
        pts = np.hstack([30 + 500 * s, 50 + 300 * s])
    elif kind == "identical":
        pts = np.tile([[200.0, 100.0]], (n, 1))
    else:
        pts = rng.uniform(0, 400, (n, 2))
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    fa = Features(pts.astype(np.float32), desc, "gftt_orb", (640, 480))
    fb = Features((pts + 3.0).astype(np.float32), desc.copy(), "gftt_orb", (640, 480))
    for method in ("virtual_plane", "planar"):
        p = compare_features(fa, fb, K, key_id=4, method=method)
        assert p.key_id == 4
        assert p.direction == 0 and p.t_a_b is None  # no homography for this pair
        assert p.n_matches <= 8  # nothing verifiable beyond the paper's mu
