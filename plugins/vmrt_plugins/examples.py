"""Small example plugins: the README's walkthrough (a pipeline of three nodes), also used by
the runtime's and the recorder's integration tests.

- ``ticker``: publishes a counter (as an Event) at ``rate_hz``;
- ``relay``: republishes every Event it receives, tagged with its node name;
- ``counter``: counts Events and answers a ``count`` service with the total.

Try them: ``vmrt up tests/assets/runtime/pipeline.yaml``.
"""

from __future__ import annotations

from pydantic import BaseModel

from vmrt import messages as m
from vmrt.plugin import Input, Output, Service, plugin


class TickerParams(BaseModel):
    rate_hz: float = 10.0
    text: str = "tick"


@plugin(name="ticker", outputs={"out": Output("example/ticks", m.Event)}, params=TickerParams)
def ticker(node, params: TickerParams):
    """Publish an Event with a running count at rate_hz."""
    n = 0
    node.every(1.0 / params.rate_hz)
    for ev in node.events():
        if ev.kind == "timer":
            node.send("out", m.Event(kind="tick", text=params.text, data={"n": n}))
            n += 1


@plugin(name="relay", inputs={"in": Input("example/ticks", m.Event)},
        outputs={"out": Output("example/relayed", m.Event)})
def relay(node, params):
    """Republish every Event received, tagged with this node's name."""
    for ev in node.events():
        if ev.kind == "input":
            node.send("out", m.Event(kind=ev.value.kind, text=node.name, data=ev.value.data))


@plugin(name="counter", inputs={"in": Input("example/relayed", m.Event)},
        services={"count": Service("example/count", m.Reply, m.Reply)})
def counter(node, params):
    """Count received Events; the `count` service answers with the total."""
    total = 0
    for ev in node.events():
        if ev.kind == "input":
            total += 1
        elif ev.kind == "request":
            ev.reply(m.Reply(ok=True, data={"count": total, "node": node.name}))
