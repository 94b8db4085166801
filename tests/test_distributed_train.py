"""Data-parallel training on 2 CPU processes (gloo): the same global batches as one process, so the loss follows
the single-process run; one log and one set of checkpoints (rank 0); two processes resume a run's last.pt."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from uptor_sim.errors import ConfigError
from uptor_sim.forecast.dataset import PhasedClip, load_phased
from uptor_sim.forecast.distributed import DataParallel, train_parallel
from uptor_sim.forecast.predictor import load_checkpoint
from uptor_sim.forecast.train import TrainSettings

pytestmark = pytest.mark.data

TRAIN_IDS = ("cmu:07_01", "bandai:dataset-2_walk_active_001")
VAL_IDS = ("bandai:dataset-1_walk_sad_002",)
LOSS_TOLERANCE = 0.03  # relative; dropout draws differ per rank (measured: 0.1 to 2 % per epoch over 50 steps)


@pytest.fixture(scope="module")
def clips(data_root: Path) -> tuple[list[PhasedClip], list[PhasedClip]]:
    from uptor_sim.motion.sources import catalog

    entries = {e.clip_id: e for e in catalog("all", locomotion_only=True, root=data_root)}
    return (
        load_phased([entries[i] for i in TRAIN_IDS], "nav-2s"),
        load_phased([entries[i] for i in VAL_IDS], "nav-2s"),
    )


def test_two_processes_follow_one_process_and_resume_its_run(clips: tuple, tmp_path: Path) -> None:
    settings = TrainSettings(epochs=2, batch_size=8, max_steps_per_epoch=3, warmup_steps=2, seed=1, sensors=())
    options = {"progress": False, "train_clips": clips[0], "val_clips": clips[1]}
    train_parallel(dataclasses.replace(settings, epochs=1), tmp_path / "one", **options)
    shutil.copytree(tmp_path / "one", tmp_path / "two")  # epoch 0 of one process, resumed by one and by two
    one = train_parallel(settings, tmp_path / "one", resume=True, **options).log
    two = train_parallel(settings, tmp_path / "two", resume=True, nproc=2, **options).log
    assert [r["epoch"] for r in two] == [0, 1] and two[0] == one[0] and two[1]["steps"] == one[1]["steps"] == 3
    assert len((tmp_path / "two" / "log.jsonl").read_text().splitlines()) == 2  # written by rank 0 only
    assert two[1]["train_loss"] == pytest.approx(one[1]["train_loss"], rel=LOSS_TOLERANCE)
    assert two[1]["val_loss"] == pytest.approx(one[1]["val_loss"], rel=LOSS_TOLERANCE)
    assert two[1]["val_loss"] != one[1]["val_loss"]  # two processes trained it, not a copy of one's run
    last = load_checkpoint(tmp_path / "two" / "last.pt")
    assert last.train_state is not None and last.train_state["epoch"] == 1 and last.train_state["step"] == 6
    assert not any(name.startswith("module.") for name in last.model.state_dict())  # the model, not its wrapper


def test_the_global_batch_must_split_evenly(clips: tuple, tmp_path: Path) -> None:
    settings = TrainSettings(epochs=1, batch_size=15, max_steps_per_epoch=1, sensors=())
    with pytest.raises(ConfigError, match="--batch-size 15"):
        train_parallel(settings, tmp_path, nproc=2, progress=False, train_clips=clips[0], val_clips=clips[1])
    assert DataParallel().shard({"x": [1, 2, 3]}) == {"x": [1, 2, 3]}  # one process: the whole batch
