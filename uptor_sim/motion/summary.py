"""What a clip holds at a glance: size, rate, distance, speeds and pelvis height (``uptor-sim data info``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from uptor_sim.motion.clip import MotionClip

__all__ = ["PEAK_WINDOW_S", "clip_summary"]

PEAK_WINDOW_S = 0.25  # peak speed is the fastest average root velocity over this long


def clip_summary(clip: MotionClip) -> dict[str, Any]:
    """Size, rate and root motion of a clip; peak speed is the maximum of the 0.25 s average root velocity."""
    root = clip.root_trajectory().astype(np.float64)
    valid = clip.frame_valid
    peak = 0.0
    if clip.num_frames > 1:
        window = max(1, min(clip.num_frames - 1, round(PEAK_WINDOW_S * clip.rate_hz)))
        chord_m = np.linalg.norm(root[window:, :2] - root[:-window, :2], axis=1)
        average = chord_m / (clip.timestamps[window:] - clip.timestamps[:-window])
        both_valid = valid[window:] & valid[:-window]
        peak = float(average[both_valid].max()) if both_valid.any() else 0.0
    return {
        "clip_id": clip.meta.clip_id,
        "skeleton": clip.skeleton.name,
        "joints": clip.num_joints,
        "frames": clip.num_frames,
        "rate_hz": clip.rate_hz,
        "duration_s": clip.duration_s,
        "distance_m": clip.distance_travelled_m(),
        "mean_speed_mps": float(clip.speed()[valid].mean()) if valid.any() else 0.0,
        "peak_speed_mps": peak,
        "pelvis_height_m": float(np.median(root[valid, 2])) if valid.any() else 0.0,
        "valid_fraction": float(valid.mean()) if clip.num_frames else 0.0,
    }
