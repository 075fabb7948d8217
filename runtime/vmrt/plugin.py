"""Declaring a plugin: its inputs, outputs, services, parameters and run function.

```python
from pydantic import BaseModel
from vmrt.plugin import plugin, Input, Output
from vmrt import messages as m

class Params(BaseModel):
    gain: float = 2.0

@plugin(name="scaler", inputs={"cmd": Input("cmd/raw", m.VelocityCommand)},
        outputs={"out": Output("cmd/com_velocity", m.VelocityCommand)}, params=Params)
def run(node, params):
    for ev in node.events():
        if ev.kind == "input":
            c = ev.value
            node.send("out", m.VelocityCommand(vx=params.gain * c.vx, vy=c.vy, wz=c.wz))
```

Key suffixes live under ``vmrt/<namespace>/``; a node's config can ``remap`` any port to
another suffix. Heavy imports (mujoco, placo) belong inside ``run``: specs are imported by
``vmrt check`` and ``vmrt plugins``, which should stay fast.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ConfigDict

from vmrt.messages import Message


class NoParams(BaseModel):
    """The parameters of a plugin that takes none."""

    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class Input:
    """A subscription: ``key`` suffix, message type, and how many unread messages to keep
    (older ones are dropped and counted: ``queue=1`` means "latest only").
    ``required=False`` marks an input the node works without (validation does not ask
    for a provider). ``latched=True``: a node that subscribes after the last message was
    published still receives it, from a ``latched`` output (ROS's transient-local; Zenoh's
    advanced publisher cache and subscriber history). ``wake=False``: the input never wakes the
    event loop; the plugin reads its newest message with ``node.latest(port)`` when it needs
    it (joint states at 100 Hz for a loop that runs on camera frames)."""

    key: str
    type: type[Message]
    queue: int = 64
    doc: str = ""
    required: bool = True
    latched: bool = False
    wake: bool = True


@dataclass(frozen=True)
class Output:
    """A publication: ``key`` suffix and message type. ``latched=True`` keeps the last
    message for subscribers that join later (their input must be ``latched`` too)."""

    key: str
    type: type[Message]
    doc: str = ""
    latched: bool = False


@dataclass(frozen=True)
class Service:
    """A queryable this node serves: ``key`` suffix, request and reply types."""

    key: str
    request: type[Message]
    reply: type[Message]
    doc: str = ""


@dataclass(frozen=True)
class PluginSpec:
    name: str
    run: Callable[..., Any]
    inputs: dict[str, Input] = field(default_factory=dict)
    outputs: dict[str, Output] = field(default_factory=dict)
    services: dict[str, Service] = field(default_factory=dict)
    params: type[BaseModel] = NoParams
    doc: str = ""
    module: str = ""
    clock: bool = False  # this plugin publishes the session clock (a simulator)
    early: bool = False  # started before the other nodes, which wait until it has joined the bus
    #: key suffixes published beyond ``outputs``, from the params (a replay node's channels)
    provides: Callable[[BaseModel], list[str]] | None = None

    def ports(self) -> dict[str, Input | Output | Service]:
        return {**self.inputs, **self.outputs, **self.services}

    def params_model(self) -> type[BaseModel]:
        """The params model with unknown keys forbidden (a typo is an error, not a no-op) and
        infinite or NaN numbers refused (no one means ``camera_hz: .inf``)."""
        return _strict(self.params)


@functools.cache
def _strict(model: type[BaseModel]) -> type[BaseModel]:
    cfg = model.model_config
    if cfg.get("extra") == "forbid" and cfg.get("allow_inf_nan") is False:
        return model
    return type(model.__name__, (model,), {"model_config": ConfigDict(extra="forbid", allow_inf_nan=False),
                                           "__module__": model.__module__, "__doc__": model.__doc__})


def plugin(*, name: str, inputs: dict[str, Input] | None = None, outputs: dict[str, Output] | None = None,
           services: dict[str, Service] | None = None, params: type[BaseModel] = NoParams, doc: str = "",
           clock: bool = False, provides: Callable[[BaseModel], list[str]] | None = None, early: bool = False):
    """Decorator: declare ``run(node, params)`` as the plugin ``name``; returns its spec.

    ``clock=True`` marks a simulator: it publishes the session clock with
    ``node.publish_clock(t)`` and every node then runs on simulated time.
    ``provides(params)`` lists extra key suffixes the node publishes (for validation).
    ``early=True``: the launcher starts this node first and waits for its liveliness token
    before starting the rest (a recorder that must not miss the first messages).
    """

    def wrap(fn: Callable[..., Any]) -> PluginSpec:
        clash = set(inputs or {}) & set(outputs or {}) | (set(inputs or {}) | set(outputs or {})) & set(services or {})
        if clash:
            raise ValueError(f"plugin {name!r}: port names used twice: {sorted(clash)}")
        return PluginSpec(name=name, run=fn, inputs=dict(inputs or {}), outputs=dict(outputs or {}),
                          services=dict(services or {}), params=params,
                          doc=doc or (fn.__doc__ or "").strip().split("\n")[0], module=fn.__module__,
                          clock=clock, provides=provides, early=early)

    return wrap
