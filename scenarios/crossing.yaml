name: crossing
description: >
  Two CMU walkers (test split) cross the robot's path in front of it, one from its left and, a little
  later, one from its right, each heading a little towards the robot (so that a forward sensor sees
  them coming), while the robot drives 8 m along world +x. Both walk on before and after their clip
  (on_end: loop), entering and leaving the arena through its walls.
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
  - clip: "cmu:08_11"  # subject 8, walk (test split)
    placement: {x: 0.94, y: 2.6, heading_rad: -1.92}
    time_offset_s: 2.25
    on_end: loop
  - clip: "cmu:08_01"  # subject 8, walk (test split)
    placement: {x: 3.01, y: -2.8, heading_rad: 1.92}
    time_offset_s: 4.64
    on_end: loop
sensor: kinect-metrabs
control_rate_hz: 10
physics_timestep_s: 0.01
time_limit_s: 25.0
seed: 0
