"""The play-operator observer: hand-worked values, histories, and torch beside numpy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from softarm_common.errors import ConfigError
from softarm_ik.control import hysteresis
from softarm_ik.data.dataset import DatasetError
from softarm_ik.learn.models import ForwardModel, play_lag_features, play_update
from softarm_ik.learn.train import TrainConfig

RADII = np.array([10.0, 40.0])


def test_a_turn_is_seen_for_as_long_as_the_dead_band_lasts() -> None:
    # Channel 0 only matters here; radius 10 and 40 kPa. Start: come down to 50 kPa.
    u = np.full(6, 50.0)
    state = hysteresis.start(u, RADII)
    assert np.array_equal(state[0], [60.0, 90.0])
    assert np.array_equal(hysteresis.lags(state, u, RADII)[0], [1.0, 1.0])
    # Rise by 5: both operators still in their bands (lag 0.5 and 35/40).
    u = np.full(6, 55.0)
    state = hysteresis.update(state, u, RADII)
    assert np.allclose(hysteresis.lags(state, u, RADII)[0], [0.5, 35.0 / 40.0])
    # Rise to 80: the 10-kPa operator is dragged (lag -1), the 40-kPa one not yet.
    u = np.full(6, 80.0)
    state = hysteresis.update(state, u, RADII)
    assert np.allclose(state[0], [70.0, 90.0])
    assert np.allclose(hysteresis.lags(state, u, RADII)[0], [-1.0, 0.25])
    # Turn down by 5: the small one leaves its bound at once, the large one stays put.
    u = np.full(6, 75.0)
    state = hysteresis.update(state, u, RADII)
    assert np.allclose(hysteresis.lags(state, u, RADII)[0], [-0.5, 15.0 / 40.0])


def test_states_start_over_at_each_episode() -> None:
    u = np.zeros((5, 6))
    u[:, 2] = [0.0, 100.0, 100.0, 20.0, 20.0]
    first = np.array([True, False, False, True, False])
    states = hysteresis.states(u, first, RADII)
    assert states.shape == (5, 6, 2)
    assert np.allclose(states[1, 2], [90.0, 60.0])  # dragged up
    # Row 3 starts an episode: not dragged down from 90 and 60, but started at 20.
    assert np.allclose(states[3, 2], [30.0, 60.0])
    assert np.allclose(states[4, 2], states[3, 2])
    with pytest.raises(ConfigError, match="first row"):
        hysteresis.states(u, np.zeros(5, bool), RADII)
    assert hysteresis.states(np.zeros((0, 6)), np.zeros(0, bool), RADII).shape == (0, 6, 2)


@pytest.mark.parametrize("radii", [(0.0,), (-5.0, 10.0), (float("nan"),)])
def test_bad_radii_are_refused(radii: tuple[float, ...]) -> None:
    with pytest.raises(ConfigError, match="play radii"):
        hysteresis.check_radii(radii)
    with pytest.raises(DatasetError, match="play radii"):
        TrainConfig(play_radii_kpa=radii)
    assert TrainConfig(play_radii_kpa=()).play_radii_kpa == ()


def test_torch_operators_equal_numpy_and_pass_gradients_where_dragged() -> None:
    rng = np.random.default_rng(3)
    u = rng.uniform(0.0, 250.0, (7, 4, 6))
    state0 = u[:, 0, :, None] + RADII * rng.uniform(-1.0, 1.0, (7, 6, 2))
    expected = np.empty((7, 3, 6, 2))
    state = state0
    for k in range(1, 4):
        state = hysteresis.update(state, u[:, k], RADII)
        expected[:, k - 1] = hysteresis.lags(state, u[:, k], RADII)
    radii = torch.as_tensor(np.tile(RADII, (6, 1)))
    u_t = torch.as_tensor(u, dtype=torch.float64).requires_grad_(True)
    lags = play_lag_features(u_t, torch.as_tensor(state0), radii)
    assert np.abs(lags.detach().numpy().reshape(7, 3, 6, 2) - expected).max() < 1e-12
    # One step from the middle of the band: no gradient; from its edge, the state follows u.
    y = torch.tensor([[[50.0]]])
    inside = torch.tensor([[52.0]], requires_grad=True)
    play_update(y, inside, torch.tensor([[10.0]])).sum().backward()
    assert inside.grad is not None and float(inside.grad) == 0.0
    dragged = torch.tensor([[75.0]], requires_grad=True)
    out = play_update(y, dragged, torch.tensor([[10.0]]))
    out.sum().backward()
    assert float(out.detach()) == 65.0 and float(dragged.grad) == 1.0


def test_an_f_with_play_operators_needs_their_state() -> None:
    forward = ForwardModel(play_radii_kpa=(10.0, 40.0))
    assert forward.lstm.input_size == 12 + 12
    window = torch.zeros(2, 4, 6)
    with pytest.raises(ValueError, match="pass their state"):
        forward(window)
    assert forward(window, torch.zeros(2, 6, 2)).shape == (2, 3)
    assert ForwardModel().lstm.input_size == 12  # the paper's F
