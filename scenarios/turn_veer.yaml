name: turn_veer
description: >
  Two people who change direction unexpectedly (Bandai walk-turn trials, test split). One comes towards
  the robot on its left, as if to pass it, then turns 90 degrees to their left, across the robot's path;
  the other walks towards the robot's line from its right and turns right, into the robot's way ahead
  of it, walking on towards the goal. Both walk in along their first heading before the clip and on
  along their last after it (on_end: loop).
arena:
  size_m: [14.0, 10.0]
  walls: true
robot:
  start: {x: -5.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 5.0, y: 0.0}
people:
  - clip: "bandai:dataset-2_walk-turn-left_normal_006"  # walks 3 s straight, then turns left (test split)
    placement: {x: 4.5, y: 1.4, heading_rad: 3.1416}
    time_offset_s: 2.0
    on_end: loop
  - clip: "bandai:dataset-2_walk-turn-right_normal_017"  # walks 2 s straight, then turns right (test split)
    placement: {x: 2.5, y: -3.5, heading_rad: 1.5708}
    time_offset_s: 4.0
    on_end: loop
sensor: kinect-metrabs
time_limit_s: 25.0
seed: 6
