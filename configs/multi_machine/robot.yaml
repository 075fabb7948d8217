# The robot's share of configs/multi_machine/session.yaml; the router runs on the robot too:
#
#   vmrt router --zenoh-config configs/multi_machine/router.json5
#   vmrt up configs/multi_machine/robot.yaml --host robot
extends: session.yaml
zenoh:
  connect: [tls/localhost:7447]   # the router, on this machine (its certificate names localhost)
  config_file: configs/multi_machine/robot_zenoh.json5
  credentials_file: configs/multi_machine/secrets/robot.credentials
