"""Run a trained dual LSTM with numpy alone (no torch): what the controller uses.

    model = runtime.load("models/arm.npz")
    model.check_arm(arm)           # refuse a model of another arm
    session = runtime.ControllerSession(model)
    session.prime(rest_kpa, rest_position_m)     # fill the history window
    for target in targets:
        command = session.command(target)        # G: pressures for the next 3-s step
        ...apply command, wait one period, read the tip (or None without mocap)...
        session.push(command, measured_position_m_or_None)

``load`` reads the model file ``softarm_train`` writes (``softarm_ik.control.modelfile``); the
networks run in float64 and match torch to about 1e-7 of the normalized outputs.
Units: pressures kPa, positions metres in ``softarm_base``; histories are oldest first.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.arm import arm_label, check_same_arm, description_of, upgrade_record
from softarm_common.errors import ConfigError
from softarm_ik.control.modelfile import Normalization, normalization_from_meta, read_model_file
from softarm_ik.control.posture import BaseReference

#: Pressure step of the numeric Jacobian (kPa), small beside the hysteresis dead bands.
JACOBIAN_STEP_KPA = 0.5


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def numeric_jacobian(forward: Any, pressure_window_kpa: np.ndarray) -> np.ndarray:
    """Jacobian d position / d target-step pressure (3, 6) of ``forward``, central differences.

    ``forward`` maps pressure windows (B, rows, 6) to positions (B, 3); the last row of
    ``pressure_window_kpa`` (rows, 6) is the target step, the one perturbed.
    """
    u = np.asarray(pressure_window_kpa, dtype=float)
    probes = np.repeat(u[None], 12, axis=0)
    for channel in range(6):
        probes[2 * channel, -1, channel] += JACOBIAN_STEP_KPA
        probes[2 * channel + 1, -1, channel] -= JACOBIAN_STEP_KPA
    p = forward(probes)
    return ((p[0::2] - p[1::2]) / (2.0 * JACOBIAN_STEP_KPA)).T


class _Lstm:
    """A stacked LSTM with torch's gate order (input, forget, cell, output)."""

    def __init__(self, arrays: Mapping[str, np.ndarray], prefix: str, layers: int) -> None:
        self.layers = [
            (
                arrays[f"{prefix}.weight_ih_l{k}"].T.copy(),
                arrays[f"{prefix}.weight_hh_l{k}"].T.copy(),
                arrays[f"{prefix}.bias_ih_l{k}"] + arrays[f"{prefix}.bias_hh_l{k}"],
            )
            for k in range(layers)
        ]
        self.hidden = self.layers[0][1].shape[0]

    def last_output(
        self, x: np.ndarray, h0: np.ndarray | None = None, c0: np.ndarray | None = None
    ) -> np.ndarray:
        """Top layer's output at the last step, (B, hidden), for input (B, T, features)."""
        batch, steps, _ = x.shape
        sequence = x
        for k, (w_ih, w_hh, bias) in enumerate(self.layers):
            h = np.zeros((batch, self.hidden)) if h0 is None else h0[k]
            c = np.zeros((batch, self.hidden)) if c0 is None else c0[k]
            projected = sequence @ w_ih + bias
            outputs = np.empty((batch, steps, self.hidden))
            for t in range(steps):
                gates = projected[:, t] + h @ w_hh
                i, f, g, o = np.split(gates, 4, axis=1)
                c = _sigmoid(f) * c + _sigmoid(i) * np.tanh(g)
                h = _sigmoid(o) * np.tanh(c)
                outputs[:, t] = h
            sequence = outputs
        return sequence[:, -1]


class _Head:
    """LSTM -> FC-ReLU -> FC -> Sigmoid scaled to [low, high] (or linear)."""

    def __init__(self, arrays: Mapping[str, np.ndarray], prefix: str, bounded: bool) -> None:
        self.fc_w, self.fc_b = arrays[f"{prefix}/fc.weight"].T, arrays[f"{prefix}/fc.bias"]
        self.out_w, self.out_b = arrays[f"{prefix}/out.weight"].T, arrays[f"{prefix}/out.bias"]
        self.bounded = bounded

    def __call__(self, features: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        raw = np.maximum(features @ self.fc_w + self.fc_b, 0.0) @ self.out_w + self.out_b
        return low + (high - low) * _sigmoid(raw) if self.bounded else raw


class DualModel:
    """Forward model F and inverse model G of one model file, in numpy.

    Attributes: ``meta`` (the whole meta document), ``arm_config`` and ``fingerprint``
    (the arm it was trained on), ``window`` (steps F sees: ``window - 1`` past steps
    and the target step; histories hold ``window`` past steps), ``normalization``,
    ``workspace`` (``softarm_ik.control.trajectories.Workspace.to_dict()`` of the training tip
    positions), ``max_pressure_kpa`` and ``metrics``.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
        shape = meta["networks"]
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
        self.meta = dict(meta)
        self.arm_config: dict[str, Any] = upgrade_record(meta["arm_config"])
        self.fingerprint: str = str(self.arm_config.get("fingerprint", meta["fingerprint"]))
        self.window: int = int(shape["window"])
        self.normalization: Normalization = normalization_from_meta(meta)
        self.workspace: dict[str, Any] = dict(meta.get("workspace", {}))
        #: The campaign's mean base orientation (posture reference), None if not recorded.
        self.base_reference = BaseReference.from_meta(meta.get("base_orientation"))
        self.max_pressure_kpa = description_of(self.arm_config, "model").max_pressure_kpa
        self.metrics: dict[str, Any] = dict(meta.get("metrics", {}))
        self._layers = int(shape["layers"])
        self._f = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("forward/")}
        self._g = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("inverse/")}
        self._f_lstm = _Lstm(self._f, "lstm", self._layers)
        self._g_lstm = _Lstm(self._g, "lstm", self._layers)
        self._f_head = _Head(arrays, "forward", shape["forward_output"] == "sigmoid")
        self._g_head = _Head(arrays, "inverse", True)

    @property
    def arm_label(self) -> str:
        """The arm the model was trained on, as messages name it."""
        return arm_label(self.arm_config)

    def check_arm(self, arm: Mapping[str, Any]) -> None:
        """Raise ConfigError (naming both arms and what differs) unless trained on ``arm``.

        ``arm`` is a record (``softarm_common.arm.load_arm``). A simulated arm of
        another seed is another instance of the same arm, and passes.
        """
        check_same_arm(
            self.arm_config,
            arm,
            "model trained on arm {expected}, but this arm is {actual}",
            "train a model on data from this arm",
        )

    # -- the networks in z-space (batched), mirroring softarm_ik.learn.models ------------------
    def forward_z(self, u_window: np.ndarray) -> np.ndarray:
        """F in z-space: (B, window + 1, 6) -> (B, 3)."""
        f = self._f
        du = (np.diff(u_window, axis=1) - f["du_mean"]) / f["du_std"]
        x = np.concatenate([u_window[:, 1:], du], axis=-1)
        return self._f_head(self._f_lstm.last_output(x), f["p_low"], f["p_high"])

    def initial_state_z(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G's task prior ``(h0, c0) = tanh(W target + b)``, each (layers, B, hidden)."""
        g = self._g
        state = np.tanh(target @ g["prior.weight"].T + g["prior.bias"])
        state = state.reshape(len(target), 2, self._layers, -1).transpose(1, 2, 0, 3)
        return state[0], state[1]

    def inverse_z(self, target: np.ndarray, p_hist: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
        """G in z-space: target (B, 3), histories (B, window, 3|6) -> (B, 6)."""
        g = self._g
        steps = p_hist.shape[1]
        repeated = np.repeat((target - p_hist[:, -1])[:, None], steps, axis=1)
        historical = np.concatenate(
            [np.zeros_like(p_hist[:, :1]), np.diff(p_hist, axis=1)], axis=1
        )
        current = target[:, None] - p_hist
        increments = np.concatenate([repeated, historical, current], -1) / np.tile(
            g["increment_std"], 3
        )
        x = np.concatenate([u_hist, increments], axis=-1)
        h0, c0 = self.initial_state_z(target)
        return self._g_head(self._g_lstm.last_output(x, h0, c0), g["u_low"], g["u_high"])

    # -- physical units --------------------------------------------------------------------
    def forward(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        """Tip position (m) at the target step from ``window + 1`` pressure rows (kPa).

        Rows are oldest first: the step before the window (for the first difference),
        the ``window - 1`` past steps, then the target step's pressures. A leading
        batch axis is allowed: (B, window + 1, 6) -> (B, 3).
        """
        u = self._rows(pressure_window_kpa, self.window + 1, 6, "pressure_window_kpa")
        p_z = self.forward_z(self.normalization.u_to_z(u))
        return self._unbatch(self.normalization.p_from_z(p_z), pressure_window_kpa, 2)

    def inverse(
        self,
        target_xyz: np.ndarray,
        pressure_history_kpa: np.ndarray,
        position_history_m: np.ndarray,
    ) -> np.ndarray:
        """Pressures (kPa, six, within [0, max_pressure_kpa]) to bring the tip to the target.

        ``pressure_history_kpa`` (window, 6) and ``position_history_m`` (window, 3) are
        the last ``window`` steps, oldest first. Batched inputs (B, ...) give (B, 6).
        """
        norm = self.normalization
        u = self._rows(pressure_history_kpa, self.window, 6, "pressure_history_kpa")
        p = self._rows(position_history_m, self.window, 3, "position_history_m")
        target = np.asarray(target_xyz, dtype=float).reshape(-1, 3)
        if not (np.isfinite(target).all() and np.isfinite(u).all() and np.isfinite(p).all()):
            raise ConfigError("inverse: target and histories must be finite (no NaN)")
        u_z = self.inverse_z(norm.p_to_z(target), norm.p_to_z(p), norm.u_to_z(u))
        pressures = np.clip(norm.u_from_z(u_z), 0.0, self.max_pressure_kpa)
        return self._unbatch(pressures, target_xyz, 1)

    def jacobian(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        """Jacobian of F: d tip position (m) / d target-step pressure (kPa), (3, 6), numeric."""
        return numeric_jacobian(self.forward, pressure_window_kpa)

    def _rows(self, values: np.ndarray, rows: int, columns: int, name: str) -> np.ndarray:
        array = np.asarray(values, dtype=float)
        if array.shape[-2:] != (rows, columns) or array.ndim not in (2, 3):
            raise ConfigError(f"{name} must have shape ({rows}, {columns}), got {array.shape}")
        return array.reshape(-1, rows, columns)

    @staticmethod
    def _unbatch(result: np.ndarray, given: np.ndarray, single_ndim: int) -> np.ndarray:
        return result[0] if np.ndim(given) < single_ndim + 1 else result


def load(path: str | Path) -> DualModel:
    """Load a model file written by ``softarm_train`` (numpy only)."""
    arrays, meta = read_model_file(path)
    try:
        return DualModel(arrays, meta)
    except KeyError as error:
        raise ConfigError(f"{path}: model file lacks {error}") from error


class ControllerSession:
    """The history window of one run of the arm, and the commands G gives from it.

    ``prime`` fills the window with one state (e.g. the rest pressures and position);
    after each step ``push`` the pressures applied and the tip position reached.
    Without a measurement (no mocap, or a dropout) pass ``None``: F's prediction of that
    step stands in for it, so the controller can run open loop.
    """

    def __init__(self, model: DualModel) -> None:
        self.model = model
        self._u = np.zeros((model.window, 6))
        self._p = np.zeros((model.window, 3))
        self._primed = False

    @property
    def pressure_history_kpa(self) -> np.ndarray:
        """The last ``window`` pressures applied, oldest first (a copy)."""
        return self._u.copy()

    @property
    def position_history_m(self) -> np.ndarray:
        """The last ``window`` tip positions (measured or predicted), oldest first."""
        return self._p.copy()

    def prime(self, pressure_kpa: np.ndarray, position_m: np.ndarray | None = None) -> None:
        """Fill the whole window with one state; ``None``: F's prediction for it."""
        self._u[:] = np.asarray(pressure_kpa, dtype=float).reshape(6)
        if position_m is None:
            position_m = self.model.forward(np.vstack([self._u[:1], self._u]))
        self._p[:] = np.asarray(position_m, dtype=float).reshape(3)
        self._primed = True

    def predict(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """F's tip position (m) if ``pressure_kpa`` is applied next."""
        self._require_primed()
        return self.model.forward(np.vstack([self._u, np.asarray(pressure_kpa, float)[None]]))

    def jacobian(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """F's d position / d pressure (3, 6) at ``pressure_kpa`` applied next."""
        self._require_primed()
        return self.model.jacobian(np.vstack([self._u, np.asarray(pressure_kpa, float)[None]]))

    def command(self, target_xyz: np.ndarray) -> np.ndarray:
        """G's pressures (kPa) for the next step towards ``target_xyz`` (m)."""
        self._require_primed()
        return self.model.inverse(target_xyz, self._u, self._p)

    def push(self, pressure_kpa: np.ndarray, position_m: np.ndarray | None) -> np.ndarray:
        """Record one step: pressures applied, position reached (None/NaN: predicted).

        Returns the position recorded.
        """
        pressure = np.asarray(pressure_kpa, dtype=float).reshape(6)
        position = None if position_m is None else np.asarray(position_m, float).reshape(3)
        if position is None or not np.isfinite(position).all():
            position = self.predict(pressure)
        self._u = np.vstack([self._u[1:], pressure])
        self._p = np.vstack([self._p[1:], position])
        return position

    def _require_primed(self) -> None:
        if not self._primed:
            raise ConfigError("session not primed: call prime() with the arm's current state")
