"""Message types: one schema each, every one with a timestamp and a sequence number.

A message is a keyword-only dataclass registered with :func:`message` under a stable,
dotted type name (``"vmrt.Image"``). The runtime fills two fields on every send:

- ``stamp``: the session clock in seconds when the message was made (simulated time when a
  simulator runs, see :mod:`vmrt.clock`); a publisher may set it itself (a camera frame
  carries the time it was rendered);
- ``seq``: a per-output counter starting at 0, so that a receiver or the recorder can count
  drops.

Field types are plain Python values (``float``, ``int``, ``str``, ``bool``, lists and dicts
of those), ``bytes``, ``numpy.ndarray`` and nested messages. One field of a message may
be declared its *blob* (``Image.data``): the codec ships it as the raw Zenoh payload, not
copied into the header, so an image crosses the bus with no more copies than raw bytes.

The annotations are the schema the codec checks every received message against (a message
off the bus is untrusted input): what an annotation cannot say is declared with the field,
as a :class:`Constraint` in its metadata (bounds of a number, the length of a list, an
array's dtype kinds and shape), and rules across fields in :meth:`Message.violation` (and
:meth:`Message.blob_violation` for the blob, which arrives apart from the header).

Frames follow one convention (see docs/conventions.md): ``world`` is z up; the robot
body frame is x forward, y left, z up; camera optical frames are z forward, x right,
y down. Quaternions are ``[x, y, z, w]`` (Foxglove's order).

Third-party packages add types with the same decorator; the names must be unique.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from vmrt.errors import VmrtError

#: type name -> message class
REGISTRY: dict[str, type[Message]] = {}

#: |stamp| at most this (s): a finite time that MCAP's u64 nanoseconds can hold (about
#: 1.8e10 s) with room; wall-clock stamps are ~1.8e9 s, simulated ones smaller
STAMP_LIMIT = 1e10
SEQ_LIMIT = (1 << 63) - 1
META = "vmrt"  # the key of a field's Constraint in its dataclass metadata


@dataclass(frozen=True)
class Constraint:
    """What a field's annotation cannot say, checked by the codec when a message is decoded.

    ``lo``/``hi``: inclusive bounds of a number (a bounded float is then finite); ``size``:
    the exact length of a list; ``kinds``: the numpy dtype kinds an array may have (``"f"``,
    ``"iu"``, ``"uf"``); ``shape``: an array's shape, None for a free dimension (so its
    number of dimensions); ``dtype``: what a list of numbers sent for an array becomes.
    """

    lo: float | None = None
    hi: float | None = None
    size: int | None = None
    kinds: str | None = None
    shape: tuple[int | None, ...] | None = None
    dtype: Any = None


def constraint(f: dataclasses.Field) -> Constraint | None:
    """The Constraint declared with a dataclass field, if any."""
    return f.metadata.get(META)


def _bounded(default: float, lo: float | None, hi: float | None):
    return field(default=default, metadata={META: Constraint(lo=lo, hi=hi)})


def _sized(n: int, value: float = 0.0):
    return field(default_factory=lambda: [value] * n, metadata={META: Constraint(size=n)})


def message(name: str, *, blob: str | None = None, version: int = 1, wall_time: tuple[str, ...] = ()):
    """Class decorator: make ``cls`` a registered, keyword-only message dataclass.

    ``name`` is the schema name written on the wire and in recordings; ``blob`` names a
    ``bytes`` field sent as the raw payload; ``version`` is bumped on incompatible change;
    ``wall_time`` names fields that say how long something took, not what it gave (they
    differ on every run: a regression check does not compare them).
    """

    def wrap(cls):
        if name in REGISTRY and REGISTRY[name].__qualname__ != cls.__qualname__:
            raise VmrtError(f"message type {name!r} is registered twice")
        dc = dataclass(kw_only=True, eq=False)(cls)
        dc.TYPE = name
        dc.VERSION = version
        dc.BLOB = blob
        dc.WALL_TIME = tuple(wall_time)
        REGISTRY[name] = dc
        return dc

    return wrap


@dataclass(kw_only=True, eq=False)
class Message:
    """Base of all messages: ``stamp`` (session-clock seconds) and ``seq`` (per output)."""

    TYPE: ClassVar[str] = "vmrt.Message"
    VERSION: ClassVar[int] = 1
    BLOB: ClassVar[str | None] = None
    WALL_TIME: ClassVar[tuple[str, ...]] = ()
    stamp: float = _bounded(0.0, -STAMP_LIMIT, STAMP_LIMIT)
    seq: int = _bounded(0, 0, SEQ_LIMIT)

    def violation(self) -> str | None:
        """The rule across fields this message breaks (``"2 names but 3 positions"``), or None.

        The codec calls it on every decoded message whose fields have their declared types
        (an override may rely on that): a message that breaks a rule is a DecodeError.
        Types that have such rules override it; keep it to a few scalar checks."""
        return None

    def blob_violation(self, size: int) -> str | None:
        """What is wrong with a blob of ``size`` bytes for this message (its header decoded), or None."""
        return None

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _values_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        )

    def to_dict(self) -> dict[str, Any]:
        """Fields as plain values (arrays as lists, bytes left as they are)."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}  # type: ignore[arg-type]


def _values_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
        )
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_values_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_values_equal(a[k], b[k]) for k in a)
    return bool(a == b)


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Message):
        return v.to_dict()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    return v


def _arr(dtype=np.float64, shape: tuple[int | None, ...] = (None,), kinds: str = "f"):
    """An array field: empty by default, of ``kinds`` and ``shape`` (None: any length)."""
    empty = tuple(0 if d is None else d for d in shape)
    return field(default_factory=lambda: np.zeros(empty, dtype=dtype),
                 metadata={META: Constraint(kinds=kinds, shape=shape, dtype=np.dtype(dtype))})


# --------------------------------------------------------------------------- time, health


@message("vmrt.Clock")
class Clock(Message):
    """The session clock, published by the simulator (``stamp`` is the simulated time)."""

    realtime_factor: float = 1.0  # simulated seconds per wall second over the last second


@message("vmrt.NodeStatus", version=3)  # 2: dropped; 3: rejected
class NodeStatus(Message):
    """A node's health, once a second on ``@status/<node>``: what it sent and received.

    ``rejected`` counts the messages the plugin refused, or corrected, for what they mean
    (``cmd/base_velocity: non-finite``, ``joint_targets: outside the joint limits``): they
    decoded, but were not acted on as they were (see :meth:`vmrt.node.Node.reject`).
    """

    node: str = ""
    plugin: str = ""
    pid: int = 0
    state: str = "running"  # starting | running | stopping
    published: dict[str, int] = field(default_factory=dict)  # key -> messages sent
    received: dict[str, int] = field(default_factory=dict)  # key -> messages received
    decode_errors: dict[str, int] = field(default_factory=dict)  # key -> undecodable payloads
    dropped: dict[str, int] = field(default_factory=dict)  # input key -> dropped for newer (a full queue)
    rejected: dict[str, int] = field(default_factory=dict)  # "key: why" -> refused or corrected for their meaning


@message("vmrt.Event")
class Event(Message):
    """A discrete event: ``kind`` is a short machine name (``fall``, ``reset``, ...)."""

    kind: str = ""
    text: str = ""
    data: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- sensors


@message("vmrt.Image", blob="data")
class Image(Message):
    """A camera image with its intrinsics (pinhole ``K``, row-major 3x3).

    ``encoding`` is ``rgb8``, ``bgr8`` or ``mono8``; ``step`` is the row length in bytes.
    """

    width: int = 0
    height: int = 0
    encoding: str = "rgb8"
    step: int = 0
    frame_id: str = "camera_top"
    K: list[float] = _sized(9)
    D: list[float] = field(default_factory=list)  # distortion (plumb_bob k1 k2 p1 p2 k3), empty = none
    data: bytes = b""

    CHANNELS: ClassVar[dict[str, int]] = {"rgb8": 3, "bgr8": 3, "mono8": 1}
    MAX_SIDE: ClassVar[int] = 1 << 16  # px; a row of 3 x 65536 bytes at most

    def violation(self) -> str | None:
        c = self.CHANNELS.get(self.encoding)
        if c is None:
            return f"unknown encoding {self.encoding!r} (known: {', '.join(self.CHANNELS)})"
        if not (0 <= self.width <= self.MAX_SIDE and 0 <= self.height <= self.MAX_SIDE
                and self.width * c <= self.step <= 3 * self.MAX_SIDE):
            return (f"a {self.width} x {self.height} {self.encoding} image in rows of {self.step} bytes (sides "
                    f"at most {self.MAX_SIDE} px, rows from {c} x width to {3 * self.MAX_SIDE} bytes)")
        return None

    def blob_violation(self, size: int) -> str | None:
        if size != self.step * self.height:
            return f"{size} bytes of pixels for {self.height} rows of {self.step} bytes"
        return None

    @classmethod
    def from_array(cls, array: np.ndarray, K: np.ndarray | None = None, *, encoding: str | None = None,
                   frame_id: str = "camera_top", stamp: float = 0.0) -> Image:
        """Wrap an (H, W, 3) or (H, W) uint8 array; ``K`` a 3x3 intrinsic matrix."""
        a = np.ascontiguousarray(array, dtype=np.uint8)
        if a.ndim == 2:
            enc = encoding or "mono8"
        elif a.ndim == 3 and a.shape[2] == 3:
            enc = encoding or "rgb8"
        else:
            raise VmrtError(f"Image.from_array: expected (H, W) or (H, W, 3) uint8, got shape {a.shape}")
        k = [0.0] * 9 if K is None else [float(x) for x in np.asarray(K, dtype=float).reshape(9)]
        return cls(width=a.shape[1], height=a.shape[0], encoding=enc, step=a.strides[0],
                   frame_id=frame_id, K=k, data=a.tobytes(), stamp=stamp)

    def array(self) -> np.ndarray:
        """The pixels as a read-only (H, W, C) or (H, W) uint8 view; no copy."""
        try:
            c = self.CHANNELS[self.encoding]
        except KeyError:
            raise VmrtError(f"Image: unknown encoding {self.encoding!r} (known: {', '.join(self.CHANNELS)})") from None
        if self.step < self.width * c or len(self.data) < self.step * self.height:
            raise VmrtError(
                f"Image: {len(self.data)} bytes do not hold {self.height} rows of step {self.step} "
                f"({self.width} x {self.height} {self.encoding})"
            )
        shape = (self.height, self.width, c) if c > 1 else (self.height, self.width)
        if self.step == self.width * c and len(self.data) == self.step * self.height:  # packed rows
            return np.frombuffer(self.data, dtype=np.uint8).reshape(shape)
        rows = np.frombuffer(self.data, dtype=np.uint8, count=self.step * self.height).reshape(self.height, self.step)
        return rows[:, : self.width * c].reshape(shape)

    def K_matrix(self) -> np.ndarray:
        return np.asarray(self.K, dtype=np.float64).reshape(3, 3)


@message("vmrt.JointState")
class JointState(Message):
    """Measured joint positions (rad), velocities (rad/s) and efforts (N m), by name."""

    names: list[str] = field(default_factory=list)
    position: np.ndarray = _arr()
    velocity: np.ndarray = _arr()  # empty when not measured (as in ROS), else one per name
    effort: np.ndarray = _arr()

    def violation(self) -> str | None:
        n = len(self.names)
        if len(self.position) != n:
            return f"{n} names but {len(self.position)} positions"
        for what, a in (("velocities", self.velocity), ("efforts", self.effort)):
            if len(a) not in (0, n):
                return f"{n} names but {len(a)} {what} (one per name, or none)"
        return None


@message("vmrt.JointTargets")
class JointTargets(Message):
    """Joint position targets (rad) for the position servos, by name."""

    names: list[str] = field(default_factory=list)
    position: np.ndarray = _arr()

    def violation(self) -> str | None:
        if len(self.position) != len(self.names):
            return f"{len(self.names)} names but {len(self.position)} positions"
        return None


@message("vmrt.Pose")
class Pose(Message):
    """The pose of ``child_frame_id`` in ``frame_id``: position (m) and quaternion [x, y, z, w]."""

    frame_id: str = "world"
    child_frame_id: str = ""
    position: list[float] = _sized(3)
    orientation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0], metadata={META: Constraint(size=4)})

    @classmethod
    def from_matrix(cls, T: np.ndarray, *, frame_id: str = "world", child_frame_id: str = "",
                    stamp: float = 0.0) -> Pose:
        from vmrt.transforms import quat_from_matrix

        T = np.asarray(T, dtype=float)
        return cls(frame_id=frame_id, child_frame_id=child_frame_id, stamp=stamp,
                   position=[float(x) for x in T[:3, 3]],
                   orientation=[float(x) for x in quat_from_matrix(T[:3, :3])])

    def matrix(self) -> np.ndarray:
        from vmrt.transforms import matrix_from_quat

        T = np.eye(4)
        T[:3, :3] = matrix_from_quat(np.asarray(self.orientation, dtype=float))
        T[:3, 3] = self.position
        return T


# --------------------------------------------------------------------------- commands


@message("vmrt.VelocityCommand")
class VelocityCommand(Message):
    """A planar velocity reference in the robot body frame (CoM or base): m/s and rad/s."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0


@message("vmrt.Twist")
class Twist(Message):
    """A 6-D velocity (for example the camera velocity nu_c of eq. 7) in ``frame_id``."""

    frame_id: str = ""
    linear: list[float] = _sized(3)
    angular: list[float] = _sized(3)


# --------------------------------------------------------------------------- perception


@message("vmrt.Features", version=2, wall_time=("compute_ms",))  # 2: descriptors, tracked, image geometry
class Features(Message):
    """The interest points of one camera frame (perception): positions, stable track ids,
    descriptors of ``method`` computed at those positions, and the image they came from.

    ``ids`` are stable across frames for a tracked point (pyramidal LK); ``tracked[i]`` is
    False for a point detected in this frame. ``descriptors`` row i describes point i
    (uint8 for binary methods such as ORB, float32 for SIFT); (N, 0) when not computed.
    ``stamp`` is the image's stamp, ``image_seq`` its sequence number.
    """

    frame_id: str = "camera_top"
    image_seq: int = 0  # seq of the image they were computed on
    method: str = ""
    width: int = 0  # the image's size in pixels
    height: int = 0
    K: list[float] = _sized(9)  # the image's intrinsics
    points: np.ndarray = _arr(np.float32, (None, 2))  # (N, 2) px
    ids: np.ndarray = _arr(np.int64, kinds="iu")
    tracked: np.ndarray = _arr(np.bool_, kinds="b")  # (N,) from the previous frame
    descriptors: np.ndarray = _arr(np.uint8, (None, None), kinds="uf")  # (N, D)
    compute_ms: float = 0.0  # wall ms the perception node spent on this image

    def violation(self) -> str | None:
        n = len(self.points)
        if len(self.ids) != n or len(self.tracked) != n:
            return f"{n} points but {len(self.ids)} ids and {len(self.tracked)} tracked flags"
        if len(self.descriptors) != n and self.descriptors.size:
            return f"{n} points but {len(self.descriptors)} descriptors"
        return None


@message("vmrt.ServoState", version=2, wall_time=("compute_ms",))  # 2: status, errors, image stamp, path
class ServoState(Message):
    """Path-following state (Algorithm 3), one per servo iteration: the current key image
    and its index in the path, the error of eq. (8), h(t) of eq. (7), the law's error.

    ``status``: ``idle`` (no path) | ``following`` | ``holding`` (a bad frame: the last
    reference decays) | ``arrived`` | ``lost``. ``image_stamp`` is the stamp of the image
    the iteration used (latency = this message's stamp minus it, on the sim clock).
    """

    status: str = "idle"
    key_image: int = -1
    path_index: int = 0
    path_length: int = 0
    path: list[int] = field(default_factory=list)
    goal_id: int = 0  # the FollowRequest's: which goal this path serves
    epsilon_px: float = 0.0  # mean point error, eq. (8)
    h: float = 1.0  # transition function h(t), eq. (7)
    n_points: int = 0  # verified matches with the current key image
    below_threshold_count: int = 0  # consecutive iterations with epsilon < T_eps
    iteration: int = 0  # servo iterations in the current subtask
    t_norm: float = 0.0  # ||t|| of the current decomposition (units of the plane distance)
    theta_deg: float = 0.0  # rotation angle to the current key image
    law: str = ""  # pbvs | ibvs
    image_stamp: float = 0.0
    text: str = ""
    compute_ms: float = 0.0  # wall ms of this iteration in the servoing node


@message("vmrt.FollowRequest")
class FollowRequest(Message):
    """What the servoing node is to follow: a visual path (key-image ids of ``memory``).

    An empty ``path`` stops it (zero velocity). ``goal_id`` names the goal the path serves
    (the mission's counter), so a progress report can be told from an older one.
    """

    path: list[int] = field(default_factory=list)
    memory: str = ""  # the memory folder the ids refer to (checked against the node's)
    goal_id: int = 0


@message("vmrt.GotoRequest")
class GotoRequest(Message):
    """A navigation goal for the mission: a key-image id or a named place of the memory."""

    target: str = ""


@message("vmrt.MissionState")
class MissionState(Message):
    """The navigation mission (Algorithm 1): where it stands and how it ended.

    ``stage``: ``idle`` | ``localizing`` | ``planning`` | ``following`` | ``arriving`` (the
    last key image reached: the robot settles) | ``recovering`` | ``done``. ``outcome`` is
    empty while running, else ``arrived`` or ``failed`` (``text`` says why).
    ``distance_left_images`` counts key images still to reach; ``distance_left_cost`` is the
    eq. (1) cost of the rest of the path.
    """

    goal_id: int = 0
    stage: str = "idle"
    target: str = ""
    target_id: int = -1
    path: list[int] = field(default_factory=list)
    key_image: int = -1
    path_index: int = 0
    distance_left_images: int = 0
    distance_left_cost: float = 0.0
    recoveries: int = 0
    outcome: str = ""
    text: str = ""


# --------------------------------------------------------------------------- services


@message("vmrt.ResetRequest")
class ResetRequest(Message):
    """Put the robot at (x, y, yaw) in the world, standing."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0


@message("vmrt.Reply")
class Reply(Message):
    """A generic service answer."""

    ok: bool = True
    text: str = ""
    data: dict[str, Any] = field(default_factory=dict)


@message("vmrt.LocalizeRequest")
class LocalizeRequest(Message):
    """Localize an image (or, when ``image`` is None, the latest camera image) against the memory."""

    target: int | None = None  # target key image id (used by the branch rule of Algorithm 2)
    image: Image | None = None


@message("vmrt.LocalizeReply", version=2)  # 2: confidence
class LocalizeReply(Message):
    """Algorithm 2's answer and its diagnostics; ``confidence`` (0-1) is the acceptance
    model's confidence in the chosen key image (when not localized: the best of any key image
    that passed mu; 0 when none did)."""

    ok: bool = False
    key_image: int | None = None
    rule: str = ""  # one of vmrt.memory.localization.RULES, or no_image | error
    candidates: list[dict[str, Any]] = field(default_factory=list)
    elapsed_s: float = 0.0
    text: str = ""
    confidence: float = _bounded(0.0, 0.0, 1.0)


@message("vmrt.PlanRequest")
class PlanRequest(Message):
    start: int = 0
    goal: int = 0
    planner: str = ""  # empty: the plugin's configured planner


@message("vmrt.Path")
class Path(Message):
    """A visual path: the key-image sequence I* and its cost (eq. 1 sums)."""

    ok: bool = True
    nodes: list[int] = field(default_factory=list)
    cost: float = 0.0
    planner: str = ""
    text: str = ""


def type_for(name: str) -> type[Message]:
    try:
        return REGISTRY[name]
    except KeyError:
        raise VmrtError(f"unknown message type {name!r} (known: {', '.join(sorted(REGISTRY))})") from None


# --------------------------------------------------------------------------- JSON schema


def json_schema(cls: type[Message]) -> dict[str, Any]:
    """A JSON Schema of the message as :func:`Message.to_dict` renders it (for MCAP, docs)."""
    hints = typing.get_type_hints(cls)
    props = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        props[f.name] = _schema_of(hints.get(f.name, Any))
    return {"title": cls.TYPE, "type": "object", "properties": props}


def _schema_of(tp: Any) -> dict[str, Any]:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is float:
        return {"type": "number"}
    if tp is int:
        return {"type": "integer"}
    if tp is bool:
        return {"type": "boolean"}
    if tp is str:
        return {"type": "string"}
    if tp is bytes:
        return {"type": "string", "contentEncoding": "base64"}
    if tp is np.ndarray:
        return {"type": "array"}
    if origin in (list, tuple):
        return {"type": "array", "items": _schema_of(args[0]) if args else {}}
    if origin is dict:
        return {"type": "object"}
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        opts = [a for a in args if a is not type(None)]
        inner = _schema_of(opts[0]) if len(opts) == 1 else {}
        return {"anyOf": [inner, {"type": "null"}]}
    if isinstance(tp, type) and issubclass(tp, Message):
        return json_schema(tp)
    return {}
