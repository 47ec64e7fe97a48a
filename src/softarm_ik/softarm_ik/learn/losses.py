"""The paper's losses (section II.E), all in z-score space.

For a batch of windows ``u`` (B, W + R, 6) and ``p`` (B, W + R, 3), W past frames then
R target frames (R = 1 unless a multi-step rollout is asked for):

- ``L_forward = ||F(u[t-W..t]) - p[t]||^2``: F fitted to what the arm did;
- ``L_inverse = ||G(p[t], history) - u[t]||^2``: G regressed on the recorded commands;
- ``L_consistency = ||F(history modified by G(p*, history)) - p*||^2``: G's pressures,
  put into F's window as the target step, must bring F to the target. Over a rollout of
  R steps, each step's G output and F prediction enter the history of the next step.

Each is the mean over batch, components and (for R > 1) steps. By default the
consistency term trains G only: F appears in it with its parameters detached, so F
cannot bend itself towards G's outputs (``consistency_updates_forward=True`` lets it).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.func import functional_call

from softarm_ik.learn.models import ForwardModel, InverseModel

#: The loss sets of the paper's Table I.
LOSS_SETS = ("f+i", "f+i+c", "f+c")


@dataclass
class LossTerms:
    """The three terms of one batch (the ones not computed are None)."""

    forward: torch.Tensor
    inverse: torch.Tensor | None
    consistency: torch.Tensor | None

    def total(self, consistency_weight: float) -> torch.Tensor:
        """``L = L_forward [+ L_inverse] [+ lambda * L_consistency]``."""
        loss = self.forward
        if self.inverse is not None:
            loss = loss + self.inverse
        if self.consistency is not None:
            loss = loss + consistency_weight * self.consistency
        return loss


def forward_loss(forward: ForwardModel, u: torch.Tensor, p: torch.Tensor, history: int):
    """L_forward averaged over the R target steps of the windows."""
    steps = u.shape[1] - history
    terms = [
        torch.mean((forward(u[:, r : r + history + 1]) - p[:, r + history]) ** 2)
        for r in range(steps)
    ]
    return torch.stack(terms).mean()


def inverse_loss(inverse: InverseModel, u: torch.Tensor, p: torch.Tensor, history: int):
    """L_inverse (supervised on the recorded pressures) averaged over the R target steps."""
    steps = u.shape[1] - history
    terms = [
        torch.mean(
            (
                inverse(p[:, r + history], p[:, r : r + history], u[:, r : r + history])
                - u[:, r + history]
            )
            ** 2
        )
        for r in range(steps)
    ]
    return torch.stack(terms).mean()


def rollout(
    forward: ForwardModel,
    inverse: InverseModel,
    u: torch.Tensor,
    p: torch.Tensor,
    history: int,
    *,
    update_forward: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """G's pressures and F's resulting positions over the R target steps: (B,R,6), (B,R,3).

    The history starts as the recorded one; each step appends G's pressures and F's
    predicted position (not the recorded one: a real rollout knows neither).
    """
    if update_forward:

        def predict(window: torch.Tensor) -> torch.Tensor:
            return forward(window)
    else:
        frozen = {name: value.detach() for name, value in forward.named_parameters()}
        frozen.update(dict(forward.named_buffers()))

        def predict(window: torch.Tensor) -> torch.Tensor:
            return functional_call(forward, frozen, (window,))

    u_hist, p_hist = u[:, :history], p[:, :history]
    pressures, positions = [], []
    for r in range(u.shape[1] - history):
        u_hat = inverse(p[:, history + r], p_hist, u_hist)
        p_roll = predict(torch.cat([u_hist, u_hat.unsqueeze(1)], dim=1))
        pressures.append(u_hat)
        positions.append(p_roll)
        u_hist = torch.cat([u_hist[:, 1:], u_hat.unsqueeze(1)], dim=1)
        p_hist = torch.cat([p_hist[:, 1:], p_roll.unsqueeze(1)], dim=1)
    return torch.stack(pressures, 1), torch.stack(positions, 1)


def consistency_loss(
    forward: ForwardModel,
    inverse: InverseModel,
    u: torch.Tensor,
    p: torch.Tensor,
    history: int,
    *,
    update_forward: bool = False,
) -> torch.Tensor:
    """L_consistency = mean ||p_roll - p*||^2 over the rollout."""
    _, positions = rollout(forward, inverse, u, p, history, update_forward=update_forward)
    return torch.mean((positions - p[:, history:]) ** 2)


def loss_terms(
    losses: str,
    forward: ForwardModel,
    inverse: InverseModel,
    u: torch.Tensor,
    p: torch.Tensor,
    *,
    history: int,
    consistency_updates_forward: bool = False,
) -> LossTerms:
    """The terms of loss set ``losses`` (one of LOSS_SETS) for a batch of windows."""
    if losses not in LOSS_SETS:
        raise ValueError(f"loss set must be one of {LOSS_SETS}, not {losses!r}")
    parts = losses.split("+")
    return LossTerms(
        forward=forward_loss(forward, u, p, history),
        inverse=inverse_loss(inverse, u, p, history) if "i" in parts else None,
        consistency=(
            consistency_loss(
                forward, inverse, u, p, history, update_forward=consistency_updates_forward
            )
            if "c" in parts
            else None
        ),
    )
