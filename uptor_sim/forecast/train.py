"""Training UPTor on a protocol's windows: seeded, resumable, validated every epoch, best and last checkpoints.

``out/last.pt`` carries the optimiser, step, elapsed time and random states so
that ``resume=True`` continues where a run stopped; ``out/best.pt`` is the epoch with
the lowest validation score (the mean L2 error on the validation clips of the split
scheme, clean and with 30 % of the observed frames dropped), with the spread head's
calibration fitted on the same windows. ``out/log.jsonl`` has one line per epoch.
Training clips are ``train`` under the scheme and under the trial split; test clips
are never read here.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uptor_sim.errors import CheckpointError, ConfigError, UptorSimError
from uptor_sim.forecast.dataset import (
    Augmentation,
    ForecastDataset,
    FrameDrops,
    PhasedClip,
    SensorCorruption,
    check_train_clips,
    drop_exact,
    protocol_clips,
    split_validation,
)
from uptor_sim.forecast.distributed import DataParallel
from uptor_sim.forecast.predictor import load_checkpoint, save_checkpoint
from uptor_sim.forecast.protocols import get_protocol
from uptor_sim.forecast.uptor import UPTor, UPTorConfig, l2_loss, scale_loss
from uptor_sim.motion.sources import split_of
from uptor_sim.perception import SensorParams

__all__ = ["TrainResult", "TrainSettings", "git_commit", "train"]

VAL_DROP_RATE = 0.3


@dataclass(frozen=True)
class TrainSettings:
    """Everything that determines a training run (stored in its checkpoints)."""

    protocol: str = "nav-2s"
    sources: tuple[str, ...] = ("cmu", "bandai")
    config: str = "compact"
    joint_dim: int | None = None  # overrides the named configuration's joint_dim
    epochs: int = 40
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    drop_max: float = 0.5
    seed: int = 0
    time_budget_min: float | None = None
    motion_transform: bool = True
    use_graph: bool = True
    stride: int = 1
    val_stride: int = 2  # frames between validation windows
    val_fraction: float = 0.1  # share of the given training clips held out when no validation clips are given
    scheme: str = "subjects"  # split scheme: train on its train part (minus the trial split's test), select on val
    sensors: tuple[dict[str, Any], ...] = ()  # sensor presets (SensorParams fields) that training windows pass through
    sensor_share: float = 0.5  # share of training windows seen through one of the sensors
    still_share: float = 0.05  # share of training windows with a standing person (repeated as needed)
    spread_weight: float = 0.1  # weight of the spread head's likelihood beside the L2 loss
    augment_motion: bool = True  # speed and time warping, stops, body size (rigid changes and mirroring always)
    max_steps_per_epoch: int | None = None
    threads: int = 1
    device: str | None = None

    def model_config(self) -> UPTorConfig:
        base = UPTorConfig.named(self.config)
        if self.joint_dim is not None:
            base = dataclasses.replace(base, joint_dim=self.joint_dim)
        return dataclasses.replace(
            base, use_graph=self.use_graph, time_unit_s=1.0 / get_protocol(self.protocol).rate_hz
        )

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "sources": list(self.sources), "sensors": [dict(s) for s in self.sensors]}


@dataclass
class TrainResult:
    """Where the checkpoints went and the per-epoch log."""

    out_dir: Path
    best_path: Path
    last_path: Path
    log: list[dict[str, Any]] = field(default_factory=list)
    stopped_early: bool = False


def git_commit(cwd: Path | None = None) -> str:
    """The repository's ``HEAD`` commit (with ``+dirty`` when the tree has changes), or ``unknown``."""
    where = cwd or Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=where, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


WARMUP_TIME_SHARE = 0.05


def _schedule(step: int, total: int, warmup: int, time_progress: float = 0.0) -> float:
    """Linear warm-up, then cosine decay to 5 % of the peak learning rate over the steps or, when a time budget
    binds first, over the time (``time_progress``: share of the budget used), so a budget still ends decayed;
    the warm-up then lasts at most the first 5 % of the budget."""
    warming = max((step + 1) / warmup, time_progress / WARMUP_TIME_SHARE)
    if warming < 1.0:
        return warming
    progress = min(1.0, max((step - warmup) / max(1, total - warmup), time_progress))
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * progress))


def _resumable(settings: dict[str, Any]) -> dict[str, Any]:
    """The settings that must match for a run to resume (epochs, time budget, threads and device may change)."""
    return {k: v for k, v in settings.items() if k not in ("epochs", "time_budget_min", "threads", "device")}


def _device(requested: str | None) -> torch.device:
    if requested:
        return torch.device(requested)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@torch.no_grad()
def _validate(
    model: UPTor, dataset: ForecastDataset, device: torch.device, batch_size: int
) -> tuple[dict[str, float], dict[str, list[float]] | None]:
    """Mean L2 loss and root/pose errors (canonical frame) on fixed, unaugmented windows, clean and with drops;
    and the spread calibration: per horizon step, the 50 % and 90 % quantiles of error / predicted scale."""
    model.eval()
    rng = np.random.default_rng(12345)
    keep_drop = drop_exact(rng, len(dataset), dataset.protocol.observed, VAL_DROP_RATE)
    root = dataset.skeleton.root
    sums = {"loss": 0.0, "loss_drop": 0.0, "ade_tr": 0.0, "mpjpe_pose": 0.0}
    ratios: list[torch.Tensor] = []
    for start in range(0, len(dataset), batch_size):
        idx = np.arange(start, min(start + batch_size, len(dataset)))
        raw = dataset[idx]
        for key, keep in (("loss", None), ("loss_drop", keep_drop[idx])):
            if keep is not None:
                valid = raw["observed_valid"] & keep[..., None]
                raw = {**raw, "observed": raw["observed"] * valid[..., None], "observed_valid": valid}
            batch = dataset.collate(raw, device)
            i = batch.inputs
            pred, scale = model.forward_with_scale(i.observed, i.valid, i.obs_times_s, i.future_times_s)
            sums[key] += float(l2_loss(pred, batch.target)) * idx.size
            if scale is not None:
                ratios.append(((pred - batch.target).norm(dim=-1) / scale).transpose(0, 1).reshape(pred.shape[1], -1))
            if keep is None:
                sums["ade_tr"] += (
                    float((pred[..., root, :] - batch.target[..., root, :]).norm(dim=-1).mean()) * idx.size
                )
                rel = (pred - pred[..., root : root + 1, :]) - (batch.target - batch.target[..., root : root + 1, :])
                sums["mpjpe_pose"] += float(rel.norm(dim=-1).mean()) * idx.size
    out = {k: v / len(dataset) for k, v in sums.items()}
    out["score"] = 0.5 * (out["loss"] + out["loss_drop"])
    if not ratios:
        return out, None
    steps = torch.cat(ratios, dim=1)  # [T_out, windows x joints x conditions]
    levels = torch.tensor([0.5, 0.9], dtype=steps.dtype)
    quantiles = torch.quantile(steps, levels, dim=1)
    return out, {"0.5": quantiles[0].tolist(), "0.9": quantiles[1].tolist()}


def _windows_per_source(dataset: ForecastDataset) -> dict[str, int]:
    """Distinct windows (start frames, before repetition of standing windows) per data source."""
    unique = np.unique(dataset.index, axis=0)
    sources = np.array([c.source for c in dataset.clips])[unique[:, 0]]
    return {str(k): int(v) for k, v in zip(*np.unique(sources, return_counts=True), strict=True)}


def _datasets(
    settings: TrainSettings, train_clips: Sequence[PhasedClip] | None, val_clips: Sequence[PhasedClip] | None
) -> tuple[ForecastDataset, ForecastDataset]:
    protocol = get_protocol(settings.protocol)
    schemes = (settings.scheme, "trials")
    still_clips: list[PhasedClip] = []
    if train_clips is None:
        clips = protocol_clips(protocol, "train", sources=settings.sources, scheme=settings.scheme, progress=True)
        train_clips = [c for c in clips if split_of(c.clip_id, "trials") == "train"]
        val_clips = protocol_clips(protocol, "val", sources=settings.sources, scheme=settings.scheme, progress=True)
        if settings.still_share > 0:
            others = protocol_clips(
                protocol, "train", sources=settings.sources, scheme=settings.scheme, locomotion=False
            )
            still_clips = [c for c in others if split_of(c.clip_id, "trials") == "train"]
    elif val_clips is None:
        train_clips, val_clips = split_validation(train_clips, settings.val_fraction, seed=settings.seed)
        check_train_clips(val_clips, schemes)
    check_train_clips([*train_clips, *still_clips], schemes)
    motion = {} if settings.augment_motion else {"speed_range": (1.0, 1.0), "warp": 0.0, "stop_p": 0.0,
                                                  "scale_range": (1.0, 1.0)}  # fmt: skip
    sensor = (
        SensorCorruption(tuple(SensorParams.from_mapping(p) for p in settings.sensors), share=settings.sensor_share)
        if settings.sensors and settings.sensor_share > 0
        else None
    )
    train_set = ForecastDataset(
        train_clips,
        protocol,
        stride=settings.stride,
        augmentation=Augmentation(**motion),
        drops=FrameDrops(max_fraction=settings.drop_max) if settings.drop_max > 0 else None,
        sensor=sensor,
        still_clips=still_clips,
        still_share=settings.still_share,
        seed=settings.seed,
        motion_transform=settings.motion_transform,
    )
    val_set = ForecastDataset(
        val_clips, protocol, stride=settings.val_stride, seed=settings.seed, motion_transform=settings.motion_transform
    )
    return train_set, val_set


def train(
    settings: TrainSettings,
    out_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    train_clips: Sequence[PhasedClip] | None = None,
    val_clips: Sequence[PhasedClip] | None = None,
) -> TrainResult:
    """Train a model as ``settings`` say, writing ``best.pt``, ``last.pt`` and ``log.jsonl`` into ``out_dir``.

    Clips default to the catalog's training split of the protocol's sources (a validation share held out).
    """
    from torch.utils.data import BatchSampler, DataLoader, RandomSampler
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    best_path, last_path, log_path = out / "best.pt", out / "last.pt", out / "log.jsonl"
    torch.set_num_threads(settings.threads)
    parallel = DataParallel.current()  # one process unless launched by train_parallel or torchrun
    device = parallel.device(_device(settings.device))
    protocol = get_protocol(settings.protocol)
    train_set, val_set = _datasets(settings, train_clips, val_clips)
    if len(train_set) < settings.batch_size:  # every batch is full (drop_last): there would be nothing to train on
        raise ConfigError(
            f"batch_size: {settings.batch_size} is more than the {len(train_set)} training windows; "
            "use a smaller batch or more clips"
        )
    config = settings.model_config()
    torch.manual_seed(settings.seed)
    model = UPTor(config, train_set.skeleton).to(device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
    steps_per_epoch = len(train_set) // settings.batch_size or 1
    if settings.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, settings.max_steps_per_epoch)
    total_steps = steps_per_epoch * settings.epochs
    warmup = min(settings.warmup_steps, total_steps // 4 + 1)
    start_epoch, best_score, log, step, spent_s = 0, math.inf, [], 0, 0.0
    if resume and last_path.is_file():
        previous = load_checkpoint(last_path, expected_protocol=protocol)
        state = previous.train_state
        if state is None or _resumable(state.get("settings", {})) != _resumable(settings.to_dict()):
            raise CheckpointError(f"{last_path}: cannot resume: it was written by a run with other settings")
        model.load_state_dict(previous.model.state_dict())
        optimiser.load_state_dict(state["optimiser"])
        torch.set_rng_state(state["torch_rng"])
        start_epoch, best_score, log = state["epoch"] + 1, state["best_score"], list(state["log"])
        step, spent_s = int(state["step"]), float(state["trained_s"])
    net = parallel.wrap(model, settings.spread_weight)
    commit = git_commit()
    meta_base = {
        "settings": settings.to_dict(),
        "commit": commit,
        "train_clips": sorted(c.clip_id for c in train_set.clips),
        "val_clips": sorted(c.clip_id for c in val_set.clips),
        "windows_per_source": {"train": _windows_per_source(train_set), "val": _windows_per_source(val_set)},
        "still_windows": train_set.still_windows,
        "train_windows": len(train_set),
        "val_windows": len(val_set),
        "parameters": model.count_parameters(),
    }
    budget_s = settings.time_budget_min * 60.0 if settings.time_budget_min else math.inf
    started, stopped_early = time.monotonic() - spent_s, False
    for epoch in range(start_epoch, settings.epochs):
        model.train()
        parallel.set_epoch(train_set, epoch)
        sampler = BatchSampler(
            RandomSampler(train_set, generator=torch.Generator().manual_seed(settings.seed * 1000 + epoch)),
            settings.batch_size,
            drop_last=True,
        )
        loader = DataLoader(train_set, sampler=sampler, batch_size=None, collate_fn=lambda b: b)
        bar = tqdm(total=steps_per_epoch, desc=f"epoch {epoch + 1}/{settings.epochs}", disable=not progress)
        epoch_loss, steps, epoch_start = 0.0, 0, time.monotonic()
        for raw in loader:
            if steps >= steps_per_epoch:
                break
            batch = train_set.collate(parallel.shard(raw), device)  # this rank's share of the global batch
            i = batch.inputs
            pred, scale = net(i.observed, i.valid, i.obs_times_s, i.future_times_s)
            loss = l2_loss(pred, batch.target, batch.target_valid)
            if scale is not None and settings.spread_weight > 0:
                loss = loss + settings.spread_weight * scale_loss(scale, pred, batch.target)
            lr = settings.lr * _schedule(step, total_steps, warmup, parallel.elapsed_s(started) / budget_s)
            for group in optimiser.param_groups:
                group["lr"] = lr
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optimiser.step()
            epoch_loss, steps, step = epoch_loss + loss.item(), steps + 1, step + 1
            bar.update(1)
            bar.set_postfix(loss=f"{epoch_loss / steps:.4f}")
            if parallel.elapsed_s(started) > budget_s:
                stopped_early = True
                break
        bar.close()
        val, calibration = parallel.on_main(_validate, model, val_set, device, 256)
        record = {
            "epoch": epoch,
            "train_loss": parallel.mean(epoch_loss / max(steps, 1)),
            "steps": steps,
            "lr": optimiser.param_groups[0]["lr"],
            "windows_per_s": steps * settings.batch_size / max(time.monotonic() - epoch_start, 1e-9),
            **{f"val_{k}": v for k, v in val.items()},
        }
        log.append(record)
        if parallel.is_main:
            with log_path.open("a") as handle:
                handle.write(json.dumps(record) + "\n")
        if progress:
            print(json.dumps(record))
        meta = {**meta_base, "epoch": epoch, "val": val, "trained_s": time.monotonic() - started}
        if calibration is not None:
            meta["spread_calibration"] = calibration  # factors on the spread head's scale, fitted on validation
        args = (model, config, protocol, train_set.skeleton)
        if val["score"] < best_score:
            best_score = val["score"]
            parallel.on_main(save_checkpoint, best_path, *args, meta, motion_transform=settings.motion_transform)
        train_state = {
            "settings": settings.to_dict(),
            "optimiser": optimiser.state_dict(),
            "step": step,
            "trained_s": time.monotonic() - started,
            "torch_rng": torch.get_rng_state(),
            "epoch": epoch,
            "best_score": best_score,
            "log": log,
        }
        parallel.on_main(
            save_checkpoint, last_path, *args, meta, motion_transform=settings.motion_transform, train_state=train_state
        )
        if stopped_early:
            break
    if not best_path.is_file():
        raise UptorSimError(f"{out}: training ran no epoch (epochs={settings.epochs}, already done on resume?)")
    return TrainResult(out, best_path, last_path, log, stopped_early)
