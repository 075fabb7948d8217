# The world of experiment 2 (the paper's Fig. 4): the open room of vmrt_sim (two pillars)
# with a branching memory taught along these routes, one branch each: a trunk that forks
# into three branches (north, middle, south; each leaves the fork straight ahead, so that
# its first key image joins the trunk's last) and a weave that leaves the fork, dips
# towards the south and merges into the middle branch near its end.
name: graph_room
size: [10, 10]
wall_height: 2.5
blocks:
  - {min: [1.7, 7.7], max: [2.3, 8.3]}
  - {min: [7.7, 1.7], max: [8.3, 2.3]}
routes:
  trunk: {shape: line, start: [0.8, 5.0], yaw: 0.0, length: 3.2}
  north: {points: [[4.0, 5.0], [4.5, 5.0], [5.6, 6.4], [9.0, 6.4]]}
  middle: {shape: line, start: [4.0, 5.0], yaw: 0.0, length: 5.0}
  south: {points: [[4.0, 5.0], [4.5, 5.0], [5.6, 3.6], [9.0, 3.6]]}
  weave: {points: [[4.0, 5.0], [4.8, 5.0], [6.0, 4.55], [7.6, 4.55], [8.6, 5.0], [8.9, 5.0]]}
start: [0.8, 5.0, 0.0]
