"""The paper's losses (section II.E), all in z-score space.

For a batch of windows ``u`` (B, W + R, 6) and ``p`` (B, W + R, 3), W past frames then
R target frames (R = 1 unless a multi-step rollout is asked for):

- ``L_forward = ||F(u[t-W..t]) - p[t]||^2``: F fitted to what the arm did;
- ``L_inverse = ||G(p[t], history) - u[t]||^2``: G regressed on the recorded commands;
- ``L_consistency = ||F(history modified by G(p*, history)) - p*||^2``: G's pressures,
  put into F's window as the target step, must bring F to the target. Over a rollout of
  R steps, each step's G output and F prediction enter the history of the next step.

Each is the mean over batch, components and (for R > 1) steps. ``play`` is the state
of F's play operators after the batch's first row (None for an F without them); each
window's state follows from it through the rows before that window. By default the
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


def forward_loss(
    forward: ForwardModel,
    u: torch.Tensor,
    p: torch.Tensor,
    history: int,
    play: torch.Tensor | None = None,
):
    """L_forward averaged over the R target steps of the windows."""
    steps = u.shape[1] - history
    terms = []
    for r in range(steps):
        state = forward.play_after(play, u[:, 1 : r + 1]) if r else play
        window = u[:, r : r + history + 1]
        terms.append(torch.mean((forward(window, state) - p[:, r + history]) ** 2))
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
    play: torch.Tensor | None = None,
    update_forward: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """G's pressures and F's resulting positions over the R target steps: (B,R,6), (B,R,3).

    The history starts as the recorded one; each step appends G's pressures and F's
    predicted position (not the recorded one: a real rollout knows neither).
    """
    if update_forward:

        def predict(window: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
            return forward(window, state)
    else:
        frozen = {name: value.detach() for name, value in forward.named_parameters()}
        frozen.update(dict(forward.named_buffers()))

        def predict(window: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
            return functional_call(forward, frozen, (window, state))

    u_hist, p_hist = u[:, :history], p[:, :history]
    pressures, positions = [], []
    for r in range(u.shape[1] - history):
        u_hat = inverse(p[:, history + r], p_hist, u_hist)
        p_roll = predict(torch.cat([u_hist, u_hat.unsqueeze(1)], dim=1), play)
        pressures.append(u_hat)
        positions.append(p_roll)
        play = forward.play_after(play, u_hist[:, 1:2])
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
    play: torch.Tensor | None = None,
    update_forward: bool = False,
) -> torch.Tensor:
    """L_consistency = mean ||p_roll - p*||^2 over the rollout."""
    _, positions = rollout(
        forward, inverse, u, p, history, play=play, update_forward=update_forward
    )
    return torch.mean((positions - p[:, history:]) ** 2)


def loss_terms(
    losses: str,
    forward: ForwardModel,
    inverse: InverseModel,
    u: torch.Tensor,
    p: torch.Tensor,
    *,
    history: int,
    play: torch.Tensor | None = None,
    consistency_updates_forward: bool = False,
) -> LossTerms:
    """The terms of loss set ``losses`` (one of LOSS_SETS) for a batch of windows."""
    if losses not in LOSS_SETS:
        raise ValueError(f"loss set must be one of {LOSS_SETS}, not {losses!r}")
    parts = losses.split("+")
    return LossTerms(
        forward=forward_loss(forward, u, p, history, play),
        inverse=inverse_loss(inverse, u, p, history) if "i" in parts else None,
        consistency=(
            consistency_loss(
                forward,
                inverse,
                u,
                p,
                history,
                play=play,
                update_forward=consistency_updates_forward,
            )
            if "c" in parts
            else None
        ),
    )
