"""Benchmark of the vision core per 640 x 480 image pair: time and accuracy.

Run:  python tools/bench_vision.py            (about a minute)
      python tools/bench_vision.py --quick    (fewer pairs and repeats)
      python tools/bench_vision.py --sim      (also rendered simulator pairs)

For every extractor (gftt_orb, gftt_sift, orb) and estimator (virtual_plane, planar) it
times, per pair of images: detection + description of one image, matching the current
features against the key image's cached features, homography estimation + decomposition,
and one whole key-image comparison (``relative_pose``: cached key features, current
features already extracted, through the decomposition). Accuracy is the rotation error
and translation direction error against ground truth.

Image pairs: seeded synthetic two-layer scenes (a textured box 1.2-1.8 m ahead of a
textured wall 4-5 m away: non-planar), rendered by exact per-plane warps from known poses
(forward/backward steps of 10-30 cm, sideways 0-10 cm, turns up to 8 deg), plus the
Middlebury motorcycle pair from scikit-image (real, pure sideways translation) when
scikit-image is installed. With ``--sim`` it also renders pairs in the three simulator
worlds (vmrt_sim, kinematic ``render_at``: steps of 10-40 cm, turns up to 8.6 deg, 0-10 cm
sideways) and reports accuracy there for a few settings (about 30 s more). Prints tables,
then as the very last line a JSON object of headline figures (the default choice's median
comparison time; the target is 3 ms).
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import sys
import time

import cv2
import numpy as np

from vmrt.transforms import rot_xyz
from vmrt.vision import decompose_homography, estimate_homography, make_extractor, relative_pose
from vmrt.vision.matching import candidate_matches
from vmrt.vision.synthetic import NAO_K, pose_errors_deg, textured_image, warp

METHODS = ("gftt_orb", "gftt_sift", "orb")
ESTIMATORS = ("virtual_plane", "planar")
DEFAULT = ("gftt_orb", "virtual_plane")
TARGET_MS = 3.0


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
        sim = Simulation(name, mode="kinematic", camera_hz=10, seed=0)
        K = sim.camera_intrinsics()
        world = build_world(name)
        rng = np.random.default_rng(0)
        for _ in range(per_world):
            x, y, yaw = world.sample_free_pose(rng, clearance=0.8)
            img_a, T_w_a = sim.render_at(x, y, yaw)
            step = rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.4)
            dyaw, lat = rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1)
            xb = x + step * np.cos(yaw) - lat * np.sin(yaw)
            yb = y + step * np.sin(yaw) + lat * np.cos(yaw)
            img_b, T_w_b = sim.render_at(xb, yb, yaw + dyaw)
            T_a_b = np.linalg.inv(T_w_a) @ T_w_b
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


def timed(fn, repeats: int, best: list | None = None):
    """(result, median wall-clock ms); appends the fastest repeat to ``best`` if given."""
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    if best is not None:
        best.append(min(ts))
    return out, statistics.median(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--sim", action="store_true", help="also measure on rendered sim pairs")
    args = ap.parse_args(argv)
    n_pairs = args.pairs or (4 if args.quick else 10)
    repeats = args.repeats or (5 if args.quick else 15)
    cv2.setRNGSeed(0)

    pairs = [two_layer_pair(100 + i) for i in range(n_pairs)]
    moto = motorcycle_pair()
    if moto is not None:
        pairs.append(moto)

    rows = []
    for method in METHODS:
        ex = make_extractor(method)
        for estimator in ESTIMATORS:
            det, mat, est_t, cmp_t, rot_e, dir_e, n_m, fails = [], [], [], [], [], [], [], 0
            cmp_best: list[float] = []
            for img_a, img_b, R, t, K in pairs:
                fb = ex.extract(img_b)  # the key image: extracted once, cached
                fa, t_det = timed(functools.partial(ex.extract, img_a), repeats)
                m, t_mat = timed(functools.partial(candidate_matches, fa, fb), repeats)

                def est_dec(m=m, K=K, estimator=estimator):
                    e = estimate_homography(m.pts_a, m.pts_b, K, method=estimator)
                    if e is None:
                        return None
                    return decompose_homography(
                        e.H_a_b, K, pts_a=m.pts_a[e.inliers], pts_b=m.pts_b[e.inliers]
                    )

                _, t_est = timed(est_dec, repeats)
                compare = functools.partial(relative_pose, fa, fb, K, method=estimator)
                rp, t_cmp = timed(compare, repeats, cmp_best)
                det.append(t_det)
                mat.append(t_mat)
                est_t.append(t_est)
                cmp_t.append(t_cmp)
                if rp is None:
                    fails += 1
                    continue
                r_err, d_err = pose_errors_deg(rp.R_a_b, rp.t_a_b, R, t)
                rot_e.append(r_err)
                dir_e.append(d_err)
                n_m.append(rp.n_matches)
            rows.append(
                dict(
                    method=method,
                    estimator=estimator,
                    detect_ms=statistics.median(det),
                    match_ms=statistics.median(mat),
                    estimate_ms=statistics.median(est_t),
                    compare_ms=statistics.median(cmp_t),
                    compare_p90_ms=float(np.percentile(cmp_t, 90)),
                    compare_best_ms=statistics.median(cmp_best),
                    matches=statistics.median(n_m) if n_m else 0,
                    rot_med_deg=statistics.median(rot_e) if rot_e else float("nan"),
                    rot_max_deg=max(rot_e) if rot_e else float("nan"),
                    dir_med_deg=statistics.median(dir_e) if dir_e else float("nan"),
                    dir_max_deg=max(dir_e) if dir_e else float("nan"),
                    failures=fails,
                )
            )

    head = (
        f"{'method':10} {'estimator':14} {'detect':>7} {'match':>6} {'estim':>6} {'compare':>8}"
        f" {'p90':>6} {'best':>5} {'matches':>7} {'rot med/max (deg)':>18}"
        f" {'dir med/max (deg)':>18} {'fail':>4}"
    )
    print(
        f"{len(pairs)} image pairs of 640 x 480, {repeats} repeats, times in ms (median over"
        " repeats and pairs; best = fastest repeat, median over pairs: the unloaded cost)"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['method']:10} {r['estimator']:14} {r['detect_ms']:7.2f} {r['match_ms']:6.2f}"
            f" {r['estimate_ms']:6.2f} {r['compare_ms']:8.2f} {r['compare_p90_ms']:6.2f}"
            f" {r['compare_best_ms']:5.2f}"
            f" {r['matches']:7.0f} {r['rot_med_deg']:8.3f}/{r['rot_max_deg']:<9.3f}"
            f" {r['dir_med_deg']:8.2f}/{r['dir_max_deg']:<9.2f} {r['failures']:4d}"
        )
    default = next(r for r in rows if (r["method"], r["estimator"]) == DEFAULT)
    print(
        f"default {DEFAULT[0]} + {DEFAULT[1]}: {default['compare_ms']:.2f} ms per key-image"
        f" comparison (target <= {TARGET_MS} ms); load average {_load()}"
    )
    sim_rows = []
    if args.sim:
        spairs = sim_pairs(4 if args.quick else 20)
        sim_rows = sim_accuracy(spairs) if spairs else []
        if sim_rows:
            print(f"simulator worlds: {len(spairs)} rendered pairs (accuracy, deg; time ms)")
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
    print(
        json.dumps(
            {
                "median_compare_ms": round(default["compare_ms"], 3),
                "best_compare_ms": round(default["compare_best_ms"], 3),
                "load_average": float(_load()) if _load() != "?" else None,
                "target_ms": TARGET_MS,
                "meets_target": default["compare_ms"] <= TARGET_MS,
                "default_rot_max_deg": round(default["rot_max_deg"], 3),
                "default_dir_max_deg": round(default["dir_max_deg"], 3),
                "detect_ms": round(default["detect_ms"], 3),
                "match_ms": round(default["match_ms"], 3),
                "estimate_ms": round(default["estimate_ms"], 3),
                **summary_sim,
            }
        )
    )
    return 0


def _load() -> str:
    try:
        import os

        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "?"


if __name__ == "__main__":
    sys.exit(main())
