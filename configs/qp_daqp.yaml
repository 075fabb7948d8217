# The main job with another QP solver under the walking MPC (daqp through qpsolvers;
# `vmrt plugins` lists the installed backends).
#
#   vmrt up configs/qp_daqp.yaml
extends: default.yaml
nodes:
  - name: locomotion
    params: {qp_backend: "qpsolvers:daqp"}
