"""Benchmark of the vision core per 640 x 480 image pair: time and accuracy, against OpenCV.

Run:  python tools/bench_vision.py            (about a minute)
      python tools/bench_vision.py --quick    (fewer pairs and repeats, ~15 s)
      python tools/bench_vision.py --sim      (also rendered simulator pairs)

The headline, ``compare``, is one key-image comparison exactly as Algorithm 2 runs it per
key image (``vmrt.memory.localization.compare_features``, what ``Localizer.compare``
calls): descriptor matching against the key image's cached features (ratio test,
cross-check), the fundamental-matrix verification, the homography and its decomposition,
from features of the current image already extracted. Its steps are also timed one by
one (match, verify, estimate, decompose), as is ``relative_pose`` (``pose``: the servo
loop's measure, one robust stage) and the extraction of one image (``detect``). Accuracy
is the rotation and translation direction error of the comparison's decomposition
against ground truth, and whether the sign of t_z (Algorithm 2's direction) is right.

Baseline, in the same run, on the same features: the same steps written with OpenCV as
a textbook would (``BFMatcher.knnMatch`` with the ratio test and a cross-check,
``findFundamentalMat`` MAGSAC, ``findHomography`` MAGSAC, ``decomposeHomographyMat``
filtered by visible reference points, the plane facing the camera). Comparisons and
baseline take turns in every repeat (alternating order), so they see the same load;
``vs_baseline`` is the median over pairs of the paired ratio of the default comparison
(gftt_orb + virtual_plane) to the baseline's time.

Image pairs: seeded synthetic two-layer scenes (a textured box 1.2-1.8 m ahead of a
textured wall 4-5 m away: non-planar), rendered by exact per-plane warps from known poses
(forward/backward steps of 10-30 cm, sideways 0-10 cm, turns up to 8 deg), plus the
Middlebury motorcycle pair from scikit-image (real, pure sideways translation) when
scikit-image is installed. With ``--sim`` it also renders pairs in the three simulator
worlds (vmrt_sim, kinematic ``render_at``: steps of 10-40 cm, turns up to 8.6 deg, 0-10 cm
sideways) and reports ``relative_pose`` accuracy there for a few settings (about 30 s
more). Prints tables, then as the very last line a JSON object of headline figures.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import time

import cv2
import numpy as np

from vmrt.memory.localization import compare_features
from vmrt.transforms import invert_T, rot_xyz
from vmrt.vision import decompose_homography, estimate_homography, make_extractor, relative_pose
from vmrt.vision.matching import candidate_matches, verify_epipolar
from vmrt.vision.synthetic import NAO_K, pose_errors_deg, textured_image, warp

METHODS = ("gftt_orb", "gftt_sift", "orb")
ESTIMATORS = ("virtual_plane", "planar")
BASELINE = "opencv"
DEFAULT = ("gftt_orb", "virtual_plane")
TARGET_MS = 3.0  # one comparison of the default choice, median
KEY_ID = 0  # compare_features seeds OpenCV's sampler from the key id


def two_layer_pair(seed: int, K: np.ndarray = NAO_K):
    """(img_a, img_b, R_a_b, t_a_b, K): a box in front of a wall, two known poses."""
    rng = np.random.default_rng(seed)
    w, h = 640, 480
    wall, box = textured_image(rng), textured_image(rng)
    tz = rng.choice([-1.0, 1.0]) * rng.uniform(0.10, 0.30)
    t_a_b = np.array([rng.uniform(-0.10, 0.10), rng.uniform(-0.02, 0.02), tz])
    R_a_b = rot_xyz(
        rng.uniform(-0.01, 0.01), np.radians(rng.uniform(-8, 8)), rng.uniform(-0.01, 0.01)
    )
    R_b_a, t_b_a = R_a_b.T, -R_a_b.T @ t_a_b
    Kinv = np.linalg.inv(K)

    def H_b_a(n_a, d_a):
        return K @ (R_b_a + np.outer(t_b_a, n_a) / d_a) @ Kinv

    n_wall = np.array([rng.uniform(-0.2, 0.2), 0.0, 1.0])
    n_wall /= np.linalg.norm(n_wall)
    n_box = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2), 1.0])
    n_box /= np.linalg.norm(n_box)
    H_wall, H_box = H_b_a(n_wall, rng.uniform(4.0, 5.0)), H_b_a(n_box, rng.uniform(1.2, 1.8))
    mask_a = np.zeros((h, w), np.uint8)
    x0, y0 = rng.integers(80, 260), rng.integers(60, 180)
    mask_a[y0 : y0 + rng.integers(180, 280), x0 : x0 + rng.integers(200, 320)] = 255
    img_a = np.where(mask_a > 0, box, wall).astype(np.uint8)
    img_b = warp(wall, H_wall)
    box_b = warp(box, H_box)
    mask_b = cv2.warpPerspective(mask_a, H_box, (w, h), flags=cv2.INTER_NEAREST) > 0
    img_b[mask_b] = box_b[mask_b]
    return img_a, img_b, R_a_b, t_a_b, K


def motorcycle_pair():
    """Middlebury motorcycle, centre-cropped to 640 x 480, right image in the left's K."""
    try:
        from skimage import data
    except ImportError:
        return None
    left, right, _ = data.stereo_motorcycle()
    f, cx, cy, dcx = 994.978, 311.193, 254.877, 31.086
    x0, y0 = (741 - 640) // 2, (500 - 480) // 2
    a = cv2.cvtColor(left[y0 : y0 + 480, x0 : x0 + 640], cv2.COLOR_RGB2GRAY)
    # shift the right image by dcx so that both images share one K
    M = np.float32([[1, 0, -dcx], [0, 1, 0]])
    rs = cv2.warpAffine(right, M, (741, 500), flags=cv2.INTER_LINEAR)
    b = cv2.cvtColor(rs[y0 : y0 + 480, x0 : x0 + 640], cv2.COLOR_RGB2GRAY)
    K = np.array([[f, 0, cx - x0], [0, f, cy - y0], [0, 0, 1.0]])
    return a, b, np.eye(3), np.array([1.0, 0.0, 0.0]), K


def sim_pairs(per_world: int):
    """Rendered (img_a, img_b, R_a_b, t_a_b, K) in the simulator worlds, or [] without it."""
    try:
        from vmrt_sim.core import Simulation
        from vmrt_sim.worlds import build_world
    except Exception:  # the simulator or its rendering is not available
        return []
    out = []
    for name in ("corridor", "open_room", "cluttered_room"):
        world = build_world(name, seed=0)
        with Simulation(world, mode="kinematic", seed=0) as sim:
            K = sim.camera_intrinsics()
            rng = np.random.default_rng(0)
            for _ in range(per_world):
                x, y, yaw = world.sample_free_pose(rng, clearance=0.8)
                img_a, T_w_a = sim.render_at(x, y, yaw)
                step = rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.4)
                dyaw, lat = rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1)
                xb = x + step * np.cos(yaw) - lat * np.sin(yaw)
                yb = y + step * np.sin(yaw) + lat * np.cos(yaw)
                img_b, T_w_b = sim.render_at(xb, yb, yaw + dyaw)
                T_a_b = invert_T(T_w_a) @ T_w_b
                out.append((img_a, img_b, T_a_b[:3, :3], T_a_b[:3, 3], K))
    return out


def sim_accuracy(pairs) -> list[dict]:
    from vmrt.vision import GroundMotionPrior

    settings = [
        ("gftt_orb 300 (default)", make_extractor(), None),
        ("gftt_orb 300 + ground prior", make_extractor(), GroundMotionPrior()),
        ("gftt_orb 600", make_extractor(max_features=600), None),
        ("gftt_orb 1000", make_extractor(max_features=1000), None),
    ]
    rows = []
    for label, ex, prior in settings:
        rot, dirn, sign, fails, ms = [], [], 0, 0, []
        for img_a, img_b, R, t, K in pairs:
            fa, fb = ex.extract(img_a), ex.extract(img_b)
            t0 = time.perf_counter()
            rp = relative_pose(fa, fb, K, motion_prior=prior)
            ms.append((time.perf_counter() - t0) * 1e3)
            if rp is None:
                fails += 1
                continue
            r_err, d_err = pose_errors_deg(rp.R_a_b, rp.t_a_b, R, t)
            rot.append(r_err)
            dirn.append(d_err)
            sign += rp.key_image_ahead == (t[2] > 0)
        rows.append(
            dict(
                setting=label,
                rot_med=float(np.median(rot)),
                rot_p90=float(np.percentile(rot, 90)),
                dir_med=float(np.median(dirn)),
                dir_p90=float(np.percentile(dirn, 90)),
                sign_ok=f"{sign}/{len(pairs) - fails}",
                failures=fails,
                compare_ms=float(np.median(ms)),
            )
        )
    return rows


# ----------------------------------------------------------------------------- the baseline


def opencv_compare(fa, fb, K, ratio: float = 0.8):
    """The comparison's steps in plain OpenCV: (R_a_b, t_a_b / d, verified matches) or None."""
    norm = cv2.NORM_HAMMING if fa.descriptors.dtype == np.uint8 else cv2.NORM_L2
    bf = cv2.BFMatcher(norm)
    knn = bf.knnMatch(fa.descriptors, fb.descriptors, k=2)
    back = {m.queryIdx: m.trainIdx for m in bf.match(fb.descriptors, fa.descriptors)}
    good = [
        p[0]
        for p in knn
        if len(p) == 2 and p[0].distance < ratio * p[1].distance and back.get(p[0].trainIdx) == p[0].queryIdx
    ]
    if len(good) < 8:
        return None
    pa = np.float64([fa.keypoints[m.queryIdx] for m in good])
    pb = np.float64([fb.keypoints[m.trainIdx] for m in good])
    F, mask = cv2.findFundamentalMat(pb, pa, cv2.USAC_MAGSAC, 1.5, 0.999, 1000)
    if F is None or mask is None:
        return None
    keep = mask.ravel() > 0
    pa, pb = pa[keep], pb[keep]
    if len(pa) <= 8:  # Algorithm 2: more than mu = 8 matches
        return None
    H, hmask = cv2.findHomography(pb, pa, cv2.USAC_MAGSAC, 2.0, maxIters=2000, confidence=0.999)
    if H is None:
        return None
    # p_a ~ H p_b: OpenCV's camera 1 is b, camera 2 is a (X_a = R X_b + t)
    _, Rs, ts, ns = cv2.decomposeHomographyMat(H, K)
    inl = hmask.ravel() > 0
    Kinv = np.linalg.inv(K)  # the visibility test takes normalized (rectified) points
    nb = (pb[inl] @ Kinv[:2, :2].T + Kinv[:2, 2]).astype(np.float32).reshape(-1, 1, 2)
    na = (pa[inl] @ Kinv[:2, :2].T + Kinv[:2, 2]).astype(np.float32).reshape(-1, 1, 2)
    ok = cv2.filterHomographyDecompByVisibleRefpoints(Rs, ns, nb, na)
    idx = range(len(Rs)) if ok is None else ok.ravel().tolist()
    best = max(idx, key=lambda i: float(ns[i][2, 0]))  # the plane facing the camera
    return Rs[best], ts[best].ravel(), len(pa)


# ----------------------------------------------------------------------------- timing


def timed(fn, repeats: int):
    """(result, median wall-clock ms over repeats) after one warm-up call."""
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return out, statistics.median(ts)


def timed_in_turns(fns: dict, repeats: int) -> tuple[dict, dict, dict]:
    """Like ``timed`` for several functions taking turns in every repeat (the order rotates),
    so they share the machine's load: (results, median ms, fastest ms) per name."""
    out = {k: fn() for k, fn in fns.items()}
    ts: dict = {k: [] for k in fns}
    names = list(fns)
    for r in range(repeats):
        for k in names[r % len(names) :] + names[: r % len(names)]:
            t0 = time.perf_counter()
            fns[k]()
            ts[k].append((time.perf_counter() - t0) * 1e3)
    return out, {k: statistics.median(v) for k, v in ts.items()}, {k: min(v) for k, v in ts.items()}


def _accuracy(R, t, R_true, t_true):
    """(rotation error, direction error, t_z sign right) with the sign None where the true
    motion has no clear forward component (|t_z| < 0.2 ||t||: the sideways motorcycle pair)."""
    r_err, d_err = pose_errors_deg(R, t, R_true, t_true)
    if abs(t_true[2]) < 0.2 * np.linalg.norm(t_true):
        return r_err, d_err, None
    return r_err, d_err, bool((t[2] > 0) == (t_true[2] > 0))


def _decomposed(m, K, estimator):
    """The comparison's estimate + decomposition of verified matches m (its seeding)."""
    e = estimate_homography(m.pts_a, m.pts_b, K, method=estimator, rng=np.random.default_rng(KEY_ID))
    if e is None and estimator != "planar":
        e = estimate_homography(m.pts_a, m.pts_b, K, method="planar")
    return e


def measure(pairs, repeats: int) -> list[dict]:
    """One row per (method, estimator) and per method for the OpenCV baseline."""
    rows = []
    for method in METHODS:
        ex = make_extractor(method)
        acc: dict = {e: {"t": {}, "rot": [], "dir": [], "sign": [], "n": [], "fail": 0}
                     for e in (*ESTIMATORS, BASELINE)}
        ratios = []
        for img_a, img_b, R, t, K in pairs:
            fb = ex.extract(img_b)  # the key image: extracted once, cached
            fa, t_det = timed(functools.partial(ex.extract, img_a), repeats)
            cand, t_match = timed(functools.partial(candidate_matches, fa, fb), repeats)
            ver, t_ver = timed(functools.partial(verify_epipolar, cand), repeats)
            compares = {
                e: functools.partial(compare_features, fa, fb, K, key_id=KEY_ID, method=e, matches=None)
                for e in ESTIMATORS
            }
            compares[BASELINE] = functools.partial(opencv_compare, fa, fb, K)
            res, t_cmp, t_best = timed_in_turns(compares, repeats)
            if t_cmp[BASELINE] > 0:
                ratios.append(t_cmp[DEFAULT[1]] / t_cmp[BASELINE])
            for e in ESTIMATORS:
                a = acc[e]
                est, t_est = timed(functools.partial(_decomposed, ver, K, e), repeats)
                t_dec, dec = float("nan"), None
                if est is not None:
                    inl = est.inliers
                    dec, t_dec = timed(
                        functools.partial(
                            decompose_homography, est.H_a_b, K, pts_a=ver.pts_a[inl], pts_b=ver.pts_b[inl]
                        ),
                        repeats,
                    )
                _, t_pose = timed(functools.partial(relative_pose, fa, fb, K, method=e), repeats)
                for k, v in (("detect", t_det), ("match", t_match), ("verify", t_ver), ("estimate", t_est),
                             ("decompose", t_dec), ("compare", t_cmp[e]), ("best", t_best[e]), ("pose", t_pose)):
                    a["t"].setdefault(k, []).append(v)
                # the comparison of these verified matches: what the timed steps computed
                pr = compare_features(fa, fb, K, key_id=KEY_ID, method=e, matches=ver)
                if dec is None or pr.direction == 0:
                    a["fail"] += 1
                    continue
                assert np.allclose(dec.t_a_b, pr.t_a_b, atol=1e-12), "the timed steps must be the comparison's"
                r_err, d_err, sign = _accuracy(dec.R_a_b, dec.t_a_b, R, t)
                a["rot"].append(r_err)
                a["dir"].append(d_err)
                a["sign"].append(sign)
                a["n"].append(pr.n_matches)
            b = acc[BASELINE]
            b["t"].setdefault("compare", []).append(t_cmp[BASELINE])
            b["t"].setdefault("best", []).append(t_best[BASELINE])
            if res[BASELINE] is None:
                b["fail"] += 1
            else:
                R_cv, t_cv, n_cv = res[BASELINE]
                r_err, d_err, sign = _accuracy(R_cv, t_cv, R, t)
                b["rot"].append(r_err)
                b["dir"].append(d_err)
                b["sign"].append(sign)
                b["n"].append(n_cv)
        for e, a in acc.items():
            med = {k: statistics.median(v) for k, v in a["t"].items()}
            rows.append(
                dict(
                    method=method,
                    estimator=e,
                    **{f"{k}_ms": v for k, v in med.items()},
                    compare_p90_ms=float(np.percentile(a["t"]["compare"], 90)),
                    matches=statistics.median(a["n"]) if a["n"] else 0,
                    rot_med_deg=statistics.median(a["rot"]) if a["rot"] else float("nan"),
                    rot_max_deg=max(a["rot"]) if a["rot"] else float("nan"),
                    dir_med_deg=statistics.median(a["dir"]) if a["dir"] else float("nan"),
                    dir_max_deg=max(a["dir"]) if a["dir"] else float("nan"),
                    sign_ok=f"{sum(x is True for x in a['sign'])}/{sum(x is not None for x in a['sign'])}",
                    failures=a["fail"],
                    vs_baseline=statistics.median(ratios) if e == DEFAULT[1] and ratios else None,
                )
            )
    return rows


def _f(x: float | None, width: int, prec: int = 2) -> str:
    return f"{'-':>{width}}" if x is None or x != x else f"{x:{width}.{prec}f}"


def print_table(rows, n_pairs: int, repeats: int) -> None:
    print(
        f"{n_pairs} image pairs of 640 x 480, {repeats} repeats, times in ms (median over repeats and"
        " pairs; best = fastest repeat, median over pairs: the unloaded cost). compare = Algorithm 2's"
        " per-key-image comparison (match + verify + estimate + decompose); pose = relative_pose"
    )
    head = (
        f"{'method':10} {'estimator':14} {'detect':>7} {'match':>6} {'verify':>6} {'estim':>6} {'decomp':>6}"
        f" {'compare':>8} {'p90':>6} {'best':>5} {'pose':>6} {'matches':>7} {'rot med/max (deg)':>18}"
        f" {'dir med/max (deg)':>18} {'t_z ok':>6} {'fail':>4}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['method']:10} {r['estimator']:14} {_f(r.get('detect_ms'), 7)} {_f(r.get('match_ms'), 6)}"
            f" {_f(r.get('verify_ms'), 6)} {_f(r.get('estimate_ms'), 6)} {_f(r.get('decompose_ms'), 6)}"
            f" {_f(r['compare_ms'], 8)} {_f(r['compare_p90_ms'], 6)} {_f(r['best_ms'], 5)}"
            f" {_f(r.get('pose_ms'), 6)} {r['matches']:7.0f}"
            f" {r['rot_med_deg']:8.3f}/{r['rot_max_deg']:<9.3f} {r['dir_med_deg']:8.2f}/{r['dir_max_deg']:<9.2f}"
            f" {r['sign_ok']:>6} {r['failures']:4d}"
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 synthetic pairs, 3 repeats (~15 s)")
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--sim", action="store_true", help="also measure on rendered sim pairs")
    args = ap.parse_args(argv)
    n_pairs = args.pairs or (3 if args.quick else 10)
    repeats = args.repeats or (3 if args.quick else 15)
    cv2.setRNGSeed(0)

    pairs = [two_layer_pair(100 + i) for i in range(n_pairs)]
    moto = motorcycle_pair()
    if moto is not None:
        pairs.append(moto)
    rows = measure(pairs, repeats)
    print_table(rows, len(pairs), repeats)
    default = next(r for r in rows if (r["method"], r["estimator"]) == DEFAULT)
    base = next(r for r in rows if (r["method"], r["estimator"]) == (DEFAULT[0], BASELINE))
    print(
        f"default {DEFAULT[0]} + {DEFAULT[1]}: {default['compare_ms']:.2f} ms per key-image comparison"
        f" (target <= {TARGET_MS} ms), OpenCV baseline {base['compare_ms']:.2f} ms, ratio"
        f" {default['vs_baseline']:.2f} (median of paired ratios); load average {_load()}"
    )
    sim_rows = []
    if args.sim:
        spairs = sim_pairs(4 if args.quick else 20)
        sim_rows = sim_accuracy(spairs) if spairs else []
        if sim_rows:
            print(f"simulator worlds: {len(spairs)} rendered pairs, relative_pose (accuracy, deg; time ms)")
            print(
                f"{'setting':28} {'rot med':>8} {'rot p90':>8} {'dir med':>8} {'dir p90':>8}"
                f" {'t_z sign':>9} {'fail':>4} {'ms':>6}"
            )
            for r in sim_rows:
                print(
                    f"{r['setting']:28} {r['rot_med']:8.3f} {r['rot_p90']:8.3f}"
                    f" {r['dir_med']:8.2f} {r['dir_p90']:8.2f} {r['sign_ok']:>9}"
                    f" {r['failures']:4d} {r['compare_ms']:6.2f}"
                )
        else:
            print("simulator worlds: vmrt_sim not available, skipped")
    summary_sim = {}
    if sim_rows:
        d = sim_rows[0]
        summary_sim = {
            "sim_rot_med_deg": round(d["rot_med"], 3),
            "sim_dir_med_deg": round(d["dir_med"], 2),
            "sim_dir_p90_deg": round(d["dir_p90"], 2),
        }
    load = _load()
    print(
        json.dumps(
            {
                "median_compare_ms": round(default["compare_ms"], 3),
                "best_compare_ms": round(default["best_ms"], 3),
                "baseline_compare_ms": round(base["compare_ms"], 3),
                "vs_baseline": round(default["vs_baseline"], 4),
                "target_ms": TARGET_MS,
                "meets_target": default["compare_ms"] <= TARGET_MS,
                "load_average": float(load) if load != "?" else None,
                "default_rot_max_deg": round(default["rot_max_deg"], 3),
                "default_dir_max_deg": round(default["dir_max_deg"], 3),
                "baseline_rot_max_deg": round(base["rot_max_deg"], 3),
                "baseline_dir_max_deg": round(base["dir_max_deg"], 3),
                "detect_ms": round(default["detect_ms"], 3),
                "match_ms": round(default["match_ms"], 3),
                "verify_ms": round(default["verify_ms"], 3),
                "estimate_ms": round(default["estimate_ms"], 3),
                "decompose_ms": round(default["decompose_ms"], 3),
                "pose_ms": round(default["pose_ms"], 3),
                "quick": bool(args.quick),
                **summary_sim,
            }
        )
    )
    return 0


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "?"


if __name__ == "__main__":
    sys.exit(main())
