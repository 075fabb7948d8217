"""Algorithm 2 decision logic (lines 3, 11-29) over synthetic pair results D."""

from __future__ import annotations

import math

from vmrt.memory.localization import PairResult, classify_direction, select_key_image

BRANCH = {0: "a", 1: "a", 2: "a", 3: "b", 4: "b"}


def same(a, b):
    return BRANCH[a] == BRANCH[b]


def no_plane(a, b):
    raise AssertionError("constant plane must not be used here")


def test_not_localized_when_nothing_passes_mu():
    d = select_key_image([PairResult(0, 8, 1, 0.3), PairResult(1, 3)], mu=8, same_branch=same,
                         closest=no_plane, path_cost=None)
    assert not d.localized and d.rule == "not_localized" and d.candidates == ()


def test_forward_set_preferred_over_more_matches_backward():
    pairs = [PairResult(0, 200, -1, 0.1), PairResult(1, 40, +1, 0.5), PairResult(2, 10, -1, 0.2)]
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None)
    assert d.key_id == 1 and d.rule == "single_candidate" and d.direction_set == "forward"


def test_backward_set_when_no_forward():
    pairs = [PairResult(0, 50, -1, 0.4), PairResult(1, 90, -1, 0.3), PairResult(2, 70, -1, 0.2)]
    calls = []

    def closest(a, b):
        calls.append((a, b))
        return (0.9, 0.2)  # the second candidate (2) is closer

    d = select_key_image(pairs, mu=8, same_branch=same, closest=closest, path_cost=None)
    assert calls == [(1, 2)]  # the two with most matches, most first
    assert d.key_id == 2 and d.rule == "same_branch_closest" and d.direction_set == "backward"
    assert d.constant_plane_distances == {1: 0.9, 2: 0.2}


def test_same_branch_fallback_without_constant_plane():
    pairs = [PairResult(0, 50, 1, 0.4), PairResult(1, 90, 1, 0.3)]
    d = select_key_image(pairs, mu=8, same_branch=same, closest=lambda a, b: None, path_cost=None)
    assert d.key_id == 1 and d.rule == "same_branch_most_matches"


def test_different_branches_shorter_path_wins():
    pairs = [PairResult(1, 90, 1, 0.3), PairResult(3, 80, 1, 0.3), PairResult(4, 20, 1, 0.1)]
    costs = {1: 5.0, 3: 1.0}
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=costs.get)
    assert d.key_id == 3 and d.rule == "different_branch_shortest_path"
    assert d.path_costs == {1: 5.0, 3: 1.0}
    costs = {1: 0.5, 3: 1.0}  # another target: the other candidate
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=costs.get)
    assert d.key_id == 1
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane,
                         path_cost=lambda k: math.inf if k == 1 else 7.0)
    assert d.key_id == 3
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None)
    assert d.key_id == 1 and d.rule == "different_branch_most_matches"


def test_direction_classification():
    assert classify_direction([0.1, 0.0, 0.5]) == 1
    assert classify_direction([0.1, 0.0, -0.5]) == -1
    assert classify_direction([0.001, 0.0, -0.01], coincident_distance=0.05) == 1



def _two_key_memory():
    """Key images 0 and 1 of one branch, both behind the current image (1.3 m and 0.3 m),
    which shares 12 matches with each."""
    import numpy as np

    from vmrt.memory.graph import EdgeMeasurement, KeyImage, VisualMemory
    from vmrt.vision.synthetic import NAO_K, twelve_point_triplet

    f_cur, f_key0, f_key1, _ = twelve_point_triplet(np.random.default_rng(0), s=1.3)
    mem = VisualMemory("gftt_orb")
    mem.add_key_image(KeyImage(0, "a", 0, f_key0, NAO_K))
    mem.add_key_image(KeyImage(1, "a", 1, f_key1, NAO_K))
    mem.add_edge(0, 1, EdgeMeasurement(n_matches=12, theta_u_y=0.03))
    return mem, f_cur


def test_configured_mu_reaches_the_constant_plane_step():
    """Lines 21-23 use LocalizerParams.mu: 12 shared matches pass mu = 8, not mu = 15."""
    from vmrt.memory.localization import Localizer, LocalizerParams
    from vmrt.vision import match_features

    mem, f_cur = _two_key_memory()
    r = Localizer(mem, LocalizerParams(mu=8, mode="exhaustive")).localize(features=f_cur)
    assert r.rule == "same_branch_closest" and r.direction_set == "backward"
    assert r.candidates == (0, 1) and r.key_id == 1  # key image 1 is the closer one
    d = r.constant_plane_distances
    assert d[1] < d[0]
    matches = {k: match_features(f_cur, mem.key(k).features) for k in (0, 1)}
    pairs = r.pairs
    for mu, rule, key in ((8, "same_branch_closest", 1), (15, "same_branch_most_matches", 0)):
        loc = Localizer(mem, LocalizerParams(mu=mu, mode="exhaustive"))
        dist = loc.constant_plane_distances(f_cur, 0, 1, matches)
        assert (dist is None) == (mu == 15)
        assert loc.constant_plane_distances(f_cur, 0, 1) == dist  # matching again: the same
        # lines 11-29 over the same D, the constant-plane step with this localizer's mu
        dec = select_key_image(pairs, mu=8, same_branch=mem.same_branch,
                               closest=lambda a, b, loc=loc: loc.constant_plane_distances(f_cur, a, b, matches),
                               path_cost=None)
        assert (dec.rule, dec.key_id) == (rule, key)
    # and line 3 with the same mu: nothing has more than 12 matches
    assert not Localizer(mem, LocalizerParams(mu=12, mode="exhaustive")).localize(features=f_cur).localized


# -- beyond the paper: the acceptance test, the forward set's ratio, the chain walk -------------
def _p(k, n, direction, conf=0.9, dist=0.5):
    return PairResult(k, n, direction, dist, confidence=conf)


def test_unconfident_pairs_are_not_kept():
    pairs = [_p(0, 200, -1, conf=0.2), _p(1, 40, +1, conf=0.1)]
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None, min_confidence=0.5)
    assert not d.localized and d.rule == "not_localized"
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None)  # the paper: mu alone
    assert d.key_id == 1
    pairs[1] = _p(1, 40, +1, conf=0.6)
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None, min_confidence=0.5)
    assert d.key_id == 1 and d.rule == "single_candidate"


def test_a_weak_forward_candidate_does_not_beat_a_strong_backward_one():
    pairs = [_p(0, 200, -1), _p(1, 40, +1), _p(2, 150, -1)]
    # the paper: any forward key image first
    assert select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None).key_id == 1
    calls = []

    def closest(a, b):
        calls.append((a, b))
        return (0.3, 0.6)

    d = select_key_image(pairs, mu=8, same_branch=same, closest=closest, path_cost=None, forward_ratio=0.5)
    assert d.direction_set == "backward" and d.key_id == 0 and calls == [(0, 2)]
    # a forward key image with half the best's matches or more stays first
    pairs[1] = _p(1, 100, +1)
    d = select_key_image(pairs, mu=8, same_branch=same, closest=no_plane, path_cost=None, forward_ratio=0.5)
    assert d.key_id == 1 and d.direction_set == "forward"


def _walk_world(dists, directions, kept=None):
    """A chain 0 -> 1 -> 2 -> 3 -> 4 of one branch; dists: true constant-plane distance per key
    image; directions: t_pm per key image; kept: key images that pass the acceptance test."""
    kept = set(dists) if kept is None else kept
    pairs = {k: _p(k, 100 - 10 * abs(k - 3), directions[k], conf=0.9 if k in kept else 0.1) for k in dists}
    asked = []

    def pair_of(k):
        asked.append(k)
        return pairs[k]

    def toward(k, direction):
        nb = k - 1 if direction > 0 else k + 1
        return [nb] if nb in dists else []

    return list(pairs.values()), pair_of, toward, (lambda a, b: (dists[a], dists[b])), asked


def test_the_chain_walk_moves_to_closer_neighbours_of_the_same_direction():
    # the decided key image 3 is ahead; 2 and 1 are ahead too and closer, 0 is behind
    dists = {0: 0.4, 1: 0.3, 2: 0.6, 3: 0.9, 4: 1.2}
    dirs = {0: -1, 1: +1, 2: +1, 3: +1, 4: +1}
    pairs, pair_of, toward, closest, asked = _walk_world(dists, dirs)
    top = [p for p in pairs if p.key_id in (3, 4)]
    d = select_key_image(top, mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5,
                         walk_steps=3, toward=toward, pair_of=pair_of, backward_factor=0.5)
    assert d.key_id == 1 and d.rule == "chain_closer" and d.walked == (2, 1) and d.direction_set == "forward"
    assert asked == [2, 1, 0]  # 0 is behind and not closer by the factor 0.5: the walk stops at 1
    # without the walk: Algorithm 2's pick among the two candidates
    d = select_key_image(top, mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5)
    assert d.key_id == 3 and d.rule == "same_branch_closest"
    # at most walk_steps steps
    d = select_key_image(top, mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5,
                         walk_steps=1, toward=toward, pair_of=pair_of, backward_factor=0.5)
    assert d.key_id == 2 and d.walked == (2,)


def test_the_chain_walk_crosses_to_a_much_closer_backward_key_image_and_stops():
    dists = {0: 0.5, 1: 0.1, 2: 0.6, 3: 0.9, 4: 1.2}
    dirs = {0: -1, 1: -1, 2: +1, 3: +1, 4: +1}
    pairs, pair_of, toward, closest, _ = _walk_world(dists, dirs)
    top = [p for p in pairs if p.key_id in (3, 4)]
    d = select_key_image(top, mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5,
                         walk_steps=3, toward=toward, pair_of=pair_of, backward_factor=0.5)
    assert d.key_id == 1 and d.walked == (2, 1) and d.direction_set == "backward"
    # not closer by the factor: stays forward
    d = select_key_image(top, mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5,
                         walk_steps=3, toward=toward, pair_of=pair_of, backward_factor=0.1)
    assert d.key_id == 2 and d.direction_set == "forward"


def test_the_chain_walk_skips_neighbours_that_fail_the_acceptance_test():
    dists = {0: 0.4, 1: 0.3, 2: 0.6, 3: 0.9, 4: 1.2}
    dirs = {0: -1, 1: +1, 2: +1, 3: +1, 4: +1}
    pairs, pair_of, toward, closest, _ = _walk_world(dists, dirs, kept={1, 3, 4})
    top = [p for p in pairs if p.key_id in (3, 4)]
    d = select_key_image(top, mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5,
                         walk_steps=3, toward=toward, pair_of=pair_of, backward_factor=0.5)
    assert d.key_id == 3 and d.walked == ()  # 2 is not accepted: the walk does not pass it


# -- beyond the paper: the step ahead of the closest key image ---------------------------------
def test_a_key_image_behind_gives_way_to_its_forward_chain_successor():
    # the walk ends on 1, much closer and behind the camera; its successor 2 is ahead and kept
    dists = {0: 0.5, 1: 0.1, 2: 0.6, 3: 0.9, 4: 1.2}
    dirs = {0: -1, 1: -1, 2: +1, 3: +1, 4: +1}
    pairs, pair_of, toward, closest, _ = _walk_world(dists, dirs)
    top = [p for p in pairs if p.key_id in (3, 4)]
    kw = dict(mu=8, same_branch=same, closest=closest, path_cost=None, min_confidence=0.5, walk_steps=3,
              toward=toward, pair_of=pair_of, backward_factor=0.5)
    d = select_key_image(top, **kw, ahead_of_closest=True)
    assert d.key_id == 2 and d.rule == "ahead_of_closest" and d.direction_set == "forward"
    assert d.walked == (2, 1, 2)
    assert select_key_image(top, **kw).key_id == 1  # off (the paper's side): the closest, behind


def test_the_backward_set_steps_ahead_to_a_weak_forward_successor():
    # only backward key images pass the forward ratio; 2, just ahead of the robot, is weak but kept
    pairs = {0: _p(0, 60, -1), 1: _p(1, 200, -1), 2: _p(2, 40, +1), 3: _p(3, 30, +1)}

    def toward(k, direction):
        nb = k - 1 if direction > 0 else k + 1
        return [nb] if nb in pairs else []

    kw = dict(mu=8, same_branch=same, closest=lambda a, b: (0.2, 0.6), path_cost=None, min_confidence=0.5,
              forward_ratio=0.5, toward=toward, pair_of=pairs.__getitem__)
    d = select_key_image(list(pairs.values()), **kw)
    assert d.key_id == 1 and d.direction_set == "backward"
    d = select_key_image(list(pairs.values()), **kw, ahead_of_closest=True)
    assert d.key_id == 2 and d.rule == "ahead_of_closest" and d.walked == (2,) and d.candidates == (1, 0)


def test_no_step_ahead_to_a_successor_that_is_behind_or_not_kept():
    def toward(k, direction):
        return [k + 1] if direction < 0 and k + 1 in pairs else []

    for succ in (_p(2, 90, -1), _p(2, 90, +1, conf=0.1), PairResult(2, 5)):  # behind; unconfident; under mu
        pairs = {1: _p(1, 100, -1), 2: succ}
        d = select_key_image([pairs[1]], mu=8, same_branch=same, closest=no_plane, path_cost=None,
                             min_confidence=0.5, toward=toward, pair_of=pairs.__getitem__, ahead_of_closest=True)
        assert d.key_id == 1 and d.rule == "single_candidate" and d.walked == ()
    # a key image ahead (or coincident, counted forward) stays: no successor is asked for
    asked = []
    pairs = {1: _p(1, 100, +1), 2: _p(2, 90, +1)}
    d = select_key_image([pairs[1]], mu=8, same_branch=same, closest=no_plane, path_cost=None,
                         toward=lambda k, s: asked.append((k, s)) or [k + 1], pair_of=pairs.__getitem__,
                         ahead_of_closest=True)
    assert d.key_id == 1 and asked == []


def test_the_step_ahead_takes_the_best_matched_of_several_successors():
    pairs = {1: _p(1, 100, -1), 2: _p(2, 40, +1), 3: _p(3, 70, +1), 4: _p(4, 95, -1)}  # 1 -> 2, 3, 4 (a fork)
    d = select_key_image([pairs[1]], mu=8, same_branch=same, closest=no_plane, path_cost=None, min_confidence=0.5,
                         toward=lambda k, s: [2, 3, 4] if (k, s) == (1, -1) else [], pair_of=pairs.__getitem__,
                         ahead_of_closest=True)
    assert d.key_id == 3 and d.rule == "ahead_of_closest"


def test_the_paper_procedure_does_not_step_ahead():
    from vmrt.memory.localization import RULES, LocalizerParams

    assert "ahead_of_closest" in RULES
    assert LocalizerParams().ahead_of_closest and not LocalizerParams.paper().ahead_of_closest


def _seen_from(c_b, theta):
    """t_a_b of a key camera rotated by theta about the vertical (R_a_b = R_y(theta)) when the
    current camera's centre is at c_b in the key camera's frame: t_a_b = -R_a_b c_b."""
    c, s = math.cos(theta), math.sin(theta)
    x, z = c_b
    return (-(c * x + s * z), 0.0, -(-s * x + c * z))


def test_a_key_image_in_front_of_the_camera_can_be_passed():
    from vmrt.memory.localization import has_passed

    th = math.radians(-30)  # the robot turned 30 degrees towards the path, half a metre to its left
    t = _seen_from((-0.5, 0.1), th)  # and 0.1 past the key image along its optical axis
    assert t[2] > 0 and classify_direction(t) == 1  # in front of the camera
    p = PairResult(1, 90, 1, math.hypot(t[0], t[2]), t_a_b=t, theta_u_y=th)
    assert has_passed(p) and has_passed(p, 0.05) and not has_passed(p, 0.15)
    ahead = PairResult(2, 90, 1, 0.5, t_a_b=_seen_from((-0.5, -0.2), th), theta_u_y=th)
    assert not has_passed(ahead)
    assert not has_passed(PairResult(3, 90, 1, 0.5, t_a_b=(0.0, 0.0, 0.5), theta_u_y=0.0))  # straight ahead
    assert has_passed(PairResult(3, 90, -1, 0.3, t_a_b=(0.0, 0.0, -0.3), theta_u_y=0.0))  # straight behind
    assert not has_passed(PairResult(3, 5))  # no decomposition


def test_the_step_ahead_leaves_key_images_the_robot_has_passed():
    th = math.radians(-30)

    def key(k, along):  # key image k, the robot `along` past it (< 0: before it), 0.5 m to its left
        t = _seen_from((-0.5, along), th)
        return PairResult(k, 100 - k, 1, math.hypot(t[0], t[2]), t_a_b=t, theta_u_y=th, confidence=0.9)

    pairs = {1: key(1, 0.4), 2: key(2, 0.1), 3: key(3, -0.2), 4: key(4, -0.5)}
    kw = dict(mu=8, same_branch=same, closest=no_plane, path_cost=None, min_confidence=0.5,
              toward=lambda k, s: [k + 1] if s < 0 and k + 1 in pairs else [], pair_of=pairs.__getitem__,
              ahead_of_closest=True)
    d = select_key_image([pairs[1]], **kw)
    assert d.key_id == 1  # in front of the camera: t_z alone keeps it
    d = select_key_image([pairs[1]], **kw, passed_margin=0.02)
    assert d.key_id == 3 and d.rule == "ahead_of_closest" and d.walked == (2, 3)  # 1 and 2 passed, 3 not
    d = select_key_image([pairs[1]], **kw, passed_margin=0.45)  # passed by more than 0.45: none
    assert d.key_id == 1 and d.walked == ()
