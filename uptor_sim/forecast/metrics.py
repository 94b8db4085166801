"""Forecast errors in metres (DESIGN.md, "Metrics"), per horizon step and per window, vectorised.

Every function takes a prediction and the ground truth of shape ``[..., T, J, 3]``
(any leading batch shape) and returns errors in metres:

- ``tr``: Euclidean distance of the root joint (``ade_tr`` mean over steps, ``fde_tr`` last step);
- ``pose``: mean over the non-root joints of the distance of root-relative positions
  (``mpjpe_pose``, ``fpjpe_pose``);
- ``global``: mean over all joints of the distance of world positions (``mpjpe_global``,
  what clearance depends on);
- ``po_vec``: the L2 norm of the whole flattened root-relative pose vector, the UPTor/STPOTR
  convention (``ade_po_vec``, ``fde_po_vec``), so that numbers stand beside the paper's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["METRIC_NAMES", "STEP_ERRORS", "step_errors", "summarise_steps", "window_metrics"]

METRIC_NAMES: tuple[str, ...] = (
    "ade_tr",
    "fde_tr",
    "mpjpe_pose",
    "fpjpe_pose",
    "mpjpe_global",
    "ade_po_vec",
    "fde_po_vec",
)

# Which per-step error each metric reads, and whether it averages the steps (True) or takes the last one.
_FROM_STEPS: dict[str, tuple[str, bool]] = {
    "ade_tr": ("tr", True),
    "fde_tr": ("tr", False),
    "mpjpe_pose": ("pose", True),
    "fpjpe_pose": ("pose", False),
    "mpjpe_global": ("global", True),
    "ade_po_vec": ("po_vec", True),
    "fde_po_vec": ("po_vec", False),
}
STEP_ERRORS: tuple[str, ...] = ("tr", "pose", "global", "po_vec")


def _check(pred: np.ndarray, target: np.ndarray) -> None:
    if pred.shape != target.shape or pred.ndim < 3 or pred.shape[-1] != 3:
        raise ValueError(f"pred and target must share a shape [..., T, J, 3]; found {pred.shape} and {target.shape}")


def step_errors(pred: np.ndarray, target: np.ndarray, *, root: int = 0) -> dict[str, np.ndarray]:
    """Per-step errors ``{"tr", "pose", "global", "po_vec"}``, each of shape ``[..., T]``."""
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    _check(pred, target)
    others = np.delete(np.arange(pred.shape[-2]), root)
    rel_pred = pred[..., others, :] - pred[..., root : root + 1, :]
    rel_target = target[..., others, :] - target[..., root : root + 1, :]
    rel_diff = rel_pred - rel_target
    return {
        "tr": np.linalg.norm(pred[..., root, :] - target[..., root, :], axis=-1),
        "pose": np.linalg.norm(rel_diff, axis=-1).mean(axis=-1),
        "global": np.linalg.norm(pred - target, axis=-1).mean(axis=-1),
        "po_vec": np.linalg.norm(rel_diff.reshape(*rel_diff.shape[:-2], -1), axis=-1),
    }


def summarise_steps(errors: dict[str, np.ndarray], steps: int | None = None) -> dict[str, np.ndarray]:
    """Window metrics (``METRIC_NAMES``, each ``[...]``) from per-step errors over the first ``steps`` steps."""
    out = {}
    for name, (key, mean) in _FROM_STEPS.items():
        err = errors[key] if steps is None else errors[key][..., :steps]
        out[name] = err.mean(axis=-1) if mean else err[..., -1]
    return out


def window_metrics(
    pred: np.ndarray, target: np.ndarray, *, root: int = 0, steps: int | None = None
) -> dict[str, np.ndarray]:
    """Every metric of ``METRIC_NAMES`` per window (shape ``[...]``), over the first ``steps`` future frames."""
    return summarise_steps(step_errors(pred, target, root=root), steps)
