name: runner
description: >
  Two runners (Bandai run trials, test split, about 3 m/s) appear and cut across the robot's path: one
  from its left, straight across just ahead of it, and one from its right front, diagonally, a couple
  of seconds later. Both run on before and after their clips (on_end: loop), into and out of the arena
  through its walls.
arena:
  size_m: [14.0, 10.0]
  walls: true
robot:
  start: {x: -5.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 5.0, y: 0.0}
people:
  - clip: "bandai:dataset-2_run_normal_011"  # run, 8.1 m in 2.6 s (test split)
    placement: {x: 0.5, y: 4.0, heading_rad: -1.5708}
    time_offset_s: 2.8
    on_end: loop
  - clip: "bandai:dataset-2_run_normal_021"  # run, 8.3 m in 3.1 s (test split)
    placement: {x: 5.0, y: -2.5, heading_rad: 2.7}
    time_offset_s: 4.3
    on_end: loop
sensor: kinect-metrabs
time_limit_s: 25.0
seed: 7
