"""Simulation: scenario files, the MuJoCo scene, the robot, replayed people and the keypoint sensor."""
