"""A BVH header that declares far more frames than the file holds is refused before anything is allocated."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest

from uptor_sim.errors import DataFormatError
from uptor_sim.motion.bvh import parse_bvh

HEADER = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  End Site
  {
    OFFSET 0 10 0
  }
}
MOTION
"""


@pytest.mark.parametrize("declared", [10**12, 1000])
def test_a_frame_count_beyond_the_rows_fails_fast(tmp_path: Path, declared: int) -> None:
    rows = "\n".join("0 90 0 0 0 0" for _ in range(5))
    path = tmp_path / "huge.bvh"
    path.write_text(f"{HEADER}Frames: {declared}\nFrame Time: 0.033333\n{rows}\n")
    tracemalloc.start()
    with pytest.raises(DataFormatError, match=rf"huge\.bvh:\d+: Frames: declares {declared} frames, found 5 "):
        parse_bvh(path)
    _, peak_bytes = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak_bytes < 10_000_000


def test_the_declared_count_still_matches_exactly(tmp_path: Path) -> None:
    rows = "\n".join("0 90 0 0 0 0" for _ in range(5))
    path = tmp_path / "five.bvh"
    path.write_text(f"{HEADER}Frames: 5\nFrame Time: 0.033333\n{rows}\n")
    assert parse_bvh(path).values.shape == (5, 6)
