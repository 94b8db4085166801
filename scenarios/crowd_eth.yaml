name: crowd_eth
description: >
  The robot crosses a stream of eight pedestrians taken from the ETH "hotel" scene (test split of the
  ETH/UCY benchmark, biwi_hotel.txt, 12 s from t = 640 s, pedestrians 362-368 and 373, pairs walking
  together). Approximation of track following: each track's first point, initial heading (over its first
  1.2 s), start time and mean speed place a straight-walking test-split clip (played at speed_scale =
  track speed / clip speed, looping so that the walk goes on); the tracks are straight (end-to-end
  distance over path length 0.99 or more), so the clip's path stays within a few decimetres of the
  track over the robot's crossing. People wait at their track's first point until their start time.
  Coordinates are the scene's shifted by (-0.55, +3.0) m so that the crossing line is y = 0.
  Deliberate blind-spot encounters: pedestrians 364 and 365 reach the robot's straight line from its
  side, where the forward-facing default sensor sees them less than a stopping distance before contact
  (the full-view and ring-360 sensor tracks do see them); the others are seen in time.
arena:
  size_m: [10.0, 16.0]
  walls: true
robot:
  start: {x: -4.2, y: 0.0, yaw_rad: 0.0}
  goal: {x: 4.2, y: 0.0}
people:
  - clip: "bandai:dataset-1_walk_active_001"  # pedestrian 362, 1.48 m/s
    placement: {x: 1.14, y: 5.49, heading_rad: -1.59}
    time_offset_s: 0.4
    speed_scale: 1.01
    on_end: loop
  - clip: "bandai:dataset-1_walk_active_002"  # pedestrian 363, 1.48 m/s
    placement: {x: 1.70, y: 5.49, heading_rad: -1.54}
    time_offset_s: 0.4
    speed_scale: 0.93
    on_end: loop
  - clip: "bandai:dataset-2_walk_normal_015"  # pedestrian 364, 1.86 m/s
    placement: {x: 1.37, y: 6.47, heading_rad: -1.76}
    time_offset_s: 0.8
    speed_scale: 1.62
    on_end: loop
  - clip: "bandai:dataset-2_walk_normal_018"  # pedestrian 365, 1.54 m/s
    placement: {x: 0.73, y: 7.00, heading_rad: -1.40}
    time_offset_s: 1.6
    speed_scale: 1.33
    on_end: loop
  - clip: "bandai:dataset-1_walk_giant_001"  # pedestrian 366, 1.57 m/s
    placement: {x: 0.09, y: 7.11, heading_rad: -1.43}
    time_offset_s: 1.6
    speed_scale: 1.41
    on_end: loop
  - clip: "bandai:dataset-1_walk_giant_002"  # pedestrian 367, 1.41 m/s
    placement: {x: 2.83, y: -3.80, heading_rad: 1.58}
    time_offset_s: 4.4
    speed_scale: 1.38
    on_end: loop
  - clip: "bandai:dataset-1_walk_proud_001"  # pedestrian 368, 1.43 m/s
    placement: {x: 3.61, y: -3.96, heading_rad: 1.53}
    time_offset_s: 4.4
    speed_scale: 1.93
    on_end: loop
  - clip: "cmu:08_03"  # pedestrian 373, 1.75 m/s
    placement: {x: 2.03, y: 5.43, heading_rad: -1.60}
    time_offset_s: 5.6
    speed_scale: 1.15
    on_end: loop
sensor: kinect-metrabs
time_limit_s: 25.0
seed: 8
