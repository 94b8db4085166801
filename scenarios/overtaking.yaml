name: overtaking
description: >
  A slow walker (a CMU walk of subject 8, test split, replayed at half speed, looping so that the walk
  goes on) is ahead of the robot on its line; the robot has to pass them on the way to the goal.
arena:
  size_m: [20.0, 6.0]
  walls: true
robot:
  start: {x: -6.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 6.5, y: 0.0}
people:
  - clip: "cmu:08_04"  # subject 8, walk (test split)
    placement: {x: -4.0, y: 0.0, heading_rad: 0.0}
    speed_scale: 0.5
    on_end: loop
sensor: kinect-metrabs
time_limit_s: 30.0
seed: 2
