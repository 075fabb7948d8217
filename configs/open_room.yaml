# The main job in a second world: the uncluttered room with two pillars, along its
# S-curve (7.8 m, two bends). The memory is taught on the first start like the default's.
#
#   vmrt up configs/open_room.yaml
extends: default.yaml
memory:
  path: ~/.cache/vmrt/memories/open_room-s_curve
  teach: {world: open_room, route: s_curve, keyframe_fraction: 0.6}
nodes:
  - name: sim
    params:
      world: open_room
      start: [2.05, 5.15, 0.35]  # 0.4 m right of the curve, 10 degrees off
  - name: mission
    params: {target: "s_curve:end"}
