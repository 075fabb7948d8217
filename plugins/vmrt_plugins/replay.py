"""The ``replay`` plugin: a recording as the source of a session (instead of the simulator).

```yaml
nodes:
  - name: replay
    plugin: replay
    params: {path: recordings/run.mcap, topics: ["camera/**", "clock"], rate: 1.0}
  - name: perception ...        # re-run on the recorded camera images
```
Publishes the recorded messages byte for byte on their keys with the recorded timing
(divided by ``rate``). It is the session's clock source: the recorded ``clock`` is
replayed, or, for a recording without one, a clock is made from the log times.
The node ends (exit 0) when the file is done, unless ``loop``.
"""

from __future__ import annotations

import threading
import time

from pydantic import BaseModel, Field

from vmrt.plugin import plugin


class ReplayParams(BaseModel):
    path: str = Field(..., description="the MCAP recording")
    rate: float = Field(1.0, gt=0, description="time scale (2 = twice as fast)")
    loop: bool = False
    start: float = Field(0.0, ge=0, description="seconds into the recording to start at")
    topics: list[str] = Field(default_factory=lambda: ["**"], description="recorded key patterns to publish")
    exclude: list[str] = Field(default_factory=list)
    wait_for: list[str] = Field(default_factory=list, description="node names to wait for (liveliness) first")
    wait_timeout_s: float = 20.0
    delay_s: float = Field(0.5, ge=0, description="wait before the first message (subscribers connect)")


def provided_keys(params: ReplayParams) -> list[str]:
    """The key suffixes this node will publish (for config validation)."""
    from vmrt.recording.reader import Recording, matches_any

    rec = Recording(params.path)
    keys = [k for k in rec.keys() if matches_any(params.topics, k)
            and not (params.exclude and matches_any(params.exclude, k))]
    return sorted(set(keys) | {"clock"})


@plugin(name="replay", params=ReplayParams, provides=provided_keys, clock=True)
def replay(node, params: ReplayParams):
    """Publish a recording back on its key expressions with its timing."""
    from vmrt.recording.reader import Recording
    from vmrt.recording.session import Replayer

    rec = Recording(params.path)
    stop = threading.Event()
    _wait_nodes(node, params)
    if params.delay_s:
        time.sleep(params.delay_s)
    rp = Replayer(node.publish_raw, rec, namespace=node.namespace, rate=params.rate, loop=params.loop, start_s=params.start,
                  topics=params.topics, exclude=params.exclude, stop=stop)
    th = threading.Thread(target=rp.run, name="vmrt-replay", daemon=True)
    th.start()
    node.log.info("replaying %s (%d keys) at rate %g", params.path, len(rp.keys), params.rate)
    while th.is_alive():
        if node.stopping:
            stop.set()
        th.join(0.05)
    node.log.info("replayed %d messages in %.2f s", sum(rp.stats.published.values()), rp.stats.duration_s)


def _wait_nodes(node, params: ReplayParams) -> None:
    pending = set(params.wait_for)
    t_end = time.monotonic() + params.wait_timeout_s
    while pending and time.monotonic() < t_end and not node.stopping:
        for name in list(pending):
            if node.node_alive(name):
                pending.discard(name)
        if pending:
            time.sleep(0.1)
    if pending:
        node.log.warning("replay: nodes %s did not come up within %g s; replaying anyway",
                         ", ".join(sorted(pending)), params.wait_timeout_s)
