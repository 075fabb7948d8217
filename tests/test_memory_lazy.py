"""The lazy shortcut of Algorithm 2 (``LocalizerParams.lazy``) decides as the full procedure.

With ``lazy=True`` the localizer computes homographies in decreasing order of matches and
stops at the second forward key image; docs/memory.md claims the decision is then the one
``lazy=False`` (every homography, as the paper) makes. Checked here on a memory of two
parallel branches (53 key images, junction-linked) in a seeded synthetic landmark world,
for random poses near the paths, with no target and with a target on either branch, so
that the same-branch rule (constant virtual plane) and the different-branch rule (path
to the target) both decide some of the queries.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from vmrt.memory import Localizer, LocalizerParams
from vmrt.memory.build import BuildParams, build_memory
from vmrt.memory.synthetic import LandmarkWorld, T_world_camera_at, teach_frames


@pytest.fixture(scope="module")
def world_memory():
    w = LandmarkWorld.corridor(seed=4, width=4.0, length=18.0, n=12000)
    frames = teach_frames(w, [(0, -0.6, 0), (14, -0.6, 0)], branch="A", step=0.1, seed=1)
    frames += teach_frames(w, [(0, 0.6, 0), (14, 0.6, 0)], branch="B", step=0.1, seed=2, t0=100.0)
    mem = build_memory(frames, BuildParams(keyframe_fraction=0.8, junction_min_matches=60))
    return w, mem


def _queries(w, mem, n: int, seed: int):
    """n (features, target) pairs: poses within 0.5 m of a branch, yaw +-0.2 rad; the
    target cycles through none, the end of branch A, the end of branch B."""
    rng = np.random.default_rng(seed)
    br = mem.branches()
    targets = (None, br["A"][-2], br["B"][-2])
    out = []
    for i in range(n):
        x, y, yaw = rng.uniform(0.0, 13.6), rng.choice([-0.6, 0.6]) + rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2)
        out.append((w.features(T_world_camera_at(x, y, yaw), rng=rng), targets[i % 3]))
    return out


@pytest.mark.parametrize("mode", ["exhaustive", "retrieval"])
def test_lazy_chooses_the_key_image_of_the_full_procedure(world_memory, mode):
    w, mem = world_memory
    assert len(mem) >= 50 and len(mem.branches()) == 2 and mem.junction_nodes()
    lazy = Localizer(mem, LocalizerParams(mode=mode, lazy=True))
    full = Localizer(mem, LocalizerParams(mode=mode, lazy=False), index=lazy.index if mode == "retrieval" else None)
    rules: Counter[str] = Counter()
    skipped = 0
    qs = _queries(w, mem, 30, seed=21 if mode == "exhaustive" else 22)
    for i, (f, target) in enumerate(qs):
        a = lazy.localize(features=f, target=target)
        b = full.localize(features=f, target=target)
        assert (a.key_id, a.rule, a.candidates) == (b.key_id, b.rule, b.candidates), (i, target, a.rule, b.rule)
        assert a.key_id is not None, (i, b.rule)
        rules[b.rule] += 1
        computed = {p.key_id for p in a.pairs if p.direction != 0}
        skipped += sum(1 for p in b.pairs if p.direction != 0 and p.key_id not in computed)
    # the comparison means something only if the shortcut skipped work and both of
    # Algorithm 2's two-candidate rules decided some of the queries
    assert skipped > 0
    assert rules["same_branch_closest"] > 0 and rules["different_branch_shortest_path"] > 0, rules


def test_fallback_compares_the_rest_of_the_memory_when_the_shortlist_misses(world_memory, monkeypatch):
    """Retrieval proposes only key images 10 m away (no match): without the fallback the
    answer is "not localized"; with it the rest of the memory is compared and the key image
    is the one the exhaustive procedure finds, at the same pose."""
    w, mem = world_memory
    br = mem.branches()
    f = w.features(T_world_camera_at(1.0, -0.6, 0.05), rng=np.random.default_rng(5))
    far = br["A"][-4:]  # the far end of the same branch
    exhaustive = Localizer(mem, LocalizerParams(mode="exhaustive")).localize(features=f)
    assert exhaustive.key_id is not None and exhaustive.key_id not in far
    answers = {}
    for fallback in (False, True):
        loc = Localizer(mem, LocalizerParams(fallback=fallback))
        monkeypatch.setattr(loc, "shortlist", lambda _f: list(far))
        answers[fallback] = loc.localize(features=f)
    assert answers[False].key_id is None and answers[False].rule == "not_localized"
    assert answers[True].key_id == exhaustive.key_id and answers[True].shortlist == list(far)
    assert len(answers[True].pairs) == len(mem)  # every key image was matched
