"""The numpy runtime: same outputs as torch, no torch import, and its history helper."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from softarm_common.arm import ArmDescription, description_of
from softarm_common.errors import ConfigError
from softarm_ik.control import runtime
from softarm_ik.data.dataset import from_simulation
from softarm_ik.learn.models import ForwardModel, InverseModel, state_arrays
from softarm_ik.learn.train import TrainConfig, load_networks, save, train
from softarm_sim import SimulatorConfig

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dataset = from_simulation(n_frames=300, seed=3)
    config = TrainConfig(epochs=2, seed=1, min_train_windows=32)
    trained = train([dataset], ["sim"], config, dataset.arm_config, log=lambda _: None)
    return save(trained, tmp_path_factory.mktemp("model") / "model.npz")


def _inputs(model: runtime.DualModel, n: int = 16):
    rng = np.random.default_rng(0)
    center = np.asarray(model.workspace["center_m"])
    u = rng.uniform(0.0, model.max_pressure_kpa, (n, model.window + 1, 6))
    p_hist = center + rng.normal(0.0, 0.03, (n, model.window, 3))
    target = center + rng.normal(0.0, 0.03, (n, 3))
    # The play operators anywhere in their band around the first row's pressures.
    radii = model.play_radii_kpa
    play = u[:, 0, :, None] + radii * rng.uniform(-1.0, 1.0, (n, 6, len(radii)))
    return u, p_hist, target, play


def _lags(u: np.ndarray, play: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """The play lags of each step after the first row, written out independently."""
    lags = np.empty((len(u), u.shape[1] - 1, 6, radii.shape[-1]))
    state = play.copy()
    for k in range(1, u.shape[1]):
        low, high = u[:, k, :, None] - radii, u[:, k, :, None] + radii
        state = np.minimum(np.maximum(state, low), high)
        lags[:, k - 1] = (state - u[:, k, :, None]) / radii
    return lags


def _torch_outputs(model_path: Path, dtype: torch.dtype, u, p_hist, target, *, play):
    forward, inverse, meta = load_networks(model_path)
    forward.to(dtype)
    inverse.to(dtype)
    norm = meta["normalization_object"]
    play_z = (play - np.asarray(norm.u_mean_kpa)[:, None]) / np.asarray(norm.u_std_kpa)[:, None]
    with torch.no_grad():
        p_z = forward(
            torch.as_tensor(norm.u_to_z(u), dtype=dtype), torch.as_tensor(play_z, dtype=dtype)
        )
        p_z = p_z.double().numpy()
        u_z = inverse(
            torch.as_tensor(norm.p_to_z(target), dtype=dtype),
            torch.as_tensor(norm.p_to_z(p_hist), dtype=dtype),
            torch.as_tensor(norm.u_to_z(u[:, :-1]), dtype=dtype),
        )
    return norm.p_from_z(p_z), norm.u_from_z(u_z.double().numpy()), p_z, u_z.double().numpy()


@pytest.mark.parametrize(("dtype", "tolerance_z"), [(torch.float64, 1e-12), (torch.float32, 1e-6)])
def test_runtime_matches_torch(model_path: Path, dtype: torch.dtype, tolerance_z: float) -> None:
    model = runtime.load(model_path)
    assert len(model.play_radii_kpa) == 4  # the default: F sees four play operators
    u, p_hist, target, play = _inputs(model)
    p_torch, u_torch, p_z, u_z = _torch_outputs(model_path, dtype, u, p_hist, target, play=play)
    norm = model.normalization
    # In z-space (where the networks live) to the tolerance of torch's precision, the
    # lags from the radii in z units that F was trained with ...
    radii_z = load_networks(model_path)[0].play_radii_z.double().numpy()
    u_std = np.asarray(norm.u_std_kpa)[:, None]
    assert np.abs(radii_z * u_std - model.play_radii_kpa).max() < 1e-4  # float32 of r / std
    play_z = (play - np.asarray(norm.u_mean_kpa)[:, None]) / u_std
    lags = _lags(norm.u_to_z(u), play_z, radii_z)
    assert np.abs(model.forward_z(norm.u_to_z(u), lags) - p_z).max() < tolerance_z
    u_z_np = model.inverse_z(norm.p_to_z(target), norm.p_to_z(p_hist), norm.u_to_z(u[:, :-1]))
    assert np.abs(u_z_np - u_z).max() < tolerance_z
    # ... and in physical units through the public API (metres and kPa).
    if dtype == torch.float64:
        assert np.abs(model.forward(u, play) - p_torch).max() < 1e-9
        assert np.abs(model.inverse(target, u[:, :-1], p_hist) - u_torch).max() < 1e-9
        single = model.inverse(target[0], u[0, :-1], p_hist[0])
        assert single.shape == (6,) and np.allclose(single, u_torch[0], atol=1e-9)
        assert model.forward(u[0], play[0]).shape == (3,)
        with pytest.raises(ConfigError, match="play_kpa"):
            model.forward(u[0])


@pytest.mark.parametrize(
    ("window", "hidden", "layers", "fc", "output"),
    [(2, 8, 1, 4, "linear"), (3, 16, 3, 8, "sigmoid"), (5, 4, 2, 3, "sigmoid")],
)
def test_fused_networks_match_torch_for_other_shapes(
    window: int, hidden: int, layers: int, fc: int, output: str
) -> None:
    # Random float64 networks of other windows, widths and depths (one and three layers
    # exercise the wavefront's first and restored waves), at batch 1, a small batch and
    # one too large to keep its work arrays; a result must not change on the next call.
    torch.manual_seed(window * 10 + layers)
    forward = ForwardModel(window=window, hidden=hidden, layers=layers, fc=fc, output=output)
    inverse = InverseModel(window=window, hidden=hidden, layers=layers, fc=fc)
    rng = np.random.default_rng(layers)
    with torch.no_grad():
        for module in (forward, inverse):
            module.double()
            for name, buffer in module.named_buffers():
                low = -2.0 if name.endswith("low") else 0.5
                buffer.copy_(torch.as_tensor(rng.uniform(low, low + 1.5, buffer.shape)))
    arrays = {**state_arrays(forward, "forward"), **state_arrays(inverse, "inverse")}
    meta = {
        "networks": {
            "window": window,
            "hidden": hidden,
            "layers": layers,
            "fc": fc,
            "forward_output": output,
        },
        "normalization": {
            "u_mean_kpa": list(rng.uniform(80, 120, 6)),
            "u_std_kpa": list(rng.uniform(30, 60, 6)),
            "p_mean_m": [0.0, 0.01, 0.28],
            "p_std_m": list(rng.uniform(0.01, 0.05, 3)),
        },
        "arm_config": ArmDescription.default().record(),
        "fingerprint": ArmDescription.default().fingerprint(),
    }
    model = runtime.DualModel(arrays, meta)
    for batch in (1, 5, 100):
        u = rng.normal(0.0, 1.0, (batch, window + 1, 6))
        p_hist, target = rng.normal(0.0, 1.0, (batch, window, 3)), rng.normal(0.0, 1.0, (batch, 3))
        with torch.no_grad():
            p_z = forward(torch.as_tensor(u)).numpy()
            u_z = inverse(*(torch.as_tensor(a) for a in (target, p_hist, u[:, :-1]))).numpy()
        p_np = model.forward_z(u)
        u_np = model.inverse_z(target, p_hist, u[:, :-1])
        assert np.abs(p_np - p_z).max() < 1e-12, batch
        assert np.abs(u_np - u_z).max() < 1e-12, batch
        kept_p, kept_u = p_np.copy(), u_np.copy()
        model.forward_z(u + 1.0)
        model.inverse_z(target + 1.0, p_hist, u[:, :-1])
        assert np.array_equal(p_np, kept_p) and np.array_equal(u_np, kept_u), batch


def test_runtime_does_not_import_torch(model_path: Path) -> None:
    code = (
        "import sys, numpy as np\n"
        "from softarm_ik.control import runtime\n"
        f"m = runtime.load({str(model_path)!r})\n"
        "s = runtime.ControllerSession(m); s.prime(np.full(6, 80.0))\n"
        "u = s.command(np.asarray(m.workspace['center_m']))\n"
        "s.push(u, None); s.jacobian(u)\n"
        "assert u.shape == (6,)\n"
        "print('torch' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert result.stdout.strip() == "False"


def test_model_file_records_arm_and_training(model_path: Path) -> None:
    model = runtime.load(model_path)
    assert model.window == 3
    assert model.fingerprint == SimulatorConfig.default().fingerprint(3)
    assert model.meta["training"]["losses"] == "f+c"
    assert model.metrics["best_epoch"] >= 1
    assert model.meta["provenance"]["frames"] == 300
    # The default campaign: each segment's fixed-sum draw, both segments alike.
    assert model.pressure_span.dimensions == 2
    model.check_arm(SimulatorConfig.default().record(3))
    model.check_arm(SimulatorConfig.default().record(7))  # another instance of the arm
    model.check_arm(SimulatorConfig.default().arm.record())  # the real arm it simulates
    longer = SimulatorConfig.default().replace(segment_lengths_m=(0.15, 0.16)).record(3)
    with pytest.raises(
        ConfigError,
        match=r"trained on arm simulated 'softarm-default' \(seed 3, \w+\), but this arm is "
        r"simulated .*differ in segment_lengths_m \[0\.15, 0\.15\] vs \[0\.15, 0\.16\]",
    ):
        model.check_arm(longer)


def _play_z(norm, play_kpa: np.ndarray) -> torch.Tensor:
    """A play state (6, R) kPa in z-space, batch of one, as torch's F takes it."""
    u_mean, u_std = np.asarray(norm.u_mean_kpa)[:, None], np.asarray(norm.u_std_kpa)[:, None]
    return torch.as_tensor(((play_kpa - u_mean) / u_std)[None])


def _torch_f_m(model_path: Path, window_kpa: np.ndarray, play_kpa: np.ndarray) -> np.ndarray:
    """F in torch float64, physical units: (window + 1, 6) kPa and play state -> (3,) m."""
    forward, _, meta = load_networks(model_path)
    norm = meta["normalization_object"]
    with torch.no_grad():
        window_z = torch.as_tensor(norm.u_to_z(window_kpa)[None])
        p_z = forward.double()(window_z, _play_z(norm, play_kpa))
    return norm.p_from_z(p_z.numpy()[0])


def _torch_g_kpa(model_path: Path, target_m, u_hist_kpa, p_hist_m) -> np.ndarray:
    """G in torch float64, physical units, clipped to the valve range like the runtime."""
    _, inverse, meta = load_networks(model_path)
    norm = meta["normalization_object"]
    with torch.no_grad():
        u_z = inverse.double()(
            torch.as_tensor(norm.p_to_z(np.asarray(target_m))[None]),
            torch.as_tensor(norm.p_to_z(np.asarray(p_hist_m))[None]),
            torch.as_tensor(norm.u_to_z(np.asarray(u_hist_kpa))[None]),
        )
    ceiling = description_of(meta["arm_config"]).max_pressure_kpa
    return np.clip(norm.u_from_z(u_z.numpy()[0]), 0.0, ceiling)


def test_session_history_and_predicted_fallback(model_path: Path) -> None:
    # Every command and recorded position is checked against torch's networks fed the
    # history and play state this test builds itself (not the session's or the runtime's).
    model = runtime.load(model_path)
    radii = model.play_radii_kpa
    session = runtime.ControllerSession(model)
    with pytest.raises(ConfigError, match="not primed"):
        session.command(np.zeros(3))
    rest, start = np.full(6, 50.0), np.array([0.0, 0.0, 0.29])
    session.prime(rest, start)
    center = np.asarray(model.workspace["center_m"])
    targets = center + np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.0], [-0.015, 0.02, 0.005]])
    measured = np.array([0.01, 0.02, 0.28])
    readings = [None, measured, np.array([0.01, np.nan, 0.28]), None]  # a NaN: predicted
    u_hist, p_hist = [rest] * 3, [start] * 3
    play = rest[:, None] + radii  # primed: as if the pressures had come down to rest
    assert np.array_equal(session.play_state_kpa, play)
    for step, (target, given) in enumerate(zip([*targets, targets[0]], readings, strict=True)):
        command = session.command(target)
        expected = _torch_g_kpa(model_path, target, u_hist, p_hist)
        assert command.shape == (6,)
        assert (command >= 0).all() and (command <= model.max_pressure_kpa).all()
        assert np.abs(command - expected).max() < 1e-9, step
        # No reading (None or NaN): F's prediction for the window ending in the command.
        position = session.push(command, given)
        reading = given
        if given is None or not np.isfinite(given).all():
            reading = _torch_f_m(model_path, np.vstack([*u_hist, command]), play)
        assert np.abs(position - reading).max() < 1e-9, step
        # The oldest row drops out: the operators move on past the next one.
        play = np.clip(play, u_hist[1][:, None] - radii, u_hist[1][:, None] + radii)
        u_hist, p_hist = [*u_hist[1:], command], [*p_hist[1:], reading]
        assert np.abs(session.play_state_kpa - play).max() < 1e-12, step
    assert np.abs(session.pressure_history_kpa - np.array(u_hist)).max() < 1e-9
    assert np.abs(session.position_history_m - np.array(p_hist)).max() < 1e-9
    # Primed without a position: F's prediction of holding the rest pressures.
    session.prime(rest)
    held = _torch_f_m(model_path, np.tile(rest, (model.window + 1, 1)), rest[:, None] + radii)
    assert np.abs(session.position_history_m - held).max() < 1e-9
    with pytest.raises(ConfigError, match="shape"):
        model.inverse(center, np.zeros((2, 6)), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="finite"):
        model.inverse(np.full(3, np.nan), np.zeros((3, 6)), np.zeros((3, 3)))


# A one-unit F whose derivative is known in closed form: gates i and o saturated open, f
# shut, no recurrent weights, so the tip depends only on the target step's pressures
# and their differences: p_z = OUT_W * (1.5 * tanh(tanh(z)) + 2) + OUT_B with
# z = A . u_z[t] + B . du_z[t] + G0, du_z[t] = (u_z[t] - u_z[t-1] - DU_MEAN) / DU_STD.
A = np.array([0.3, -0.2, 0.25, 0.1, -0.35, 0.15])
B = np.array([0.2, 0.1, -0.3, 0.05, 0.1, -0.2])
G0 = 0.2
DU_MEAN = np.full(6, 0.05)
DU_STD = np.array([0.5, 0.8, 1.0, 1.2, 0.6, 0.9])
OUT_W, OUT_B = np.array([1.0, -2.0, 0.5]), np.array([0.1, 0.2, -0.3])
U_MEAN, U_STD = np.full(6, 100.0), np.array([40.0, 50.0, 45.0, 35.0, 60.0, 55.0])
P_MEAN, P_STD = np.array([0.0, 0.01, 0.28]), np.array([0.04, 0.05, 0.01])


def _one_unit_model() -> runtime.DualModel:
    weight_ih = np.zeros((4, 12))
    weight_ih[2, :6], weight_ih[2, 6:] = A, B
    forward = {
        "lstm.weight_ih_l0": weight_ih,
        "lstm.weight_hh_l0": np.zeros((4, 1)),
        "lstm.bias_ih_l0": np.array([100.0, -100.0, G0, 100.0]),  # gates i, f, g, o
        "lstm.bias_hh_l0": np.zeros(4),
        "fc.weight": np.array([[1.5]]),
        "fc.bias": np.array([2.0]),  # 1.5 tanh(.) + 2 > 0: the ReLU passes it unchanged
        "out.weight": OUT_W[:, None],
        "out.bias": OUT_B,
        "du_mean": DU_MEAN,
        "du_std": DU_STD,
        "p_low": np.full(3, -3.0),
        "p_high": np.full(3, 3.0),
    }
    inverse = {
        "prior.weight": np.zeros((2, 3)),
        "prior.bias": np.zeros(2),
        "lstm.weight_ih_l0": np.zeros((4, 15)),
        "lstm.weight_hh_l0": np.zeros((4, 1)),
        "lstm.bias_ih_l0": np.zeros(4),
        "lstm.bias_hh_l0": np.zeros(4),
        "fc.weight": np.zeros((1, 1)),
        "fc.bias": np.zeros(1),
        "out.weight": np.zeros((6, 1)),
        "out.bias": np.zeros(6),
        "increment_std": np.ones(3),
        "u_low": np.full(6, -2.5),
        "u_high": np.full(6, 3.0),
    }
    arrays = {f"forward/{k}": v for k, v in forward.items()}
    arrays.update({f"inverse/{k}": v for k, v in inverse.items()})
    meta = {
        "networks": {"window": 3, "hidden": 1, "layers": 1, "fc": 1, "forward_output": "linear"},
        "normalization": {
            "u_mean_kpa": list(U_MEAN),
            "u_std_kpa": list(U_STD),
            "p_mean_m": list(P_MEAN),
            "p_std_m": list(P_STD),
        },
        "arm_config": ArmDescription.default().record(),
        "fingerprint": ArmDescription.default().fingerprint(),
    }
    return runtime.DualModel(arrays, meta)


def _one_unit_tip_and_jacobian(window_kpa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tip (m) and d tip (m) / d u[t] (kPa), (3, 6), of ``_one_unit_model``'s F, by hand."""
    u_z = (window_kpa - U_MEAN) / U_STD
    z = A @ u_z[-1] + B @ ((u_z[-1] - u_z[-2] - DU_MEAN) / DU_STD) + G0
    c = np.tanh(z)
    tip = (OUT_W * (1.5 * np.tanh(c) + 2.0) + OUT_B) * P_STD + P_MEAN
    dh_dz = (1.0 - np.tanh(c) ** 2) * (1.0 - c**2)
    dz_du = (A + B / DU_STD) / U_STD  # per kPa of each target-step channel
    return tip, (P_STD * OUT_W * 1.5)[:, None] * dh_dz * dz_du[None, :]


def test_jacobian_matches_the_analytic_derivative_of_a_one_unit_model() -> None:
    model = _one_unit_model()
    rng = np.random.default_rng(4)
    for _ in range(5):
        window = rng.uniform(0.0, 250.0, (model.window + 1, 6))
        tip, expected = _one_unit_tip_and_jacobian(window)
        # The runtime's F is the function derived (so the derivative is of what it runs) ...
        assert np.abs(model.forward(window) - tip).max() < 1e-12
        # ... and its Jacobian is that derivative: central differences of 0.5 kPa are
        # within 1e-4 of it here; a one-sided difference or another row is not.
        jac = model.jacobian(window)
        assert jac.shape == (3, 6)
        assert np.abs(jac - expected).max() < 1e-4 * np.abs(expected).max()


def test_jacobian_of_a_trained_model_matches_torch_autograd(model_path: Path) -> None:
    model = runtime.load(model_path)
    forward, _, meta = load_networks(model_path)
    forward.double()
    norm = meta["normalization_object"]
    u_mean = torch.tensor(norm.u_mean_kpa, dtype=torch.float64)
    u_std = torch.tensor(norm.u_std_kpa, dtype=torch.float64)
    p_std = torch.tensor(norm.p_std_m, dtype=torch.float64)
    rng = np.random.default_rng(5)
    radii = model.play_radii_kpa
    for _ in range(3):
        window = rng.uniform(20.0, 200.0, (model.window + 1, 6))
        play = window[0, :, None] + radii * rng.uniform(-1.0, 1.0, (6, len(radii)))
        play_z = _play_z(norm, play)

        def tip(last: torch.Tensor, window: np.ndarray = window, play_z=play_z) -> torch.Tensor:
            rows = torch.cat([torch.as_tensor(window[:-1]), last[None]])
            return forward(((rows - u_mean) / u_std)[None], play_z)[0] * p_std

        # Through the target step's play lags too (autograd follows the clip).
        expected = torch.autograd.functional.jacobian(tip, torch.as_tensor(window[-1])).numpy()
        jac = model.jacobian(window, play)
        assert np.abs(expected).max() > 1e-6  # m/kPa: F does respond
        assert np.abs(jac - expected).max() < 1e-3 * np.abs(expected).max()


def test_load_rejects_other_files(tmp_path: Path) -> None:
    bogus = tmp_path / "x.npz"
    np.savez(bogus, a=np.zeros(3))
    with pytest.raises(ConfigError, match="not a softarm model"):
        runtime.load(bogus)
    with pytest.raises(ConfigError, match="cannot read"):
        runtime.load(tmp_path / "missing.npz")
