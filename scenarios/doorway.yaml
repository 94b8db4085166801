name: doorway
description: >
  A wall splits the room, with a 1.2 m door in the middle. The robot has to go through the door while a
  Bandai walker (test split) comes through it from the other side, hidden by the wall until they reach it;
  beyond the door a CMU walker (test split) crosses the robot's way to the goal. Both walk on before
  and after their clips (on_end: loop).
arena:
  size_m: [12.0, 8.0]
  walls: true
  boxes:
    - {x: 0.5, y: 2.3, yaw_rad: 0.0, size_m: [0.2, 3.4, 1.2]}   # wall above the door (y 0.6 .. 4.0)
    - {x: 0.5, y: -2.3, yaw_rad: 0.0, size_m: [0.2, 3.4, 1.2]}  # wall below the door (y -4.0 .. -0.6)
robot:
  start: {x: -4.0, y: -1.5, yaw_rad: 0.0}
  goal: {x: 4.0, y: 1.0}
people:
  - clip: "bandai:dataset-2_walk_normal_018"  # Bandai dataset 2, walk, normal style (test split)
    placement: {x: 5.2, y: 0.1, heading_rad: 3.1416}
    time_offset_s: 0.7
    on_end: loop
  - clip: "cmu:05_01"  # subject 5, walk (test split)
    placement: {x: 3.0, y: -3.5, heading_rad: 1.5708}
    time_offset_s: 5.0
    on_end: loop
sensor: kinect-metrabs
time_limit_s: 25.0
seed: 5
