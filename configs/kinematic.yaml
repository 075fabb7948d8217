# The main job on the kinematic simulator: the base moved holonomically by the servoing
# node's velocity (no physics, no walking; a gait-like head sway), the same camera, memory
# and mission. Fast: for vision and servoing experiments.
#
#   vmrt up configs/kinematic.yaml
extends: default.yaml
nodes:
  - name: sim
    params: {mode: kinematic, lockstep: false, sway: true}
  - name: locomotion
    enabled: false
  - name: servoing
    remap: {cmd: cmd/base_velocity}
