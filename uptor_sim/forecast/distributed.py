"""Data-parallel training with ``torch.nn.parallel.DistributedDataParallel``: what :func:`train` asks of the
process group, and the launcher behind ``uptor-sim train --nproc N`` (or ``torchrun``).

Every rank draws the global batches of one process (same sampler, same augmentation stream: preparing a batch
is about 3 % of a training step on a CPU) and trains on its shard of each, ``batch_size / world_size`` windows;
DDP averages the gradients, so the windows, the global batch, the learning-rate schedule and the number of steps
are the single-process ones, and only dropout (a per-rank stream seeded by seed, epoch and rank) and the order of
floating-point sums differ. Rank 0 validates, writes the log and the checkpoints, and hands the validation result
to the others. A single process (``world_size == 1``) takes none of these paths: its numbers are exactly those of
plain :func:`train`.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch
import torch.distributed as dist

from uptor_sim.errors import ConfigError, UptorSimError

__all__ = ["DataParallel", "launch_env", "train_parallel"]

T = TypeVar("T")


@dataclass(frozen=True)
class DataParallel:
    """This process's place in the data-parallel group (rank 0 of 1 when training is not distributed)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @classmethod
    def current(cls) -> DataParallel:
        """The initialised process group's ranks, or a single process."""
        if not (dist.is_available() and dist.is_initialized()):
            return cls()
        return cls(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", dist.get_rank())))

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    def device(self, device: torch.device) -> torch.device:
        """``device``, with a CUDA device made this rank's own GPU (``cuda:LOCAL_RANK``)."""
        if not self.distributed or device.type != "cuda":
            return device
        torch.cuda.set_device(self.local_rank)
        return torch.device("cuda", self.local_rank)

    def wrap(self, model: Any, spread_weight: float) -> Callable[..., Any]:
        """``model.forward_with_scale``, through DDP when distributed (gradients averaged over the ranks)."""
        if not self.distributed:
            return model.forward_with_scale
        from torch.nn.parallel import DistributedDataParallel

        unused = model.spread is not None and spread_weight == 0  # the spread head gets no gradient then
        ids = [self.local_rank] if next(model.parameters()).is_cuda else None
        return DistributedDataParallel(_WithScale(model), device_ids=ids, find_unused_parameters=unused)

    def shard(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """This rank's windows (every ``world_size``-th, from ``rank``) of a global batch of arrays ``[B, ...]``."""
        if not self.distributed:
            return batch
        size = len(next(iter(batch.values())))
        if size % self.world_size:
            raise ConfigError(f"batch size {size} does not split into {self.world_size} equal shards")
        return {name: values[self.rank :: self.world_size] for name, values in batch.items()}

    def set_epoch(self, dataset: Any, epoch: int) -> None:
        """Reseed the dataset's augmentation for ``epoch``; distributed, dropout's torch stream too, per rank."""
        dataset.set_epoch(epoch)
        if self.distributed:
            torch.manual_seed(int(np.random.SeedSequence([dataset.seed, epoch, self.rank]).generate_state(1)[0]))

    def elapsed_s(self, started: float) -> float:
        """Seconds since ``started`` on rank 0's clock, so that every rank takes the same schedule and stop."""
        elapsed = time.monotonic() - started
        if not self.distributed:
            return elapsed
        value = torch.tensor([elapsed], dtype=torch.float64, device=self._collective_device())
        dist.broadcast(value, src=0)
        return float(value.item())

    def mean(self, value: float) -> float:
        """The mean of ``value`` over the ranks."""
        if not self.distributed:
            return value
        total = torch.tensor([value], dtype=torch.float64, device=self._collective_device())
        dist.all_reduce(total)
        return float(total.item()) / self.world_size

    def on_main(self, function: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``function(*args, **kwargs)`` run on rank 0 only; every rank returns rank 0's result once it is done."""
        if not self.distributed:
            return function(*args, **kwargs)
        result = [function(*args, **kwargs) if self.is_main else None]
        dist.broadcast_object_list(result, src=0, device=self._collective_device())
        return result[0]

    def _collective_device(self) -> torch.device:
        return torch.device("cuda", self.local_rank) if dist.get_backend() == "nccl" else torch.device("cpu")


class _WithScale(torch.nn.Module):
    """A model whose ``forward`` is its ``forward_with_scale``, for DDP (which hooks ``forward``)."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, *inputs: torch.Tensor) -> Any:
        return self.model.forward_with_scale(*inputs)


# --- launching ------------------------------------------------------------------------------------------------


def launch_env() -> tuple[int, int] | None:
    """``(rank, world_size)`` set by ``torchrun`` (or any ``env://`` launcher), or None."""
    if "WORLD_SIZE" not in os.environ or "RANK" not in os.environ:
        return None
    return int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])


def _backend(device: str | None) -> str:
    """``nccl`` when the ranks train on GPUs, ``gloo`` on CPUs."""
    cuda = device.startswith("cuda") if device else torch.cuda.is_available()
    return "nccl" if cuda else "gloo"


@contextlib.contextmanager
def _process_group(device: str | None) -> Iterator[None]:
    """The process group of an ``env://`` launch, for the duration of a training run."""
    dist.init_process_group(_backend(device), init_method="env://")
    try:
        yield
    finally:
        dist.destroy_process_group()


def train_parallel(
    settings: Any,
    out_dir: str | Path,
    *,
    nproc: int = 1,
    resume: bool = False,
    progress: bool = True,
    train_clips: Sequence[Any] | None = None,
    val_clips: Sequence[Any] | None = None,
) -> Any:
    """:func:`~uptor_sim.forecast.train.train` on ``nproc`` processes of this machine, or on the ranks of a
    ``torchrun`` launch (then ``nproc`` must be 1 or the launch's world size); one process trains as usual."""
    from uptor_sim.forecast.train import train

    options = {"resume": resume, "train_clips": train_clips, "val_clips": val_clips}
    launched = launch_env()
    if launched is not None and launched[1] > 1:
        if nproc not in (1, launched[1]):
            raise ConfigError(f"--nproc {nproc}: this launch already has {launched[1]} processes")
        with _process_group(settings.device):
            return train(settings, out_dir, progress=progress and launched[0] == 0, **options)
    if nproc == 1:
        return train(settings, out_dir, progress=progress, **options)
    return _spawn(nproc, settings, out_dir, progress, options)


def _spawn(nproc: int, settings: Any, out_dir: str | Path, progress: bool, options: dict[str, Any]) -> Any:
    """Train on ``nproc`` spawned processes of this machine (rendezvous on a free local port); rank 0's result."""
    import torch.multiprocessing as mp
    from torch.multiprocessing.spawn import ProcessException

    if settings.batch_size % nproc:
        raise ConfigError(f"--batch-size {settings.batch_size}: must split into --nproc {nproc} equal shards")
    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    context = mp.get_context(method)
    if method == "forkserver":  # torch and the training code imported once, by the server, for every rank
        context.set_forkserver_preload(["uptor_sim.forecast.train"])
    results = context.SimpleQueue()
    environ = {**os.environ, "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(_free_port()), "WORLD_SIZE": str(nproc)}
    result = None
    try:
        ranks = mp.start_processes(
            _rank_main,
            args=(environ, settings, str(out_dir), progress, options, results),
            nprocs=nproc,
            start_method=method,
            join=False,
        )
        while not ranks.join(timeout=1.0):
            if result is None and not results.empty():
                result = results.get()  # read while rank 0 lives, so that a long log cannot fill the pipe
    except ProcessException as exc:  # an error raised in a rank (its traceback is in the message) or a death
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        raise UptorSimError(f"training process {exc.error_index} of {nproc} failed: {lines[-1]}") from None
    return result if result is not None else results.get()


def _rank_main(
    rank: int,
    environ: dict[str, str],
    settings: Any,
    out_dir: str,
    progress: bool,
    options: dict[str, Any],
    results: Any,
) -> None:
    """One spawned rank: the launching process's environment, join the group, train, (rank 0) hand back the result."""
    from uptor_sim.forecast.train import train

    os.environ.update({**environ, "RANK": str(rank), "LOCAL_RANK": str(rank)})
    with _process_group(settings.device):
        result = train(settings, out_dir, progress=progress and rank == 0, **options)
    if rank == 0:
        results.put(result)


def _free_port() -> int:
    """A TCP port that was free a moment ago on the loopback interface."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])
