# The kinematic navigation with the lens covered from t = 14 s to t = 17 s (session time):
# the sim's image goes through a test double (camera_cover) that blackens it meanwhile.
extends: ../../../configs/kinematic.yaml
nodes:
  - name: sim
    remap: {image: camera/raw}
  - name: cover
    plugin: camera_cover
    params: {covered: [[14.0, 17.0]]}
  - name: mission
    params: {target: "one_turn:-6", localize_attempts: 6}
