# The corridor world's walls with only its last leg as a teach route (3.5 m, the one_turn
# route after its turn): a memory that tests/test_servo_replay.py teaches in a fraction of
# the time of one_turn's.
name: corridor_end
size: [10, 10]
wall_height: 2.5
blocks:
  - {min: [0, 2], max: [8, 4]}
  - {min: [2, 6], max: [10, 8]}
routes:
  last_leg: {points: [[9, 1.5], [9, 5]]}
start: [9, 1.5, 1.5708]
