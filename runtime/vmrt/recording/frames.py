"""Teach frames from a recording: the camera images of a vmrt MCAP file as the input of
:func:`vmrt.memory.build.build_memory` (``vmrt memory build --recording``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vmrt.errors import VmrtError
from vmrt.memory.build import Frame
from vmrt.messages import Image, Pose
from vmrt.recording.reader import Recording


def frames_from_recording(path: str | Path, *, topic: str = "camera/top/image", branch: str = "main",
                          every: int = 1, pose_topic: str | None = None) -> list[Frame]:
    """Teach frames from a vmrt MCAP recording: the ``vmrt.Image`` messages on ``topic``
    (key suffix), every ``every``-th one, with their stamp and intrinsics.

    ``pose_topic``: a ``vmrt.Pose`` key suffix giving the camera's ground-truth pose (the
    latest one at or before each image is attached, evaluation only).
    """
    rec = Recording(path)
    topics = [topic] + ([pose_topic] if pose_topic else [])
    frames: list[Frame] = []
    pose = None
    n = 0
    for r in rec.messages(topics=topics):
        msg = r.message()
        if pose_topic and r.suffix == pose_topic and isinstance(msg, Pose):
            pose = msg
            continue
        if r.suffix != topic or not isinstance(msg, Image):
            continue
        if n % max(1, every) == 0:
            K = msg.K_matrix()
            if not np.any(K):
                raise VmrtError(f"{path}: {topic} image at {msg.stamp:.3f} s has no intrinsics K")
            T = pose.matrix() if pose is not None and hasattr(pose, "matrix") else None
            frames.append(Frame(float(msg.stamp), np.array(msg.array()), K, branch, T))
        n += 1
    if not frames:
        raise VmrtError(f"{path}: no vmrt.Image messages on {topic!r} (keys: {', '.join(rec.keys()) or 'none'})")
    return frames

