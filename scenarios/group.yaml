name: group
description: >
  Three people (two CMU subjects and a Bandai walker, all of the test split) cross the robot's path
  diagonally side by side, coming from ahead on its left (so that a forward sensor sees them coming); a fourth, on the native Bandai skeleton, comes towards the robot from the
  goal. Everyone walks on before and after their clip (on_end: loop), in and out through the walls.
arena:
  size_m: [14.0, 12.0]
  walls: true
robot:
  start: {x: -5.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 5.0, y: 0.0}
people:
  - clip: "cmu:02_02"  # subject 2, walk (test split)
    placement: {x: 1.46, y: 3.18, heading_rad: -2.0}
    time_offset_s: 3.35
    on_end: loop
  - clip: "cmu:08_02"  # subject 8, walk (test split)
    placement: {x: 2.26, y: 3.18, heading_rad: -2.0}
    time_offset_s: 3.33
    on_end: loop
  - clip: "bandai:dataset-1_walk_proud_002"  # Bandai dataset 1, walk, proud style (test split)
    placement: {x: 3.06, y: 3.18, heading_rad: -2.0}
    time_offset_s: 2.6
    on_end: loop
  - clip: "bandai:dataset-2_walk_normal_002"  # Bandai dataset 2, walk, normal style (test split)
    skeleton: native
    placement: {x: 5.5, y: -1.0, heading_rad: 3.0}
    time_offset_s: 6.0
    on_end: loop
sensor:
  preset: kinect-metrabs
  drop_rate: 0.1
time_limit_s: 30.0
seed: 4
