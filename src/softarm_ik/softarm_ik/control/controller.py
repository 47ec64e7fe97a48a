"""The inverse controller's step, without ROS: one pressure command per 3-s period.

Open loop (the paper's mode): the inverse model G proposes the pressures for the
target, given the pressure history (where each actuator sits in its hysteresis loop)
and the position history, which in open loop is the forward model's own prediction of
where its past commands took the tip.

Closed loop (beyond the paper): the measured tip position replaces the prediction in
the history, and the gap between what was measured and what F says holding the last
command gives, ``bias``, stands for what the models get wrong about this arm now (gain
variation, the hysteresis branch, sag). The step then solves ``F(u) + bias = target``
by a few damped Gauss-Newton iterations through F's sensitivity of position to
pressure, starting from the last command: there, and only there, the bias was
measured, so the solution moves away from it only as far as the target moved. G's
answer for ``target - bias``, projected onto the span of the pressures the models
were trained on (``softarm_ik.control.span``), is the reference the iterations are
drawn to in the pressures that do not move the tip (six channels, three coordinates):
the redundant pressures stay where F was fitted. A few more iterations without that
pull then close what it left of the gap to the aim; if F itself puts their last
iterate well off the best one they passed through, that best one is sent. A solve
from the last command can stall millimetres from the aim where the arm's redundancy
asks for another share of the work between the actuators; when F puts its answer more
than ``restart_m`` off, the same solve runs again from G's reference, and the answer
F puts nearer the aim is sent. While the target stands still (the lead-in at a path's
start, a held target) the arm rests where the last command put it and every step aims
at the same point; there the polish may run ``standing_polish_iterations`` instead of
``polish_iterations``, so that a solve short of that point closes the gap rather than
take it, step after step, into the next one. Without a fresh measurement the step
falls back to open loop.

Three guards, off by default (``docs/decisions/closed-loop.md`` has their measurements):
``move_gain_max`` above 1 lets the aim be scaled down by how much further the arm has
been moving than F predicted (``softarm_ik.control.move_gain``);
``span_radius_kpa`` keeps every iterate within that distance of the training commands'
span, where F's extrapolation is trusted; ``reference_bias_gain`` below 1 aims G's
reference at ``target - reference_bias_gain * bias``: on an arm unlike the one trained
on the bias is tens of mm, and G sent all of it answers toward the edge of what it
learnt.

Safety: every command is clipped to ``[0, max_pressure_kpa]``; a non-finite output of
either model holds the last safe command and says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_common.channels import N_CHANNELS, PRESSURE_CEILING_KPA
from softarm_common.errors import ConfigError
from softarm_ik.control.move_gain import MoveGain
from softarm_ik.control.runtime import ControllerSession, DualModel
from softarm_ik.control.trajectories import Workspace

#: The polish iterations stop once F puts the tip this close to the aim (m): the
#: mocap's noise is a fifth of it.
POLISH_TOLERANCE_M = 1e-3
#: A solve whose last iterate F puts this much further from the aim (m) than the best
#: iterate the polish passed through sends that best one instead: the polish has
#: stepped across a kink of F's play operators (``docs/decisions/closed-loop.md``).
POLISH_REGRESS_M = 2e-3
#: A solve from the last command that F says ends further than this from the aim (m)
#: is tried again from G's reference (``docs/decisions/closed-loop.md``).
RESTART_M = 3e-3
#: ... and that second answer is sent only when F puts it this much nearer the aim (m).
RESTART_GAIN_M = 2e-3
#: A target that moved less than this (m) since the last step is standing still.
STANDING_M = 1e-4
#: Polish iterations at a standing target: with five there, as on a moving one, the
#: first scored step was the worst of 4 runs in 324 (``docs/decisions/closed-loop.md``,
#: 2026-12-25, twelfth session).
STANDING_POLISH_ITERATIONS = 15
#: The share of the bias G's reference is aimed off the target by: all of it (0.5 is
#: better on the long arm, worse on the packaged one: ``docs/decisions/closed-loop.md``).
REFERENCE_BIAS_GAIN = 1.0


@dataclass(frozen=True)
class _Solution:
    """A solve's command, F's distance from it to the aim (m), and how it was reached."""

    command: np.ndarray
    residual_m: float = 0.0
    reverted: bool = False
    restarted: bool = False


@dataclass(frozen=True)
class ControlStep:
    """What one step decided, for the command, the state message and the log."""

    pressure_kpa: np.ndarray  #: the command to publish, clipped to the limit
    target_m: np.ndarray  #: the target after projection into the workspace
    predicted_m: np.ndarray  #: F's prediction of the tip for this command (+ bias)
    closed_loop: bool  #: a measurement corrected this command
    projected: bool  #: the requested target was outside the workspace
    error: str = ""  #: non-empty when the models failed and the last command was held
    #: The polish ended worse, by F, than an iterate before it, which was sent instead.
    polish_reverted: bool = False
    #: The solve from the last command fell short and the one from G's reference is sent.
    restarted: bool = False


class InverseController:
    """Turns targets into safe pressure commands, one per period, keeping the history.

    ``model`` is a ``softarm_ik.control.runtime.DualModel`` (or anything with its ``window``,
    ``forward``, ``inverse``, ``jacobian`` and ``pressure_span``, which may be None).
    """

    def __init__(
        self,
        model: DualModel,
        workspace: Workspace,
        *,
        max_pressure_kpa: float = PRESSURE_CEILING_KPA,
        closed_loop: bool = False,
        bias_gain: float = 1.0,
        refine_damping: float = 0.03,
        refine_iterations: int = 5,
        null_space_gain: float = 0.5,
        polish_iterations: int = 5,
        move_gain_max: float = 1.0,
        span_radius_kpa: float | None = None,
        reference_bias_gain: float = REFERENCE_BIAS_GAIN,
        polish_regress_m: float = POLISH_REGRESS_M,
        restart_m: float | None = RESTART_M,
        standing_polish_iterations: int = STANDING_POLISH_ITERATIONS,
    ) -> None:
        if not 0.0 < max_pressure_kpa <= PRESSURE_CEILING_KPA:
            raise ConfigError(
                f"max_pressure_kpa must be in (0, {PRESSURE_CEILING_KPA}], got {max_pressure_kpa}"
            )
        if not 0.0 < bias_gain <= 1.0:
            raise ConfigError(f"bias_gain must be in (0, 1], got {bias_gain}")
        if not 1 <= refine_iterations <= 50:
            raise ConfigError(f"refine_iterations must be in 1..50, got {refine_iterations}")
        if not 0 <= polish_iterations <= 50:
            raise ConfigError(f"polish_iterations must be in 0..50, got {polish_iterations}")
        if not 0 <= standing_polish_iterations <= 50:
            raise ConfigError(
                f"standing_polish_iterations must be in 0..50, got {standing_polish_iterations}"
            )
        if not 0.0 <= null_space_gain <= 1.0:
            raise ConfigError(f"null_space_gain must be in [0, 1], got {null_space_gain}")
        if span_radius_kpa is not None and not span_radius_kpa > 0.0:
            raise ConfigError(f"span_radius_kpa must be positive or None, got {span_radius_kpa}")
        if not 0.0 <= reference_bias_gain <= 1.0:
            raise ConfigError(f"reference_bias_gain must be in [0, 1], got {reference_bias_gain}")
        if not 0.0 <= polish_regress_m <= 1.0:
            raise ConfigError(f"polish_regress_m must be in [0, 1] m, got {polish_regress_m}")
        if restart_m is not None and not 0.0 < restart_m <= 1.0:
            raise ConfigError(f"restart_m must be in (0, 1] m or None, got {restart_m}")
        self.model = model
        self.workspace = workspace
        self.max_pressure_kpa = float(max_pressure_kpa)
        self.closed_loop = closed_loop
        self.bias_gain = bias_gain
        self.refine_damping = refine_damping
        self.refine_iterations = refine_iterations
        self.null_space_gain = null_space_gain
        self.polish_iterations = polish_iterations
        self.standing_polish_iterations = standing_polish_iterations
        self.move_gain = MoveGain(move_gain_max)
        self.span_radius_kpa = span_radius_kpa
        self.reference_bias_gain = reference_bias_gain
        self.polish_regress_m = polish_regress_m
        self.restart_m = restart_m
        self.reset()

    def reset(self, pressure_kpa: np.ndarray | None = None) -> None:
        """Start from rest: the arm held at ``pressure_kpa`` (vented by default)."""
        rest = np.zeros(N_CHANNELS) if pressure_kpa is None else np.asarray(pressure_kpa, float)
        self.session = ControllerSession(self.model)
        self.session.prime(rest)
        self._bias = np.zeros(3)
        self._pending: np.ndarray | None = None
        self.last_command_kpa = rest.copy()
        self.move_gain.reset()
        # The last closed-loop step's measured tip and F's predicted move, for the gain.
        self._last_move: tuple[np.ndarray, np.ndarray] | None = None
        # The last step's target, to tell a standing target from a moving one.
        self._last_target: np.ndarray | None = None

    @property
    def bias_m(self) -> np.ndarray:
        """The current estimate of measured minus predicted tip position."""
        return self._bias.copy()

    def step(self, target_m: np.ndarray, measured_m: np.ndarray | None = None) -> ControlStep:
        """Decide the next command for ``target_m``.

        ``measured_m`` is the tip position measured at the end of the last period
        (None when there is none or it is stale; ignored in open loop).
        """
        target, inside = self.workspace.project(np.asarray(target_m, dtype=float))
        use_measurement = (
            self.closed_loop and measured_m is not None and bool(np.isfinite(measured_m).all())
        )
        if self._pending is not None:
            self.session.push(self._pending, measured_m if use_measurement else None)
        try:
            if use_measurement:
                measured = np.asarray(measured_m, dtype=float)
                held = self.session.predict(self.last_command_kpa)
                self._update_move_gain(measured)
                self._bias += self.bias_gain * (measured - held - self._bias)
            if use_measurement:
                command = self.session.command(target - self.reference_bias_gain * self._bias)
            else:
                command = self.session.command(target)
            solved = _Solution(command)
            if use_measurement:
                # The gap F has to close, shortened by how much further the arm has moved.
                aim = held + (target - self._bias - held) / self.move_gain.value
                standing = self._last_target is not None and bool(
                    np.linalg.norm(target - self._last_target) <= STANDING_M
                )
                polish = self.standing_polish_iterations if standing else self.polish_iterations
                solved = self._solve(aim, self._within_span(command), polish)
                command = solved.command
            command = np.clip(command, 0.0, self.max_pressure_kpa)
            predicted = self.session.predict(command)
            failed = not (np.isfinite(command).all() and np.isfinite(predicted).all())
        except (ConfigError, FloatingPointError, np.linalg.LinAlgError):
            failed = True
        self._last_move = None
        self._last_target = target
        if failed:
            self._pending = self.last_command_kpa.copy()
            return ControlStep(
                self.last_command_kpa.copy(),
                target,
                np.full(3, np.nan),
                use_measurement,
                not inside,
                error="the model returned a non-finite value: holding the last safe command",
            )
        self._pending = command
        self.last_command_kpa = command
        shown = predicted
        if use_measurement:
            self._last_move = (measured, predicted - held)
            shown = held + self._bias + self.move_gain.value * (predicted - held)
        return ControlStep(
            command.copy(),
            target,
            shown,
            use_measurement,
            not inside,
            polish_reverted=solved.reverted,
            restarted=solved.restarted,
        )

    def _update_move_gain(self, measured_m: np.ndarray) -> None:
        """Compare the last closed-loop step's move as measured with F's prediction of it."""
        if self.move_gain.enabled and self._last_move is not None:
            before_m, predicted_move_m = self._last_move
            self.move_gain.update(predicted_move_m, measured_m - before_m)

    def _within_span(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """``pressure_kpa`` moved onto the span of the training commands, within the limits."""
        span = self.model.pressure_span
        if span is None:
            return pressure_kpa
        return np.clip(span.project(pressure_kpa), 0.0, self.max_pressure_kpa)

    def _solve(self, aim: np.ndarray, reference: np.ndarray, polish: int) -> _Solution:
        """The command F puts at ``aim``: solved from the last command, or from ``reference``.

        From the last command, where the bias was measured, first. Along a path the
        redundant actuators can reach a point where that solve stalls with F's residual
        millimetres from the aim (a channel near empty, another share of the work far
        away); past ``restart_m`` the solve runs again from G's ``reference``, which
        answers for the target afresh, and its answer is sent if F puts it at least
        ``RESTART_GAIN_M`` nearer the aim. ``polish``: the polish iterations of each.
        """
        solved = self._descend(self.last_command_kpa, aim, reference, polish)
        if self.restart_m is None or solved.residual_m <= self.restart_m:
            return solved
        again = self._descend(reference, aim, reference, polish)
        if again.residual_m < solved.residual_m - RESTART_GAIN_M:
            return _Solution(again.command, again.residual_m, again.reverted, restarted=True)
        return solved

    def _descend(
        self, start: np.ndarray, aim: np.ndarray, reference: np.ndarray, polish: int
    ) -> _Solution:
        """Damped Gauss-Newton on ``F(history, u) = aim``, from ``start``.

        The damping matters: F is learned, and where it is flat an undamped step asks
        for large pressure jumps that throw the actuators onto another hysteresis
        branch. Each of the ``refine_iterations`` also pulls ``u`` toward G's
        ``reference`` within the pressures F says do not move the tip, so that the
        redundant channels follow the inverse model rather than drift. Under damping
        that pull leaks into the directions in which F moves the tip weakly and can
        hold the answer millimetres from the aim, so up to ``polish`` more,
        without the pull, follow while F's residual exceeds ``POLISH_TOLERANCE_M``.
        Each polish step is linearised where the last one ended, and across a kink of
        F's play operators it can land far off: when the last iterate is more than
        ``polish_regress_m`` further from the aim, by F, than the best one the polish
        passed through, that best one is the answer (``reverted``).
        """
        command = np.array(start, dtype=float)
        for _ in range(self.refine_iterations):
            command = self._gauss_newton(command, aim, reference)
        residual = float(np.linalg.norm(aim - self.session.predict(command)))
        best, best_residual = command, residual
        for _ in range(polish):
            if residual < POLISH_TOLERANCE_M:
                break
            command = self._gauss_newton(command, aim, None)
            residual = float(np.linalg.norm(aim - self.session.predict(command)))
            if residual < best_residual:
                best, best_residual = command, residual
        if residual > best_residual + self.polish_regress_m:
            return _Solution(best, best_residual, reverted=True)
        return _Solution(command, residual)

    def _gauss_newton(
        self, command: np.ndarray, aim: np.ndarray, reference: np.ndarray | None
    ) -> np.ndarray:
        """One damped step toward ``aim``, pulled toward ``reference`` if one is given."""
        jacobian = self.session.jacobian(command)
        scale = max(float(np.abs(jacobian).max()), 1e-12)
        damping = self.refine_damping * scale**2 * N_CHANNELS
        gram = jacobian @ jacobian.T + damping * np.eye(3)
        pseudo_inverse = jacobian.T @ np.linalg.inv(gram)
        delta = pseudo_inverse @ (aim - self.session.predict(command))
        if reference is not None:
            null_space = np.eye(N_CHANNELS) - pseudo_inverse @ jacobian
            delta += self.null_space_gain * null_space @ (reference - command)
        return self._near_span(np.clip(command + delta, 0.0, self.max_pressure_kpa))

    def _near_span(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """``pressure_kpa`` with its part off the training span shortened to the radius."""
        span = self.model.pressure_span
        if self.span_radius_kpa is None or span is None:
            return pressure_kpa
        on_span = span.project(pressure_kpa)
        off = float(np.linalg.norm(pressure_kpa - on_span))
        if off <= self.span_radius_kpa:
            return pressure_kpa
        moved = on_span + (pressure_kpa - on_span) * (self.span_radius_kpa / off)
        return np.clip(moved, 0.0, self.max_pressure_kpa)
