"""Test doubles of the runtime's integration tests, not offered to users as plugins: the
suite adds them with ``VMRT_PLUGINS`` (tests/conftest.py), so node processes find them too.

- ``stubborn``: like the example ``ticker``, but ignores SIGTERM (the launcher's grace-period kill);
- ``crasher``: publishes, then raises after ``after_s`` (restart policies);
- ``camera_cover``: passes camera images through, black during given intervals (a covered lens).
"""

from __future__ import annotations

import signal
import time

from pydantic import BaseModel

from vmrt import messages as m
from vmrt.plugin import Input, Output, plugin
from vmrt_plugins.examples import TickerParams


@plugin(name="stubborn", outputs={"out": Output("example/ticks", m.Event)}, params=TickerParams)
def stubborn(node, params: TickerParams):
    """Ignore SIGTERM and keep publishing: only SIGKILL stops it."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    n = 0
    while True:
        node.send("out", m.Event(kind="tick", text="stubborn", data={"n": n}))
        n += 1
        time.sleep(1.0 / params.rate_hz)


class CrasherParams(BaseModel):
    after_s: float = 0.5


@plugin(name="crasher", outputs={"out": Output("example/ticks", m.Event)}, params=CrasherParams)
def crasher(node, params: CrasherParams):
    """Publish for after_s seconds, then crash (to test restart policies)."""
    t0 = time.monotonic()
    node.every(0.05)
    for _ev in node.events():
        node.send("out", m.Event(kind="tick", text="crasher"))
        if time.monotonic() - t0 > params.after_s:
            raise RuntimeError("crasher: crashing as asked")


class CoverParams(BaseModel):
    covered: list[tuple[float, float]] = []  # session-time intervals (s) during which the lens is covered


@plugin(name="camera_cover",
        inputs={"raw": Input("camera/raw", m.Image, queue=1)},
        outputs={"image": Output("camera/top/image", m.Image)}, params=CoverParams)
def camera_cover(node, params: CoverParams):
    """Pass camera images through, black while the lens is 'covered' (fault injection)."""
    import numpy as np

    for ev in node.events():
        if ev.kind != "input":
            continue
        img = ev.value
        if any(a <= img.stamp < b for a, b in params.covered):
            img = m.Image.from_array(np.zeros_like(img.array()), img.K_matrix(), frame_id=img.frame_id,
                                     stamp=img.stamp)
        node.send("image", img)
