"""Bus benchmark: 640 x 480 RGB frames between two processes, vmrt vs raw zenoh-python.

Run:  python tools/bench_bus.py [--seconds 5] [--rounds 10] [--burst 300] [--no-shm]   (about 6 minutes)
      python tools/bench_bus.py --quick    (one round of 2 s and a burst of 100: about 20 s)

Two processes per run, a sender and a receiver on loopback peer sessions:
- ``raw``: zenoh ``put(bytes)`` of the frame; the receiver takes ``payload.to_bytes()`` and
  views it as an (H, W, 3) array;
- ``vmrt``: the sender is a :class:`vmrt.node.ZenohNode` sending :class:`vmrt.messages.Image`
  through ``node.send`` (codec, sequence numbers); the receiver is a ZenohNode whose event
  loop delivers the decoded Image, viewed with ``Image.array()``.
Latency is CLOCK_MONOTONIC (shared by processes) from just before the send to the moment
the receiver holds the array. Paced at 30 Hz for ``--seconds``; then a burst of
``--burst`` frames as fast as the sender can for throughput. The paths take turns for
``--rounds`` rounds (in alternating order), so all see the same machine load;
``vs_baseline`` is the median over rounds of the paired ratio vmrt p50 / raw p50. The
last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

W, H = 640, 480
KEY = "vmrt/bench/camera/top/image"


def _session(listen=None, connect=None):
    from vmrt.bus import ZenohSettings, open_session

    # --no-shm reaches the sender and receiver processes through the environment
    shm = os.environ.get("VMRT_BENCH_SHM", "1") == "1"
    return open_session(ZenohSettings(listen=listen or [], connect=connect or [], shared_memory=shm))


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(n)]


def send(mode: str, endpoint: str, seconds: float, burst: int) -> None:
    from vmrt import messages as m
    from vmrt.node import ZenohNode
    from vmrt.plugin import Output, plugin

    frames = _frames(8)
    K = np.array([[544.0, 0, 320], [0, 544, 240], [0, 0, 1]])
    session = _session(connect=[endpoint])
    time.sleep(1.5)  # let the receiver's subscription propagate
    if mode == "vmrt":
        @plugin(name="bench_camera", outputs={"image": Output("camera/top/image", m.Image)})
        def spec(node, params):  # pragma: no cover - not run, the node is driven below
            pass

        node = ZenohNode(spec, "camera", session, namespace="bench")
        images = [m.Image.from_array(f, K) for f in frames]

        def put(i: int) -> None:
            img = images[i % len(images)]
            img.stamp = time.monotonic()
            node.send("image", img)
    else:
        pub = session.declare_publisher(KEY)
        raws = [bytearray(f.tobytes()) for f in frames]  # the stamp is written in place

        att = (b"h" * 160) if mode == "raw_att" else None  # a vmrt-sized header as attachment

        def put(i: int) -> None:
            b = raws[i % len(raws)]
            b[:8] = np.float64(time.monotonic()).tobytes()
            pub.put(b, attachment=att)

    n = int(seconds * 30)
    t0 = time.monotonic()
    for i in range(n):  # paced at 30 Hz
        t_next = t0 + i / 30.0
        while (d := t_next - time.monotonic()) > 0:
            time.sleep(min(d, 0.002))
        put(i)
    time.sleep(0.5)
    for i in range(burst):  # as fast as possible
        put(n + i)
    time.sleep(1.5)
    session.close()


def _idle(t_recv: list[float]) -> bool:
    """Nothing received for 3 s after the first frame: the sender is done."""
    return bool(t_recv) and time.monotonic() - t_recv[-1] > 3.0


def receive(mode: str, endpoint: str, out: str, total: int) -> None:
    from vmrt import messages as m
    from vmrt.node import ZenohNode
    from vmrt.plugin import Input, plugin

    session = _session(listen=[endpoint])
    lat, t_recv = [], []
    deadline = time.monotonic() + 60
    if mode == "vmrt":
        @plugin(name="bench_sink", inputs={"image": Input("camera/top/image", m.Image, queue=1024)})
        def spec(node, params):  # pragma: no cover
            pass

        node = ZenohNode(spec, "sink", session, namespace="bench")
        node.every(0.5, "idle_check")  # wakes the loop to notice the end, like the raw get(timeout)
        for ev in node.events():  # the plugin event loop, as a plugin sees it
            if ev.kind == "input":
                a = ev.value.array()
                now = time.monotonic()
                assert a.shape == (H, W, 3)
                lat.append(now - ev.value.stamp)
                t_recv.append(now)
            if len(lat) >= total or time.monotonic() > deadline or _idle(t_recv):
                break
    else:
        import queue

        q: queue.SimpleQueue = queue.SimpleQueue()
        sub = session.declare_subscriber(KEY, lambda s: q.put(s))
        while len(lat) < total and time.monotonic() < deadline and not _idle(t_recv):
            try:
                s = q.get(timeout=0.5)
            except queue.Empty:
                continue
            b = s.payload.to_bytes()
            if s.attachment is not None:
                s.attachment.to_bytes()
            a = np.frombuffer(b, np.uint8).reshape(H, W, 3)
            now = time.monotonic()
            lat.append(now - float(np.frombuffer(b[:8], np.float64)[0]))
            t_recv.append(now)
        sub.undeclare()
    with open(out, "w") as f:
        json.dump({"lat": lat, "t": t_recv}, f)
    session.close()


def run_pair(script: str, receiver_args: list[str], sender_args: list[str], timeout: float) -> None:
    """Run ``script --role receive ...`` and, once it listens, ``script --role send ...``,
    each in its own process group; wait for both, kill (by group) what is left."""
    rx = subprocess.Popen([sys.executable, script, "--role", "receive", *receiver_args], start_new_session=True)
    time.sleep(0.8)
    tx = subprocess.Popen([sys.executable, script, "--role", "send", *sender_args], start_new_session=True)
    try:
        tx.wait(timeout)
        rx.wait(30)
    finally:
        for p in (tx, rx):
            if p.poll() is None:
                os.killpg(p.pid, 9)
                p.wait()


def run_once(mode: str, seconds: float, burst: int) -> dict:
    from vmrt.bus import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    n = int(seconds * 30)
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as tf:
        out = tf.name
    common = ["--mode", mode, "--endpoint", endpoint]
    run_pair(os.path.abspath(__file__), [*common, "--out", out, "--total", str(n + burst)],
             [*common, "--seconds", str(seconds), "--burst", str(burst)], timeout=seconds + 60)
    with open(out) as f:
        d = json.load(f)
    os.unlink(out)
    lat = np.array(d["lat"]) * 1e3
    t = np.array(d["t"])
    paced = lat[: min(n, len(lat))]
    burst_t = t[n:] if len(t) > n + 1 else np.array([0.0, 1.0])
    fps = (len(burst_t) - 1) / max(burst_t[-1] - burst_t[0], 1e-9)
    return {"received": len(lat), "expected": n + burst, "p50": float(np.median(paced)),
            "p99": float(np.percentile(paced, 99)), "fps": fps, "MBps": fps * W * H * 3 / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", choices=["bench", "send", "receive"], default="bench")
    ap.add_argument("--mode", choices=["raw", "raw_att", "vmrt"], default="raw")
    ap.add_argument("--endpoint")
    ap.add_argument("--out")
    ap.add_argument("--total", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="one round of 2 s, a burst of 100 (the defaults below)")
    ap.add_argument("--seconds", type=float, default=None, help="paced seconds per run (default 5; quick 2)")
    ap.add_argument("--burst", type=int, default=None, help="burst frames per run (default 300; quick 100)")
    ap.add_argument("--rounds", type=int, default=None, help="rounds (default 10; quick 1)")
    ap.add_argument("--no-shm", action="store_true", help="turn Zenoh's shared-memory transport off in both paths")
    a = ap.parse_args()
    for name, full, quick in (("seconds", 5.0, 2.0), ("burst", 300, 100), ("rounds", 10, 1)):
        if getattr(a, name) is None:
            setattr(a, name, quick if a.quick else full)
    if a.role == "send":
        return send(a.mode, a.endpoint, a.seconds, a.burst)
    if a.role == "receive":
        return receive(a.mode, a.endpoint, a.out, a.total)

    from rich.console import Console
    from rich.table import Table

    modes = ("raw", "raw_att", "vmrt")
    if a.no_shm:
        os.environ["VMRT_BENCH_SHM"] = "0"
    res: dict[str, list[dict]] = {m: [] for m in modes}
    for r in range(a.rounds):
        # the order alternates (raw first, then vmrt first, ...) so that neither path
        # always runs right after the other: drift within a round cancels over rounds
        for mode in (modes if r % 2 == 0 else modes[::-1]):
            res[mode].append(run_once(mode, a.seconds, a.burst))

    def agg(mode: str, k: str) -> float:
        return float(np.median([r[k] for r in res[mode]]))

    t = Table(title=f"640x480 RGB frames, 30 Hz for {a.seconds:g} s + burst of {a.burst}, "
                    f"{a.rounds} round(s), median over rounds, shared memory {'off' if a.no_shm else 'on'}")
    for c in ("path", "received", "latency p50 ms", "latency p99 ms", "burst frames/s", "burst MB/s"):
        t.add_column(c, justify="right")
    names = {"raw": "raw zenoh", "raw_att": "raw + attachment", "vmrt": "vmrt"}
    for mode in modes:
        rec = sum(r["received"] for r in res[mode])
        exp = sum(r["expected"] for r in res[mode])
        t.add_row(names[mode], f"{rec}/{exp}", f"{agg(mode, 'p50'):.3f}",
                  f"{agg(mode, 'p99'):.3f}", f"{agg(mode, 'fps'):.0f}", f"{agg(mode, 'MBps'):.0f}")
    Console().print(t)
    # paired rounds (raw then vmrt, back to back) cancel most of the machine's drift
    ratios = [v["p50"] / r["p50"] for r, v in zip(res["raw"], res["vmrt"])]
    print("per-round vmrt/raw median latency: " + ", ".join(f"{x:.2f}" for x in ratios))
    ratio = float(np.median(ratios))
    print(f"vmrt / raw median latency: {ratio:.3f} (target <= 1.10); vmrt median {agg('vmrt', 'p50'):.3f} ms "
          f"(target < 1.5 ms)")
    print(json.dumps({"vmrt_p50_ms": round(agg("vmrt", "p50"), 4), "raw_p50_ms": round(agg("raw", "p50"), 4),
                      "vmrt_p99_ms": round(agg("vmrt", "p99"), 4), "raw_p99_ms": round(agg("raw", "p99"), 4),
                      "vmrt_MBps": round(agg("vmrt", "MBps"), 1), "raw_MBps": round(agg("raw", "MBps"), 1),
                      "vs_baseline": round(ratio, 4)}))


if __name__ == "__main__":
    main()
