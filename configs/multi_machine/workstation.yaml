# The workstation's share of configs/multi_machine/session.yaml:
#
#   vmrt up configs/multi_machine/workstation.yaml --host workstation
#
# robot.local is the robot's name as make_certs.sh put it in the router's certificate;
# another name or address: --set 'zenoh.connect=[tls/192.168.1.10:7447]'.
extends: session.yaml
zenoh:
  connect: [tls/robot.local:7447]
  config_file: configs/multi_machine/workstation_zenoh.json5
  credentials_file: configs/multi_machine/secrets/workstation.credentials
