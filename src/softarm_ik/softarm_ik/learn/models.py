"""The paper's two networks (section II.D), in torch: forward model F and inverse model G.

Both work in z-score space: pressures ``u`` and tip positions ``p`` are standardized
with the training set's statistics (``softarm_ik.control.modelfile.Normalization``) before they
reach a network, and every loss is taken there. Time indices follow the paper: ``t`` is
the target step, the window holds the two past steps and the target step.

- ``ForwardModel`` F: pressures of the window and their differences -> tip position at
  the target step. Two-layer LSTM (hidden 32), FC-ReLU (16), FC-Sigmoid. The Sigmoid
  is scaled to the box of tip positions seen in training (plus a margin), which is how
  a Sigmoid can sit beside z-scored targets: predictions stay inside the physically
  reachable region (``output="linear"`` drops it). Beyond the paper, each step can also
  carry the lags of play operators on its pressures (``play_radii_kpa``;
  ``softarm_ik.control.hysteresis``): where each actuator sits in its hysteresis
  loop, which three steps of pressures cannot show.
- ``InverseModel`` G: target position and the history of pressures and positions ->
  the six pressures of the target step. Two-layer LSTM (hidden 32) whose initial state
  is the task prior ``(h0, c0) = tanh(W target + b)``, FC-ReLU (16), then an FC output
  squashed by a Sigmoid scaled to ``[0, max_pressure_kpa]`` (mapped into z-space), so
  no output of G is ever outside what a valve can be told.

The numpy twin of both (what the controller runs) is ``softarm_ik.control.runtime``; the
tests hold the two to 1e-6 of each other.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn

#: Per-step input features of F: six pressures and their six differences.
FORWARD_FEATURES = 12
#: Per-step input features of G: six pressures and three increment vectors.
INVERSE_FEATURES = 6 + 3 * 3


def pressure_window_features(
    u_window: torch.Tensor, du_mean: torch.Tensor, du_std: torch.Tensor
) -> torch.Tensor:
    """F's input sequence from ``window + 1`` pressure rows (B, W+1, 6): (B, W, 12).

    Row 0 is the step before the window; it only supplies the first difference.
    Differences of z-scored pressures are z-scored again with their own statistics.
    """
    du = (u_window[:, 1:] - u_window[:, :-1] - du_mean) / du_std
    return torch.cat([u_window[:, 1:], du], dim=-1)


def play_update(state: torch.Tensor, u: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
    """Play operators (B, 6, R) after pressures ``u`` (B, 6), all in z-space.

    ``softarm_ik.control.hysteresis.update`` in torch: where the operator is dragged
    along, its output follows ``u`` (and so does the gradient).
    """
    u = u.unsqueeze(-1)
    return torch.maximum(torch.minimum(state, u + radii), u - radii)


def play_lag_features(
    u_window: torch.Tensor, state: torch.Tensor, radii: torch.Tensor
) -> torch.Tensor:
    """The lags ``(y - u) / r`` at each step of the window: (B, W, 6 R).

    ``state`` (B, 6, R) is the operators' state after row 0 of ``u_window`` (B, W+1, 6).
    """
    lags = []
    for k in range(1, u_window.shape[1]):
        state = play_update(state, u_window[:, k], radii)
        lags.append(((state - u_window[:, k].unsqueeze(-1)) / radii).flatten(1))
    return torch.stack(lags, dim=1)


def increment_features(
    target: torch.Tensor, p_history: torch.Tensor, increment_std: torch.Tensor
) -> torch.Tensor:
    """G's three increment inputs (paper II.D), each (B, W, 3), concatenated: (B, W, 9).

    With ``p_history`` the positions of the W past steps (oldest first) and ``target``
    the target position:
    (1) the repeated target increment ``target - p[t-1]``, one copy per time step;
    (2) the historical increments ``p[k] - p[k-1]`` the arm made inside the window
        (zero for the first step, whose predecessor is outside the window);
    (3) the current increments ``target - p[k]``: what is still to go from each past
        position to the target.
    All three are divided by the standard deviation of one-step increments.
    """
    steps = p_history.shape[1]
    repeated = (target - p_history[:, -1]).unsqueeze(1).expand(-1, steps, -1)
    historical = torch.cat(
        [torch.zeros_like(p_history[:, :1]), p_history[:, 1:] - p_history[:, :-1]], dim=1
    )
    current = target.unsqueeze(1) - p_history
    return torch.cat([repeated, historical, current], dim=-1) / increment_std.repeat(3)


def bounded(raw: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Sigmoid output scaled to ``[low, high]`` per component."""
    return low + (high - low) * torch.sigmoid(raw)


class ForwardModel(nn.Module):
    """F: ``p_hat[t] = F(u[t-3..t])``, tip position from a window of pressures.

    With ``play_radii_kpa``, F also takes the state of the play operators after the
    window's first row (z-space, see ``play_update``) and sees their lags at each step.
    """

    def __init__(
        self,
        *,
        window: int = 3,
        hidden: int = 32,
        layers: int = 2,
        fc: int = 16,
        output: str = "sigmoid",
        play_radii_kpa: tuple[float, ...] = (),
    ) -> None:
        super().__init__()
        if output not in ("sigmoid", "linear"):
            raise ValueError(f"forward output must be 'sigmoid' or 'linear', not {output!r}")
        self.window = window
        self.output = output
        self.play_operators = len(play_radii_kpa)
        features = FORWARD_FEATURES + 6 * self.play_operators
        self.lstm = nn.LSTM(features, hidden, num_layers=layers, batch_first=True)
        self.fc = nn.Linear(hidden, fc)
        self.out = nn.Linear(fc, 3)
        # Statistics set from the training data (see set_statistics), saved with the model.
        self.register_buffer("du_mean", torch.zeros(6))
        self.register_buffer("du_std", torch.ones(6))
        self.register_buffer("p_low", torch.full((3,), -3.0))
        self.register_buffer("p_high", torch.full((3,), 3.0))
        if self.play_operators:
            # Each radius in each channel's z units: r / u_std.
            self.register_buffer("play_radii_z", torch.ones(6, self.play_operators))

    def play_after(self, state: torch.Tensor | None, rows: torch.Tensor) -> torch.Tensor | None:
        """The play state after the pressures ``rows`` (B, k, 6), one after the other."""
        if not self.play_operators:
            return None
        for k in range(rows.shape[1]):
            state = play_update(state, rows[:, k], self.play_radii_z)
        return state

    def forward(self, u_window: torch.Tensor, play: torch.Tensor | None = None) -> torch.Tensor:
        """Normalized tip position (B, 3) from normalized pressures (B, window + 1, 6).

        ``play``: the play operators' state after row 0 (B, 6, R), with play radii only.
        """
        x = pressure_window_features(u_window, self.du_mean, self.du_std)
        if self.play_operators:
            if play is None:
                raise ValueError("this F sees play operators: pass their state")
            x = torch.cat([x, play_lag_features(u_window, play, self.play_radii_z)], dim=-1)
        sequence, _ = self.lstm(x)
        raw = self.out(torch.relu(self.fc(sequence[:, -1])))
        if self.output == "sigmoid":
            return bounded(raw, self.p_low, self.p_high)
        return raw


class InverseModel(nn.Module):
    """G: ``u_hat[t] = G(target, p[t-3..t-1], u[t-3..t-1])``, pressures for a target."""

    def __init__(self, *, window: int = 3, hidden: int = 32, layers: int = 2, fc: int = 16):
        super().__init__()
        self.window = window
        self.hidden = hidden
        self.layers = layers
        self.prior = nn.Linear(3, 2 * layers * hidden)
        self.lstm = nn.LSTM(INVERSE_FEATURES, hidden, num_layers=layers, batch_first=True)
        self.fc = nn.Linear(hidden, fc)
        self.out = nn.Linear(fc, 6)
        self.register_buffer("increment_std", torch.ones(3))
        self.register_buffer("u_low", torch.full((6,), -3.0))
        self.register_buffer("u_high", torch.full((6,), 3.0))

    def initial_state(self, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The task prior: ``(h0, c0) = tanh(W target + b)``, each (layers, B, hidden)."""
        state = torch.tanh(self.prior(target)).view(-1, 2, self.layers, self.hidden)
        h0, c0 = state.permute(1, 2, 0, 3).contiguous()
        return h0, c0

    def forward(
        self, target: torch.Tensor, p_history: torch.Tensor, u_history: torch.Tensor
    ) -> torch.Tensor:
        """Normalized pressures (B, 6) for normalized target (B, 3) given the history.

        ``p_history`` (B, window, 3) and ``u_history`` (B, window, 6) are the positions
        and pressures of the past steps, oldest first: the pressure history says where
        each actuator sits in its hysteresis loop.
        """
        x = torch.cat([u_history, increment_features(target, p_history, self.increment_std)], -1)
        sequence, _ = self.lstm(x, self.initial_state(target))
        raw = self.out(torch.relu(self.fc(sequence[:, -1])))
        return bounded(raw, self.u_low, self.u_high)


def set_statistics(
    forward: ForwardModel, inverse: InverseModel, stats: Mapping[str, np.ndarray]
) -> None:
    """Copy the training set's z-space statistics into both models' buffers."""
    for module in (forward, inverse):
        for name, buffer in module.named_buffers():
            buffer.copy_(torch.as_tensor(stats[name], dtype=buffer.dtype))


def state_arrays(module: nn.Module, prefix: str) -> dict[str, np.ndarray]:
    """A module's parameters and buffers as float64 numpy arrays, keys ``prefix/name``."""
    return {
        f"{prefix}/{name}": value.detach().cpu().double().numpy()
        for name, value in module.state_dict().items()
    }


def load_state_arrays(module: nn.Module, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
    """Load what ``state_arrays`` wrote (exactly: every key must be present)."""
    state = {
        name[len(prefix) + 1 :]: torch.as_tensor(np.asarray(value))
        for name, value in arrays.items()
        if name.startswith(prefix + "/")
    }
    reference = module.state_dict()
    module.load_state_dict({k: v.to(reference[k].dtype) for k, v in state.items()}, strict=True)
