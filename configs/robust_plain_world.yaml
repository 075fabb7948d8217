# The main job on the kinematic simulator in the plain office (painted walls, identical doors,
# 50-200 corners a view) seen through the camera model: sensor noise and motion blur on, as a
# Nao's camera would give them (docs/sim.md, "The camera model"). The condition of the
# robustness targets (tools/bench_robustness.py, "plain+noise+blur").
#
#   vmrt up configs/robust_plain_world.yaml
#   vmrt up configs/robust_plain_world.yaml --set 'sim.params.camera={"noise": {"enabled": true}}'   (noise only)
#
# On the first start the memory of the plain office's one_turn route is taught through the
# same camera model (a real robot teaches with its own camera): `camera` is declared once here
# and used by the teach drive and by the sim node.
extends: kinematic.yaml
memory:
  path: ~/.cache/vmrt/memories/plain_office-one_turn
  teach:
    world: plain_office
    route: one_turn
    keyframe_fraction: 0.6
    camera: &camera
      noise: {enabled: true}  # shot + read noise at the gain (the Nao V5's MT9M114 figures)
      blur: {enabled: true}   # the camera's own motion over the exposure (1/60 s)
nodes:
  - name: sim
    params:
      world: plain_office
      start: [2.5, 1.8, -0.17]  # 0.3 m left of the path, 10 degrees off
      camera: *camera
  - name: mission
    params: {target: "one_turn:end"}
