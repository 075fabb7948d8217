# The main job (configs/default.yaml) on two machines that meet through `vmrt router`
# (README.md): the simulator, perception, servoing and locomotion on the robot, which keeps
# its control loop to itself; localization, planning, the mission and the recorder on the
# workstation. robot.yaml and workstation.yaml add each host's Zenoh settings:
#
#   robot:        vmrt up configs/multi_machine/robot.yaml --host robot
#   workstation:  vmrt up configs/multi_machine/workstation.yaml --host workstation
extends: ../default.yaml
zenoh:
  auth: session      # each host's own links demand its session's credentials
nodes:
  - {name: sim, host: robot}
  - {name: perception, host: robot}
  - {name: servoing, host: robot}
  - {name: locomotion, host: robot}
  - {name: localization, host: workstation}
  - {name: planning, host: workstation}
  - {name: mission, host: workstation}
  - name: recorder   # the recording section's node, placed on the workstation
    plugin: recorder
    host: workstation
    restart: never
    params: {path: "recordings/{namespace}-{time}.mcap"}
recording:
  enabled: false     # the recorder is the node above
