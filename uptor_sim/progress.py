"""Progress bars: a tqdm bar on a terminal, and one plain line per few percent when output is a log or a pipe.

``progress(items, desc="cmu", unit="file")`` wraps an iterable; ``progress(total=n, unit="B")`` gives a bar
to ``update(k)`` by hand (``unit="B"`` counts bytes, shown as kB/MB). Either is a context manager. A CI log
or a redirected run gets lines such as ``cmu: 40% (4/10 files), 2.1 s`` instead of carriage-return redraws.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any, Generic, TypeVar

__all__ = ["LineProgress", "progress"]

T = TypeVar("T")
STEP_PERCENT = 10.0  # a line per this many percent when the output is not a terminal


def _amount(value: float, unit: str) -> str:
    """``12 files`` or, for bytes, ``3.4 MB``."""
    if unit != "B":
        return f"{value:g} {unit}" if value == 1 else f"{value:g} {unit}s"
    scale, prefix = next(((f, p) for f, p in ((1e9, "G"), (1e6, "M"), (1e3, "k")) if value >= f), (1.0, ""))
    return f"{value / scale:.1f} {prefix}B" if prefix else f"{value:.0f} B"


class LineProgress(Generic[T]):
    """The non-terminal bar: prints a line each time the done fraction crosses a multiple of ``step_percent``."""

    def __init__(
        self,
        iterable: Iterable[T] | None,
        total: float | None,
        desc: str,
        unit: str,
        stream: IO[str],
        step_percent: float = STEP_PERCENT,
    ) -> None:
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.stream, self.step_percent = stream, step_percent
        self.done = 0.0
        self._printed_step = 0  # the first line comes at the first step, not at the start
        self._start_s = time.perf_counter()

    def __iter__(self) -> Iterator[T]:
        if self.iterable is None:
            raise TypeError("this progress bar has no iterable; call update() instead")
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def update(self, amount: float = 1) -> None:
        self.done += amount
        if not self.total:
            return
        step = int(100.0 * self.done / self.total // self.step_percent)
        if step > self._printed_step:
            self._printed_step = step
            self._line()

    def _line(self) -> None:
        percent = f"{100.0 * self.done / self.total:.0f}%" if self.total else "done"
        elapsed_s = time.perf_counter() - self._start_s
        print(f"{self.desc}: {percent} ({self._counts()}), {elapsed_s:.1f} s", file=self.stream, flush=True)

    def _counts(self) -> str:
        """``4/10 files``, ``1.0 MB of 4.0 MB``, or the count alone when there is no total."""
        if not self.total:
            return _amount(self.done, self.unit)
        if self.unit == "B":
            return f"{_amount(self.done, 'B')} of {_amount(self.total, 'B')}"
        return f"{self.done:g}/{_amount(self.total, self.unit)}"

    def close(self) -> None:
        if not self.total and self.done:
            self._line()

    def __enter__(self) -> LineProgress[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Silent(LineProgress[T]):
    """No output at all (``enabled=False``)."""

    def update(self, amount: float = 1) -> None:
        self.done += amount

    def close(self) -> None:
        pass


def progress(
    iterable: Iterable[T] | None = None,
    *,
    total: float | None = None,
    desc: str = "",
    unit: str = "it",
    enabled: bool = True,
    stream: IO[str] | None = None,
) -> Any:
    """A progress bar over ``iterable`` (or of ``total`` by ``update``): tqdm on a terminal, else plain lines."""
    stream = sys.stderr if stream is None else stream
    if not enabled:
        return _Silent(iterable, total, desc, unit, stream)
    if getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, unit_scale=unit == "B", file=stream)
    return LineProgress(iterable, total, desc, unit, stream)
