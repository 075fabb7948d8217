# A scripted walk: the MuJoCo Nao walking the corridor along a scripted CoM velocity (no
# vision; the walking pattern generator and the simulator alone).
#
#   vmrt up configs/scripted_walk.yaml
#
# sim (dynamic physics, camera at 10 Hz, simulated clock)
#   -> joint_states, ground_truth/torso_pose
# commander (a scripted CoM velocity reference, in place of the visual servoing node)
#   -> cmd/com_velocity
# locomotion (Herdt MPC over a QP + PlaCo whole-body IK) -> joint_targets -> sim
#
# Swap the walking pattern generator:  --set locomotion.plugin=walking_placo
# Swap the QP solver of the MPC:       --set locomotion.params.qp_backend=qpsolvers:quadprog
# Record the session:                  --record out.mcap      (or recording.enabled=true)
namespace: nao
nodes:
  - name: sim
    plugin: mujoco_sim
    params:
      world: corridor
      mode: dynamic
      camera_hz: 10
      realtime_factor: 1.0
      lockstep: true          # physics waits for the controller's targets each tick
      reset_on_fall: true
  - name: locomotion
    plugin: walking_mpc
    params:
      rate_hz: 100
      qp_backend: piqp
  - name: commander
    plugin: velocity_script
    params:                   # up and down the corridor's first leg, forever
      start_delay_s: 2.0
      loop: true
      steps:
        - {duration: 45, vx: 0.1}     # 4.5 m forward
        - {duration: 4, vy: 0.05}     # 0.2 m to the left
        - {duration: 10.5, wz: 0.3}   # half a turn
        - {duration: 45, vx: 0.1}
        - {duration: 4, vy: 0.05}
        - {duration: 10.5, wz: 0.3}
recording:
  enabled: false
  path: recordings/{namespace}-{time}.mcap
