# The main job with image-based visual servoing instead of PBVS (same as --set servoing.plugin=ibvs).
#
#   vmrt up configs/ibvs.yaml
extends: default.yaml
nodes:
  - name: servoing
    plugin: ibvs
    params: {memory: "${memory.path}"}
