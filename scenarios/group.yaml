name: group
description: >
  Three people (two CMU subjects and a Bandai walker who starts from rest, and vanishes at the end
  of the clip) cross the robot's path diagonally side by side; a fourth, on the native Bandai
  skeleton, comes towards the robot from the goal.
arena:
  size_m: [14.0, 12.0]
  walls: true
robot:
  start: {x: -5.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 5.0, y: 0.0}
people:
  - clip: "cmu:07_02"  # subject 7, walk
    placement: {x: -1.0, y: 3.2, heading_rad: -1.2}
    time_offset_s: 3.5
  - clip: "cmu:08_02"  # subject 8, walk
    placement: {x: -0.3, y: 3.45, heading_rad: -1.2}
    time_offset_s: 3.6
  - clip: "bandai:dataset-1_walk_normal_001"  # Bandai dataset 1, walk, normal style
    placement: {x: 0.4, y: 3.7, heading_rad: -1.2}
    time_offset_s: 6.5
    on_end: vanish
  - clip: "bandai:dataset-2_walk_normal_002"  # Bandai dataset 2, walk, normal style
    skeleton: native
    placement: {x: 5.5, y: -1.0, heading_rad: 3.0}
    time_offset_s: 6.0
    on_end: hold
sensor:
  preset: kinect-metrabs
  drop_rate: 0.1
time_limit_s: 30.0
seed: 4
