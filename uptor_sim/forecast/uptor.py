"""UPTor: a non-autoregressive transformer that forecasts full-body 3D keypoints and trajectory together.

The model follows Nilavadi, Rudenko and Linder (UPTor): a graph attention network
over the skeleton's bones embeds every joint of every frame (``joint_dim`` numbers
per joint, so the model width is ``D = joints x joint_dim``); sinusoidal spatial
(per joint) and temporal (per frame) encodings are added; encoder and decoder
layers use temporal self-attention with relative position representations
(Shaw et al., 2018) under a causal mask; the decoder's queries are the last
observed pose repeated over the horizon; a shared attention lets every decoder
layer attend to the graph network's output; a linear layer reads the pose out.

Beyond the paper, missing frames are native input: invalid frames are never
attended to, invalid joints carry a learned "missing" embedding, and both the
temporal encodings and the relative distances come from real timestamps, so
gappy and irregular histories need no interpolation. Inputs and outputs are in
the canonical frame of :mod:`uptor_sim.forecast.transform`. With ``velocity_base`` the
read-out is an offset from the last pose carried at the root's least-squares velocity (the
constant-velocity baseline), and ``spread_head`` adds the expected error per step and joint.
See docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from uptor_sim.errors import CheckpointError, DataFormatError, UptorSimError
from uptor_sim.skeletons import Skeleton

__all__ = ["UPTor", "UPTorConfig", "l2_loss", "relative_attention", "relative_index", "scale_loss"]


@dataclass(frozen=True)
class UPTorConfig:
    """Hyper-parameters of :class:`UPTor`; the defaults are the ``paper`` configuration."""

    joint_dim: int = 32
    num_heads: int = 8
    num_encoder_layers: int = 4
    num_decoder_layers: int = 4
    ff_dim: int = 896
    dropout: float = 0.1
    gat_heads: int = 4
    gat_layers: int = 2
    max_relative_distance: int = 20
    use_graph: bool = True  # False: a linear joint embedding instead of the graph network (ablation)
    spread_head: bool = False  # a per-step, per-joint error scale beside the pose (the named configurations have it)
    velocity_base: bool = False  # outputs are offsets from the last pose carried at the root's fitted velocity
    time_unit_s: float = 0.1  # nominal frame interval; timestamps are measured in these units

    def __post_init__(self) -> None:
        for name in ("joint_dim", "num_heads", "num_encoder_layers", "num_decoder_layers", "ff_dim", "gat_heads"):
            if int(getattr(self, name)) < 1:
                raise UptorSimError(
                    f"UPTorConfig: field {name!r} must be a positive integer, got {getattr(self, name)}"
                )
        if self.gat_layers < 1 or self.max_relative_distance < 1:
            raise UptorSimError("UPTorConfig: fields 'gat_layers' and 'max_relative_distance' must be at least 1")
        if self.joint_dim % 2 or self.joint_dim % self.gat_heads:
            raise UptorSimError(
                f"UPTorConfig: 'joint_dim' ({self.joint_dim}) must be even and divisible by 'gat_heads' "
                f"({self.gat_heads})"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise UptorSimError(f"UPTorConfig: field 'dropout' must be in [0, 1), got {self.dropout}")
        if not self.time_unit_s > 0.0:
            raise UptorSimError(f"UPTorConfig: field 'time_unit_s' must be positive, got {self.time_unit_s}")

    @classmethod
    def named(cls, name: str = "compact") -> UPTorConfig:
        """A named configuration: ``paper`` (about 23 M transformer parameters) or ``compact`` (fast)."""
        try:
            return _NAMED[name]
        except KeyError:
            raise UptorSimError(f"unknown UPTor configuration {name!r}; known: {', '.join(_NAMED)}") from None

    def to_dict(self) -> dict[str, Any]:
        """Plain types, as stored in checkpoints."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> UPTorConfig:
        """The configuration stored by :meth:`to_dict`; unknown fields raise, missing ones take defaults."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CheckpointError(f"UPTorConfig: unknown field(s) {unknown}; expected a subset of {sorted(known)}")
        return cls(**data)


_NAMED: dict[str, UPTorConfig] = {
    "paper": UPTorConfig(spread_head=True, velocity_base=True),
    "compact": UPTorConfig(
        joint_dim=12,
        num_heads=4,
        num_encoder_layers=2,
        num_decoder_layers=1,
        ff_dim=512,
        gat_heads=2,
        spread_head=True,
        velocity_base=True,
    ),
}


# --- attention primitives ------------------------------------------------------------------------


class MemoryMask(NamedTuple):
    """Which memory frames every query may attend to: ``allowed [B, 1, 1, Tm]`` and ``any_valid [B, 1, 1, 1]``.

    A memory without any valid frame allows all of them, so that no attention row is empty, and
    ``any_valid`` then zeroes the attention's output: invalid frames never contribute.
    """

    allowed: Tensor
    any_valid: Tensor

    @classmethod
    def of(cls, frame_valid: Tensor, dtype: torch.dtype) -> MemoryMask:
        any_valid = frame_valid.any(-1)[:, None, None, None]
        return cls((frame_valid[:, None, None, :] | ~any_valid), any_valid.to(dtype))


def _dropout(x: Tensor, p: float, training: bool) -> Tensor:
    """Dropout that costs nothing at inference (no call at all when not training)."""
    return F.dropout(x, p) if training and p > 0.0 else x


def masked_softmax(logits: Tensor, blocked: Tensor) -> Tensor:
    """Softmax over the keys not ``blocked``; blocked keys get weight exactly 0.

    A query whose keys are all blocked (an invalid frame with no valid frame before it) gets finite
    uniform weights instead of NaN; its output is itself invalid and never read by a valid query.
    """
    return logits.masked_fill(blocked, torch.finfo(logits.dtype).min).softmax(-1)


def relative_index(times_q: Tensor, times_k: Tensor, time_unit_s: float, max_distance: int) -> Tensor:
    """``[B, 1, Tq, Tk]`` indices ``clip(round((t_q - t_k) / unit), -K, K) + K`` into the relative embeddings."""
    distance = torch.round((times_q[:, :, None] - times_k[:, None, :]) / time_unit_s)
    return (distance.clamp(-max_distance, max_distance) + max_distance).long()[:, None]


def relative_attention(
    q: Tensor,
    k: Tensor,
    v: Tensor,
    rel_index: Tensor,
    rel_keys: Tensor,
    rel_values: Tensor,
    blocked: Tensor,
    dropout_p: float = 0.0,
) -> Tensor:
    """Attention with relative position representations (Shaw et al., 2018).

    ``e_ij = q_i . (k_j + a^K_ij) / sqrt(d)`` and ``z_i = sum_j w_ij (v_j + a^V_ij)`` with
    ``a^X_ij = rel_X[rel_index_ij]``; q, k, v are ``[B, H, T, d]``, ``rel_keys``/``rel_values`` ``[2K+1, d]``,
    ``rel_index`` ``[B, 1, Tq, Tk]`` (from :func:`relative_index`) and ``blocked`` broadcasts to ``[B, H, Tq, Tk]``.
    """
    index = rel_index.expand(q.shape[0], q.shape[1], q.shape[2], k.shape[2])
    logits = q @ k.transpose(-1, -2) + torch.gather(q @ rel_keys.T, -1, index)
    weights = _dropout(masked_softmax(logits * q.shape[-1] ** -0.5, blocked), dropout_p, True)
    per_distance = weights.new_zeros(*weights.shape[:-1], rel_values.shape[0]).scatter_add_(-1, index, weights)
    return weights @ v + per_distance @ rel_values


class RelativeSelfAttention(nn.Module):
    """Multi-head temporal self-attention with learned relative position embeddings (shared by heads)."""

    def __init__(self, width: int, heads: int, max_distance: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.dropout = heads, dropout
        head_dim = width // heads
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)
        self.rel_keys = nn.Parameter(torch.randn(2 * max_distance + 1, head_dim) * head_dim**-0.5)
        self.rel_values = nn.Parameter(torch.randn(2 * max_distance + 1, head_dim) * head_dim**-0.5)

    def forward(self, x: Tensor, rel_index: Tensor, blocked: Tensor) -> Tensor:
        batch, steps, width = x.shape
        q, k, v = self.qkv(x).view(batch, steps, 3, self.heads, -1).permute(2, 0, 3, 1, 4)
        p = self.dropout if self.training else 0.0
        z = relative_attention(q, k, v, rel_index, self.rel_keys, self.rel_values, blocked, p)
        return self.out(z.transpose(1, 2).reshape(batch, steps, width))


class CrossAttention(nn.Module):
    """Multi-head attention from queries to a memory whose keys and values are projected once."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.query = nn.Linear(width, width)
        self.key_value = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def project(self, memory: Tensor) -> tuple[Tensor, Tensor]:
        """Keys and values ``[B, H, Tm, d]`` of ``memory [B, Tm, D]`` (reusable across calls)."""
        batch, steps, _ = memory.shape
        k, v = self.key_value(memory).view(batch, steps, 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(self, x: Tensor, memory: tuple[Tensor, Tensor], mask: MemoryMask) -> Tensor:
        batch, steps, width = x.shape
        k, v = memory
        q = self.query(x).view(batch, steps, self.heads, -1).transpose(1, 2)
        p = self.dropout if self.training else 0.0
        z = F.scaled_dot_product_attention(q, k, v, attn_mask=mask.allowed, dropout_p=p) * mask.any_valid
        return self.out(z.transpose(1, 2).reshape(batch, steps, width))


class FeedForward(nn.Module):
    """Position-wise feed-forward block: linear, GELU, dropout, linear."""

    def __init__(self, width: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.hidden, self.out, self.dropout = nn.Linear(width, hidden), nn.Linear(hidden, width), dropout

    def forward(self, x: Tensor) -> Tensor:
        return self.out(_dropout(F.gelu(self.hidden(x)), self.dropout, self.training))


class EncoderLayer(nn.Module):
    """Pre-norm encoder layer: causal relative self-attention, then a feed-forward block."""

    def __init__(self, width: int, config: UPTorConfig) -> None:
        super().__init__()
        self.norm_attention, self.norm_ff = nn.LayerNorm(width), nn.LayerNorm(width)
        self.attention = RelativeSelfAttention(width, config.num_heads, config.max_relative_distance, config.dropout)
        self.ff = FeedForward(width, config.ff_dim, config.dropout)
        self.dropout = config.dropout

    def forward(self, x: Tensor, rel_index: Tensor, blocked: Tensor) -> Tensor:
        p, training = self.dropout, self.training
        x = x + _dropout(self.attention(self.norm_attention(x), rel_index, blocked), p, training)
        return x + _dropout(self.ff(self.norm_ff(x)), p, training)


class DecoderLayer(nn.Module):
    """Pre-norm decoder layer: causal relative self-attention, attention to the encoder, the shared
    attention to the graph network's output, then a feed-forward block."""

    def __init__(self, width: int, config: UPTorConfig) -> None:
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(width) for _ in range(4))
        self.attention = RelativeSelfAttention(width, config.num_heads, config.max_relative_distance, config.dropout)
        self.cross = CrossAttention(width, config.num_heads, config.dropout)
        self.ff = FeedForward(width, config.ff_dim, config.dropout)
        self.dropout = config.dropout

    def forward(
        self,
        x: Tensor,
        rel_index: Tensor,
        self_blocked: Tensor,
        encoded: tuple[Tensor, Tensor],
        graph: tuple[Tensor, Tensor],
        memory_mask: MemoryMask,
        shared: CrossAttention,
    ) -> Tensor:
        norm_self, norm_cross, norm_shared, norm_ff = self.norms
        p, training = self.dropout, self.training
        x = x + _dropout(self.attention(norm_self(x), rel_index, self_blocked), p, training)
        x = x + _dropout(self.cross(norm_cross(x), encoded, memory_mask), p, training)
        x = x + _dropout(shared(norm_shared(x), graph, memory_mask), p, training)
        return x + _dropout(self.ff(norm_ff(x)), p, training)


# --- joint embeddings ---------------------------------------------------------------------------


class GraphAttentionLayer(nn.Module):
    """One graph attention layer (Velickovic et al., 2018) over a fixed adjacency, heads concatenated."""

    def __init__(self, in_dim: int, out_dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        head_dim = out_dim // heads
        self.project = nn.Linear(in_dim, out_dim, bias=False)
        self.score = nn.Parameter(torch.randn(heads, head_dim, 2) * head_dim**-0.5)  # a = [a_target, a_source]
        self.bias = nn.Parameter(torch.zeros(out_dim))

    def forward(self, x: Tensor, blocked: Tensor) -> Tensor:
        """``x [N, J, in_dim]`` -> ``[N, J, out_dim]``; ``blocked [N, 1, J, J]`` marks non-neighbours j of i."""
        nodes, joints, _ = x.shape
        h = self.project(x).view(nodes, joints, self.heads, -1).transpose(1, 2)  # [N, H, J, F]
        score = h @ self.score  # [N, H, J, 2]
        logits = F.leaky_relu(score[..., :1] + score[..., 1:].transpose(-1, -2), 0.2)  # e_ij, [N, H, J, J]
        weights = masked_softmax(logits, blocked)
        return (weights @ h).transpose(1, 2).reshape(nodes, joints, -1) + self.bias


class GraphEmbedding(nn.Module):
    """Per-joint embedding of 3D positions by graph attention over the bones (with self loops)."""

    def __init__(self, skeleton: Skeleton, joint_dim: int, heads: int, layers: int) -> None:
        super().__init__()
        joints = skeleton.num_joints
        adjacency = torch.eye(joints, dtype=torch.bool)
        for parent, child in skeleton.edges:
            adjacency[parent, child] = adjacency[child, parent] = True
        self.register_buffer("adjacency", adjacency, persistent=False)
        self.layers = nn.ModuleList(
            GraphAttentionLayer(3 if i == 0 else joint_dim, joint_dim, heads) for i in range(layers)
        )

    def forward(self, positions: Tensor, joint_valid: Tensor) -> Tensor:
        """``positions [N, J, 3]``, ``joint_valid [N, J]`` -> ``[N, J, joint_dim]``; invalid joints are not read."""
        blocked = ~(self.adjacency & joint_valid[:, None, None, :])
        first, *rest = self.layers
        h = first(positions, blocked)
        for layer in rest:
            h = h + layer(F.elu(h), blocked)
        return h


class LinearEmbedding(nn.Module):
    """The ablation without the graph network: one linear map from the whole pose to all joint embeddings."""

    def __init__(self, joints: int, joint_dim: int) -> None:
        super().__init__()
        self.linear = nn.Linear(3 * joints, joints * joint_dim)

    def forward(self, positions: Tensor, joint_valid: Tensor) -> Tensor:
        nodes, joints, _ = positions.shape
        return self.linear(positions.reshape(nodes, -1)).view(nodes, joints, -1)


def sinusoid_frequencies(dim: int) -> Tensor:
    """The ``dim / 2`` angular frequencies of a sinusoidal encoding of width ``dim`` (Vaswani et al.)."""
    return torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))


def sinusoid(positions: Tensor, frequencies: Tensor) -> Tensor:
    """Sinusoidal encoding ``[..., 2F]`` of real-valued ``positions [...]`` (sin and cos interleaved)."""
    angles = positions[..., None] * frequencies
    return torch.stack([angles.sin(), angles.cos()], -1).flatten(-2)


@lru_cache(maxsize=32)
def _causal(steps: int, device: torch.device) -> Tensor:
    """``[steps, steps]`` lower-triangular bool: query i may attend to key j <= i."""
    return torch.ones(steps, steps, dtype=torch.bool, device=device).tril()


# --- the model ------------------------------------------------------------------------------------


class UPTor(nn.Module):
    """Forecast ``[B, T_out, J, 3]`` canonical-frame keypoints from a masked, timestamped history."""

    def __init__(self, config: UPTorConfig, skeleton: Skeleton) -> None:
        super().__init__()
        self.config, self.skeleton = config, skeleton
        joints = skeleton.num_joints
        self.width = width = joints * config.joint_dim
        if width % config.num_heads:
            raise UptorSimError(
                f"UPTor: model width {width} (= {joints} joints x joint_dim {config.joint_dim}) is not divisible "
                f"by num_heads {config.num_heads}"
            )
        if config.use_graph:
            self.embed: nn.Module = GraphEmbedding(skeleton, config.joint_dim, config.gat_heads, config.gat_layers)
        else:
            self.embed = LinearEmbedding(joints, config.joint_dim)
        self.missing = nn.Parameter(torch.randn(joints, config.joint_dim) * 0.02)
        self.encoder = nn.ModuleList(EncoderLayer(width, config) for _ in range(config.num_encoder_layers))
        self.decoder = nn.ModuleList(DecoderLayer(width, config) for _ in range(config.num_decoder_layers))
        self.shared_attention = CrossAttention(width, config.num_heads, config.dropout)
        self.encoder_norm, self.decoder_norm = nn.LayerNorm(width), nn.LayerNorm(width)
        self.output = nn.Linear(width, joints * 3)
        nn.init.zeros_(self.output.weight)  # start as the zero-velocity forecast
        nn.init.zeros_(self.output.bias)
        self.spread = nn.Linear(width, joints) if config.spread_head else None
        if self.spread is not None:
            nn.init.zeros_(self.spread.weight)
            nn.init.constant_(self.spread.bias, math.log(0.1))  # 10 cm to start with
        spatial = sinusoid(torch.arange(joints, dtype=torch.float32), sinusoid_frequencies(config.joint_dim))
        self.register_buffer("spatial_encoding", spatial.reshape(width), persistent=False)
        self.register_buffer("time_frequencies", sinusoid_frequencies(width), persistent=False)

    # --- public ---------------------------------------------------------------------------------

    def forward(self, observed: Tensor, valid: Tensor, obs_times_s: Tensor, future_times_s: Tensor) -> Tensor:
        """Canonical ``observed [B, T_in, J, 3]`` with ``valid [B, T_in]`` or ``[B, T_in, J]`` and times in
        seconds relative to the last observed frame -> ``[B, T_out, J, 3]`` at ``future_times_s [B, T_out]``."""
        return self.forward_with_scale(observed, valid, obs_times_s, future_times_s)[0]

    def forward_with_scale(
        self, observed: Tensor, valid: Tensor, obs_times_s: Tensor, future_times_s: Tensor
    ) -> tuple[Tensor, Tensor | None]:
        """The forecast and its expected error ``scale [B, T_out, J]`` (metres; None without a spread head):
        the mean distance of the true joint from the forecast, learned by a Laplace likelihood (:func:`scale_loss`)."""
        observed, joint_valid = self._clean(observed, valid, obs_times_s)
        batch, steps_in = observed.shape[:2]
        if future_times_s.ndim != 2 or future_times_s.shape[0] != batch:
            raise DataFormatError(
                f"UPTor: 'future_times_s' must have shape [B={batch}, T_out], found {tuple(future_times_s.shape)}"
            )
        base, base_valid = _last_valid_pose(observed, joint_valid)
        tokens = self._tokens(torch.cat([observed, base[:, None]], 1), torch.cat([joint_valid, base_valid[:, None]], 1))
        times = torch.cat([obs_times_s, future_times_s], 1).to(observed.dtype)
        tokens_time = sinusoid(times / self.config.time_unit_s, self.time_frequencies)
        p, training = self.config.dropout, self.training
        graph = _dropout(tokens[:, :steps_in] + tokens_time[:, :steps_in], p, training)
        queries = _dropout(tokens[:, steps_in:] + tokens_time[:, steps_in:], p, training)
        frame_valid = joint_valid.any(-1)
        encoded = self._encoder_pass(graph, frame_valid, obs_times_s)
        x = self.decoder_norm(self._decoder_pass(queries, future_times_s, encoded, graph, frame_valid))
        offsets = self.output(x).view(batch, -1, *base.shape[1:])
        scale = self.spread(x).clamp(-7.0, 3.0).exp() if self.spread is not None else None
        start = base[:, None]
        if self.config.velocity_base:
            velocity = _root_velocity(
                observed[..., self.skeleton.root, :], joint_valid[..., self.skeleton.root], obs_times_s
            )
            start = start + future_times_s[..., None, None].to(base.dtype) * velocity[:, None, None, :]
        return start + offsets, scale

    def encode(self, observed: Tensor, valid: Tensor, obs_times_s: Tensor) -> Tensor:
        """Encoder outputs ``[B, T_in, D]``: output t depends only on observed frames up to t (causal)."""
        observed, joint_valid = self._clean(observed, valid, obs_times_s)
        tokens = self._tokens(observed, joint_valid)
        times = obs_times_s.to(observed.dtype) / self.config.time_unit_s
        graph = _dropout(tokens + sinusoid(times, self.time_frequencies), self.config.dropout, self.training)
        return self._encoder_pass(graph, joint_valid.any(-1), obs_times_s)

    def count_parameters(self) -> dict[str, int]:
        """Parameters by part: ``total``, ``transformer``, ``gat``, ``embedding`` and ``output``."""

        def count(*modules: nn.Module | nn.Parameter) -> int:
            return sum(
                m.numel() if isinstance(m, nn.Parameter) else sum(p.numel() for p in m.parameters()) for m in modules
            )

        graph = self.config.use_graph
        return {
            "total": count(self),
            "transformer": count(
                self.encoder, self.decoder, self.shared_attention, self.encoder_norm, self.decoder_norm
            ),
            "gat": count(self.embed) if graph else 0,
            "embedding": count(self.missing) + (0 if graph else count(self.embed)),
            "output": count(self.output) + (count(self.spread) if self.spread is not None else 0),
        }

    # --- internals ------------------------------------------------------------------------------

    def _clean(self, observed: Tensor, valid: Tensor, obs_times_s: Tensor) -> tuple[Tensor, Tensor]:
        """Check shapes; return the observation zeroed where invalid and the per-joint mask ``[B, T, J]``."""
        joints = self.skeleton.num_joints
        if observed.ndim != 4 or observed.shape[2:] != (joints, 3):
            raise DataFormatError(
                f"UPTor: 'observed' must have shape [B, T_in, {joints}, 3] (skeleton {self.skeleton.name!r}), "
                f"found {tuple(observed.shape)}"
            )
        if valid.dtype != torch.bool or valid.shape not in (observed.shape[:2], observed.shape[:3]):
            raise DataFormatError(
                f"UPTor: 'valid' must be bool of shape {tuple(observed.shape[:2])} or {tuple(observed.shape[:3])}, "
                f"found {valid.dtype} {tuple(valid.shape)}"
            )
        if obs_times_s.shape != observed.shape[:2]:
            raise DataFormatError(
                f"UPTor: 'obs_times_s' must have shape {tuple(observed.shape[:2])}, found {tuple(obs_times_s.shape)}"
            )
        joint_valid = valid[..., None].expand(observed.shape[:3]) if valid.ndim == 2 else valid
        return torch.where(joint_valid[..., None], observed, 0.0), joint_valid

    def _tokens(self, poses: Tensor, joint_valid: Tensor) -> Tensor:
        """Embed ``poses [B, T, J, 3]`` joint by joint into tokens ``[B, T, D]`` with spatial encodings."""
        batch, steps, joints, _ = poses.shape
        embedded = self.embed(poses.reshape(batch * steps, joints, 3), joint_valid.reshape(batch * steps, joints))
        embedded = torch.where(joint_valid[..., None], embedded.view(batch, steps, joints, -1), self.missing)
        return embedded.reshape(batch, steps, self.width) + self.spatial_encoding

    def _encoder_pass(self, x: Tensor, frame_valid: Tensor, obs_times_s: Tensor) -> Tensor:
        config = self.config
        rel = relative_index(obs_times_s, obs_times_s, config.time_unit_s, config.max_relative_distance)
        blocked = ~(_causal(x.shape[1], x.device) & frame_valid[:, None, None, :])
        for layer in self.encoder:
            x = layer(x, rel, blocked)
        return self.encoder_norm(x)

    def _decoder_pass(
        self, x: Tensor, future_times_s: Tensor, encoded: Tensor, graph: Tensor, frame_valid: Tensor
    ) -> Tensor:
        config = self.config
        rel = relative_index(future_times_s, future_times_s, config.time_unit_s, config.max_relative_distance)
        self_blocked = ~_causal(x.shape[1], x.device)
        memory_mask = MemoryMask.of(frame_valid, x.dtype)
        graph_memory = self.shared_attention.project(graph)
        for layer in self.decoder:
            x = layer(
                x, rel, self_blocked, layer.cross.project(encoded), graph_memory, memory_mask, self.shared_attention
            )
        return x


def _last_valid_pose(observed: Tensor, joint_valid: Tensor) -> tuple[Tensor, Tensor]:
    """Each joint at its last valid frame ``[B, J, 3]`` (zero if never valid) and whether it was ever valid."""
    frames = torch.arange(observed.shape[1], device=observed.device)[:, None]
    last = torch.where(joint_valid, frames, -1).amax(1)  # [B, J]
    index = last.clamp(min=0)[:, None, :, None].expand(-1, 1, -1, 3)
    return observed.gather(1, index)[:, 0], last >= 0


VELOCITY_WINDOW_S = 0.4


def _root_velocity(root: Tensor, valid: Tensor, times_s: Tensor) -> Tensor:
    """Least-squares horizontal velocity ``[B, 3]`` of ``root [B, T, 3]`` over its valid frames of the last 0.4 s
    (all its valid frames when fewer than two fall there); zero with fewer than two valid frames. The same fit as
    the constant-velocity baseline, so the model starts from it and learns the corrections."""
    recent = valid & (times_s >= times_s.masked_fill(~valid, -math.inf).amax(1, keepdim=True) - VELOCITY_WINDOW_S)
    weight = torch.where((recent.sum(1, keepdim=True) >= 2), recent, valid).to(root.dtype)
    count = weight.sum(1, keepdim=True).clamp_min(1.0)
    t_mean = (weight * times_s).sum(1, keepdim=True) / count
    x_mean = (weight[..., None] * root).sum(1, keepdim=True) / count[..., None]
    dt = (times_s - t_mean) * weight
    spread = (dt * (times_s - t_mean)).sum(1)
    velocity = (dt[..., None] * (root - x_mean)).sum(1) / spread.clamp_min(1e-6)[:, None]
    velocity = velocity * (spread > 1e-6)[:, None] * torch.tensor([1.0, 1.0, 0.0], dtype=root.dtype, device=root.device)
    return velocity


def l2_loss(pred: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean Euclidean distance per joint (the paper's L2 loss); ``mask [..., T]`` or ``[..., T, J]`` selects targets."""
    if pred.shape != target.shape:
        raise DataFormatError(f"l2_loss: 'pred' {tuple(pred.shape)} and 'target' {tuple(target.shape)} differ in shape")
    distance = torch.linalg.vector_norm(pred - target, dim=-1)
    if mask is None:
        return distance.mean()
    if mask.shape not in (distance.shape, distance.shape[:-1]):
        raise DataFormatError(
            f"l2_loss: 'mask' must have shape {tuple(distance.shape[:-1])} or {tuple(distance.shape)}, "
            f"found {tuple(mask.shape)}"
        )
    weight = (mask if mask.shape == distance.shape else mask[..., None]).expand_as(distance).to(distance.dtype)
    return (distance * weight).sum() / weight.sum().clamp_min(1.0)


def scale_loss(scale: Tensor, pred: Tensor, target: Tensor) -> Tensor:
    """Negative log-likelihood of the (detached) forecast distances under a Laplace law of mean ``scale [..., T, J]``:
    ``log b + d / b``, minimised by ``b = E[d]``; it trains the spread without pulling on the forecast."""
    distance = torch.linalg.vector_norm(pred.detach() - target, dim=-1)
    return (scale.log() + distance / scale).mean()
