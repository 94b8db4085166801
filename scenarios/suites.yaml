# Benchmark suites for `uptor-sim bench closed-loop --suite NAME` (uptor_sim.bench.closed_loop.load_suite).
# Each suite lists scenario files of this folder (by stem), optionally with a shorter time limit, and a
# jitter that every seed applies to each person (uniform within +-bound): seeds vary the encounters
# (who reaches the robot's line when, and where), not only the sensor's noise and drops.

standard:
  description: >
    Every interaction the controller is tested on: perpendicular crossing, head-on in a corridor,
    overtaking, a person standing in the way, a doorway, a person who turns across the robot's path,
    a runner, a group, and a crowd following ETH pedestrian tracks.
  jitter: {time_offset_s: 0.5, position_m: 0.2, heading_rad: 0.1}
  scenarios:
    - crossing
    - head_on_corridor
    - overtaking
    - standing_person
    - doorway
    - turn_veer
    - runner
    - group
    - crowd_eth

tiny:
  description: >
    Two short scenarios for tests and `make demo`: a person standing in the robot's path and a walker
    crossing it, each cut to a few seconds of simulated time.
  jitter: {time_offset_s: 0.5, position_m: 0.2, heading_rad: 0.1}
  scenarios:
    - {scenario: standing_person, time_limit_s: 10.0}
    - {scenario: crossing, time_limit_s: 10.0}

demo:
  description: >
    A short benchmark for `make demo` where prediction matters: a person turning across the robot's
    path, runners cutting across it, and a walker coming through a door, each cut to 15 s.
  jitter: {time_offset_s: 0.5, position_m: 0.2, heading_rad: 0.1}
  scenarios:
    - {scenario: turn_veer, time_limit_s: 15.0}
    - {scenario: runner, time_limit_s: 15.0}
    - {scenario: doorway, time_limit_s: 15.0}
