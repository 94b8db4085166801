"""The predictor interface that the controller, the benchmark and users' own predictors share.

``History`` holds what a sensor saw of N people (world frame, real timestamps,
validity masks); a ``Predictor`` turns it into a ``Forecast`` at times
``t_now + k / rate_hz`` (``k = 1 .. ceil(horizon_s * rate_hz)``), where ``t_now`` is
each person's latest history timestamp (the time of the last frame, valid or
not). A person whose history has no valid frame gets zeros, flagged by
``Forecast.defined = False``; nothing raises and nothing is NaN.

``UPTorPredictor`` reads any rate and any gaps natively: every protocol grid slot
``t_now - i / rate_hz`` takes the history frame nearest to it within half a frame
interval, keeping that frame's real timestamp; slots without one are masked.
Checkpoints are plain ``torch.save`` dictionaries (see :func:`save_checkpoint`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from uptor_sim.errors import CheckpointError, DataFormatError, UptorSimError
from uptor_sim.forecast.baselines import constant_velocity, last_valid, spread_radius, zero_velocity
from uptor_sim.forecast.protocols import Protocol as ForecastProtocol
from uptor_sim.forecast.protocols import get_protocol
from uptor_sim.resources import checkpoint_path
from uptor_sim.skeletons import Skeleton, get_skeleton, joint_map

if TYPE_CHECKING:
    import torch

    from uptor_sim.forecast.transform import CanonicalFrame
    from uptor_sim.forecast.uptor import UPTor, UPTorConfig

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "DEFAULT_CHECKPOINT",
    "Checkpoint",
    "ConstantVelocityPredictor",
    "Forecast",
    "History",
    "Predictor",
    "UPTorPredictor",
    "ZeroVelocityPredictor",
    "export_checkpoint",
    "interpolate_gaps",
    "interpolate_joint_gaps",
    "load_checkpoint",
    "load_predictor",
    "model_inputs",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "uptor_sim.forecast.checkpoint"
CHECKPOINT_VERSION = 1
DEFAULT_CHECKPOINT = checkpoint_path("uptor_nav2s_compact.pt")


# --- history and forecast --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class History:
    """Observed keypoints of N people: ``keypoints [N, T, J, 3]`` (world, metres), ``timestamps [N, T]``, ``valid``.

    ``timestamps`` are float64 seconds, strictly increasing along T, given for every slot (an invalid slot
    carries the time its frame was due). ``valid`` is bool ``[N, T]`` or ``[N, T, J]``; keypoints must be
    finite everywhere (zeros where invalid, never NaN).
    """

    keypoints: np.ndarray
    timestamps: np.ndarray
    valid: np.ndarray
    skeleton: str | Skeleton = "nav17"

    def __post_init__(self) -> None:
        skeleton = get_skeleton(self.skeleton)
        kp = np.asarray(self.keypoints)
        ts = np.asarray(self.timestamps)
        valid = np.asarray(self.valid)
        if not np.issubdtype(kp.dtype, np.floating):
            raise DataFormatError(f"History: field 'keypoints': expected a float32 array, found dtype {kp.dtype}")
        if kp.ndim != 4 or kp.shape[1] == 0 or kp.shape[2:] != (skeleton.num_joints, 3):
            raise DataFormatError(
                f"History: field 'keypoints': expected shape [N, T >= 1, {skeleton.num_joints}, 3] for skeleton "
                f"{skeleton.name!r}, found {kp.shape}"
            )
        if ts.dtype != np.float64 or ts.shape != kp.shape[:2]:
            raise DataFormatError(
                f"History: field 'timestamps': expected float64 of shape {kp.shape[:2]}, found {ts.dtype} {ts.shape}"
            )
        if valid.dtype != bool or valid.shape not in (kp.shape[:2], kp.shape[:3]):
            raise DataFormatError(
                f"History: field 'valid': expected bool of shape {kp.shape[:2]} or {kp.shape[:3]}, "
                f"found {valid.dtype} {valid.shape}"
            )
        if not np.all(np.isfinite(kp)):
            raise DataFormatError("History: field 'keypoints': non-finite values (fill invalid entries with zeros)")
        if not np.all(np.isfinite(ts)) or np.any(np.diff(ts, axis=1) <= 0):
            raise DataFormatError("History: field 'timestamps': expected finite values strictly increasing along T")
        object.__setattr__(self, "keypoints", kp.astype(np.float32, copy=False))
        object.__setattr__(self, "timestamps", ts)
        object.__setattr__(self, "valid", valid)
        object.__setattr__(self, "skeleton", skeleton)

    @property
    def num_people(self) -> int:
        return int(self.keypoints.shape[0])

    @property
    def frame_valid(self) -> np.ndarray:
        """``[N, T]``: a frame is complete when all of its joints are valid."""
        return self.valid if self.valid.ndim == 2 else self.valid.all(axis=2)

    @property
    def joint_valid(self) -> np.ndarray:
        """``[N, T, J]`` per-joint validity (a per-frame mask broadcast over the joints)."""
        return self.valid if self.valid.ndim == 3 else np.broadcast_to(self.valid[..., None], self.keypoints.shape[:3])

    @property
    def any_valid(self) -> np.ndarray:
        """``[N]``: the person was seen at all (some joint of some frame is valid)."""
        return self.joint_valid.any(axis=(1, 2))

    @property
    def now_s(self) -> np.ndarray:
        """``[N]`` the time of each person's latest history slot, where forecasts start."""
        return self.timestamps[:, -1]


@dataclass(frozen=True, eq=False)
class Forecast:
    """Predicted ``keypoints [N, K, J, 3]`` at ``timestamps [N, K]``; ``defined [N]`` is False for empty histories.

    ``radius90 [N, K, J]`` (float32 metres) is the radius of the ball around each predicted joint that holds the
    true joint 90 % of the time, ``radius50`` the same for 50 %. A predictor that gives none gets the
    constant-velocity baseline's (:func:`~uptor_sim.forecast.baselines.spread_radius`, by lead time), never zeros.
    """

    keypoints: np.ndarray
    timestamps: np.ndarray
    defined: np.ndarray
    skeleton: Skeleton = field(default_factory=lambda: get_skeleton("nav17"))
    radius90: np.ndarray | None = None
    radius50: np.ndarray | None = None

    def __post_init__(self) -> None:
        shape = np.asarray(self.keypoints).shape[:3]
        times = np.asarray(self.timestamps, dtype=np.float64)
        step_s = np.diff(times, axis=-1)[..., :1] if times.shape[-1] > 1 else np.full((*times.shape[:-1], 1), 0.1)
        lead_s = times - times[..., :1] + step_s
        for name, level in (("radius90", 0.9), ("radius50", 0.5)):
            value = getattr(self, name)
            if value is None:
                value = spread_radius(lead_s, shape[2], level=level)
            value = np.asarray(value, dtype=np.float32)
            if value.shape != shape:
                raise DataFormatError(f"Forecast: field {name!r}: expected shape {shape}, found {value.shape}")
            object.__setattr__(self, name, value)


@runtime_checkable
class Predictor(Protocol):
    """Anything that forecasts a :class:`History` over ``horizon_s`` seconds."""

    def predict(self, history: History, horizon_s: float) -> Forecast: ...


def future_times(now_s: np.ndarray, rate_hz: float, horizon_s: float) -> np.ndarray:
    """``[N, K]`` forecast times ``now + k / rate_hz`` for ``k = 1 .. ceil(horizon_s * rate_hz)``."""
    if not horizon_s > 0:
        raise ValueError(f"horizon_s must be positive, got {horizon_s}")
    steps = max(1, math.ceil(horizon_s * rate_hz - 1e-6))
    return np.asarray(now_s, dtype=np.float64)[:, None] + np.arange(1, steps + 1) / rate_hz


def _baseline_forecast(history: History, rate_hz: float, horizon_s: float, hold_still: bool) -> Forecast:
    """A baseline forecast that reads the history as it is (per-joint validity, any rate, any gaps), with the
    baseline's own error radii by lead time."""
    times = future_times(history.now_s, rate_hz, horizon_s)
    valid = history.valid
    if hold_still:
        keypoints = zero_velocity(history.keypoints, valid, times)
    else:
        keypoints = constant_velocity(history.keypoints, valid, history.timestamps, times, root=history.skeleton.root)
    defined = history.any_valid
    lead_s = times - history.now_s[:, None]
    name = "zero_velocity" if hold_still else "constant_velocity"
    joints = history.skeleton.num_joints
    radius90, radius50 = (spread_radius(lead_s, joints, baseline=name, level=q) for q in (0.9, 0.5))
    return Forecast(keypoints, times, defined, history.skeleton, radius90, radius50)


@dataclass(frozen=True)
class ZeroVelocityPredictor:
    """The last valid pose, held still; forecasts at ``rate_hz``."""

    rate_hz: float = 10.0

    def predict(self, history: History, horizon_s: float) -> Forecast:
        return _baseline_forecast(history, self.rate_hz, horizon_s, hold_still=True)


@dataclass(frozen=True)
class ConstantVelocityPredictor:
    """The last valid pose carried along the root's last horizontal velocity; forecasts at ``rate_hz``."""

    rate_hz: float = 10.0

    def predict(self, history: History, horizon_s: float) -> Forecast:
        return _baseline_forecast(history, self.rate_hz, horizon_s, hold_still=False)


# --- model inputs shared by training and prediction ---------------------------------------------------


def left_right_joints(skeleton: Skeleton) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """``((l_hip, r_hip), (l_shoulder, r_shoulder))`` indices for the facing fallback, None if unmappable."""
    try:
        index = joint_map(skeleton, "nav17")
    except UptorSimError:
        return None
    nav = get_skeleton("nav17")
    pick = {n: int(index[nav.index(n)]) for n in ("l_hip", "r_hip", "l_shoulder", "r_shoulder")}
    return (pick["l_hip"], pick["r_hip"]), (pick["l_shoulder"], pick["r_shoulder"])


@dataclass(frozen=True, eq=False)
class ModelInputs:
    """Canonical-frame tensors for ``UPTor.forward`` and the frame that maps its output back to the world."""

    observed: torch.Tensor  # [B, T_in, J, 3] float32, zeros where invalid
    valid: torch.Tensor  # [B, T_in] or [B, T_in, J] bool
    obs_times_s: torch.Tensor  # [B, T_in] float32, <= 0, relative to the last valid frame, 0 where invalid
    future_times_s: torch.Tensor  # [B, T_out] float32, > 0
    frame: CanonicalFrame


def model_inputs(
    observed: np.ndarray | torch.Tensor,
    valid: np.ndarray | torch.Tensor,
    obs_times_s: np.ndarray,
    future_times_s: np.ndarray,
    *,
    skeleton: Skeleton,
    motion_transform: bool = True,
    device: str | torch.device = "cpu",
) -> ModelInputs:
    """Turn world-frame windows (absolute float64 times) into the model's canonical, relative-time input.

    ``valid`` is per frame ``[B, T_in]`` or per joint ``[B, T_in, J]``; times are relative to the last frame
    with any valid joint."""
    import torch

    from uptor_sim.forecast.transform import CanonicalFrame, canonical_frame, to_canonical

    valid_np = np.asarray(valid, dtype=bool)
    frame_valid = valid_np if valid_np.ndim == 2 else valid_np.any(axis=2)
    obs_times_s = np.asarray(obs_times_s, dtype=np.float64)
    index, exists = last_valid(frame_valid)
    t_last = np.where(exists, np.take_along_axis(obs_times_s, index[:, None], axis=1)[:, 0], obs_times_s[:, -1])
    obs_rel = np.where(frame_valid, obs_times_s - t_last[:, None], 0.0)
    fut_rel = np.asarray(future_times_s, dtype=np.float64) - t_last[:, None]
    points = torch.as_tensor(np.asarray(observed, dtype=np.float32), device=device)
    mask = torch.as_tensor(valid_np, device=device)
    if motion_transform:
        frame = canonical_frame(
            points, mask, root=skeleton.root, delta=3, left_right=left_right_joints(skeleton), min_displacement_m=0.05
        )
    else:
        frame = CanonicalFrame(
            origin=torch.zeros(points.shape[0], 3, device=device), yaw_rad=torch.zeros(points.shape[0], device=device)
        )
    canonical = to_canonical(points, frame) * (mask[..., None, None] if mask.ndim == 2 else mask[..., None])
    obs_rel_t = torch.as_tensor(obs_rel, dtype=torch.float32, device=device)
    fut_rel_t = torch.as_tensor(fut_rel, dtype=torch.float32, device=device)
    return ModelInputs(canonical, mask, obs_rel_t, fut_rel_t, frame)


def interpolate_gaps(values: np.ndarray, valid: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Fill invalid frames of ``values [N, T, ...]`` (``valid [N, T]``) linearly in time between valid ones, and
    beyond the first and the last valid frame extrapolate the motion of the two valid frames at that end (hold
    with only one), so a lost newest (or oldest) frame continues the person's motion instead of freezing it."""
    n, t = valid.shape
    frames = np.broadcast_to(np.arange(t), (n, t))
    prev = np.maximum.accumulate(np.where(valid, frames, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(valid, frames, t)[:, ::-1], axis=1)[:, ::-1]
    two = (valid.sum(axis=1) >= 2)[:, None]
    before_last, _ = last_valid(valid, 1)
    after_first = t - 1 - last_valid(valid[:, ::-1], 1)[0]
    tail = (nxt >= t) & (prev >= 0) & two  # past the last valid frame
    head = (prev < 0) & (nxt < t) & two  # before the first valid frame
    prev_ok, next_ok = prev >= 0, nxt < t
    prev = np.where(prev_ok, prev, np.where(next_ok, nxt, 0))
    nxt = np.where(next_ok, nxt, prev)
    prev = np.where(tail, before_last[:, None], prev)  # the segment (before last, last) carried past its end
    nxt = np.where(head, after_first[:, None], nxt)  # the segment (first, after first) carried before its start
    t_prev = np.take_along_axis(times_s, prev, axis=1)
    t_next = np.take_along_axis(times_s, nxt, axis=1)
    weight = np.where(nxt > prev, (times_s - t_prev) / np.where(nxt > prev, t_next - t_prev, 1.0), 0.0)
    shape = (n, t) + (1,) * (values.ndim - 2)
    v_prev = np.take_along_axis(values, prev.reshape(shape), axis=1)
    v_next = np.take_along_axis(values, nxt.reshape(shape), axis=1)
    filled = v_prev + (v_next - v_prev) * weight.reshape(shape)
    return np.where(valid.reshape(shape), values, filled).astype(values.dtype)


def interpolate_joint_gaps(keypoints: np.ndarray, valid: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """:func:`interpolate_gaps` joint by joint for ``keypoints [N, T, J, 3]`` with ``valid [N, T, J]``."""
    n, t, j, _ = keypoints.shape
    flat = np.moveaxis(keypoints, 2, 1).reshape(n * j, t, 3)
    mask = np.moveaxis(valid, 2, 1).reshape(n * j, t)
    filled = interpolate_gaps(flat, mask, np.repeat(times_s, j, axis=0))
    return np.moveaxis(filled.reshape(n, j, t, 3), 1, 2)


# --- checkpoints ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A loaded checkpoint: the model (eval mode) and what it was trained for."""

    model: UPTor
    config: UPTorConfig
    protocol: ForecastProtocol
    skeleton: Skeleton
    motion_transform: bool
    meta: dict[str, Any]
    path: Path | None = None
    train_state: dict[str, Any] | None = None


def save_checkpoint(
    path: str | Path,
    model: UPTor,
    config: UPTorConfig,
    protocol: str | ForecastProtocol,
    skeleton: str | Skeleton,
    meta: dict[str, Any] | None = None,
    *,
    motion_transform: bool = True,
    train_state: dict[str, Any] | None = None,
    half: bool = False,
) -> Path:
    """Write a checkpoint (format version, config, skeleton, protocol, weights, training meta) atomically;
    ``training["train_clips"]`` / ``["val_clips"]`` repeat the meta's sorted clip ids at the top level.

    ``half`` stores floating-point weights as float16 (half the file size; loading restores float32).
    """
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    protocol, skeleton = get_protocol(protocol), get_skeleton(skeleton)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": config.to_dict(),
        "skeleton": skeleton.name,
        "joint_names": list(skeleton.names),
        "protocol": protocol.name,
        "protocol_spec": protocol.to_dict(),
        "motion_transform": bool(motion_transform),
        "state_dict": {k: _stored(v, half) for k, v in model.state_dict().items()},
        "meta": dict(meta or {}),
    }
    training = {k: sorted(payload["meta"][k]) for k in ("train_clips", "val_clips") if k in payload["meta"]}
    if training:
        payload["training"] = training  # the clips it learned from, readable without building the model
    if train_state is not None:
        payload["train_state"] = train_state
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def _stored(tensor: torch.Tensor, half: bool) -> torch.Tensor:
    tensor = tensor.detach().cpu()
    return tensor.half() if half and tensor.is_floating_point() else tensor


def _read_payload(path: Path) -> dict[str, Any]:
    import pickle
    import zipfile

    import torch

    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, OSError) as exc:
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{path}: field 'format': expected {CHECKPOINT_FORMAT!r}, found {found!r}")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: field 'version': expected {CHECKPOINT_VERSION}, found {payload.get('version')!r}"
        )
    missing = [k for k in ("config", "skeleton", "joint_names", "protocol", "state_dict") if k not in payload]
    if missing:
        raise CheckpointError(f"{path}: missing fields {missing}")
    for name, (kind, what) in _PAYLOAD_TYPES.items():
        if name in payload and not kind(payload[name]):
            raise CheckpointError(f"{path}: field {name!r}: expected {what}, found {type(payload[name]).__name__}")
    return payload


def _is_str_list(value: object) -> bool:
    return isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)


def _is_tensor_dict(value: object) -> bool:
    import torch

    return isinstance(value, dict) and all(isinstance(k, str) and torch.is_tensor(v) for k, v in value.items())


_PAYLOAD_TYPES: dict[str, tuple[Callable[[object], bool], str]] = {
    "config": (lambda v: isinstance(v, dict), "a dict of model settings"),
    "skeleton": (lambda v: isinstance(v, str), "a skeleton name"),
    "joint_names": (_is_str_list, "a list of joint names"),
    "protocol": (lambda v: isinstance(v, str), "a protocol name"),
    "protocol_spec": (lambda v: isinstance(v, dict), "a dict"),
    "motion_transform": (lambda v: isinstance(v, bool), "true or false"),
    "state_dict": (_is_tensor_dict, "a dict of parameter names to tensors"),
    "meta": (lambda v: isinstance(v, dict), "a dict"),
    "train_state": (lambda v: v is None or isinstance(v, dict), "a dict"),
}
"""What each checkpoint field must be: a file with a list as ``state_dict`` stops here, naming the field."""


def _check_finite_weights(path: Path, state_dict: dict[str, torch.Tensor]) -> None:
    """NaN or inf weights would drive the robot with NaN forecasts: refuse them, naming the first tensor."""
    import torch

    bad = next((k for k, v in state_dict.items() if v.is_floating_point() and not torch.isfinite(v).all()), None)
    if bad is not None:
        raise CheckpointError(f"{path}: field 'state_dict': weights {bad!r} are not finite (NaN or inf)")


def load_checkpoint(
    path: str | Path,
    *,
    expected_skeleton: str | Skeleton | None = None,
    expected_protocol: str | ForecastProtocol | None = None,
    device: str = "cpu",
) -> Checkpoint:
    """Read a checkpoint and rebuild its model; any corruption or mismatch raises :class:`CheckpointError`."""
    from uptor_sim.forecast.uptor import UPTor, UPTorConfig

    path = Path(path)
    payload = _read_payload(path)
    _check_finite_weights(path, payload["state_dict"])
    try:
        skeleton = get_skeleton(payload["skeleton"])
    except KeyError as exc:
        raise CheckpointError(f"{path}: field 'skeleton': {exc.args[0]}") from None
    if tuple(payload["joint_names"]) != skeleton.names:
        raise CheckpointError(
            f"{path}: field 'joint_names': the checkpoint's joints {payload['joint_names']} differ from the "
            f"registered skeleton {skeleton.name!r} {list(skeleton.names)}"
        )
    if expected_skeleton is not None and get_skeleton(expected_skeleton).name != skeleton.name:
        raise CheckpointError(
            f"{path}: skeleton mismatch: expected {get_skeleton(expected_skeleton).name!r}, "
            f"the checkpoint is for {skeleton.name!r}"
        )
    try:
        protocol = get_protocol(payload["protocol"])
    except UptorSimError as exc:
        raise CheckpointError(f"{path}: field 'protocol': {exc}") from None
    if payload.get("protocol_spec", protocol.to_dict()) != protocol.to_dict():
        raise CheckpointError(
            f"{path}: field 'protocol_spec': protocol {protocol.name!r} was {payload['protocol_spec']} at training "
            f"time, now {protocol.to_dict()}"
        )
    if expected_protocol is not None and get_protocol(expected_protocol).name != protocol.name:
        raise CheckpointError(
            f"{path}: protocol mismatch: expected {get_protocol(expected_protocol).name!r}, "
            f"the checkpoint was trained for {protocol.name!r}"
        )
    try:
        config = UPTorConfig.from_dict(payload["config"])
        model = UPTor(config, skeleton)
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()})
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: fields 'config'/'state_dict' do not build a model: {exc}") from exc
    model.to(device).eval()
    return Checkpoint(
        model=model,
        config=config,
        protocol=protocol,
        skeleton=skeleton,
        motion_transform=bool(payload.get("motion_transform", True)),
        meta=dict(payload.get("meta", {})),
        path=path,
        train_state=payload.get("train_state"),
    )


def export_checkpoint(source: str | Path, target: str | Path, *, half: bool = True) -> Path:
    """A shippable copy of a training checkpoint: weights (float16 with ``half``) and meta, no optimiser state."""
    ckpt = load_checkpoint(source)
    return save_checkpoint(
        target,
        ckpt.model,
        ckpt.config,
        ckpt.protocol,
        ckpt.skeleton,
        {**ckpt.meta, "exported_from": str(source), "weights_dtype": "float16" if half else "float32"},
        motion_transform=ckpt.motion_transform,
        half=half,
    )


# --- the learned predictor ---------------------------------------------------------------------------------


def history_to_grid(history: History, protocol: ForecastProtocol) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map a history at any rate onto the protocol's ``observed`` grid slots ending at ``history.now_s``.

    Slot i (time ``now - (T_in - 1 - i) / rate``) takes the frame with any valid joint in
    ``(slot - dt/2, slot + dt/2]`` nearest to it, with that frame's own timestamp and per-joint validity;
    returns ``(keypoints [N, T_in, J, 3], valid [N, T_in, J], timestamps [N, T_in])``.
    """
    half_s = 0.5 / protocol.rate_hz
    grid = history.now_s[:, None] - np.arange(protocol.observed - 1, -1, -1) / protocol.rate_hz  # [N, T_in]
    offset = history.timestamps[:, None, :] - grid[:, :, None]  # [N, T_in, T]
    seen = history.joint_valid.any(axis=2)
    inside = (offset > -half_s) & (offset <= half_s + 1e-9) & seen[:, None, :]
    score = np.where(inside, np.abs(offset), np.inf)
    pick = np.argmin(score, axis=2)
    filled = np.isfinite(np.take_along_axis(score, pick[..., None], axis=2)[..., 0])
    valid = np.take_along_axis(history.joint_valid, pick[..., None], axis=1) & filled[..., None]
    keypoints = np.take_along_axis(history.keypoints, pick[..., None, None], axis=1) * valid[..., None]
    times = np.where(filled, np.take_along_axis(history.timestamps, pick, axis=1), grid)
    return keypoints.astype(np.float32), valid, times


class UPTorPredictor:
    """UPTor from a checkpoint, batched over people in one forward pass.

    ``gap_mode="mask"`` gives the model its validity mask (native missing frames);
    ``gap_mode="interpolate"`` fills gaps linearly and marks every slot valid (the paper's way).
    """

    def __init__(self, checkpoint: Checkpoint, *, gap_mode: str = "mask", device: str = "cpu") -> None:
        if gap_mode not in ("mask", "interpolate"):
            raise ValueError(f"gap_mode must be 'mask' or 'interpolate', got {gap_mode!r}")
        self.checkpoint = checkpoint
        self.protocol = checkpoint.protocol
        self.skeleton = checkpoint.skeleton
        self.gap_mode = gap_mode
        self.device = device
        self.model = checkpoint.model.to(device).eval()
        stored = checkpoint.meta.get("spread_calibration")
        self.calibration = {q: np.asarray(v, dtype=np.float32) for q, v in stored.items()} if stored else None

    @property
    def rate_hz(self) -> float:
        return self.protocol.rate_hz

    def predict(self, history: History, horizon_s: float) -> Forecast:
        import torch

        from uptor_sim.forecast.transform import to_world

        if history.skeleton.name != self.skeleton.name:
            raise DataFormatError(
                f"History: field 'skeleton': this predictor reads {self.skeleton.name!r}, found "
                f"{history.skeleton.name!r} (map the keypoints with uptor_sim.joint_map first)"
            )
        if horizon_s > self.protocol.horizon_s + 1e-9:
            raise ValueError(
                f"horizon_s {horizon_s} exceeds the {self.protocol.horizon_s} s this checkpoint was trained for "
                f"(protocol {self.protocol.name!r})"
            )
        times = future_times(history.now_s, self.rate_hz, horizon_s)
        keypoints, valid, obs_times = history_to_grid(history, self.protocol)
        defined = valid.any(axis=(1, 2))
        if self.gap_mode == "interpolate":
            keypoints = interpolate_joint_gaps(keypoints, valid, obs_times)
            valid = np.broadcast_to(valid.any(axis=1, keepdims=True), valid.shape).copy()
        if history.num_people == 0:
            empty = np.zeros((0, times.shape[1], self.skeleton.num_joints, 3), np.float32)
            return Forecast(empty, times, defined, self.skeleton)
        inputs = model_inputs(
            keypoints,
            valid,
            obs_times,
            times,
            skeleton=self.skeleton,
            motion_transform=self.checkpoint.motion_transform,
            device=self.device,
        )
        with torch.no_grad():
            canonical, scale = self.model.forward_with_scale(
                inputs.observed, inputs.valid, inputs.obs_times_s, inputs.future_times_s
            )
            world = to_world(canonical, inputs.frame).cpu().numpy()
        world = np.where(defined[:, None, None, None], world, 0.0).astype(np.float32)
        if not np.isfinite(world).all():
            raise CheckpointError(f"{self.checkpoint.path}: the model's forecast is not finite (NaN or inf)")
        if scale is None or self.calibration is None:
            return Forecast(world, times, defined, self.skeleton)
        steps = times.shape[1]
        scale_np = scale.cpu().numpy()
        radius90, radius50 = (scale_np * self.calibration[q][None, :steps, None] for q in ("0.9", "0.5"))
        return Forecast(world, times, defined, self.skeleton, radius90, radius50)


def load_predictor(
    spec: str | Path = "default",
    *,
    gap_mode: str = "mask",
    device: str = "cpu",
    expected_skeleton: str | Skeleton | None = None,
    expected_protocol: str | ForecastProtocol | None = None,
    rate_hz: float = 10.0,
) -> Predictor:
    """``"default"`` (the shipped nav-2s checkpoint), ``"constant_velocity"``, ``"zero_velocity"`` or a checkpoint path.

    ``rate_hz`` sets the output rate of the two baselines; a checkpoint brings its protocol's rate.
    """
    if spec == "zero_velocity":
        return ZeroVelocityPredictor(rate_hz)
    if spec == "constant_velocity":
        return ConstantVelocityPredictor(rate_hz)
    path = DEFAULT_CHECKPOINT if spec == "default" else Path(spec)
    if spec == "default" and not path.is_file():
        raise CheckpointError(f"{path}: the shipped default checkpoint is missing from this installation")
    checkpoint = load_checkpoint(
        path, expected_skeleton=expected_skeleton, expected_protocol=expected_protocol, device=device
    )
    return UPTorPredictor(checkpoint, gap_mode=gap_mode, device=device)
