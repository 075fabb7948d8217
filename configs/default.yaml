# The main job: the Nao walks to a goal by its visual memory (the paper's whole scheme).
#
#   vmrt up configs/default.yaml
#
# On the first start the memory of the corridor's one_turn route is taught in the simulator
# (a progress bar; cached in memory.path, reused after). Then, every stage its own process:
#   sim (MuJoCo, dynamic walking)  -> camera/top/image, joint_states, ground_truth/*
#   perception (Shi-Tomasi + ORB, LK tracks)  -> perception/features
#   localization (Algorithm 2), planning (eq. 1, Dijkstra): services for the mission
#   mission (Algorithm 1): localize, plan, hand the path over, follow it to the outcome
#   servoing (PBVS, Algorithm 3, eq. 3-8)  -> cmd/com_velocity
#   locomotion (Herdt MPC over piqp + PlaCo IK)  -> joint_targets -> sim
#   recorder -> recordings/nao-<time>.mcap
# The robot starts 0.4 m off the path and 10 degrees off its heading, about 6.5 m and one
# turn from the target; the session ends with the mission: exit 0 arrived, 1 failed.
#
# Swaps (each a config of its own in this folder, or --set):
#   IBVS:             --set servoing.plugin=ibvs                  (configs/ibvs.yaml)
#   PlaCo's walk:     --set locomotion.plugin=walking_placo       (configs/walking_placo.yaml)
#   another QP:       --set locomotion.params.qp_backend=qpsolvers:daqp   (configs/qp_daqp.yaml)
#   kinematic sim:    configs/kinematic.yaml (fast);  another world: configs/open_room.yaml
namespace: nao
memory:
  path: ~/.cache/vmrt/memories/corridor-one_turn
  teach: {world: corridor, route: one_turn, keyframe_fraction: 0.6}
nodes:
  - name: sim
    plugin: mujoco_sim
    params:
      world: corridor
      mode: dynamic
      start: [6.5, 1.4, -0.17]  # 0.4 m left of the path, 10 degrees off
      camera_hz: 10
      realtime_factor: 0        # as fast as the nodes keep up: lockstep with the walking and vision loops
      lockstep: true
      camera_lockstep: true
      reset_on_fall: true
  - name: perception
    plugin: perception
  - name: localization
    plugin: localization
    params: {memory: "${memory.path}", source: features}
  - name: planning
    plugin: planning
    params: {memory: "${memory.path}"}
  - name: servoing
    plugin: pbvs
    params: {memory: "${memory.path}"}
  - name: locomotion
    plugin: walking_mpc
    params: {rate_hz: 100, qp_backend: piqp}
  - name: mission
    plugin: mission
    restart: never
    ends_session: true
    params:
      memory: "${memory.path}"
      target: one_turn:end
      exit_on_outcome: true
      report_dir: recordings/mission
recording:
  enabled: true
  path: recordings/{namespace}-{time}.mcap
