# The suite of the throughput measurements in docs/scaling.md: the tiny suite's two scenarios cut to 4 s (paths from the repository root).
scale:
  description: The tiny suite's scenarios, 4 s each, for measuring sweep throughput.
  jitter: {time_offset_s: 0.5, position_m: 0.2, heading_rad: 0.1}
  scenarios:
    - {scenario: scenarios/standing_person.yaml, time_limit_s: 4.0}
    - {scenario: scenarios/crossing.yaml, time_limit_s: 4.0}
