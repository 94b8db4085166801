"""One :class:`Policy` for every planner: ``act(observation, info) -> action`` on the raw ``HumanNav-v0`` observation.

Implemented by the sampling controller (:class:`~uptor_sim.control.planner.HumanAwareController`), by
:class:`StraightToGoal` (a reference that ignores people) and by :class:`LearnedPolicy`, a trained
Stable-Baselines3 model that acts through the same :class:`~uptor_sim.control.features.ObservationEncoder`
it was trained behind. ``info`` is read only by privileged things (the oracle forecasters); a policy
must not use it otherwise. :func:`make_policy` resolves a planner spec of the benchmark:

- a name of :data:`~uptor_sim.control.planner.PLANNER_VARIANTS` (``sampling``, ...): the controller;
- ``straight``: :class:`StraightToGoal`;
- ``LABEL=PATH`` or ``PATH`` ending in ``.zip``: the learned policy saved there (labelled ``LABEL``, else
  the file's folder name), e.g. ``ppo=runs/planner/policy.zip``.

A learned policy saved by :func:`save_policy` is one zip: Stable-Baselines3's own entries plus
``uptor_sim_policy.json`` (algorithm, encoder config, training summary), so it loads with nothing beside it.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from pydantic import ValidationError

from uptor_sim.control.features import EncoderConfig, ObservationEncoder
from uptor_sim.control.planner import PLANNER_VARIANTS, Forecaster, HumanAwareController, PlannerConfig
from uptor_sim.errors import CheckpointError, ScenarioError

if TYPE_CHECKING:
    from uptor_sim.sim.scenario import Scenario

__all__ = [
    "ALGORITHMS",
    "POLICY_METADATA",
    "STRAIGHT",
    "LearnedPolicy",
    "Policy",
    "StraightToGoal",
    "check_planner",
    "is_policy_spec",
    "load_policy",
    "make_policy",
    "planner_label",
    "policy_file",
    "read_metadata",
    "save_policy",
]

ALGORITHMS = ("ppo", "sac")
POLICY_METADATA = "uptor_sim_policy.json"  # the entry of a policy zip that says how to encode and load it
STRAIGHT = "straight"


@runtime_checkable
class Policy(Protocol):
    """Picks the normalised action (``Box(-1, 1, (2,))``) for a raw observation; ``reset`` starts an episode."""

    def reset(self) -> None: ...

    def act(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None) -> np.ndarray: ...


class StraightToGoal:
    """Turn toward the goal and drive at it, blind to people: the floor every planner should clear."""

    def __init__(self, turn_gain: float = 2.0) -> None:
        self.turn_gain = turn_gain

    def reset(self) -> None:
        """Nothing to forget."""

    def act(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None) -> np.ndarray:
        gx, gy = (float(v) for v in observation["goal"])
        bearing = math.atan2(gy, gx)
        forward = max(math.cos(bearing), 0.0) if abs(bearing) < math.pi / 2 else 0.0
        return np.array([forward, np.clip(self.turn_gain * bearing / math.pi, -1.0, 1.0)], dtype=np.float32)


class LearnedPolicy:
    """A trained Stable-Baselines3 model acting on raw observations through its encoder (deterministic)."""

    def __init__(self, model: Any, encoder: ObservationEncoder, metadata: Mapping[str, Any]) -> None:
        self.model, self.encoder, self.metadata = model, encoder, dict(metadata)

    def reset(self) -> None:
        """Nothing to forget: the policy and its encoder are stateless."""

    def act(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None) -> np.ndarray:
        action, _ = self.model.predict(self.encoder.encode(observation, info), deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1.0, 1.0)

    def with_forecaster(self, forecaster: Forecaster) -> LearnedPolicy:
        """This policy fed by another forecaster (for policies that observe a forecast; others are unchanged)."""
        if self.encoder.config.forecast is None:
            return self
        return LearnedPolicy(self.model, ObservationEncoder(self.encoder.config, forecaster), self.metadata)


def save_policy(model: Any, path: str | Path, algo: str, encoder: EncoderConfig, extra: Mapping[str, Any]) -> Path:
    """Save ``model`` as one policy zip at ``path`` with its algorithm, encoder config and ``extra`` metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    metadata = {"algo": algo, "encoder": encoder.model_dump(mode="json"), **extra}
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr(POLICY_METADATA, json.dumps(metadata, indent=2))
    return path


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata of a policy zip, checked: a readable zip, a known algorithm and a valid encoder config."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            metadata = json.loads(archive.read(POLICY_METADATA))
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such policy file") from None
    except (OSError, zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(
            f"{path}: expected a policy zip written by uptor-sim train-planner with {POLICY_METADATA} ({exc})"
        ) from None
    algo = metadata.get("algo") if isinstance(metadata, dict) else None
    if algo not in ALGORITHMS:
        raise CheckpointError(f"{path}: {POLICY_METADATA}.algo: expected one of {ALGORITHMS}, found {algo!r}")
    try:
        EncoderConfig.model_validate(metadata.get("encoder"))
    except ValidationError as exc:
        raise CheckpointError(f"{path}: {POLICY_METADATA}.encoder: {exc.errors()[0]['msg']}") from None
    return metadata


@lru_cache(maxsize=8)
def _load_model(path: str, mtime_ns: int, algo: str) -> Any:
    """The Stable-Baselines3 model in a policy zip, loaded once per process and file version (on the CPU)."""
    try:
        import stable_baselines3
    except ImportError:  # pragma: no cover - the optional rl extra
        raise CheckpointError(
            f"{path}: loading a learned planner needs stable-baselines3 (pip install 'uptor-sim[rl]')"
        ) from None
    cls = {"ppo": stable_baselines3.PPO, "sac": stable_baselines3.SAC}[algo]
    try:
        return cls.load(path, device="cpu")
    except (ValueError, KeyError, RuntimeError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"{path}: cannot load the {algo} model ({type(exc).__name__}: {exc})") from None


def load_policy(path: str | Path, forecaster: Forecaster | None = None) -> LearnedPolicy:
    """The learned policy saved at ``path``; ``forecaster`` replaces the one it was trained with, if it has one."""
    path = Path(path)
    metadata = read_metadata(path)
    model = _load_model(str(path.resolve()), path.stat().st_mtime_ns, metadata["algo"])
    config = EncoderConfig.model_validate(metadata["encoder"])
    encoder = ObservationEncoder(config, forecaster if config.forecast is not None else None)
    return LearnedPolicy(model, encoder, metadata)


def policy_file(spec: str) -> Path | None:
    """The policy zip a planner spec names (``LABEL=PATH`` or ``PATH.zip``), or None for the built-in planners."""
    label, _, source = spec.partition("=")
    source = source or label
    return Path(source) if source.endswith(".zip") else None


def is_policy_spec(spec: str) -> bool:
    """Whether a planner spec is a :class:`Policy` other than the sampling controller's variants."""
    return spec == STRAIGHT or policy_file(spec) is not None


def planner_label(spec: str) -> str:
    """A planner spec's name in records: ``ppo=DIR/policy.zip`` -> ``ppo``, ``DIR/policy.zip`` -> DIR's name."""
    label, _, source = spec.partition("=")
    if source:
        return label
    path = policy_file(spec)
    return (path.parent.name or path.stem) if path is not None else spec


def check_planner(spec: str) -> None:
    """Fail early on a planner spec that names no variant, no built-in policy and no loadable policy zip."""
    path = policy_file(spec)
    if path is not None:
        read_metadata(path)
    elif spec != STRAIGHT and spec not in PLANNER_VARIANTS:
        raise ScenarioError(
            f"planner: unknown name {spec!r}; expected one of {', '.join([*PLANNER_VARIANTS, STRAIGHT])} "
            "or LABEL=PATH to a policy zip"
        )


def make_policy(
    spec: str, scenario: Scenario, forecaster: Forecaster, config: PlannerConfig | None = None
) -> HumanAwareController | StraightToGoal | LearnedPolicy:
    """The :class:`Policy` of a planner spec for one episode of ``scenario`` (see the module docstring).

    ``forecaster`` feeds the controller, and a learned policy that observes a forecast; ``config`` replaces
    a controller variant's settings.
    """
    check_planner(spec)
    path = policy_file(spec)
    if path is not None:
        return load_policy(path, forecaster)
    if spec == STRAIGHT:
        return StraightToGoal()
    return HumanAwareController.from_scenario(scenario, forecaster, config or PlannerConfig(**PLANNER_VARIANTS[spec]))
