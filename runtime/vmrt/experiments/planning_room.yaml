# The planning case of experiment 2 (eq. (1) against beta = 0), a memory of its own so that
# the Fig. 4 memory (graph_room.yaml) and its cases stay as they are. Two branches from the
# same start to the same end: "corridor" goes straight through a 0.9 m wide corridor between
# two textured blocks (its close side walls leave the view fast: a key image every 0.12-0.3 m,
# and almost no rotation); "detour" goes around the north block along the open room (the far
# wall in view: a key image every 0.4-1.1 m on its long leg) with four turns of about 53
# degrees. In a taught memory every key image costs about the same (1 - s) (the key-image rule
# keeps each pair at about the same matched fraction), so beta = 0 counts key images and takes
# the detour; eq. (1) adds the detour's 230-odd degrees of rotation and takes the corridor.
# Each metre of corridor favours the detour under beta = 0: with a 4 m corridor the corridor was
# cheaper under both costs; blocks 6.3 m long balance the two margins (about 1.0 under beta = 0, 1.4
# under eq. (1); blocks 6.5 m long: 1.5 and 0.7, 6.1 m: 0.8 and 1.5).
name: planning_room
size: [13, 10]
wall_height: 2.5
blocks:
  - {min: [3.0, 5.45], max: [9.3, 6.0]}
  - {min: [3.0, 4.0], max: [9.3, 4.55]}
routes:
  corridor: {shape: line, start: [0.8, 5.0], yaw: 0.0, length: 11.0}
  detour: {points: [[0.8, 5.0], [1.4, 5.0], [2.6, 6.6], [9.7, 6.6], [10.9, 5.0], [11.8, 5.0]]}
start: [0.8, 5.0, 0.0]
