name: head_on_corridor
description: >
  A 3 m wide corridor with two pillars along its walls: a Bandai walker comes straight at the
  robot from the far end, so one of them has to make room. The walker walks on before and after the
  clip (on_end: loop).
arena:
  size_m: [14.0, 3.0]
  walls: true
  cylinders:
    - {x: -1.5, y: 1.2, radius_m: 0.2, height_m: 1.2}
    - {x: 2.5, y: -1.2, radius_m: 0.2, height_m: 1.2}
robot:
  start: {x: -6.0, y: 0.0, yaw_rad: 0.0}
  goal: {x: 6.0, y: 0.0}
people:
  - clip: "bandai:dataset-2_walk_normal_001"  # Bandai dataset 2, walk, normal style
    placement: {x: 5.5, y: 0.1, heading_rad: 3.1416}
    time_offset_s: 0.5
    on_end: loop
sensor: kinect-metrabs
time_limit_s: 30.0
seed: 1
