"""The numpy runtime: same outputs as torch, no torch import, and its history helper."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from softarm_common.errors import ConfigError
from softarm_ik.control import runtime
from softarm_ik.data.dataset import from_simulation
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
    return u, p_hist, target


def _torch_outputs(model_path: Path, dtype: torch.dtype, u, p_hist, target):
    forward, inverse, meta = load_networks(model_path)
    forward.to(dtype)
    inverse.to(dtype)
    norm = meta["normalization_object"]
    with torch.no_grad():
        p_z = forward(torch.as_tensor(norm.u_to_z(u), dtype=dtype)).double().numpy()
        u_z = inverse(
            torch.as_tensor(norm.p_to_z(target), dtype=dtype),
            torch.as_tensor(norm.p_to_z(p_hist), dtype=dtype),
            torch.as_tensor(norm.u_to_z(u[:, :-1]), dtype=dtype),
        )
    return norm.p_from_z(p_z), norm.u_from_z(u_z.double().numpy()), p_z, u_z.double().numpy()


@pytest.mark.parametrize(("dtype", "tolerance_z"), [(torch.float64, 1e-12), (torch.float32, 1e-6)])
def test_runtime_matches_torch(model_path: Path, dtype: torch.dtype, tolerance_z: float) -> None:
    model = runtime.load(model_path)
    u, p_hist, target = _inputs(model)
    p_torch, u_torch, p_z, u_z = _torch_outputs(model_path, dtype, u, p_hist, target)
    norm = model.normalization
    # In z-space (where the networks live) to the tolerance of torch's precision ...
    assert np.abs(model.forward_z(norm.u_to_z(u)) - p_z).max() < tolerance_z
    u_z_np = model.inverse_z(norm.p_to_z(target), norm.p_to_z(p_hist), norm.u_to_z(u[:, :-1]))
    assert np.abs(u_z_np - u_z).max() < tolerance_z
    # ... and in physical units through the public API (metres and kPa).
    if dtype == torch.float64:
        assert np.abs(model.forward(u) - p_torch).max() < 1e-9
        assert np.abs(model.inverse(target, u[:, :-1], p_hist) - u_torch).max() < 1e-9
        single = model.inverse(target[0], u[0, :-1], p_hist[0])
        assert single.shape == (6,) and np.allclose(single, u_torch[0], atol=1e-9)
        assert model.forward(u[0]).shape == (3,)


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


def test_jacobian_matches_finite_differences_of_forward(model_path: Path) -> None:
    model = runtime.load(model_path)
    window = np.full((model.window + 1, 6), 90.0)
    jac = model.jacobian(window)
    assert jac.shape == (3, 6)
    bumped = window.copy()
    bumped[-1, 2] += 2.0
    linear = model.forward(window) + jac[:, 2] * 2.0
    assert np.abs(model.forward(bumped) - linear).max() < 2e-4  # metres
    assert np.abs(jac).max() > 0


def test_session_history_and_predicted_fallback(model_path: Path) -> None:
    model = runtime.load(model_path)
    session = runtime.ControllerSession(model)
    with pytest.raises(ConfigError, match="not primed"):
        session.command(np.zeros(3))
    session.prime(np.full(6, 50.0), np.array([0.0, 0.0, 0.29]))
    assert np.allclose(session.position_history_m, [0.0, 0.0, 0.29])
    target = np.asarray(model.workspace["center_m"])
    command = session.command(target)
    assert command.shape == (6,)
    assert (command >= 0).all() and (command <= model.max_pressure_kpa).all()
    expected = model.inverse(target, session.pressure_history_kpa, session.position_history_m)
    assert np.array_equal(command, expected)
    predicted = session.predict(command)
    recorded = session.push(command, None)  # no mocap: F's prediction stands in
    assert np.array_equal(recorded, predicted)
    assert np.array_equal(session.pressure_history_kpa[-1], command)
    assert np.allclose(session.pressure_history_kpa[0], 50.0)
    measured = np.array([0.01, 0.02, 0.28])
    session.push(command, measured)
    assert np.array_equal(session.position_history_m[-1], measured)
    with pytest.raises(ConfigError, match="shape"):
        model.inverse(target, np.zeros((2, 6)), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="finite"):
        model.inverse(np.full(3, np.nan), np.zeros((3, 6)), np.zeros((3, 3)))


def test_load_rejects_other_files(tmp_path: Path) -> None:
    bogus = tmp_path / "x.npz"
    np.savez(bogus, a=np.zeros(3))
    with pytest.raises(ConfigError, match="not a softarm model"):
        runtime.load(bogus)
    with pytest.raises(ConfigError, match="cannot read"):
        runtime.load(tmp_path / "missing.npz")
