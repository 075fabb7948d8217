# The servo loop of configs/kinematic.yaml re-run on one of its recordings:
#
#   vmrt up configs/kinematic.yaml --set recording.path=run.mcap
#   vmrt replay run.mcap --check tests/assets/navigation/replay_check.yaml --rate 20
#
# Only perception and the servoing node (pbvs, its cmd on cmd/base_velocity) are left: the
# simulator is a source (check leaves it out), and the mission's path, like the camera
# images, joint states and clock, comes from the recording. Their fresh perception/features,
# servo/state, servo/camera_twist and cmd/base_velocity are compared with the recorded ones.
# memory.path must be the recorded session's (the path names it; the servoing node refuses
# a path for another memory).
extends: ../../../configs/kinematic.yaml
nodes:
  - name: localization
    enabled: false
  - name: planning
    enabled: false
  - name: mission
    enabled: false
