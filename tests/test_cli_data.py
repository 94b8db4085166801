"""``uptor-sim data info|list|export-darko`` and ``uptor-sim bench data`` through ``uptor_sim.cli.main``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uptor_sim.cli import main
from uptor_sim.motion.io import load_clip
from uptor_sim.motion.sources import catalog, split_of

SPEED_MPS = 1.5
FRAMES = 31


def _write_walker(path: Path) -> Path:
    """A two-bone BVH in centimetres at 30 Hz whose root moves along x at 1.5 m/s, 0.95 m above the floor."""
    header = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Head
  {
    OFFSET 0 75 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
  JOINT Foot
  {
    OFFSET 0 -95 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 0 10
    }
  }
}
MOTION
"""
    step_cm = 100 * SPEED_MPS / 30
    rows = "\n".join(f"{step_cm * f:.4f} 95 0 0 0 0 0 0 0 0 0 0" for f in range(FRAMES))
    path.write_text(f"{header}Frames: {FRAMES}\nFrame Time: 0.0333333\n{rows}\n")
    return path


def test_info_of_a_synthetic_walker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write_walker(tmp_path / "walker.bvh")
    assert main(["data", "info", str(path), "--units-m", "0.01", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["joints"], info["frames"]) == (3, FRAMES)
    assert info["rate_hz"] == pytest.approx(30.0, rel=1e-6)
    assert info["duration_s"] == pytest.approx((FRAMES - 1) / 30, rel=1e-6)
    assert info["distance_m"] == pytest.approx(SPEED_MPS * (FRAMES - 1) / 30, rel=1e-4)
    assert info["mean_speed_mps"] == pytest.approx(SPEED_MPS, rel=1e-4)
    assert info["peak_speed_mps"] == pytest.approx(SPEED_MPS, rel=1e-4)
    assert info["pelvis_height_m"] == pytest.approx(0.95, abs=1e-5)
    assert info["valid_fraction"] == 1.0
    assert main(["data", "info", str(path), "--units-m", "0.01"]) == 0
    table = capsys.readouterr().out
    assert "mean speed  1.50 m/s" in table and "pelvis      0.95 m" in table and "100.0 % of frames" in table


def test_info_errors_go_to_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write_walker(tmp_path / "walker.bvh")
    assert main(["data", "info", str(path)]) == 2
    assert "pass units_m=" in capsys.readouterr().err
    assert main(["data", "info", str(tmp_path / "missing.bvh")]) == 2
    assert "missing.bvh: no such file" in capsys.readouterr().err


def test_export_darko_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write_walker(tmp_path / "walker.bvh")
    out = tmp_path / "darko"
    assert main(["data", "export-darko", str(path), str(out), "--units-m", "0.01", "--trial", "7"]) == 0
    split = split_of(load_clip(path, units_m=0.01).meta.clip_id, "trials").capitalize()
    assert f"split {split.lower()}" in capsys.readouterr().out
    exported = load_clip(out / split / "7.npy")
    original = load_clip(path, units_m=0.01)
    np.testing.assert_array_equal(exported.joints, original.joints)
    assert (out / "darko.yaml").is_file()
    assert main(["data", "export-darko", str(path), str(out), "--units-m", "0.01", "--split", "test"]) == 0
    assert (out / "Test" / "walker.npy").is_file()


def test_list_on_a_synthetic_root(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "cmu" / "bvh" / "07").mkdir(parents=True)
    (tmp_path / "cmu" / "index.csv").write_text('subject,trial,description,fps\n7,1,walk,120\n7,2,"jump, land",120\n')
    for trial in (1, 2):
        (tmp_path / "cmu" / "bvh" / "07" / f"07_{trial:02d}.bvh").write_text("HIERARCHY\n")
    assert main(["data", "list", "--root", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["clip", "activity", "locomotion", "split", "style", "description"]
    assert lines[2].split()[:3] == ["cmu:07_01", "walk", "yes"] and lines[3].split()[:3] == ["cmu:07_02", "other", "no"]
    assert lines[-1] == "2 clips (subjects split): 2 train, 0 val, 0 test"  # subject 07 is a training subject
    assert main(["data", "list", "--root", str(tmp_path), "--locomotion", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)
    assert entry["clip_id"] == "cmu:07_01" and entry["path"] == str(tmp_path / "cmu" / "bvh" / "07" / "07_01.bvh")


@pytest.mark.data
def test_info_of_a_cmu_walk(data_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "info", str(data_root / "cmu" / "bvh" / "07" / "07_01.bvh"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["clip_id"], info["skeleton"], info["joints"], info["activity"]) == ("cmu:07_01", "cmu31", 31, "walk")
    assert info["rate_hz"] == pytest.approx(120.0)
    assert 1.1 < info["mean_speed_mps"] < 1.6 and info["mean_speed_mps"] < info["peak_speed_mps"] < 2.0
    assert 0.8 < info["pelvis_height_m"] < 1.2


@pytest.mark.data
def test_list_locomotion_test_split(data_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "list", "--source", "cmu", "--locomotion", "--split", "test", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    expected = {e.clip_id for e in catalog("cmu", root=data_root, locomotion_only=True, split="test")}
    assert {e["clip_id"] for e in listed} == expected and "cmu:08_01" in expected and "cmu:09_12" not in expected
    assert all(e["locomotion"] and e["split"] == "test" for e in listed)


@pytest.mark.data
def test_bench_data_on_a_small_root(data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "root"
    for name in ("07/07_01.bvh", "09/09_01.bvh"):
        (root / "cmu" / "bvh" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "cmu" / "bvh" / name).symlink_to(data_root / "cmu" / "bvh" / name)
    (root / "eth_ucy").mkdir()
    (root / "eth_ucy" / "hotel").symlink_to(data_root / "eth_ucy" / "hotel")
    out = tmp_path / "out"
    assert main(["bench", "data", "--root", str(root), "--out", str(out), "--repeat", "1"]) == 0
    table = capsys.readouterr().out
    assert "bare np.fromstring parse" in table and "CMU BVH cold" in table and "ETH/UCY fold hotel" in table
    result = json.loads((out / "bench_data.json").read_text())
    cmu = result["cmu_bvh"]
    assert (cmu["files"], cmu["frames"]) == (2, 316 + 148)
    assert min(cmu["bare_s"], cmu["cold_s"], cmu["cached_s"]) > 0
    assert cmu["cold_ratio"] == pytest.approx(cmu["cold_s"] / cmu["bare_s"])
    assert cmu["cached_ratio"] == pytest.approx(cmu["cached_s"] / cmu["bare_s"])
    assert cmu["cold_frames_per_s"] == pytest.approx(464 / cmu["cold_s"])
    assert set(result["eth_ucy"]) == {"hotel"} and result["eth_ucy"]["hotel"]["tracks"] > 0
