"""A bounded soak of the navigation: memory and open files of every node over time, and
messages recorded against what was published.

Run:  python tools/bench_soak.py                 (10 minutes of navigation, then the report)
      python tools/bench_soak.py --minutes 30
      python tools/bench_soak.py --quick         (about 40 s: one goal under way, the accounting checked)

The session is configs/kinematic.yaml (every stage its own process, recorded) with the
mission waiting for goals. This process is the user: it sends a goal (`mission/goto`, the
end of the corridor's one_turn route), and when it is reached it puts the robot back
(`sim/reset`) a little off the path and sends the goal again, until the time is up: the
navigation loop, repeated. Every ``--sample-s`` seconds it reads each node's resident
memory (VmRSS) and its open file descriptors from /proc. At the end the recording is read:
for every key, the messages recorded against the publisher's count (``seq``: none missing
is the target), and each node's memory and fd trend (a least-squares slope over the second
half of the run, after warm-up; flat is the target).

The baseline in the same run is the first sample after warm-up: `vs_baseline` is the
largest node's resident memory at the end over its value then (1.0 = no growth).
The very last stdout line is one JSON object of headline figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TARGET = "one_turn:end"
START = (8.9, 3.3, 1.45)  # 0.1 m off the second leg, 5 degrees: about 7 key images from its end


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _fds(pid: int) -> int | None:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


def _slope_per_min(ts: list[float], ys: list[float]) -> float:
    """Least-squares slope (per minute) over the second half of the samples."""
    n = len(ts)
    if n < 4:
        return 0.0
    t, y = np.array(ts[n // 2:]), np.array(ys[n // 2:])
    if np.ptp(t) <= 0:
        return 0.0
    return float(np.polyfit(t / 60.0, y, 1)[0])


def memory_folder(tmp: Path) -> Path:
    """The default config's memory (reused from the cache when taught from the same spec)."""
    from vmrt.config import load_config
    from vmrt_sim.taught_memory import ensure_memory

    cfg = load_config(ROOT / "configs" / "kinematic.yaml")
    cached = cfg.memory.folder()
    try:
        return ensure_memory(cfg.memory)
    except Exception:  # the cache holds another memory: teach it into a temporary folder
        cfg.memory.path = str(tmp / "corridor-one_turn")
        return ensure_memory(cfg.memory) if cached is not None else cached


def soak(minutes: float, sample_s: float, tmp: Path, log, report: bool = True) -> dict:
    from vmrt import bus
    from vmrt import messages as m
    from vmrt.config import load_config
    from vmrt.launcher import Launcher
    from vmrt.node import call_service
    from vmrt.recording.reader import Recording
    from vmrt.registry import discover

    memory = memory_folder(tmp)
    rec_path = tmp / "soak.mcap"
    ns = f"soak{os.getpid()}"
    cfg = load_config(ROOT / "configs" / "kinematic.yaml", [
        f"namespace={ns}", f"memory.path={memory}", "mission.params.target=null",
        "mission.params.exit_on_outcome=false", *([f"mission.params.report_dir={tmp}/report"] if report else []),
        f"recording.path={rec_path}", f"sim.params.start=[{START[0]}, {START[1]}, {START[2]}]"])
    reg = discover()
    launcher = Launcher(cfg, reg, live_table=False, log_level="WARNING")
    samples: dict[str, list[tuple[float, float, int]]] = {}
    goals = arrived = failed = 0
    t0 = time.monotonic()
    launcher.start()
    session = None
    latest: dict[str, m.MissionState] = {}

    def on_state(raw) -> None:
        try:
            st = bus.codec.decode(raw.header, raw.payload)
        except Exception:
            return
        if isinstance(st, m.MissionState):
            latest["state"] = st

    try:
        session = bus.open_session(bus.tool_settings(ns, None))
        bus.subscribe_raw(session, ns, "mission/state", on_state)
        t_end = t0 + 60.0 * minutes
        next_sample = time.monotonic()
        goal_id = None
        while time.monotonic() < t_end:
            with launcher._lock:
                launcher._check_children()
            failed_nodes = [n.cfg.name for n in launcher.nodes.values() if n.state == "failed"]
            if failed_nodes:
                raise RuntimeError(f"node(s) failed during the soak: {', '.join(failed_nodes)}")
            now = time.monotonic()
            if now >= next_sample:
                next_sample += sample_s
                for n in launcher.nodes.values():
                    if n.pid is None or n.state not in ("running", "starting"):
                        continue
                    rss, fds = _rss_mb(n.pid), _fds(n.pid)
                    if rss is not None and fds is not None:
                        samples.setdefault(n.cfg.name, []).append((now - t0, rss, fds))
            if goal_id is None:
                if not bus.service_available(session, ns, "mission/goto", timeout=1.0):
                    time.sleep(0.5)
                    continue
                reply = call_service(session, bus.key(ns, "mission/goto"), m.GotoRequest(target=TARGET), 10.0)
                goal_id, goals = reply.data.get("goal_id"), goals + 1
                log(f"goal {goal_id} at {now - t0:.0f} s")
            st = latest.get("state")
            if st is not None and st.goal_id == goal_id and st.outcome:
                arrived += st.outcome == "arrived"
                failed += st.outcome != "arrived"
                log(f"goal {goal_id}: {st.outcome} at {time.monotonic() - t0:.0f} s {st.text}")
                x, y, yaw = START[0] + 0.05 * math.sin(goals), START[1], START[2] + 0.05 * math.cos(goals)
                call_service(session, bus.key(ns, "sim/reset"), m.ResetRequest(x=x, y=y, yaw=yaw), 10.0)
                time.sleep(1.0)
                goal_id = None
            time.sleep(0.2)
    finally:
        if session is not None:
            session.close()
        launcher.shutdown()
    rec = Recording(rec_path)
    stats = (rec.recorder_stats() or {}).get("keys", {})
    missing = {k: v.get("gaps", 0) for k, v in stats.items() if isinstance(v, dict) and v.get("gaps")}
    recorded = sum(v.get("count", 0) for v in stats.values() if isinstance(v, dict))
    nodes = {}
    for name, xs in samples.items():
        ts, rss, fds = [x[0] for x in xs], [x[1] for x in xs], [x[2] for x in xs]
        warm = len(xs) // 4
        nodes[name] = {"rss_start_mb": rss[warm], "rss_end_mb": rss[-1], "rss_mb_per_min": _slope_per_min(ts, rss),
                       "fds_start": fds[warm], "fds_end": fds[-1], "fds_per_min": _slope_per_min(ts, fds),
                       "samples": len(xs)}
    return {"minutes": minutes, "goals": goals, "arrived": arrived, "failed": failed, "nodes": nodes,
            "recorded": recorded, "missing": missing, "corrupt_chunks": len(rec.verify())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--sample-s", type=float, default=5.0)
    ap.add_argument("--quick", action="store_true", help="about 40 s")
    ap.add_argument("--no-report", action="store_true", help="the mission writes no mission.json/png per goal")
    a = ap.parse_args()
    minutes, sample_s = (0.4, 2.0) if a.quick else (a.minutes, a.sample_s)
    with tempfile.TemporaryDirectory(prefix="vmrt-soak-") as d:
        r = soak(minutes, sample_s, Path(d), lambda s: print(f"[soak] {s}", file=sys.stderr, flush=True),
                 report=not a.no_report)
    print(f"soak of {r['minutes']:g} min: {r['goals']} goals, {r['arrived']} arrived, {r['failed']} failed; "
          f"{r['recorded']} messages recorded, missing by seq: {sum(r['missing'].values())}, "
          f"corrupt chunks: {r['corrupt_chunks']}")
    print(f"{'node':<14}{'RSS MB start':>14}{'end':>8}{'MB/min':>9}{'fds start':>11}{'end':>6}{'fds/min':>9}")
    for name, n in sorted(r["nodes"].items()):
        print(f"{name:<14}{n['rss_start_mb']:>14.1f}{n['rss_end_mb']:>8.1f}{n['rss_mb_per_min']:>9.2f}"
              f"{n['fds_start']:>11d}{n['fds_end']:>6d}{n['fds_per_min']:>9.2f}")
    growth = max((n["rss_end_mb"] / n["rss_start_mb"] for n in r["nodes"].values() if n["rss_start_mb"]), default=1)
    head = {"minutes": r["minutes"], "goals": r["goals"], "arrived": r["arrived"],
            "missing": sum(r["missing"].values()),
            "max_rss_mb_per_min": round(max((n["rss_mb_per_min"] for n in r["nodes"].values()), default=0.0), 3),
            "max_fds_per_min": round(max((n["fds_per_min"] for n in r["nodes"].values()), default=0.0), 3),
            "vs_baseline": round(growth, 3)}
    print(json.dumps(head))


if __name__ == "__main__":
    main()
