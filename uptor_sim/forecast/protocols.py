"""Forecasting protocols: the rate, window lengths, data sources and skeleton that make numbers comparable.

A protocol fixes how clips become windows (``observed`` frames in, ``predicted``
frames out, both at ``rate_hz``) so that every predictor and every table of a
protocol is measured on exactly the same footing (DESIGN.md, "Protocols").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from uptor_sim.errors import UptorSimError

__all__ = ["PROTOCOLS", "Protocol", "get_protocol"]


@dataclass(frozen=True)
class Protocol:
    """A forecasting task: ``observed`` frames of history and ``predicted`` future frames at ``rate_hz``."""

    name: str
    rate_hz: float
    observed: int
    predicted: int
    sources: tuple[str, ...]
    skeleton: str
    locomotion_only: bool = True
    description: str = ""

    @property
    def dt_s(self) -> float:
        """Frame interval in seconds."""
        return 1.0 / self.rate_hz

    @property
    def observed_s(self) -> float:
        """Length of the observed history in seconds."""
        return self.observed / self.rate_hz

    @property
    def horizon_s(self) -> float:
        """Length of the forecast horizon in seconds."""
        return self.predicted / self.rate_hz

    @property
    def window_frames(self) -> int:
        """Frames in one window, observed plus predicted."""
        return self.observed + self.predicted

    def steps_for(self, horizon_s: float) -> int:
        """Number of future frames that cover ``horizon_s`` seconds (at least one)."""
        return max(1, math.ceil(horizon_s * self.rate_hz - 1e-6))

    def to_dict(self) -> dict[str, object]:
        """Plain-type description, as stored in checkpoints and metrics files."""
        return {**asdict(self), "sources": list(self.sources)}


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in (
        Protocol("cmu-paper", 10.0, 5, 10, ("cmu",), "nav17", description="CMU locomotion, as the UPTor paper"),
        Protocol("cmu-paper31", 10.0, 5, 10, ("cmu",), "cmu31", description="cmu-paper on the 31-joint CMU skeleton"),
        Protocol("nav-2s", 10.0, 10, 20, ("cmu", "bandai"), "nav17", description="all locomotion sources"),
        Protocol("darko", 16.0, 15, 30, ("darko",), "darko30", locomotion_only=False, description="DARKO data"),
    )
}


def get_protocol(name: str | Protocol) -> Protocol:
    """The protocol called ``name`` (a Protocol passes through unchanged)."""
    if isinstance(name, Protocol):
        return name
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise UptorSimError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}") from None
