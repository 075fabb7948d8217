"""The ``live_view`` plugin: serve the live session to Foxglove (WebSocket protocol).

Enabled by the config's ``view`` section or ``vmrt up ... --view`` (node ``view``);
open Foxglove and connect to ``ws://127.0.0.1:8765``. What is shown is described in
:mod:`vmrt.recording.liveview`.
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from vmrt.errors import VmrtError
from vmrt.plugin import plugin


class LiveViewParams(BaseModel):
    port: int = Field(8765, ge=0, lt=65536, description="WebSocket port (0: any free port)")
    host: str = Field("127.0.0.1", description="interface to bind (0.0.0.0 to serve other machines)")
    topics: list[str] = Field(default_factory=lambda: ["**"], description="key patterns forwarded")
    image_rate_hz: float = Field(10.0, gt=0, description="camera images forwarded per second, per key")
    trajectory_key: str = Field("ground_truth/torso_pose", description="pose whose history is /view/trajectory")
    memory: str | None = Field(None, description="visual memory folder: key-image poses and the current key image")


@plugin(name="live_view", params=LiveViewParams)
def live_view(node, params: LiveViewParams):
    """Serve the session to Foxglove: camera, tracked points, trajectory, key images, commands."""
    from vmrt.recording.liveview import LiveView, LiveViewOptions

    view = LiveView(node.namespace, LiveViewOptions(host=params.host, port=params.port,
                                                    image_rate_hz=params.image_rate_hz,
                                                    trajectory_key=params.trajectory_key, memory=params.memory))
    try:
        port = view.start()
    except Exception as e:
        raise VmrtError(f"node {node.name}: cannot serve on {params.host}:{params.port}: {e}") from None
    node.log.info("live view on ws://%s:%d (open it in Foxglove)", params.host, port)

    subs = [node.subscribe_raw(t, lambda s: view.on_sample(s.key, s.header, s.payload)) for t in params.topics]
    try:
        for _ev in node.events():
            pass
    finally:
        for s in subs:  # no sample reaches the view once it is stopped
            s.undeclare()
        view.stop()
