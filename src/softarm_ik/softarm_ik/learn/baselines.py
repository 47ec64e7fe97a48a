"""The ablation's two baselines, both blind to actuation history.

- ``ConstantCurvatureModel``: the textbook analytic model. Each actuator's elongation is
  a quadratic in its own pressure (no hysteresis, no creep, no rate), the two segments
  are constant-curvature arcs of the arm's configured geometry
  (``softarm_sim.tip_from_lengths``'s kinematics), plus a constant curvature
  offset per segment for the gravity sag. The eight parameters are fitted to the
  training frames by Levenberg-Marquardt; the inverse solves the same model for six
  pressures, damped towards the training mean (common-mode pressure does not move a
  constant-curvature tip, so the inverse needs a choice).
- ``MlpModel``: a memoryless multilayer perceptron pair, target -> pressures (inverse,
  trained on the recorded commands) and pressures -> tip (forward, for predictions).

Both expose what ``softarm_ik.control.runtime.ControllerSession`` and
``softarm_ik.control.controller`` use of a
``DualModel`` (``window``, ``max_pressure_kpa``, ``forward``, ``inverse``,
``jacobian``), so the evaluation drives all methods through the same controller.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from softarm_common.arm import ArmDescription, description_of
from softarm_common.kinematics import arm_curvatures, per_segment, tip_from_curvatures
from softarm_ik.control.modelfile import Normalization
from softarm_ik.control.runtime import numeric_jacobian
from softarm_ik.data.windows import Frames

#: Pressures are scaled by this in the elongation polynomial (keeps parameters near 1e-2).
_KPA_SCALE = 100.0


class MemorylessModel(ABC):
    """Shared shape of the baselines: the histories are accepted and ignored."""

    window = 3
    #: The baselines are the paper's comparison points: their closed loop pulls toward
    #: their own answer, wherever it lies.
    pressure_span = None

    def __init__(self, max_pressure_kpa: float) -> None:
        self.max_pressure_kpa = float(max_pressure_kpa)

    @abstractmethod
    def tip(self, pressures_kpa: np.ndarray) -> np.ndarray:
        """Tip positions (B, 3) for pressures (B, 6)."""

    @abstractmethod
    def solve(self, targets_m: np.ndarray) -> np.ndarray:
        """Pressures (B, 6) for tip targets (B, 3)."""

    def forward(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        """Tip position for the last (target-step) row of each window."""
        u = np.asarray(pressure_window_kpa, dtype=float)
        p = self.tip(u.reshape(-1, u.shape[-2], 6)[:, -1])
        return p[0] if u.ndim == 2 else p

    def inverse(
        self, target_xyz: np.ndarray, pressure_history_kpa: Any, position_history_m: Any
    ) -> np.ndarray:
        """Pressures for the target, whatever the history (they have no memory)."""
        target = np.asarray(target_xyz, dtype=float)
        u = np.clip(self.solve(target.reshape(-1, 3)), 0.0, self.max_pressure_kpa)
        return u[0] if target.ndim == 1 else u

    def jacobian(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        """Jacobian d tip / d target-step pressure (3, 6), numeric."""
        return numeric_jacobian(self.forward, pressure_window_kpa)


def _levenberg_marquardt(
    residual: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    iterations: int,
    step: float,
    bounds: tuple[float, float] = (-np.inf, np.inf),
) -> np.ndarray:
    """Minimize ||residual(x)||^2 from x0 with a numeric Jacobian and adaptive damping."""
    x = np.clip(np.asarray(x0, dtype=float), *bounds)
    r = residual(x)
    damping = 1e-3
    for _ in range(iterations):
        jac = np.empty((len(r), len(x)))
        for k in range(len(x)):
            bumped = x.copy()
            bumped[k] += step
            jac[:, k] = (residual(bumped) - r) / step
        normal = jac.T @ jac
        gradient = jac.T @ r
        while damping < 1e12:
            trial = np.clip(
                x - np.linalg.solve(normal + damping * np.diag(np.diag(normal) + 1e-12), gradient),
                *bounds,
            )
            r_trial = residual(trial)
            if r_trial @ r_trial < r @ r:
                x, r, damping = trial, r_trial, max(damping / 3.0, 1e-9)
                break
            damping *= 4.0
        else:
            break
    return x


class ConstantCurvatureModel(MemorylessModel):
    """Constant-curvature kinematics with a fitted, hysteresis-free pressure-to-length map."""

    def __init__(self, arm_config: dict[str, Any], params: np.ndarray, mean_kpa: np.ndarray):
        self.arm = description_of(arm_config)
        super().__init__(self.arm.max_pressure_kpa)
        self.params = np.asarray(params, dtype=float)
        self.mean_kpa = np.asarray(mean_kpa, dtype=float)

    @staticmethod
    def predict(arm: ArmDescription, params: np.ndarray, pressures_kpa: np.ndarray) -> np.ndarray:
        """Tip positions (B, 3) of the model with parameters ``params`` (8,)."""
        x = np.asarray(pressures_kpa, dtype=float) / _KPA_SCALE
        linear = np.repeat(params[0:2], 3)
        square = np.repeat(params[2:4], 3)
        length = np.repeat(per_segment(arm.segment_lengths_m), 3)
        curvatures = arm_curvatures(
            length + linear * x + square * x * x,
            arm.segment_lengths_m,
            arm.actuator_offsets_m,
            arm.actuator_angles_deg,
        )
        curvatures = curvatures + params[4:8].reshape(2, 2)
        return tip_from_curvatures(
            curvatures, per_segment(arm.segment_lengths_m), arm.tool_length_m
        )[0]

    @classmethod
    def fit(
        cls, frames: Frames, arm_config: dict[str, Any], max_points: int = 3000
    ) -> ConstantCurvatureModel:
        """Least-squares fit of the eight parameters to the training frames."""
        rows = np.flatnonzero(frames.usable & frames.train)
        rows = rows[np.linspace(0, len(rows) - 1, min(max_points, len(rows))).astype(int)]
        u, p = frames.u_kpa[rows], frames.p_m[rows]

        arm = description_of(arm_config)

        def residual(params: np.ndarray) -> np.ndarray:
            return (cls.predict(arm, params, u) - p).ravel()

        x0 = np.array([0.01, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        params = _levenberg_marquardt(residual, x0, iterations=60, step=1e-6)
        return cls(arm_config, params, u.mean(0))

    def tip(self, pressures_kpa: np.ndarray) -> np.ndarray:
        """CC tip positions (B, 3)."""
        return self.predict(self.arm, self.params, pressures_kpa)

    def solve(self, targets_m: np.ndarray, regularization: float = 1e-4) -> np.ndarray:
        """Solve the CC model for each target, from and damped towards the mean pressure."""
        solutions = []
        for target in targets_m:

            def residual(u: np.ndarray, target: np.ndarray = target) -> np.ndarray:
                miss = self.tip(u[None])[0] - target
                return np.r_[miss, regularization * (u - self.mean_kpa) / _KPA_SCALE]

            solutions.append(
                _levenberg_marquardt(
                    residual,
                    self.mean_kpa,
                    iterations=30,
                    step=0.01,
                    bounds=(0.0, self.max_pressure_kpa),
                )
            )
        return np.array(solutions)


class _Mlp(nn.Module):
    """Two hidden ReLU layers; optional output Sigmoid scaled to [low, high]."""

    def __init__(self, inputs: int, outputs: int, hidden: int, low=None, high=None) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(inputs, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, outputs),
        )
        self.low, self.high = low, high

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        raw = self.net(x)
        return raw if self.low is None else self.low + (self.high - self.low) * torch.sigmoid(raw)


def _fit_mlp(
    net: _Mlp,
    x: np.ndarray,
    y: np.ndarray,
    x_val: np.ndarray,
    y_val: np.ndarray,
    *,
    epochs: int,
    patience: int,
    rng: np.random.Generator,
) -> None:
    """Adam on MSE, batch 32, keeping the best validation epoch."""
    x_t, y_t = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    xv, yv = (
        torch.as_tensor(x_val, dtype=torch.float32),
        torch.as_tensor(y_val, dtype=torch.float32),
    )
    optimizer = torch.optim.Adam(net.parameters(), lr=2e-3)
    best, best_epoch, best_state = float("inf"), 0, None
    for epoch in range(1, epochs + 1):
        for batch in np.array_split(rng.permutation(len(x)), max(1, len(x) // 32)):
            loss = torch.mean((net(x_t[batch]) - y_t[batch]) ** 2)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        with torch.no_grad():
            val = float(torch.mean((net(xv) - yv) ** 2))
        if val < best:
            best, best_epoch = val, epoch
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        if epoch - best_epoch >= patience:
            break
    net.load_state_dict(best_state)


def _numpy_mlp(net: _Mlp) -> Callable[[np.ndarray], np.ndarray]:
    layers = [
        (m.weight.detach().double().numpy(), m.bias.detach().double().numpy())
        for m in net.net
        if isinstance(m, nn.Linear)
    ]
    low = None if net.low is None else net.low.double().numpy()
    high = None if net.high is None else net.high.double().numpy()

    def run(x: np.ndarray) -> np.ndarray:
        for k, (w, b) in enumerate(layers):
            x = x @ w.T + b
            if k < len(layers) - 1:
                x = np.maximum(x, 0.0)
        return x if low is None else low + (high - low) / (1.0 + np.exp(-x))

    return run


class MlpModel(MemorylessModel):
    """Memoryless MLP inverse (target -> pressures) with an MLP forward for predictions."""

    def __init__(self, norm: Normalization, inverse_net, forward_net, max_pressure_kpa: float):
        super().__init__(max_pressure_kpa)
        self.norm = norm
        self._inverse = inverse_net
        self._forward = forward_net

    @classmethod
    def fit(
        cls,
        frames: Frames,
        max_pressure_kpa: float,
        *,
        seed: int,
        epochs: int = 30,
        patience: int = 5,
        hidden: int = 64,
    ) -> MlpModel:
        """Train both MLPs on the usable frames of the training part (validation: the rest)."""
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        train = frames.usable & frames.train
        val = frames.usable & ~frames.train
        norm = Normalization.fit(frames.u_kpa[train], frames.p_m[train])
        u, p = norm.u_to_z(frames.u_kpa), norm.p_to_z(frames.p_m)
        low = torch.as_tensor(norm.u_to_z(np.zeros(6)), dtype=torch.float32)
        high = torch.as_tensor(norm.u_to_z(np.full(6, max_pressure_kpa)), dtype=torch.float32)
        inverse = _Mlp(3, 6, hidden, low, high)
        forward = _Mlp(6, 3, hidden)
        options = {"epochs": epochs, "patience": patience, "rng": rng}
        _fit_mlp(inverse, p[train], u[train], p[val], u[val], **options)
        _fit_mlp(forward, u[train], p[train], u[val], p[val], **options)
        return cls(norm, _numpy_mlp(inverse), _numpy_mlp(forward), max_pressure_kpa)

    def tip(self, pressures_kpa: np.ndarray) -> np.ndarray:
        """Forward MLP: tip positions (B, 3)."""
        return self.norm.p_from_z(self._forward(self.norm.u_to_z(pressures_kpa)))

    def solve(self, targets_m: np.ndarray) -> np.ndarray:
        """Inverse MLP: pressures (B, 6)."""
        return self.norm.u_from_z(self._inverse(self.norm.p_to_z(targets_m)))
