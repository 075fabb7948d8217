# The main job with PlaCo's own walk pattern generator instead of the Herdt MPC
# (same as --set locomotion.plugin=walking_placo).
#
#   vmrt up configs/walking_placo.yaml
extends: default.yaml
nodes:
  - name: locomotion
    plugin: walking_placo
