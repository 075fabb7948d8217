"""Where an image's latency goes, stage by stage, through vmrt and through raw zenoh-python.

Run:  python tools/bench_bus_stages.py [--rounds 4] [--frames 150]   (about 2 minutes)
      python tools/bench_bus_stages.py --quick    (one round of 60 frames: about 15 s)

The set-up of tools/bench_bus.py (640 x 480 RGB at 30 Hz between two processes on
loopback peer sessions, the paths taking turns), with CLOCK_MONOTONIC timestamps (shared by
the processes) at each stage of each frame:

  t0 just before the send        t1 the publisher's put returned
  t2 the subscriber callback starts, t3 it returns (on Zenoh's thread)
  t4 the receiving loop takes the frame (raw: q.get returned; vmrt: the node's thread
     starts finishing the sample, Node._decode)
  t5 the loop holds the (H, W, 3) array

The table gives, per stage, the median over rounds of each round's median, in
microseconds, and the median of the paired (same round) vmrt - raw differences; the last
line is JSON. It explains bench_bus's totals, it does not replace
them: vmrt's timestamps come from wrappers around the node's subscriber callback and its
``_decode`` (Python frames that the raw path does not have), which on this machine add
0.1-0.2 ms to vmrt's stages. Take tools/bench_bus.py for the totals and the ratio, this
for where the time goes.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import tempfile
import time

import numpy as np

from bench_bus import KEY, H, W, run_pair  # tools/ is on the path when this runs as a script

STAGES = [("put", "t0", "t1"), ("to callback", "t0", "t2"), ("in callback", "t2", "t3"),
          ("callback to loop", "t2", "t4"), ("loop to array", "t4", "t5"), ("total", "t0", "t5")]


def _session(listen=None, connect=None):
    from vmrt.bus import ZenohSettings, open_session

    return open_session(ZenohSettings(listen=listen or [], connect=connect or []))  # shared memory on


def send(mode: str, endpoint: str, n: int, out: str) -> None:
    from vmrt import messages as m
    from vmrt.node import ZenohNode
    from vmrt.plugin import Output, plugin

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(4)]
    session = _session(connect=[endpoint])
    time.sleep(1.5)  # let the receiver's subscription propagate
    t0s, t1s = [], []
    if mode == "vmrt":
        @plugin(name="bench_camera", outputs={"image": Output("camera/top/image", m.Image)})
        def spec(node, params):  # pragma: no cover - not run, the node is driven below
            pass

        node = ZenohNode(spec, "camera", session, namespace="bench")
        images = [m.Image.from_array(f) for f in frames]

        def put(i: int) -> float:
            img = images[i % 4]
            t = img.stamp = time.monotonic()
            node.send("image", img)
            return t
    else:
        pub = session.declare_publisher(KEY)
        raws = [bytearray(f.tobytes()) for f in frames]

        def put(i: int) -> float:
            b = raws[i % 4]
            t = time.monotonic()
            b[:16] = np.array([t, i], np.float64).tobytes()
            pub.put(b)
            return t

    start = time.monotonic()
    for i in range(n):
        while (d := start + i / 30.0 - time.monotonic()) > 0:
            time.sleep(min(d, 0.002))
        t0s.append(put(i))
        t1s.append(time.monotonic())
    time.sleep(1.0)
    with open(out, "w") as f:
        json.dump({"t0": t0s, "t1": t1s}, f)
    session.close()


class _TimedSession:
    """A Zenoh session whose subscriber callbacks are timed (t2, t3), for a ZenohNode."""

    def __init__(self, session, t2: list, t3: list) -> None:
        self._s, self._t2, self._t3 = session, t2, t3

    def declare_subscriber(self, key, callback):
        def timed(sample):
            self._t2.append(time.monotonic())
            callback(sample)
            self._t3.append(time.monotonic())

        return self._s.declare_subscriber(key, timed)

    def __getattr__(self, name):
        return getattr(self._s, name)


def receive(mode: str, endpoint: str, n: int, out: str) -> None:
    from vmrt import messages as m
    from vmrt.node import ZenohNode
    from vmrt.plugin import Input, plugin

    session = _session(listen=[endpoint])
    t2, t3, t4, t5, idx = [], [], [], [], []
    deadline = time.monotonic() + n / 30.0 + 30
    if mode == "vmrt":
        @plugin(name="bench_sink", inputs={"image": Input("camera/top/image", m.Image, queue=1024)})
        def spec(node, params):  # pragma: no cover
            pass

        node = ZenohNode(spec, "sink", _TimedSession(session, t2, t3), namespace="bench")
        finish = node._decode

        def timed_decode(port, arrival):
            t4.append(time.monotonic())
            return finish(port, arrival)

        node._decode = timed_decode
        node.every(0.5, "idle_check")
        for ev in node.events():
            if ev.kind == "input":
                ev.value.array()
                t5.append(time.monotonic())
                idx.append(ev.value.seq)
            if len(t5) >= n or time.monotonic() > deadline:
                break
        node.close()
    else:
        q: queue.SimpleQueue = queue.SimpleQueue()

        def callback(sample):
            t2.append(time.monotonic())
            q.put(sample)
            t3.append(time.monotonic())

        sub = session.declare_subscriber(KEY, callback)
        while len(t5) < n and time.monotonic() < deadline:
            try:
                s = q.get(timeout=0.5)
            except queue.Empty:
                continue
            t4.append(time.monotonic())
            b = s.payload.to_bytes()
            np.frombuffer(b, np.uint8).reshape(H, W, 3)
            t5.append(time.monotonic())
            idx.append(int(np.frombuffer(b[8:16], np.float64)[0]))
        sub.undeclare()
    with open(out, "w") as f:
        json.dump({"t2": t2, "t3": t3, "t4": t4, "t5": t5, "idx": idx}, f)
    session.close()


def run_once(mode: str, n: int) -> dict[str, list[float]] | None:
    """Per-stage intervals (us) of one run, or None if frames were lost (no alignment)."""
    from vmrt.bus import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    fr, fs = (tempfile.NamedTemporaryFile(suffix=".json", delete=False).name for _ in range(2))
    common = ["--mode", mode, "--endpoint", endpoint, "--frames", str(n)]
    run_pair(os.path.abspath(__file__), [*common, "--out", fr], [*common, "--out", fs], timeout=n / 30.0 + 60)
    with open(fs) as f:
        sent = json.load(f)
    with open(fr) as f:
        got = json.load(f)
    os.unlink(fs)
    os.unlink(fr)
    if got["idx"] != list(range(n)) or not (len(got["t2"]) == len(got["t3"]) == len(got["t4"]) == n):
        return None  # a frame was lost: the per-frame stages cannot be paired
    t = {"t0": sent["t0"], "t1": sent["t1"], **{k: got[k] for k in ("t2", "t3", "t4", "t5")}}
    return {name: [(b - a) * 1e6 for a, b in zip(t[s], t[e])] for name, s, e in STAGES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", choices=["bench", "send", "receive"], default="bench")
    ap.add_argument("--mode", choices=["raw", "vmrt"], default="raw")
    ap.add_argument("--endpoint")
    ap.add_argument("--out")
    ap.add_argument("--quick", action="store_true", help="one round of 60 frames (the defaults below)")
    ap.add_argument("--frames", type=int, default=None, help="frames per run (default 150; quick 60)")
    ap.add_argument("--rounds", type=int, default=None, help="rounds (default 4; quick 1)")
    a = ap.parse_args()
    if a.frames is None:
        a.frames = 60 if a.quick else 150
    if a.rounds is None:
        a.rounds = 1 if a.quick else 4
    if a.role == "send":
        return send(a.mode, a.endpoint, a.frames, a.out)
    if a.role == "receive":
        return receive(a.mode, a.endpoint, a.frames, a.out)

    from rich.console import Console
    from rich.table import Table

    modes = ("raw", "vmrt")
    # per round and path: the median of each stage; then the median over rounds (and of the
    # paired vmrt - raw differences), so that the machine's drift between rounds cancels
    per: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
    skipped = 0
    for r in range(a.rounds):
        res = {}
        for mode in (modes if r % 2 == 0 else modes[::-1]):
            res[mode] = run_once(mode, a.frames)
        if any(v is None for v in res.values()):
            skipped += 1
            continue
        for mode in modes:
            per[mode].append({name: float(np.median(v)) for name, v in res[mode].items()})
    if not per["raw"]:
        sys.exit("bench_bus_stages: every round lost a frame; nothing to show")

    def med(mode: str, name: str) -> float:
        return float(np.median([d[name] for d in per[mode]]))

    def diff(name: str) -> float:
        return float(np.median([v[name] - r[name] for r, v in zip(per["raw"], per["vmrt"])]))

    lost = f"; {skipped} round(s) with a lost frame left out" if skipped else ""
    t = Table(title=f"640x480 RGB at 30 Hz, {len(per['raw'])} round(s) x {a.frames} frames: median over rounds "
                    f"of each stage's median (us){lost}")
    for c in ("stage", "raw zenoh", "vmrt", "vmrt - raw (paired)"):
        t.add_column(c, justify="left" if c == "stage" else "right")
    for name, _, _ in STAGES:
        t.add_row(name, f"{med('raw', name):.0f}", f"{med('vmrt', name):.0f}", f"{diff(name):+.0f}")
    Console().print(t)
    ratio = float(np.median([v["total"] / r["total"] for r, v in zip(per["raw"], per["vmrt"])]))
    print(json.dumps({"raw_total_us": round(med("raw", "total"), 1), "vmrt_total_us": round(med("vmrt", "total"), 1),
                      "vmrt_minus_raw_us": round(diff("total"), 1),
                      "vmrt_callback_us": round(med("vmrt", "in callback"), 1), "vs_baseline": round(ratio, 4)}))


if __name__ == "__main__":
    main()
