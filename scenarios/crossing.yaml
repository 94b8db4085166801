name: crossing
description: >
  Two CMU walkers cross the robot's path in front of it, one from its left and, a little later,
  one from its right, while the robot drives 8 m along world +x.
arena:
  size_m: [12.0, 10.0]
  walls: true
robot:
  start: {x: -4.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 4.0, y: 0.0}
  goal_tolerance_m: 0.3
  max_speed_mps: 1.0
  max_angular_speed_radps: 1.5
  max_linear_accel_mps2: 1.0
  max_angular_accel_radps2: 3.0
people:
  - clip: "cmu:07_01"  # subject 7, walk
    placement: {x: 0.0, y: 2.6, heading_rad: -1.5708}
    time_offset_s: 4.0
    on_end: hold
  - clip: "cmu:08_01"  # subject 8, walk
    placement: {x: 2.0, y: -2.8, heading_rad: 1.5708}
    time_offset_s: 7.5
    on_end: hold
sensor: kinect-metrabs
control_rate_hz: 10
physics_timestep_s: 0.01
time_limit_s: 25.0
seed: 0
