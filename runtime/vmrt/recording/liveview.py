"""The live view: a running session served to Foxglove over its WebSocket protocol.

Every received key is forwarded on topic ``/<suffix>`` in the same representation as in
a recording (:mod:`.transcode`: ``foxglove.RawImage``, ``foxglove.PoseInFrame``, JSON
with a JSON schema), so a Foxglove layout made for a recording works live. On top:

- ``/tf``: ``foxglove.FrameTransform`` of every Pose with a child frame;
- ``/view/trajectory``: ``foxglove.PosesInFrame``, the history of the pose on
  ``trajectory_key`` (the robot's path), thinned to one pose per ``trajectory_step_m``;
- ``/<features key>/annotations``: ``foxglove.ImageAnnotations``, the tracked points of
  every ``vmrt.Features`` message, drawn on the camera image;
- with a visual memory (``memory`` param): ``/view/memory/key_poses``
  (``foxglove.PosesInFrame`` of the key images' camera poses, re-sent every second) and
  ``/view/key_image`` (``foxglove.RawImage``, the current key image of ``ServoState``).

Camera images are forwarded at most ``image_rate_hz`` per key; nothing is encoded for a
channel that no client subscribes to. The server binds to 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from vmrt import bus, codec
from vmrt.errors import DecodeError
from vmrt.messages import Features, Image, Message, Pose, ServoState
from vmrt.recording import transcode as tc

log = logging.getLogger("vmrt.liveview")


@dataclass
class LiveViewOptions:
    host: str = "127.0.0.1"
    port: int = 8765
    image_rate_hz: float = 10.0
    trajectory_key: str = "ground_truth/torso_pose"
    trajectory_step_m: float = 0.02
    trajectory_max: int = 5000
    memory: str | None = None
    exclude: list[str] = field(default_factory=list)


def _pb(name: str):
    import importlib

    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


class LiveView:
    """Forward decoded session samples to a Foxglove WebSocket server."""

    def __init__(self, namespace: str, options: LiveViewOptions | None = None) -> None:
        import foxglove

        self.fg = foxglove
        self.namespace = namespace
        self.opt = options or LiveViewOptions()
        self.ctx = foxglove.Context()
        self.server = None
        self._channels: dict[str, object] = {}
        self._last_image: dict[str, float] = {}
        self._trajectory: list[Pose] = []
        self._traj_sent = 0.0
        self._mem_sent = 0.0
        self._lock = threading.Lock()
        self._key_image = None
        self.memory = None
        self.forwarded = 0
        if self.opt.memory:
            from vmrt.memory.storage import load_memory

            self.memory = load_memory(self.opt.memory, load_images=True)

    def start(self) -> int:
        self.server = self.fg.start_server(name=f"vmrt {self.namespace}", host=self.opt.host, port=self.opt.port,
                                           context=self.ctx)
        return int(self.server.port)

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None

    # -- channels -------------------------------------------------------------------------
    def _channel(self, topic: str, sd: tc.SchemaDef):
        ch = self._channels.get(topic)
        if ch is None:
            schema = self.fg.Schema(name=sd.name, encoding=sd.encoding, data=sd.data)
            ch = self.fg.Channel(topic, schema=schema, message_encoding=sd.message_encoding, context=self.ctx)
            self._channels[topic] = ch
        return ch

    def topics(self) -> list[str]:
        return sorted(self._channels)

    # -- samples --------------------------------------------------------------------------
    def on_sample(self, key: str, header: bytes, payload: bytes) -> None:
        """A Zenoh sample (from any thread)."""
        try:
            msg = codec.decode(header, payload, where=key)
        except DecodeError:
            return
        with self._lock:
            self.handle(bus.suffix_of(self.namespace, key), msg)

    def handle(self, suffix: str, msg: Message) -> None:
        now = time.time_ns()
        ch = self._channel(tc.view_topic(suffix), tc.view_schema(type(msg)))
        send = ch.has_sinks()
        if isinstance(msg, Image) and send:
            t = time.monotonic()
            if t - self._last_image.get(suffix, -1e9) < 1.0 / max(self.opt.image_rate_hz, 1e-6):
                send = False
            else:
                self._last_image[suffix] = t
        if send:
            ch.log(tc.to_view(msg), log_time=now)
            self.forwarded += 1
        if isinstance(msg, Pose):
            if msg.child_frame_id:
                tf = self._channel(tc.TF_TOPIC, tc.tf_schema())
                if tf.has_sinks():
                    tf.log(tc.to_frame_transform(msg), log_time=now)
            if suffix == self.opt.trajectory_key.strip("/"):
                self._add_trajectory(msg, now)
        elif isinstance(msg, Features):
            self._annotations(suffix, msg, now)
        elif isinstance(msg, ServoState):
            self._servo(msg, now)
        self._memory_poses(now)

    def _add_trajectory(self, p: Pose, now: int) -> None:
        tr = self._trajectory
        if not tr or math.dist(tr[-1].position, p.position) >= self.opt.trajectory_step_m:
            tr.append(p)
            if len(tr) > self.opt.trajectory_max:
                del tr[: len(tr) - self.opt.trajectory_max]
        if time.monotonic() - self._traj_sent < 0.5:
            return
        self._traj_sent = time.monotonic()
        self._log_poses("/view/trajectory", p.frame_id, tr, now, stamp=p.stamp)

    def _log_poses(self, topic: str, frame_id: str, poses, now: int, stamp: float | None = None) -> None:
        """One foxglove.PosesInFrame of ``poses`` on ``topic`` (built only if someone listens)."""
        PosesInFrame = _pb("PosesInFrame")
        ch = self._channel(topic, tc.protobuf_schema(PosesInFrame))
        if not ch.has_sinks():
            return
        m = PosesInFrame(frame_id=frame_id)
        if stamp is not None:
            tc._set_time(m.timestamp, stamp)
        for q in poses:
            tc._fill_pose(m.poses.add(), q)
        ch.log(m.SerializeToString(), log_time=now)

    def _annotations(self, suffix: str, f: Features, now: int) -> None:
        ImageAnnotations = _pb("ImageAnnotations")
        ch = self._channel(f"/{suffix}/annotations", tc.protobuf_schema(ImageAnnotations))
        if not ch.has_sinks():
            return
        m = ImageAnnotations()
        pts = m.points.add()
        tc._set_time(m.points[0].timestamp, f.stamp)
        pts.type = 1  # POINTS
        pts.thickness = 4.0
        pts.outline_color.g, pts.outline_color.a = 1.0, 1.0
        for x, y in np.asarray(f.points, dtype=float).reshape(-1, 2):
            p = pts.points.add()
            p.x, p.y = float(x), float(y)
        ch.log(m.SerializeToString(), log_time=now)

    def _servo(self, s: ServoState, now: int) -> None:
        if self.memory is None or s.key_image < 0 or s.key_image == self._key_image:
            return
        if s.key_image not in self.memory:
            return
        key = self.memory.key(s.key_image)
        if key.image is None:
            return
        self._key_image = s.key_image
        img = Image.from_array(key.image, key.K, stamp=s.stamp)
        ch = self._channel("/view/key_image", tc.view_schema(Image))
        ch.log(tc.to_view(img), log_time=now)

    def _memory_poses(self, now: int) -> None:
        if self.memory is None or time.monotonic() - self._mem_sent < 1.0:
            return
        self._mem_sent = time.monotonic()
        poses = (Pose.from_matrix(k.T_world_camera) for k in self.memory if k.T_world_camera is not None)
        self._log_poses("/view/memory/key_poses", "world", poses, now)
