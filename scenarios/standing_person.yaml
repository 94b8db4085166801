name: standing_person
description: >
  A person stands in the middle of the robot's path, moving only their arms (CMU subject 2,
  "wash self"), beside a box; the robot has to go around them.
arena:
  size_m: [10.0, 8.0]
  walls: true
  boxes:
    - {x: 0.0, y: -1.6, yaw_rad: 0.0, size_m: [1.2, 0.6, 0.8]}
robot:
  start: {x: -3.5, y: 0.0, yaw_rad: 0.0}
  goal: {x: 3.5, y: 0.0}
people:
  - clip: "cmu:02_10"  # subject 2, wash self (standing in place)
    placement: {x: 0.0, y: 0.1, heading_rad: 3.1416}
    on_end: loop
sensor: perfect
time_limit_s: 25.0
seed: 3
