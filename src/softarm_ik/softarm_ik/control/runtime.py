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
networks run in float64 and match torch float64 to 1e-12 of the normalized outputs (torch
float32 to about 1e-7). One step is a few dozen small numpy calls (see ``_Network``).
Units: pressures kPa, positions metres in ``softarm_base``; histories are oldest first.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.arm import arm_label, check_same_arm, description_of, upgrade_record
from softarm_common.errors import ConfigError
from softarm_ik.control import hysteresis
from softarm_ik.control.modelfile import Normalization, normalization_from_meta, read_model_file
from softarm_ik.control.posture import BaseReference
from softarm_ik.control.span import PressureSpan

#: Pressure step of the numeric Jacobian (kPa), small beside the hysteresis dead bands.
JACOBIAN_STEP_KPA = 0.5

#: The 12 probes of ``numeric_jacobian``: + and - the step on each target-step channel.
_PROBE_STEPS_KPA = (
    np.repeat(np.eye(6), 2, axis=0) * np.tile([JACOBIAN_STEP_KPA, -JACOBIAN_STEP_KPA], 6)[:, None]
)

_HALF = np.float64(0.5)

#: Batch sizes up to this keep their work arrays between calls (per thread).
_KEPT_BATCH = 64


def numeric_jacobian(forward: Any, pressure_window_kpa: np.ndarray) -> np.ndarray:
    """Jacobian d position / d target-step pressure (3, 6) of ``forward``, central differences.

    ``forward`` maps pressure windows (B, rows, 6) to positions (B, 3); the last row of
    ``pressure_window_kpa`` (rows, 6) is the target step, the one perturbed. All 12
    probes go to ``forward`` as one batch.
    """
    u = np.asarray(pressure_window_kpa, dtype=float)
    probes = np.repeat(u[None], 12, axis=0)
    probes[:, -1] += _PROBE_STEPS_KPA
    p = forward(probes)
    return ((p[0::2] - p[1::2]) / (2.0 * JACOBIAN_STEP_KPA)).T


def _forward_features(u_window: np.ndarray, du_mean: np.ndarray, du_std: np.ndarray) -> np.ndarray:
    """F's LSTM input (B, window, 12) from z-space pressures (B, window + 1, 6).

    Each step: its pressures and their difference from the step before, normalized
    (``softarm_ik.learn.models.pressure_window_features``).
    """
    du = (np.diff(u_window, axis=1) - du_mean) / du_std
    return np.concatenate([u_window[:, 1:], du], axis=-1)


def _inverse_features(
    target: np.ndarray, p_hist: np.ndarray, u_hist: np.ndarray, increment_std: np.ndarray
) -> np.ndarray:
    """G's LSTM input (B, window, 15) from z-space target (B, 3) and histories.

    Each step: its pressures, then the target's increment from the last position,
    the position's increment from the step before (0 at the first) and the target's
    from the position (``softarm_ik.learn.models.increment_features``).
    """
    steps = p_hist.shape[1]
    repeated = np.repeat((target - p_hist[:, -1])[:, None], steps, axis=1)
    historical = np.concatenate([np.zeros_like(p_hist[:, :1]), np.diff(p_hist, axis=1)], axis=1)
    current = target[:, None] - p_hist
    increments = np.concatenate([repeated, historical, current], -1) / np.tile(increment_std, 3)
    return np.concatenate([u_hist, increments], axis=-1)


def _affine(
    function: Callable[[np.ndarray], np.ndarray], size: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(matrix, offset)`` with ``function(v) == v @ matrix + offset`` for an affine ``function``.

    ``function`` maps (B, size) to (B, ...); read off its value at zero and at the unit vectors.
    """
    offset = function(np.zeros((1, size)))[0]
    return function(np.eye(size)) - offset, offset


class _Wave:
    """The work arrays of one wave (the layers ``low`` to ``high`` it runs) for one batch."""

    def __init__(self, net: _Network, batch: int, wave: int, pre: np.ndarray) -> None:
        hidden, stacked = net.hidden, net.layers * net.hidden
        low, high = net.active[wave]
        width = (high - low + 1) * hidden  # of each gate block
        self.recurrent = net.recurrent[wave]
        self.additive = pre
        self.gates = np.empty((batch, 4 * width))  # input | forget | output | cell
        self.sigmoids = self.gates[:, : 3 * width]
        self.i, self.f, self.o, self.g = (
            self.gates[:, k * width : (k + 1) * width] for k in range(4)
        )
        self.tmp = np.empty((batch, width))
        self.h_in = slice(max(low - 1, 0) * hidden, (high + 1) * hidden)
        self.h_out = slice(low * hidden, (high + 1) * hidden)
        self.c = slice(stacked + low * hidden, stacked + (high + 1) * hidden)


class _Scratch:
    """The work arrays of one network for one batch size, reused call after call."""

    def __init__(self, net: _Network, batch: int) -> None:
        stacked = net.layers * net.hidden
        self.inputs = np.empty((batch, net.input_size))
        self.finite = np.empty((batch, net.input_size), dtype=bool)
        self.pre = np.empty((batch, net.matrix.shape[1]))
        bounds = np.cumsum([0, *net.wave_widths])
        self.waves = [
            _Wave(net, batch, w, self.pre[:, bounds[w] : bounds[w + 1]]) for w in range(net.waves)
        ]
        self.prior = self.pre[:, bounds[-1] :]
        self.state = np.empty((batch, 2 * stacked))  # h of every layer, then c of every layer
        self.initial = np.zeros((batch, 2 * stacked))
        for wave in self.waves:
            wave.h_in, wave.h_out = self.state[:, wave.h_in], self.state[:, wave.h_out]
            wave.c = self.state[:, wave.c]
        self.top = self.state[:, stacked - net.hidden : stacked]
        self.fc = np.empty((batch, net.fc_w.shape[1]))


class _Network:
    """One network (F or G) in z-space as fused float64 matrices; batch in, batch out.

    Mirrors ``softarm_ik.learn.models``: the features of each step, a stacked LSTM with
    torch's gate equations, FC-ReLU, FC, and a sigmoid scaled to [low, high] (or linear).
    What makes a step cheap, for batch 1 above all (the controller's case):

    - the features, the first layer's input weights, the biases and G's task prior
      are all affine in the flat input, so one matmul gives every step's input term
      and the prior's pre-activation;
    - the layers run as a wavefront: at wave ``w`` layer ``k`` does step ``w - k``
      (the layers that have a step then: ``active[w]``), and their four gates come
      from one matmul of the stacked hidden states with a block matrix, so ``window +
      layers - 1`` small matmuls, not ``window * layers``;
    - the gates are laid out input | forget | output | cell over all layers, with the
      sigmoid gates' weights halved so that one ``tanh`` gives all of them
      (``sigmoid(x) = (1 + tanh(x / 2)) / 2``; halving is exact in binary);
    - every intermediate lives in ``_Scratch`` arrays written in place (``out``
      passed by position: numpy parses it faster than the keyword).

    ``input_size`` is the flat input's length; ``features`` maps flat z-space inputs
    (B, input_size) to the LSTM input (B, steps, features); ``prior`` is G's ``(h0,
    c0) = tanh(W target + b)`` as an affine map of the flat input (None: zero state).
    Not for concurrent use of one scratch: each thread gets its own.
    """

    def __init__(
        self,
        arrays: Mapping[str, np.ndarray],
        *,
        layers: int,
        input_size: int,
        features: Callable[[np.ndarray], np.ndarray],
        prior: tuple[np.ndarray, np.ndarray] | None,
        bounds: tuple[np.ndarray, np.ndarray] | None,
    ) -> None:
        w_ih = [arrays[f"lstm.weight_ih_l{k}"] for k in range(layers)]
        w_hh = [arrays[f"lstm.weight_hh_l{k}"] for k in range(layers)]
        biases = [
            arrays[f"lstm.bias_ih_l{k}"] + arrays[f"lstm.bias_hh_l{k}"] for k in range(layers)
        ]
        self.hidden = hidden = w_hh[0].shape[1]
        self.layers, self.input_size = layers, input_size
        stacked = layers * hidden
        self.gates = 4 * stacked
        # Column of each of torch's gate rows (input, forget, cell, output) of layer k.
        columns = [
            np.concatenate(
                [block * stacked + k * hidden + np.arange(hidden) for block in (0, 1, 3, 2)]
            )
            for k in range(layers)
        ]
        halve = np.where(np.arange(self.gates) < 3 * stacked, 0.5, 1.0)
        recurrent = np.zeros((stacked, self.gates))
        bias = np.zeros(self.gates)
        first = np.zeros((w_ih[0].shape[1], self.gates))
        first[:, columns[0]] = w_ih[0].T
        for k in range(layers):
            recurrent[k * hidden : (k + 1) * hidden, columns[k]] = w_hh[k].T
            if k:
                recurrent[(k - 1) * hidden : k * hidden, columns[k]] = w_ih[k].T
            bias[columns[k]] = biases[k]
        recurrent *= halve
        feature_matrix, feature_offset = _affine(features, input_size)  # (in, steps, F)
        steps = feature_offset.shape[0]
        self.waves = steps + layers - 1
        matrix = np.zeros((input_size, self.waves, self.gates))
        matrix[:, :steps] = feature_matrix @ (first * halve)
        offset = np.tile(bias * halve, (self.waves, 1))
        offset[:steps] += feature_offset @ (first * halve)
        # Each wave keeps only the columns of its active layers, and the rows of their
        # hidden states and of the layer below the lowest.
        self.active = [(max(0, w - steps + 1), min(w, layers - 1)) for w in range(self.waves)]
        self.recurrent, matrices, offsets = [], [], []
        for w, (low, high) in enumerate(self.active):
            cols = np.concatenate(
                [b * stacked + np.arange(low * hidden, (high + 1) * hidden) for b in range(4)]
            )
            rows = np.arange(max(low - 1, 0) * hidden, (high + 1) * hidden)
            self.recurrent.append(np.ascontiguousarray(recurrent[rows][:, cols]))
            matrices.append(matrix[:, w, cols])
            offsets.append(offset[w, cols])
        self.wave_widths = [len(o) for o in offsets]
        if prior is not None:
            matrices.append(prior[0])
            offsets.append(prior[1])
        self.has_prior = prior is not None
        self.matrix = np.concatenate(matrices, axis=1)
        self.offset = np.concatenate(offsets)
        self.fc_w, self.fc_b = arrays["fc.weight"].T.copy(), arrays["fc.bias"]
        self.out_w, self.out_b = arrays["out.weight"].T.copy(), arrays["out.bias"]
        self.bounded = bounds is not None
        if bounds is not None:
            # low + (high - low) sigmoid(raw) = middle + half_range tanh(raw / 2)
            low, high = bounds
            self.out_w, self.out_b = self.out_w * 0.5, self.out_b * 0.5
            self.middle, self.half_range = low + 0.5 * (high - low), 0.5 * (high - low)
        self._local = threading.local()

    def scratch(self, batch: int) -> _Scratch:
        """This thread's work arrays for ``batch`` (kept for small batches)."""
        kept: dict[int, _Scratch] | None = getattr(self._local, "kept", None)
        if kept is None:
            kept = self._local.kept = {}
        scratch = kept.get(batch)
        if scratch is None:
            scratch = _Scratch(self, batch)
            if batch <= _KEPT_BATCH:
                kept[batch] = scratch
        return scratch

    def __call__(
        self, inputs: np.ndarray, scratch: _Scratch | None = None, shared_waves: int = 0
    ) -> np.ndarray:
        """Outputs (B, n) of flat z-space inputs (B, input_size); a new array.

        ``shared_waves``: the caller guarantees that every row of ``inputs`` gives the
        same first ``shared_waves`` waves (F's probes of one history differ only in
        the target step), so those run once, at batch 1, and the rest at batch B.
        """
        s = self.scratch(len(inputs)) if scratch is None else scratch
        self._start(inputs, s)
        if shared_waves and len(inputs) > 1:
            first = self.scratch(1)
            self._start(inputs[:1], first)
            self._waves(first, 0, shared_waves)
            np.copyto(s.state, first.state)
            self._waves(s, shared_waves, self.waves)
        else:
            self._waves(s, 0, self.waves)
        return self._head(s)

    def _start(self, inputs: np.ndarray, s: _Scratch) -> None:
        """Every wave's input term, and the initial state (G's prior, or zero)."""
        np.matmul(inputs, self.matrix, s.pre)
        np.add(s.pre, self.offset, s.pre)
        if self.has_prior:
            np.tanh(s.prior, s.initial)
        np.copyto(s.state, s.initial)

    def _waves(self, s: _Scratch, start: int, stop: int) -> None:
        """Run waves ``start`` to ``stop - 1`` on ``s.state``."""
        add, multiply, tanh, dot = np.add, np.multiply, np.tanh, np.dot
        for wave in s.waves[start:stop]:
            gates, sigmoids, c, tmp = wave.gates, wave.sigmoids, wave.c, wave.tmp
            dot(wave.h_in, wave.recurrent, gates)
            add(gates, wave.additive, gates)
            tanh(gates, gates)
            multiply(sigmoids, _HALF, sigmoids)
            add(sigmoids, _HALF, sigmoids)
            multiply(wave.f, c, c)
            multiply(wave.i, wave.g, tmp)
            add(c, tmp, c)
            tanh(c, tmp)
            multiply(wave.o, tmp, wave.h_out)

    def _head(self, s: _Scratch) -> np.ndarray:
        """FC-ReLU, FC and the bounded (or linear) output of the top layer's last h."""
        add, fc = np.add, s.fc
        np.matmul(s.top, self.fc_w, fc)
        add(fc, self.fc_b, fc)
        np.maximum(fc, 0.0, out=fc)
        out = fc @ self.out_w
        add(out, self.out_b, out)
        if self.bounded:
            np.tanh(out, out)
            np.multiply(out, self.half_range, out)
            add(out, self.middle, out)
        return out


class DualModel:
    """Forward model F and inverse model G of one model file, in numpy.

    Attributes: ``meta`` (the whole meta document), ``arm_config`` and ``fingerprint``
    (the arm it was trained on), ``window`` (steps F sees: ``window - 1`` past steps
    and the target step; histories hold ``window`` past steps), ``play_radii_kpa``
    (F's play operators, ``softarm_ik.control.hysteresis``; empty: the paper's F,
    which needs no play state), ``normalization``,
    ``workspace`` (``softarm_ik.control.trajectories.Workspace.to_dict()`` of the training tip
    positions), ``pressure_span`` (``softarm_ik.control.span.PressureSpan`` of the
    training commands; None for a file written before it), ``max_pressure_kpa`` and
    ``metrics``.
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
        span = meta.get("pressure_span")
        self.pressure_span = None if span is None else PressureSpan.from_dict(span)
        #: The campaign's mean base orientation (posture reference), None if not recorded.
        self.base_reference = BaseReference.from_meta(meta.get("base_orientation"))
        self.max_pressure_kpa = description_of(self.arm_config, "model").max_pressure_kpa
        self.metrics: dict[str, Any] = dict(meta.get("metrics", {}))
        layers, window = int(shape["layers"]), self.window
        self.play_radii_kpa = np.asarray(
            hysteresis.check_radii(shape.get("play_radii_kpa", ())), dtype=float
        )
        pressures, lags = (window + 1) * 6, window * 6 * len(self.play_radii_kpa)
        self._f_pressures = pressures
        self._f_play_radii_z = arrays.get("forward/play_radii_z", np.zeros((6, 0)))
        f = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("forward/")}
        g = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("inverse/")}
        # F's flat input: the window + 1 pressure rows (z-space), then the play lags of
        # each step after the first row; G's: the pressure history, the position history
        # and the target (z-space).
        self._f = _Network(
            f,
            layers=layers,
            input_size=pressures + lags,
            features=lambda v: np.concatenate(
                [
                    _forward_features(
                        v[:, :pressures].reshape(len(v), window + 1, 6), f["du_mean"], f["du_std"]
                    ),
                    v[:, pressures:].reshape(len(v), window, -1),
                ],
                axis=-1,
            ),
            prior=None,
            bounds=(f["p_low"], f["p_high"]) if shape["forward_output"] == "sigmoid" else None,
        )
        target_rows = np.zeros((9 * window + 3, 3))
        target_rows[9 * window :] = np.eye(3)
        self._g = _Network(
            g,
            layers=layers,
            input_size=9 * window + 3,
            features=lambda v: _inverse_features(
                v[:, 9 * window :],
                v[:, 6 * window : 9 * window].reshape(len(v), window, 3),
                v[:, : 6 * window].reshape(len(v), window, 6),
                g["increment_std"],
            ),
            prior=(target_rows @ g["prior.weight"].T, g["prior.bias"]),
            bounds=(g["u_low"], g["u_high"]),
        )
        norm = self.normalization
        self._u_mean, self._u_std = np.asarray(norm.u_mean_kpa), np.asarray(norm.u_std_kpa)
        self._p_mean, self._p_std = np.asarray(norm.p_mean_m), np.asarray(norm.p_std_m)
        self._f_mean, self._f_std = (
            np.tile(self._u_mean, window + 1),
            np.tile(self._u_std, window + 1),
        )
        self._g_mean = np.concatenate(
            [np.tile(self._u_mean, window), np.tile(self._p_mean, window + 1)]
        )
        self._g_std = np.concatenate(
            [np.tile(self._u_std, window), np.tile(self._p_std, window + 1)]
        )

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
    def forward_z(self, u_window: np.ndarray, lags: np.ndarray | None = None) -> np.ndarray:
        """F in z-space: (B, window + 1, 6) and the play lags (B, window, 6, R) -> (B, 3)."""
        flat = np.ascontiguousarray(u_window, dtype=float).reshape(len(u_window), -1)
        if len(self.play_radii_kpa):
            flat = np.concatenate([flat, np.asarray(lags, dtype=float).reshape(len(flat), -1)], 1)
        return self._f(flat)

    def inverse_z(self, target: np.ndarray, p_hist: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
        """G in z-space: target (B, 3), histories (B, window, 3|6) -> (B, 6)."""
        scratch = self._g.scratch(len(u_hist))
        self._pack_inverse(scratch.inputs, target, p_hist, u_hist)
        return self._g(scratch.inputs, scratch)

    # -- physical units --------------------------------------------------------------------
    def forward(
        self, pressure_window_kpa: np.ndarray, play_kpa: np.ndarray | None = None
    ) -> np.ndarray:
        """Tip position (m) at the target step from ``window + 1`` pressure rows (kPa).

        Rows are oldest first: the step before the window (for the first difference),
        the ``window - 1`` past steps, then the target step's pressures. A leading
        batch axis is allowed: (B, window + 1, 6) -> (B, 3). ``play_kpa`` (6, R) or
        (B, 6, R): the play operators' state after the first row (models with play
        radii only).
        """
        return self._forward(pressure_window_kpa, 0, play_kpa)

    def _forward(
        self, pressure_window_kpa: np.ndarray, shared_waves: int, play_kpa: np.ndarray | None
    ) -> np.ndarray:
        """``forward``, with F's first ``shared_waves`` waves the same for every row."""
        u = self._rows(pressure_window_kpa, self.window + 1, 6, "pressure_window_kpa")
        scratch = self._f.scratch(len(u))
        z, n = scratch.inputs, self._f_pressures
        pressures = z[:, :n]
        np.subtract(u.reshape(len(u), -1), self._f_mean, pressures)
        np.divide(pressures, self._f_std, pressures)
        if len(self.play_radii_kpa):
            u_z = pressures.reshape(len(u), self.window + 1, 6)
            z[:, n:] = self._play_lags(u_z, play_kpa).reshape(len(u), -1)
        p = self._f(z, scratch, shared_waves)
        np.multiply(p, self._p_std, p)
        np.add(p, self._p_mean, p)
        return self._unbatch(p, pressure_window_kpa, 2)

    def _play_lags(self, u_z: np.ndarray, play_kpa: np.ndarray | None) -> np.ndarray:
        """The play lags (B, window, 6, R) of each step after the first row of ``u_z``.

        In z-space with the radii F was trained with (``play_radii_z``), as torch runs it.
        """
        radii = self._f_play_radii_z
        if play_kpa is None:
            raise ConfigError(
                "this model's F sees play operators: pass play_kpa, their state after the "
                "window's first row (a ControllerSession keeps it)"
            )
        state = np.asarray(play_kpa, dtype=float)
        if state.shape[-2:] != radii.shape or not np.isfinite(state).all():
            raise ConfigError(
                f"play_kpa must be finite with shape {radii.shape}, got {state.shape}"
            )
        state = self.normalization.play_to_z(state)
        out = np.empty((len(u_z), self.window, *radii.shape))
        for k in range(1, self.window + 1):
            state = hysteresis.update(state, u_z[:, k], radii)
            out[:, k - 1] = hysteresis.lags(state, u_z[:, k], radii)
        return out

    def _forward_probes(self, probes_kpa: np.ndarray, play_kpa: np.ndarray | None) -> np.ndarray:
        """F of ``numeric_jacobian``'s probes, which differ only in the target step.

        So the waves before the target step's (``window - 1`` of them) are the same
        for all and run once.
        """
        return self._forward(probes_kpa, self.window - 1, play_kpa)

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
        u = self._rows(pressure_history_kpa, self.window, 6, "pressure_history_kpa")
        p = self._rows(position_history_m, self.window, 3, "position_history_m")
        target = np.asarray(target_xyz, dtype=float).reshape(-1, 3)
        scratch = self._g.scratch(max(len(u), len(p), len(target)))
        z = scratch.inputs
        self._pack_inverse(z, target, p, u)
        if not np.isfinite(z, out=scratch.finite).all():
            raise ConfigError("inverse: target and histories must be finite (no NaN)")
        np.subtract(z, self._g_mean, z)
        np.divide(z, self._g_std, z)
        pressures = self._g(z, scratch)
        np.multiply(pressures, self._u_std, pressures)
        np.add(pressures, self._u_mean, pressures)
        np.maximum(pressures, 0.0, out=pressures)
        np.minimum(pressures, self.max_pressure_kpa, out=pressures)
        return self._unbatch(pressures, target_xyz, 1)

    def _pack_inverse(
        self, flat: np.ndarray, target: np.ndarray, p_hist: np.ndarray, u_hist: np.ndarray
    ) -> None:
        """Write G's flat input (pressure history, position history, target) into ``flat``."""
        window = self.window
        flat[:, : 6 * window] = u_hist.reshape(len(u_hist), -1)
        flat[:, 6 * window : 9 * window] = p_hist.reshape(len(p_hist), -1)
        flat[:, 9 * window :] = target

    def jacobian(
        self, pressure_window_kpa: np.ndarray, play_kpa: np.ndarray | None = None
    ) -> np.ndarray:
        """Jacobian of F: d tip position (m) / d target-step pressure (kPa), (3, 6), numeric.

        The target step's play lags move with its pressure, as they do on the arm.
        """
        return numeric_jacobian(
            lambda probes: self._forward_probes(probes, play_kpa), pressure_window_kpa
        )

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
    step stands in for it, so the controller can run open loop. For an F with play
    operators the session also keeps their state after the window's first row, from
    every command pushed since ``prime`` (which takes the pressure to have come down
    to the rest pressures, ``softarm_ik.control.hysteresis.start``).
    """

    def __init__(self, model: DualModel) -> None:
        self.model = model
        self._u = np.zeros((model.window, 6))
        self._p = np.zeros((model.window, 3))
        self._radii = np.asarray(getattr(model, "play_radii_kpa", ()), dtype=float)
        self._play: np.ndarray | None = None
        self._primed = False

    @property
    def pressure_history_kpa(self) -> np.ndarray:
        """The last ``window`` pressures applied, oldest first (a copy)."""
        return self._u.copy()

    @property
    def position_history_m(self) -> np.ndarray:
        """The last ``window`` tip positions (measured or predicted), oldest first."""
        return self._p.copy()

    @property
    def play_state_kpa(self) -> np.ndarray | None:
        """F's play operators after the oldest pressure of the history (6, R), or None."""
        return None if self._play is None else self._play.copy()

    def prime(self, pressure_kpa: np.ndarray, position_m: np.ndarray | None = None) -> None:
        """Fill the whole window with one state; ``None``: F's prediction for it."""
        self._u[:] = np.asarray(pressure_kpa, dtype=float).reshape(6)
        if len(self._radii):
            self._play = hysteresis.start(self._u[0], self._radii)
        if position_m is None:
            position_m = self._model_call("forward", self._u[:1])
        self._p[:] = np.asarray(position_m, dtype=float).reshape(3)
        self._primed = True

    def predict(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """F's tip position (m) if ``pressure_kpa`` is applied next."""
        self._require_primed()
        return self._model_call("forward", np.asarray(pressure_kpa, float)[None])

    def jacobian(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """F's d position / d pressure (3, 6) at ``pressure_kpa`` applied next."""
        self._require_primed()
        return self._model_call("jacobian", np.asarray(pressure_kpa, float)[None])

    def _model_call(self, method: str, step: np.ndarray) -> np.ndarray:
        """F's ``forward`` or ``jacobian`` on the history followed by ``step``."""
        window = np.vstack([self._u, step])
        if self._play is None:
            return getattr(self.model, method)(window)
        return getattr(self.model, method)(window, self._play)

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
        if self._play is not None:
            # The history's oldest row drops out: the state moves on past the next one.
            self._play = hysteresis.update(self._play, self._u[1], self._radii)
        self._u = np.vstack([self._u[1:], pressure])
        self._p = np.vstack([self._p[1:], position])
        return position

    def _require_primed(self) -> None:
        if not self._primed:
            raise ConfigError("session not primed: call prime() with the arm's current state")
