"""F and G: shapes, the task prior, output ranges, and which network each loss trains."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from softarm_ik.learn.losses import consistency_loss, loss_terms, rollout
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


# -- hand-built one-unit networks, so the losses can be computed by hand ----------------
A_U, A_DU = 0.7, -0.4  #: F's LSTM cell input weights on u[t, 0] and its difference
DU_MEAN, DU_STD = 0.1, 2.0
OUT_W, OUT_B = np.array([1.0, -2.0, 0.5]), np.array([0.1, 0.2, -0.3])
G_BIAS = np.array([0.0, 1.0, -1.0, 2.0, 0.5, -0.5])
U_LOW, U_HIGH = -1.0, 2.0


def _hand_forward(reads_difference: bool) -> ForwardModel:
    """F that reads only the target step: ``out_w * (tanh(tanh(z)) + 2) + out_b``.

    ``z = A_U * u[t, 0] + A_DU * du_z[t, 0]`` (``du_z`` only if ``reads_difference``).
    Input, output gates saturated open, forget gate shut, no recurrent weights: the
    cell holds only the last step's input.
    """
    forward = ForwardModel(window=W, hidden=1, layers=1, fc=1, output="linear")
    with torch.no_grad():
        for q in forward.parameters():
            q.zero_()
        forward.lstm.bias_ih_l0.copy_(torch.tensor([100.0, -100.0, 0.0, 100.0]))  # i f g o
        forward.lstm.weight_ih_l0[2, 0] = A_U
        forward.lstm.weight_ih_l0[2, 6] = A_DU if reads_difference else 0.0
        forward.fc.weight.fill_(1.0)
        forward.fc.bias.fill_(2.0)  # tanh(.) + 2 > 0: the ReLU passes it unchanged
        forward.out.weight.copy_(torch.as_tensor(OUT_W[:, None]))
        forward.out.bias.copy_(torch.as_tensor(OUT_B))
        forward.du_mean.fill_(DU_MEAN)
        forward.du_std.fill_(DU_STD)
    return forward


def _constant_inverse() -> InverseModel:
    """G whose output is the constant ``U_LOW + (U_HIGH - U_LOW) * sigmoid(G_BIAS)``."""
    inverse = InverseModel(window=W, hidden=1, layers=1, fc=1)
    with torch.no_grad():
        for q in inverse.parameters():
            q.zero_()
        inverse.out.bias.copy_(torch.as_tensor(G_BIAS))
        inverse.u_low.fill_(U_LOW)
        inverse.u_high.fill_(U_HIGH)
    return inverse


def _g_constant() -> np.ndarray:
    return U_LOW + (U_HIGH - U_LOW) / (1.0 + np.exp(-G_BIAS))


def _hand_f(u_target: np.ndarray, u_before: np.ndarray, reads_difference: bool) -> np.ndarray:
    """What ``_hand_forward`` computes, in numpy: (B, 6), (B, 6) -> (B, 3)."""
    z = A_U * u_target[:, 0]
    if reads_difference:
        z = z + A_DU * (u_target[:, 0] - u_before[:, 0] - DU_MEAN) / DU_STD
    return OUT_W * (np.tanh(np.tanh(z)) + 2.0)[:, None] + OUT_B


def _windows(rollout_steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(3)
    u = torch.randn(B, W + rollout_steps, 6, generator=generator)
    p = torch.randn(B, W + rollout_steps, 3, generator=generator)
    return u, p


def test_g_output_enters_f_window_at_the_target_step() -> None:
    forward, inverse = _hand_forward(reads_difference=False), _constant_inverse()
    u, p = _windows(1)
    pressures, positions = rollout(forward, inverse, u, p, W)
    c = _g_constant()
    assert np.allclose(pressures[:, 0].detach().numpy(), c, atol=1e-6)
    # F reads only the target step's pressures: every window must give F(c), whatever
    # its history, and not F of the recorded target-step pressures.
    expected = _hand_f(np.tile(c, (B, 1)), np.zeros((B, 6)), reads_difference=False)
    assert np.abs(positions[:, 0].detach().numpy() - expected).max() < 1e-5
    recorded = _hand_f(u[:, W].numpy().astype(float), np.zeros((B, 6)), reads_difference=False)
    assert np.abs(recorded - expected).max() > 1e-2


def test_consistency_loss_value_by_hand() -> None:
    forward, inverse = _hand_forward(reads_difference=True), _constant_inverse()
    c = _g_constant()
    for steps in (1, 2):
        u, p = _windows(steps)
        loss = float(consistency_loss(forward, inverse, u, p, W).detach())
        # By hand: the first step's difference is taken from the last recorded pressure;
        # later steps' from G's previous output (c again).
        u_np, p_np = u.numpy().astype(float), p.numpy().astype(float)
        previous = u_np[:, W - 1]
        squared = []
        for r in range(steps):
            p_roll = _hand_f(np.tile(c, (B, 1)), previous, reads_difference=True)
            squared.append((p_roll - p_np[:, W + r]) ** 2)
            previous = np.tile(c, (B, 1))
        expected = float(np.mean(squared))
        assert loss == pytest.approx(expected, rel=1e-5, abs=1e-6), steps
    # The loss sets carry the same value, weighted by lambda in the total.
    u, p = _windows(1)
    terms = loss_terms("f+c", forward, inverse, u, p, history=W)
    assert float(terms.consistency.detach()) == pytest.approx(
        float(consistency_loss(forward, inverse, u, p, W).detach()), rel=1e-6
    )
    assert float(terms.total(3.0).detach()) == pytest.approx(
        float(terms.forward.detach()) + 3.0 * float(terms.consistency.detach()), rel=1e-6
    )
