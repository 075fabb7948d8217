# The kinematic simulator alone (no camera, no other node): the tests send it commands as a
# raw Zenoh client would, wrong-typed and non-finite ones among them.
namespace: untrusted_kin
grace_s: 2.0
nodes:
  - name: sim
    plugin: mujoco_sim
    restart: never            # a crash must show as a failure, not be hidden by a restart
    params: {world: open_room, mode: kinematic, camera_hz: 0, sway: false, start: [2.0, 5.0, 0.0],
             cmd_timeout: 1.0, state_hz: 20}
