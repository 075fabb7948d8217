"""The Foxglove layout of a navigation session (``configs/foxglove/navigation.json``).

It works live (``vmrt up configs/default.yaml --view``, Foxglove connected to
ws://127.0.0.1:8765) and on a recording opened in Foxglove, since both carry the same
topics (:mod:`vmrt.recording.liveview`, :mod:`vmrt.recording.transcode`):

- the camera with the tracked points drawn on it (``/perception/features/annotations``),
- the current key image of the servoing node (``/view/key_image``),
- a 3D view of the key images' poses and the walked path, following the camera frame,
- the CoM velocity reference and the servoing error over time (eq. 8 epsilon, h(t)),
- the mission's state (stage, key image k of N, what is left, outcome).

Regenerate the file with ``python -m vmrt.recording.layout > configs/foxglove/navigation.json``
(a test checks that the committed file is what this module writes).
"""

from __future__ import annotations

from vmrt.recording.transcode import view_topic


def navigation_layout() -> str:
    """The layout as Foxglove's JSON (foxglove-sdk's ``foxglove.layouts``, indented)."""
    import json

    import foxglove.layouts as fl

    def image(topic: str, title: str, annotations: tuple[str, ...] = ()):
        mode = fl.ImageModeConfig(image_topic=view_topic(topic),
                                  annotations={a: fl.ImageAnnotationSettings(visible=True) for a in annotations})
        return fl.ImagePanel(title=title, config=fl.ImageConfig(image_mode=mode))

    def plot(title: str, series: list[tuple[str, str]]):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label, enabled=True) for v, label in series], show_legend=True))

    poses = fl.BaseRendererPosesTopicSettings(visible=True)
    world = fl.ThreeDeePanel(title="key images and the walked path", config=fl.ThreeDeeConfig(
        topics={"/view/memory/key_poses": poses, "/view/trajectory": poses,
                view_topic("ground_truth/camera_pose"): poses},
        follow_tf="camera_top", fixed_frame="world"))
    v = view_topic("cmd/com_velocity")
    velocity = [(f"{v}.vx", "vx m/s"), (f"{v}.vy", "vy m/s"), (f"{v}.wz", "wz rad/s")]
    s = view_topic("servo/state")
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=image("camera/top/image", "camera, tracked points",
                                                 (view_topic("perception/features") + "/annotations",))),
        fl.SplitItem(proportion=3, content=image("view/key_image", "current key image")),
    ])
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=4, content=world),
        fl.SplitItem(proportion=2, content=plot("CoM velocity reference (eq. 4)", velocity)),
        fl.SplitItem(proportion=2, content=plot("servoing: eq. (8) and h(t)",
                                                [(f"{s}.epsilon_px", "epsilon px"), (f"{s}.h", "h(t)"),
                                                 (f"{s}.path_index", "key image index")])),
        fl.SplitItem(proportion=2, content=fl.RawMessagesPanel(
            title="mission", config=fl.RawMessagesConfig(topic_path=view_topic("mission/state")))),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=left), fl.SplitItem(proportion=1, content=right)]))
    return json.dumps(json.loads(layout.to_json()), indent=1)


if __name__ == "__main__":
    print(navigation_layout())
