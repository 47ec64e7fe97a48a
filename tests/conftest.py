"""Test-wide setup: loopback-only DDS, a ROS domain per test module, node launching."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator

import pytest

# Before anything touches DDS: discovery stays on this machine.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="softarm-roslog-"))

from harness import Launcher, Probe, fresh_log_dir

# Domain ids 100 to 199 are this suite's: one per test module, offset by the
# process id so that two suites running at once on one machine rarely meet.
_DOMAIN_BASE = 100
_DOMAIN_SPAN = 100
_modules_seen: dict[str, int] = {}


def _domain_for(module: str) -> int:
    index = _modules_seen.setdefault(module, len(_modules_seen))
    return _DOMAIN_BASE + (os.getpid() + 7 * index) % _DOMAIN_SPAN


@pytest.fixture(scope="module", autouse=True)
def ros_domain(request: pytest.FixtureRequest) -> Iterator[int]:
    """Give the test module its own ROS_DOMAIN_ID (children inherit it)."""
    domain = _domain_for(request.module.__name__)
    previous = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    yield domain
    if previous is None:
        os.environ.pop("ROS_DOMAIN_ID", None)
    else:
        os.environ["ROS_DOMAIN_ID"] = previous


@pytest.fixture(scope="module")
def probe(ros_domain: int) -> Iterator[Probe]:
    """An rclpy node in the test process, on the module's domain."""
    node = Probe(f"test_probe_{ros_domain}")
    yield node
    node.close()


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Keep each phase's report on the item, so fixtures can tell a failure."""
    report = yield
    setattr(item, f"report_{report.when}", report)
    return report


@pytest.fixture
def launch(request: pytest.FixtureRequest) -> Iterator[Launcher]:
    """Start node processes; all are stopped after the test, logs printed on failure."""
    launcher = Launcher(fresh_log_dir(request.node.name[:40]))
    yield launcher
    launcher.stop_all()
    report = getattr(request.node, "report_call", None)
    if report is None or report.failed:
        print(launcher.logs())


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory):
    """A small f+c model of the default simulated arm (quality does not matter here)."""
    import torch

    from softarm_ik.data.dataset import from_simulation
    from softarm_ik.learn import train

    torch.set_num_threads(1)
    dataset = from_simulation(None, 600, seed=3)
    config = train.TrainConfig(epochs=2, min_train_windows=32, min_val_windows=8)
    trained = train.train([dataset], ["sim"], config, dataset.arm_config, log=lambda _m: None)
    return train.save(trained, tmp_path_factory.mktemp("model") / "model.npz")
