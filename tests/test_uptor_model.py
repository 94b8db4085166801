"""UPTor: shapes, invariance, causality, relative attention, masks, overfitting, state round trip, configs."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from uptor_sim.errors import CheckpointError, DataFormatError, UptorSimError
from uptor_sim.forecast.transform import canonical_frame, to_canonical, to_world
from uptor_sim.forecast.uptor import UPTor, UPTorConfig, l2_loss, relative_attention, relative_index
from uptor_sim.skeletons import get_skeleton

NAV17 = get_skeleton("nav17")
LEFT_RIGHT = ((NAV17.index("l_hip"), NAV17.index("r_hip")), (NAV17.index("l_shoulder"), NAV17.index("r_shoulder")))
SMALL = UPTorConfig(
    joint_dim=4,
    num_heads=2,
    num_encoder_layers=2,
    num_decoder_layers=2,
    ff_dim=32,
    dropout=0.0,
    gat_heads=2,
    max_relative_distance=8,
)
T_IN, T_OUT, DT_S = 8, 6, 0.1


@pytest.fixture(autouse=True)
def _one_thread():
    """One intra-op thread: these models are tiny, and parallel test workers share the cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def small_model(seed: int = 0, config: UPTorConfig = SMALL) -> UPTor:
    """A small model whose output layer is random (not the zero-velocity start) so outputs depend on inputs."""
    torch.manual_seed(seed)
    model = UPTor(config, NAV17)
    torch.nn.init.normal_(model.output.weight, std=0.05)
    return model.eval()


def times(batch: int, steps_in: int = T_IN, steps_out: int = T_OUT) -> tuple[torch.Tensor, torch.Tensor]:
    obs = (torch.arange(steps_in, dtype=torch.float32) - (steps_in - 1)) * DT_S
    fut = torch.arange(1, steps_out + 1, dtype=torch.float32) * DT_S
    return obs.expand(batch, -1).clone(), fut.expand(batch, -1).clone()


def walking(batch: int, generator: torch.Generator, steps: int = T_IN + T_OUT) -> torch.Tensor:
    """World-frame people ``[batch, steps, 17, 3]``: a random body shape walking at a random heading and speed."""
    body = torch.randn(batch, 1, 17, 3, generator=generator) * 0.3 + torch.tensor([0.0, 0.0, 1.0])
    body[:, :, 0] = torch.tensor([0.0, 0.0, 0.95])
    heading = torch.rand(batch, generator=generator) * 2 * math.pi
    speed = 0.5 + torch.rand(batch, generator=generator) * 1.5
    t = torch.arange(steps, dtype=torch.float32) * DT_S
    direction = torch.stack([heading.cos(), heading.sin(), torch.zeros(batch)], -1)
    swing = 0.1 * torch.sin(2 * math.pi * t)[None, :, None, None] * torch.randn(batch, 1, 17, 3, generator=generator)
    return body + swing + (speed[:, None] * t)[..., None, None] * direction[:, None, None, :]


def test_shapes_and_dtypes_for_frame_and_joint_masks() -> None:
    model = small_model()
    gen = torch.Generator().manual_seed(0)
    observed = torch.randn(3, T_IN, 17, 3, generator=gen)
    obs_t, fut_t = times(3)
    for valid in (torch.ones(3, T_IN, dtype=torch.bool), torch.rand(3, T_IN, 17, generator=gen) > 0.3):
        out = model(observed, valid, obs_t, fut_t)
        assert out.shape == (3, T_OUT, 17, 3) and out.dtype == torch.float32
    encoded = model.encode(observed, torch.ones(3, T_IN, dtype=torch.bool), obs_t)
    assert encoded.shape == (3, T_IN, 17 * SMALL.joint_dim)


def test_bad_input_shapes_raise_naming_the_argument() -> None:
    model = small_model()
    obs_t, fut_t = times(2)
    with pytest.raises(DataFormatError, match="observed"):
        model(torch.zeros(2, T_IN, 16, 3), torch.ones(2, T_IN, dtype=torch.bool), obs_t, fut_t)
    with pytest.raises(DataFormatError, match="valid"):
        model(torch.zeros(2, T_IN, 17, 3), torch.ones(2, T_IN), obs_t, fut_t)
    with pytest.raises(DataFormatError, match="future_times_s"):
        model(torch.zeros(2, T_IN, 17, 3), torch.ones(2, T_IN, dtype=torch.bool), obs_t, fut_t[0])


def forecast_world(model: UPTor, world: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Canonical frame -> model -> world, as the predictor does it."""
    frame = canonical_frame(world, valid, root=NAV17.root, left_right=LEFT_RIGHT)
    canonical = to_canonical(world, frame) * valid[..., None, None]
    obs_t, fut_t = times(world.shape[0])
    with torch.no_grad():
        return to_world(model(canonical, valid, obs_t, fut_t), frame)


def test_prediction_is_invariant_to_translation_and_rotation() -> None:
    model = small_model()
    gen = torch.Generator().manual_seed(1)
    world = walking(4, gen)[:, :T_IN]
    valid = torch.ones(4, T_IN, dtype=torch.bool)
    valid[1, [2, 5]] = False
    pred = forecast_world(model, world, valid)
    for yaw, shift in ((math.pi, (10.0, -10.0, 0.0)), (-2.0, (3.0, 7.0, 0.5)), (0.7, (0.0, 0.0, 0.0))):
        c, s = math.cos(yaw), math.sin(yaw)
        rot = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        move = lambda p, rot=rot, shift=shift: p @ rot.T + torch.tensor(shift)  # noqa: E731
        moved_pred = forecast_world(model, move(world), valid)
        assert (moved_pred - move(pred)).abs().max().item() < 1e-4
    assert pred.abs().max().item() > 0.5  # a real prediction, not a constant


def test_encoder_is_causal() -> None:
    model = small_model()
    gen = torch.Generator().manual_seed(2)
    observed = torch.randn(2, T_IN, 17, 3, generator=gen)
    valid = torch.ones(2, T_IN, dtype=torch.bool)
    obs_t, _ = times(2)
    before = model.encode(observed, valid, obs_t)
    changed = observed.clone()
    changed[:, 5] += torch.randn(2, 17, 3, generator=gen)
    after = model.encode(changed, valid, obs_t)
    torch.testing.assert_close(after[:, :5], before[:, :5], rtol=0, atol=1e-6)
    assert (after[:, 5:] - before[:, 5:]).abs().max().item() > 1e-3


def naive_relative_attention(q, k, v, rel_index, rel_keys, rel_values, blocked) -> torch.Tensor:
    """Shaw et al. (2018), eq. 3-5, one score at a time."""
    batch, heads, steps_q, dim = q.shape
    out = torch.zeros_like(q)
    for b in range(batch):
        for h in range(heads):
            for i in range(steps_q):
                scores, keys = [], []
                for j in range(k.shape[2]):
                    if not blocked[b, 0, i, j]:
                        r = rel_index[b, 0, i, j]
                        scores.append(torch.dot(q[b, h, i], k[b, h, j] + rel_keys[r]) / math.sqrt(dim))
                        keys.append(j)
                if not keys:
                    continue
                weights = torch.softmax(torch.stack(scores), 0)
                for w, j in zip(weights, keys, strict=True):
                    out[b, h, i] += w * (v[b, h, j] + rel_values[rel_index[b, 0, i, j]])
    return out


def test_relative_attention_matches_naive_reference() -> None:
    gen = torch.Generator().manual_seed(3)
    batch, heads, steps, dim, max_distance = 2, 3, 5, 4, 2
    q, k, v = (torch.randn(batch, heads, steps, dim, generator=gen) for _ in range(3))
    rel_keys, rel_values = (torch.randn(2 * max_distance + 1, dim, generator=gen) for _ in range(2))
    # Irregular timestamps with a gap: distances beyond +-2 units are clipped.
    t = torch.tensor([[-0.6, -0.5, -0.2, -0.1, 0.0], [-0.4, -0.3, -0.2, -0.1, 0.0]])
    rel = relative_index(t, t, 0.1, max_distance)
    assert rel.shape == (batch, 1, steps, steps) and int(rel.min()) == 0 and int(rel.max()) == 2 * max_distance
    valid = torch.tensor([[True, True, False, True, True], [False, True, True, True, True]])
    blocked = ~(torch.ones(steps, steps, dtype=torch.bool).tril() & valid[:, None, None, :])
    fast = relative_attention(q, k, v, rel, rel_keys, rel_values, blocked)
    slow = naive_relative_attention(q, k, v, rel, rel_keys, rel_values, blocked)
    rows = ~blocked.all(-1)  # [B, 1, T]: queries with at least one key
    torch.testing.assert_close(fast * rows[..., None], slow, rtol=1e-5, atol=1e-5)
    assert torch.isfinite(fast).all()  # the query with no valid key (batch 1, frame 0) stays finite


def test_invalid_frames_are_never_read() -> None:
    model = small_model()
    gen = torch.Generator().manual_seed(4)
    observed = torch.randn(2, T_IN, 17, 3, generator=gen)
    valid = torch.ones(2, T_IN, dtype=torch.bool)
    valid[:, [1, 4]] = False
    obs_t, fut_t = times(2)
    out = model(observed, valid, obs_t, fut_t)
    garbage, garbage_t = observed.clone(), obs_t.clone()
    garbage[:, [1, 4]] = torch.randn(2, 2, 17, 3, generator=gen) * 100
    garbage_t[:, [1, 4]] = 5.0
    torch.testing.assert_close(model(garbage, valid, garbage_t, fut_t), out, rtol=0, atol=1e-6)
    valid_all = torch.ones_like(valid)
    assert (model(garbage, valid_all, obs_t, fut_t) - out).abs().max().item() > 1e-2  # the mask matters


def test_timestamps_enter_the_model() -> None:
    model = small_model()
    observed = torch.randn(1, T_IN, 17, 3, generator=torch.Generator().manual_seed(5))
    valid = torch.ones(1, T_IN, dtype=torch.bool)
    obs_t, fut_t = times(1)
    regular = model(observed, valid, obs_t, fut_t)
    stretched = model(observed, valid, obs_t * 2.0, fut_t)
    assert (regular - stretched).abs().max().item() > 1e-3


def test_all_invalid_history_gives_finite_output_and_gradients() -> None:
    model = small_model().train()
    observed = torch.randn(2, T_IN, 17, 3)
    valid = torch.zeros(2, T_IN, dtype=torch.bool)
    valid[0] = True
    obs_t, fut_t = times(2)
    out = model(observed, valid, obs_t, fut_t)
    assert torch.isfinite(out).all()
    out.square().sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    per_joint = torch.zeros(2, T_IN, 17, dtype=torch.bool)
    assert torch.isfinite(model.eval()(observed, per_joint, obs_t, fut_t)).all()


def test_small_model_overfits_one_batch() -> None:
    torch.manual_seed(0)
    model = UPTor(SMALL, NAV17).train()
    gen = torch.Generator().manual_seed(6)
    world = walking(8, gen)
    frame = canonical_frame(world[:, :T_IN], torch.ones(8, T_IN, dtype=torch.bool), root=0, left_right=LEFT_RIGHT)
    canonical = to_canonical(world, frame)
    observed, target = canonical[:, :T_IN], canonical[:, T_IN:]
    valid = torch.ones(8, T_IN, dtype=torch.bool)
    obs_t, fut_t = times(8)
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(250):
        loss = l2_loss(model(observed, valid, obs_t, fut_t), target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.1 * losses[0], (losses[0], losses[-1])


def test_state_dict_round_trip_gives_identical_outputs() -> None:
    model = small_model(seed=7)
    buffer = io.BytesIO()
    torch.save({"config": model.config.to_dict(), "state": model.state_dict()}, buffer)
    buffer.seek(0)
    payload = torch.load(buffer, weights_only=True)
    restored = UPTor(UPTorConfig.from_dict(payload["config"]), NAV17)
    restored.load_state_dict(payload["state"])
    restored.eval()
    observed = torch.randn(2, T_IN, 17, 3)
    valid = torch.rand(2, T_IN) > 0.3
    obs_t, fut_t = times(2)
    assert torch.equal(restored(observed, valid, obs_t, fut_t), model(observed, valid, obs_t, fut_t))


def test_linear_embedding_ablation() -> None:
    model = small_model(config=UPTorConfig.from_dict({**SMALL.to_dict(), "use_graph": False}))
    counts = model.count_parameters()
    assert counts["gat"] == 0 and counts["embedding"] > 17 * SMALL.joint_dim
    obs_t, fut_t = times(2)
    out = model(torch.randn(2, T_IN, 17, 3), torch.ones(2, T_IN, dtype=torch.bool), obs_t, fut_t)
    assert out.shape == (2, T_OUT, 17, 3)


def test_parameter_counts_add_up_and_paper_transformer_has_about_23m() -> None:
    for model in (small_model(), UPTor(UPTorConfig.named("compact"), NAV17)):
        counts = model.count_parameters()
        assert counts["total"] == counts["transformer"] + counts["gat"] + counts["embedding"] + counts["output"]
    paper = UPTor(UPTorConfig.named("paper"), NAV17).count_parameters()
    print(f"paper: {paper}")
    assert abs(paper["transformer"] - 23e6) <= 0.1 * 23e6
    assert UPTorConfig.named("paper").joint_dim == 32


def test_config_round_trip_and_errors() -> None:
    compact = UPTorConfig.named("compact")
    assert UPTorConfig.from_dict(compact.to_dict()) == compact
    assert UPTorConfig.named() == compact
    with pytest.raises(CheckpointError, match="unknown field"):
        UPTorConfig.from_dict({**compact.to_dict(), "layers": 3})
    with pytest.raises(UptorSimError, match="unknown UPTor configuration"):
        UPTorConfig.named("huge")
    with pytest.raises(UptorSimError, match="gat_heads"):
        UPTorConfig(joint_dim=6, gat_heads=4)
    with pytest.raises(UptorSimError, match="num_heads"):
        UPTor(UPTorConfig(joint_dim=4, num_heads=3, gat_heads=2), NAV17)


def test_l2_loss_against_hand_computed_values() -> None:
    pred = torch.zeros(1, 2, 2, 3)
    target = torch.zeros(1, 2, 2, 3)
    target[0, 0, 0] = torch.tensor([3.0, 4.0, 0.0])  # distance 5
    target[0, 1, 1] = torch.tensor([0.0, 0.0, 2.0])  # distance 2
    assert l2_loss(pred, target).item() == pytest.approx(7.0 / 4)
    frame_mask = torch.tensor([[True, False]])
    assert l2_loss(pred, target, frame_mask).item() == pytest.approx(5.0 / 2)
    joint_mask = torch.tensor([[[False, True], [True, True]]])
    assert l2_loss(pred, target, joint_mask).item() == pytest.approx(2.0 / 3)
    assert l2_loss(pred, target, torch.zeros(1, 2, dtype=torch.bool)).item() == 0.0
    np.testing.assert_allclose(float(l2_loss(pred + 1.0, pred)), math.sqrt(3.0), rtol=1e-6)


def test_training_works_after_inference_mode_calls() -> None:
    """Cached masks built under ``torch.inference_mode`` must not poison a later backward pass."""
    model = small_model()
    observed = torch.randn(2, T_IN, 17, 3)
    valid = torch.ones(2, T_IN, dtype=torch.bool)
    obs_t, fut_t = times(2)
    with torch.inference_mode():
        model(observed, valid, obs_t, fut_t)
    loss = l2_loss(model.train()(observed, valid, obs_t, fut_t), torch.zeros(2, T_OUT, 17, 3))
    loss.backward()
    assert model.output.weight.grad is not None and torch.isfinite(model.output.weight.grad).all()


def test_spread_head_gives_positive_scales_and_its_loss_finds_the_mean_error() -> None:
    from uptor_sim.forecast.uptor import scale_loss

    config = UPTorConfig(**{**SMALL.to_dict(), "spread_head": True})
    model = UPTor(config, NAV17)
    observed = torch.randn(3, T_IN, 17, 3)
    times = (torch.arange(T_IN) - (T_IN - 1.0)).expand(3, -1) * DT_S
    future = torch.arange(1, T_OUT + 1).expand(3, -1) * DT_S
    pred, scale = model.forward_with_scale(observed, torch.ones(3, T_IN, dtype=torch.bool), times, future)
    assert scale.shape == (3, T_OUT, 17) and torch.all(scale > 0)
    assert (
        UPTor(SMALL, NAV17).forward_with_scale(observed, torch.ones(3, T_IN, dtype=torch.bool), times, future)[1]
        is None
    )
    target = pred.detach() + torch.randn_like(pred) * 0.3
    mean_error = float((pred.detach() - target).norm(dim=-1).mean())
    candidates = torch.linspace(0.05, 1.5, 200)
    losses = [float(scale_loss(torch.full_like(scale, float(b)), pred, target)) for b in candidates]
    assert abs(float(candidates[int(np.argmin(losses))]) - mean_error) < 0.02
