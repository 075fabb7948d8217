# replay_check.yaml with the PBVS translation gain lambda_t 3 % above its default (0.3):
# a changed servoing law, which `vmrt replay --check` must report as different.
extends: replay_check.yaml
nodes:
  - name: servoing
    params: {law: {lambda_t: 0.31}}
