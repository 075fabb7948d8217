"""Benchmark of the perception stage per 640 x 480 camera frame: tracking vs detection.

Run:  python tools/bench_perception.py            (about 2 minutes)
      python tools/bench_perception.py --quick    (under 30 s)
      python tools/bench_perception.py --no-sim   (synthetic sequences only)

It runs the plugin's own per-image work (``vmrt_plugins.perception.Perception.process`` on
a ``vmrt.Image``, RGB in, ``vmrt.Features`` out) over image sequences, for several settings
side by side: every frame goes through every setting in turn (rotating order) so they
share the machine's load. Sequences:

* ``synthetic``: a camera walking towards a textured wall (``vmrt.vision.synthetic``
  textures), with the kinematic simulator's gait sway (lateral, vertical, roll), then
  panning sideways 12 px a frame (points leave the view: re-detection);
* ``corridor`` (vmrt_sim, kinematic ``render_at``): 1.5 cm a frame down the corridor with
  the gait sway, straight, then turning left 1.7 deg a frame.

Settings: ``default`` (the plugin's defaults), ``detect N`` (``tracking: false``: detect +
describe every frame, the baselines) and ``track N wW/L ...`` (LK window W, L levels;
``pure``: LK alone, ``ra``: tracks re-anchored on their corners, ``cov``: re-detection when
the tracks leave part of the image, ``min_coverage`` 0.9).

Columns, per setting: median ms per frame in total (and its p90) and by stage (gray
conversion, LK tracking with re-anchoring, corner detection as a mean per frame with the
share of frames that detected, descriptors, ``codec.encode`` of the message), points per
frame, the share of them tracked, the share of the previous frame's ids kept. Downstream,
on every frame of the first pass: the message's points matched against a key image
``--key-ahead`` frames ahead, extracted as the memory's key images are
(``make_extractor(method)``: 300 corners): verified matches (``match_features``, median
and p10), ``relative_pose`` time, the share of frames without a pose, and in the corridor
the rotation and translation-direction errors against ground truth (direction only where
the key camera is more than 5 cm away). On the synthetic walk, ``drift`` is how far a
tracked point is from its texture point (median, p90).

The headline ratio is the default's median total over ``detect N`` at as many points. The
very last line is one JSON object of headline figures.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import statistics
import sys
import time

import cv2
import numpy as np

from vmrt import codec
from vmrt import messages as m
from vmrt.vision import Features, make_extractor, match_features, relative_pose
from vmrt.vision.synthetic import NAO_K, pose_errors_deg, textured_image
from vmrt_plugins.perception import Params, Perception

STEP_PERIOD = 0.385  # s, vmrt_sim's Sway: a stride is two steps
FRAME_HZ = 10.0
PHASE_STEP = 2 * math.pi / (2 * STEP_PERIOD * FRAME_HZ)  # gait phase per frame, rad


def synthetic_walk(n: int, seed: int = 0):
    """[(rgb, K, None, H)]: a walk towards a textured wall with gait sway, the last third
    panning sideways 12 px a frame; H maps the frame's pixels to the wall texture's."""
    rng = np.random.default_rng(seed)
    base = textured_image(rng, (1600, 640))
    out = []
    n_walk = (2 * n) // 3
    for k in range(n):
        ph = k * PHASE_STEP
        s = 1.0 + 0.004 * min(k, n_walk)  # forward: the wall grows 0.4 % a frame
        pan = 12.0 * max(0, k - n_walk)
        roll = 0.025 * math.sin(ph)
        dx, dy = 8.0 * math.sin(ph) + pan, 2.0 * math.sin(2 * ph)
        c, sn = math.cos(roll), math.sin(roll)
        # output pixel p -> base pixel: centre, rotate by roll, scale down by s, shift
        A = np.array([[c / s, -sn / s, 0.0], [sn / s, c / s, 0.0], [0.0, 0.0, 1.0]])
        T_out = np.array([[1.0, 0, -320.0], [0, 1.0, -240.0], [0, 0, 1.0]])
        T_base = np.array([[1.0, 0, 400.0 + dx], [0, 1.0, 320.0 + dy], [0, 0, 1.0]])
        H = T_base @ A @ T_out
        gray = cv2.warpPerspective(base, H, (640, 480), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REFLECT)
        out.append((np.dstack([gray] * 3), NAO_K, None, H))
    return out


def corridor_walk(n: int):
    """[(rgb, K, T_world_camera, None)] rendered in the corridor: 1.5 cm a frame with the gait
    sway, straight, then the last third turning left 1.7 deg a frame (a 0.5 m radius)."""
    from vmrt_sim.core import Simulation

    frames = []
    with Simulation("corridor", mode="kinematic", seed=0) as sim:
        K = sim.camera_intrinsics()
        n_walk = (2 * n) // 3
        x, y, yaw = 1.2, 1.0, 0.0
        for k in range(n):
            img, T = sim.render_at(x, y, yaw, sway_phase=k * PHASE_STEP)
            frames.append((np.ascontiguousarray(img), K, T, None))
            x, y = x + 0.015 * math.cos(yaw), y + 0.015 * math.sin(yaw)
            yaw += 0.03 if k >= n_walk else 0.0
    return frames


def settings(quick: bool, sift: bool) -> dict[str, dict]:
    """name -> perception params: "default" (the plugin's defaults), "detect N" (tracking
    off: the baselines), and "track N wW/L" tracking with an LK window W and L levels, pure
    LK or with "ra" (re-anchoring on corners, 1 px) and "cov" (re-detection on coverage, 0.9)."""
    pure, ra, cov = {"reanchor_px": 0.0, "min_coverage": 0.0}, {"reanchor_px": 1.0}, {"min_coverage": 0.9}
    out: dict[str, dict] = {"default": {}}
    for n in ((500, 1000) if quick else (300, 500, 1000)):
        out[f"detect {n}"] = {"max_features": n, "tracking": False}
    grid = [(1000, 21, 3, "")] if quick else [(n, w, 3, "") for n in (500, 1000) for w in (21, 11)]
    grid += [] if quick else [
        (n, 11, 3, extra) for n in (500, 1000) for extra in ("ra", "ra cov")] + [
        (500, 15, 3, "ra cov"), (500, 11, 2, "ra cov"), (700, 11, 3, "ra cov")]
    for n, w, lv, extra in grid:
        cfg = {"max_features": n, "win_size": w, "max_level": lv, **pure}
        cfg.update(ra if "ra" in extra else {})
        cfg.update(cov if "cov" in extra else {})
        out[f"track {n} w{w}/{lv} {extra or 'pure'}"] = cfg
    if sift:
        out["sift detect"] = {"method": "gftt_sift", "tracking": False}
        out["sift track"] = {"method": "gftt_sift"}
    default = Params()
    return {k: v for k, v in out.items() if k == "default" or Params(**v) != default}  # no row twice


def run_sequence(frames, configs: dict[str, dict], key_ahead: int, repeats: int, stamp0: float = 0.0):
    """Per setting: lists of per-frame timings and counts, and downstream results."""
    keys_by_method: dict[str, dict[int, Features]] = {}
    res = {name: collections.defaultdict(list) for name in configs}
    names = list(configs)
    for rep in range(repeats):
        procs = {name: Perception(Params(**cfg)) for name, cfg in configs.items()}
        prev_ids: dict[str, np.ndarray] = {}
        born: dict[str, dict[int, np.ndarray]] = {name: {} for name in names}  # id -> texture point
        for k, (rgb, K, _T, H) in enumerate(frames):
            img = m.Image.from_array(rgb, K, stamp=stamp0 + k / FRAME_HZ)
            img.seq = k
            order = names[(k + rep) % len(names):] + names[: (k + rep) % len(names)]
            for name in order:
                p, r = procs[name], res[name]
                msg = p.process(img)
                t1 = time.perf_counter()
                codec.encode(msg)
                r["encode"].append(1e3 * (time.perf_counter() - t1))
                for stage, v in p.timings_ms.items():
                    r[stage].append(v)
                r["points"].append(len(msg.ids))
                r["tracked"].append(float(msg.tracked.mean()) if len(msg.ids) else 0.0)
                r["detections"].append(float(not msg.tracked.all()) if msg.tracked.size else 1.0)
                if name in prev_ids and len(prev_ids[name]):
                    r["kept_ids"].append(float(np.isin(prev_ids[name], msg.ids).mean()))
                prev_ids[name] = msg.ids
                if H is not None and p.params.tracking:  # drift: a tracked point against its true position
                    drift(r, born[name], msg, H)
                if rep == 0 and k + key_ahead < len(frames):
                    method = p.params.method
                    cache = keys_by_method.setdefault(method, {})
                    if k + key_ahead not in cache:
                        cache[k + key_ahead] = make_extractor(method).extract(frames[k + key_ahead][0])
                    downstream(r, msg, cache[k + key_ahead], K, frames[k][2], frames[k + key_ahead][2])
    return res


def drift(r, born: dict[int, np.ndarray], msg: m.Features, H: np.ndarray) -> None:
    """Distance of each tracked point from where its texture point is in this frame."""
    q = np.c_[msg.points.astype(np.float64), np.ones(len(msg.ids))] @ H.T
    q = q[:, :2] / q[:, 2:]
    new = ~msg.tracked
    for i, qi in zip(msg.ids[new].tolist(), q[new], strict=True):
        born[i] = qi
    if msg.tracked.any():
        Hinv = np.linalg.inv(H)
        b = np.array([born[i] for i in msg.ids[msg.tracked].tolist()])
        t = np.c_[b, np.ones(len(b))] @ Hinv.T
        t = t[:, :2] / t[:, 2:]
        r["drift"].extend(np.linalg.norm(msg.points[msg.tracked] - t, axis=1).tolist())


def downstream(r, msg: m.Features, key: Features, K, T_cur, T_key) -> None:
    """What a servo step does with the message: match it with a key image, estimate the pose."""
    cur = Features(msg.points, msg.descriptors, msg.method, (msg.width, msg.height))
    r["matches"].append(len(match_features(cur, key)))
    t0 = time.perf_counter()
    rp = relative_pose(cur, key, K)
    r["pose_ms"].append(1e3 * (time.perf_counter() - t0))
    if rp is None:
        r["pose_none"].append(1.0)
        return
    r["pose_none"].append(0.0)
    if T_cur is not None:  # ground truth: X_a = R_a_b X_b + t_a_b
        R_a_b = T_cur[:3, :3].T @ T_key[:3, :3]
        t_a_b = T_cur[:3, :3].T @ (T_key[:3, 3] - T_cur[:3, 3])
        rot, direction = pose_errors_deg(rp.R_a_b, rp.t_a_b, R_a_b, t_a_b)
        r["rot_err"].append(rot)
        if np.linalg.norm(t_a_b) > 0.05:  # a direction is defined (not a turn on the spot)
            r["dir_err"].append(direction)


def finite(obj):
    """``obj`` with NaN and infinities as None (JSON has no NaN)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def med(xs) -> float:
    return statistics.median(xs) if xs else float("nan")


def p10(xs) -> float:
    return float(np.percentile(xs, 10)) if xs else float("nan")


def p90(xs) -> float:
    return float(np.percentile(xs, 90)) if xs else float("nan")


def table(seq: str, res: dict) -> list[dict]:
    rows = []
    hdr = (f"{'setting':<26} {'total':>6} {'p90':>6} {'gray':>5} {'track':>6} {'detect':>6} {'det/fr':>6} "
           f"{'descr':>6} {'enc':>5} {'pts':>5} {'trk%':>5} {'ids%':>5} | {'match':>5} {'m p10':>5} {'pose':>5} "
           f"{'none':>4} {'rot°':>5} {'dir°':>5} {'d p90':>5} | {'drift':>5} {'dr90':>5}")
    print(f"\n== {seq}: ms per frame (medians; detect = mean per frame, det/fr = share of frames "
          f"that detected); downstream vs 300-corner key images")
    print(hdr)
    print("-" * len(hdr))
    for name, r in res.items():
        row = {
            "setting": name, "total_ms": med(r["total"]), "p90_ms": p90(r["total"]), "gray_ms": med(r["gray"]),
            "track_ms": med(r["track"]), "detect_ms": float(np.mean(r["detect"])),
            "detect_share": float(np.mean(r["detections"])), "describe_ms": med(r["describe"]),
            "encode_ms": med(r["encode"]), "points": med(r["points"]), "tracked": float(np.mean(r["tracked"])),
            "kept_ids": float(np.mean(r["kept_ids"])) if r["kept_ids"] else 0.0,
            "matches": med(r["matches"]), "matches_p10": p10(r["matches"]),
            "pose_ms": med(r["pose_ms"]), "dir_err_p90": p90(r["dir_err"]),
            "drift_px": med(r["drift"]), "drift_p90_px": p90(r["drift"]),
            "pose_none": float(np.mean(r["pose_none"])) if r["pose_none"] else float("nan"),
            "rot_err_deg": med(r["rot_err"]), "dir_err_deg": med(r["dir_err"]),
        }
        rows.append(row)
        print(f"{name:<26} {row['total_ms']:6.2f} {row['p90_ms']:6.2f} {row['gray_ms']:5.2f} {row['track_ms']:6.2f} "
              f"{row['detect_ms']:6.2f} {row['detect_share']:6.2f} {row['describe_ms']:6.2f} {row['encode_ms']:5.2f} "
              f"{row['points']:5.0f} {100 * row['tracked']:5.1f} {100 * row['kept_ids']:5.1f} | "
              f"{row['matches']:5.0f} {row['matches_p10']:5.0f} {row['pose_ms']:5.2f} {row['pose_none']:4.2f} "
              f"{row['rot_err_deg']:5.2f} {row['dir_err_deg']:5.1f} {row['dir_err_p90']:5.1f} | "
              f"{row['drift_px']:5.2f} {row['drift_p90_px']:5.2f}")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames, settings and repeats (under 30 s)")
    ap.add_argument("--no-sim", action="store_true", help="skip the rendered corridor sequence")
    ap.add_argument("--sift", action="store_true", help="also gftt_sift (slow)")
    ap.add_argument("--frames", type=int, default=None, help="frames per sequence")
    ap.add_argument("--repeats", type=int, default=None, help="passes over each sequence")
    ap.add_argument("--key-ahead", type=int, default=20,
                    help="frames between the current image and its key image (20: 0.3 m in the corridor)")
    ap.add_argument("--threads", type=int, default=None, help="OpenCV threads (default: OpenCV's own)")
    ap.add_argument("--only", default=None, help="comma-separated settings to run (names as in the table)")
    ap.add_argument("--add", action="append", default=[], metavar="NAME:K=V,K=V",
                    help="an extra setting, e.g. 'mine:max_features=700,min_tracks=500' (repeatable)")
    a = ap.parse_args(argv)
    if a.threads:
        cv2.setNumThreads(a.threads)
    n = a.frames or (30 if a.quick else 80)
    repeats = a.repeats or (1 if a.quick else 2)
    configs = settings(a.quick, a.sift)
    if a.only:
        configs = {k: v for k, v in configs.items() if k in a.only.split(",")}
    for spec in a.add:
        name, _, kvs = spec.partition(":")
        configs[name] = {k: json.loads(v) if v not in ("gftt_orb", "gftt_sift") else v
                         for k, v in (kv.split("=", 1) for kv in kvs.split(",") if kv)}
        Params(**configs[name])  # a typo fails here, not mid-run
    print(f"perception benchmark: {n} frames per sequence, {repeats} pass(es), cv2 {cv2.__version__}, "
          f"{cv2.getNumThreads()} OpenCV threads")
    seqs = {"synthetic": synthetic_walk(n)}
    if not a.no_sim:
        try:
            seqs["corridor"] = corridor_walk(n)
        except Exception as e:  # noqa: BLE001 - no renderer here: report and go on
            print(f"(corridor skipped: {type(e).__name__}: {e})")
    t_start = time.perf_counter()
    all_rows: dict[str, list[dict]] = {}
    for seq, frames in seqs.items():
        res = run_sequence(frames, configs, key_ahead=a.key_ahead, repeats=repeats)
        all_rows[seq] = table(seq, res)
    # headline: the plugin's defaults against "detect + describe every frame" at as many points
    d = Params()
    base_name = f"detect {d.max_features}"
    head: dict[str, object] = {"frames": n, "repeats": repeats, "threads": cv2.getNumThreads(),
                               "default": d.model_dump()}
    for seq, rows in all_rows.items():
        by = {r["setting"]: r for r in rows}
        if "default" not in by or base_name not in by:  # --only left them out
            continue
        tr, bl = by["default"], by[base_name]
        head[seq] = {
            "default_ms": round(tr["total_ms"], 2), "baseline_ms": round(bl["total_ms"], 2),
            "ratio": round(tr["total_ms"] / bl["total_ms"], 3), "default_p90_ms": round(tr["p90_ms"], 2),
            "track_ms": round(tr["track_ms"], 2), "describe_ms": round(tr["describe_ms"], 2),
            "redetect_ms_per_frame": round(tr["detect_ms"], 2), "detect_ms": round(bl["detect_ms"], 2),
            "matches": tr["matches"], "matches_baseline": bl["matches"],
            "pose_ms": round(tr["pose_ms"], 2), "dir_err_deg": round(tr["dir_err_deg"], 2),
            "dir_err_deg_baseline": round(bl["dir_err_deg"], 2),
            "fastest": min(rows, key=lambda r: r["total_ms"])["setting"],
        }
        if "detect 1000" in by:  # what 1000 corners on the current image would give
            head[seq]["detect_1000_ms"] = round(by["detect 1000"]["total_ms"], 2)
            head[seq]["matches_detect_1000"] = by["detect 1000"]["matches"]
    print(f"\ndefault (tracking) vs {base_name} (detect + describe every frame): ratio of medians "
          + ", ".join(f"{s} {head[s]['ratio']:.2f}" for s in all_rows if s in head)
          + f"; {time.perf_counter() - t_start:.0f} s")
    print(json.dumps(finite(head)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
