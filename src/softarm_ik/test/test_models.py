"""F and G: shapes, the task prior, output ranges, and which network each loss trains."""

from __future__ import annotations

import pytest
import torch

from softarm_ik.learn.losses import consistency_loss, loss_terms
from softarm_ik.learn.models import ForwardModel, InverseModel

torch.set_num_threads(1)
B, W = 5, 3


@pytest.fixture
def nets() -> tuple[ForwardModel, InverseModel]:
    torch.manual_seed(0)
    return ForwardModel(window=W), InverseModel(window=W)


def test_shapes(nets) -> None:
    forward, inverse = nets
    assert forward(torch.randn(B, W + 1, 6)).shape == (B, 3)
    assert inverse(torch.randn(B, 3), torch.randn(B, W, 3), torch.randn(B, W, 6)).shape == (B, 6)
    assert forward.lstm.num_layers == 2 and forward.lstm.hidden_size == 32
    assert forward.fc.out_features == 16 and inverse.fc.out_features == 16
    assert inverse.lstm.num_layers == 2 and inverse.lstm.hidden_size == 32


def test_task_prior_is_tanh_of_affine_target(nets) -> None:
    _, inverse = nets
    target = torch.tensor([[0.3, -1.2, 0.7], [2.0, 0.1, -0.4]])
    h0, c0 = inverse.initial_state(target)
    assert h0.shape == c0.shape == (2, 2, 32)  # (layers, batch, hidden)
    expected = torch.tanh(target @ inverse.prior.weight.T + inverse.prior.bias)
    # Layout: [h layer0, h layer1, c layer0, c layer1], each 32 wide.
    for b in range(2):
        assert torch.equal(h0[0, b], expected[b, 0:32])
        assert torch.equal(h0[1, b], expected[b, 32:64])
        assert torch.equal(c0[0, b], expected[b, 64:96])
        assert torch.equal(c0[1, b], expected[b, 96:128])
    # Changing only the target changes the state exactly by the prior.
    moved = target + torch.tensor([0.5, 0.0, 0.0])
    h1, _ = inverse.initial_state(moved)
    delta = (
        torch.tanh(moved @ inverse.prior.weight.T + inverse.prior.bias)[:, :32] - expected[:, :32]
    )
    assert torch.allclose(h1[0] - h0[0], delta, atol=0, rtol=0)
    assert (h1[0] - h0[0]).abs().max() > 1e-3


def test_target_reaches_the_output_through_the_prior(nets) -> None:
    _, inverse = nets
    p_hist, u_hist = torch.randn(1, W, 3), torch.randn(1, W, 6)
    target = torch.randn(1, 3)
    # Same increments (target - history) but a different absolute target: only the
    # prior tells the two apart.
    shift = torch.tensor([[1.0, -1.0, 0.5]])
    a = inverse(target, p_hist, u_hist)
    b = inverse(target + shift, p_hist + shift, u_hist)
    assert not torch.allclose(a, b)


def test_outputs_stay_in_their_sigmoid_ranges(nets) -> None:
    forward, inverse = nets
    with torch.no_grad():
        for p in [*forward.parameters(), *inverse.parameters()]:
            p.mul_(50.0)  # saturate
    u = inverse(100 * torch.randn(64, 3), 100 * torch.randn(64, W, 3), torch.randn(64, W, 6))
    assert (u >= inverse.u_low).all() and (u <= inverse.u_high).all()
    p = forward(100 * torch.randn(64, W + 1, 6))
    assert (p >= forward.p_low).all() and (p <= forward.p_high).all()
    linear = ForwardModel(window=W, output="linear")
    with torch.no_grad():
        for q in linear.parameters():
            q.mul_(50.0)
    assert (linear(100 * torch.randn(64, W + 1, 6)).abs() > 3.0).any()


@pytest.mark.parametrize("updates_forward", [False, True])
def test_consistency_trains_forward_only_when_asked(nets, updates_forward: bool) -> None:
    forward, inverse = nets
    u, p = torch.randn(B, W + 2, 6), torch.randn(B, W + 2, 3)  # rollout of 2 steps
    loss = consistency_loss(forward, inverse, u, p, W, update_forward=updates_forward)
    loss.backward()
    f_grad = sum(float(q.grad.abs().sum()) for q in forward.parameters() if q.grad is not None)
    g_grad = sum(float(q.grad.abs().sum()) for q in inverse.parameters())
    assert g_grad > 0
    assert (f_grad > 0) == updates_forward


def test_loss_sets_have_the_right_terms(nets) -> None:
    forward, inverse = nets
    u, p = torch.randn(B, W + 1, 6), torch.randn(B, W + 1, 3)
    fi = loss_terms("f+i", forward, inverse, u, p, history=W)
    fic = loss_terms("f+i+c", forward, inverse, u, p, history=W)
    fc = loss_terms("f+c", forward, inverse, u, p, history=W)
    assert fi.consistency is None and fi.inverse is not None
    assert fc.inverse is None and fc.consistency is not None
    assert torch.allclose(fic.total(2.0), fic.forward + fic.inverse + 2.0 * fic.consistency)
    expected_forward = torch.mean((forward(u) - p[:, W]) ** 2)
    assert torch.allclose(fi.forward, expected_forward)
    with pytest.raises(ValueError, match="loss set"):
        loss_terms("f", forward, inverse, u, p, history=W)
