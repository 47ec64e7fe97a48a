"""The shape of the repository: layering, where rclpy may be imported, declared dependencies.

These read the source with ``ast`` (no imports, no ROS), so they hold for every
module, including the ones no other test imports.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from harness import ROOT

SRC = ROOT / "src"

#: Each package may import only the packages of lower layers (and its own).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("softarm_msgs",),
    ("softarm_common",),
    ("softarm_driver", "softarm_bag"),
    ("softarm_mocap",),
    ("softarm_sim",),
    ("softarm_ik", "softarm_tools"),
    ("softarm_bringup",),
)
LAYER = {package: depth for depth, names in enumerate(LAYERS) for package in names}
PYTHON_PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / "setup.py").exists())

#: Imports that bring the ROS client library (or launch) into a process.
ROS_RUNTIME = frozenset({"rclpy", "launch", "launch_ros"})

#: Modules where the layout puts ROS code: node plumbing, nodes, and the ROS side of
#: the commands. Everything else is logic and must not reach rclpy, even indirectly.
ROS_ALLOWED_PREFIXES = ("softarm_common.ros.",)
ROS_ALLOWED_MODULES = frozenset(
    {
        "softarm_driver.valve_params",  # declares the valve parameters on a node
        "softarm_mocap.base_params",  # declares the arm base's parameters on a node
        "softarm_bag.play.player",  # the ROS side of `softarm bag play`
        "softarm_tools.cli",  # dispatches to ROS verbs (imports them lazily)
        "softarm_tools.__main__",  # python -m softarm_tools
        "softarm_tools.topic",  # `softarm topic`: graph queries, subscriptions
        "softarm_tools.graph",  # discovery until settled, `softarm node list`
        "softarm_tools.service",  # `softarm service`: service clients (param, valves use it)
        "softarm_tools.param",  # `softarm param`: the nodes' parameter services
        "softarm_tools.valves",  # `softarm valves`: bridge services, valve_state subscription
    }
)

#: Third-party imports and the rosdep key a package.xml must declare for them.
ROSDEP_KEYS = {
    "rclpy": "rclpy",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "ament_index_python": "ament_index_python",
    "builtin_interfaces": "builtin_interfaces",
    "rcl_interfaces": "rcl_interfaces",
    "std_msgs": "std_msgs",
    "std_srvs": "std_srvs",
    "geometry_msgs": "geometry_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "rosgraph_msgs": "rosgraph_msgs",
    "nav_msgs": "nav_msgs",
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "pymodbus": "python3-pymodbus",
    "serial": "python3-serial",
    "mcap": "python3-mcap",
    "rosbags": "python3-rosbags",
    "zstandard": "python3-zstandard",
    "torch": "python3-torch",
    "matplotlib": "python3-matplotlib",
    "psutil": "python3-psutil",
}


@dataclass(frozen=True)
class Module:
    """One source module of a package, with every module it imports (at any depth)."""

    package: str
    name: str
    path: Path
    imports: frozenset[str]


def _imports(path: Path, name: str) -> frozenset[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: -node.level]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found.add(module)
            # ``from pkg import submodule`` imports the submodule too.
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return frozenset(found)


def _modules() -> Iterator[Module]:
    for package in PYTHON_PACKAGES:
        root = SRC / package / package
        for path in sorted(root.rglob("*.py")):
            parts = path.relative_to(root.parent).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield Module(package, name, path, _imports(path, name))


MODULES = {module.name: module for module in _modules()}


def _top(name: str) -> str:
    return name.split(".", 1)[0]


def test_every_python_package_has_a_layer() -> None:
    assert set(PYTHON_PACKAGES) <= set(LAYER), set(PYTHON_PACKAGES) - set(LAYER)


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_no_package_imports_one_above_it(package: str) -> None:
    wrong = sorted(
        f"{module.path.relative_to(ROOT)} imports {target}"
        for module in MODULES.values()
        if module.package == package
        for target in module.imports
        if _top(target) in LAYER
        and _top(target) != package
        and LAYER[_top(target)] >= LAYER[package]
    )
    assert not wrong, "\n".join(wrong)


def _reaches(name: str, tops: frozenset[str], seen: dict[str, bool]) -> bool:
    """Whether importing ``name`` (one of ours) imports one of ``tops``, at any depth."""
    if name in seen:
        return seen[name]
    seen[name] = False  # an import cycle adds nothing
    reaches = any(
        _top(target) in tops or (target in MODULES and _reaches(target, tops, seen))
        for target in MODULES[name].imports
    )
    seen[name] = reaches
    return reaches


def _reaches_ros(name: str, seen: dict[str, bool]) -> bool:
    return _reaches(name, ROS_RUNTIME, seen)


def _ros_allowed(name: str) -> bool:
    return (
        name.endswith("_node")
        or name in ROS_ALLOWED_MODULES
        or any(name.startswith(prefix) for prefix in ROS_ALLOWED_PREFIXES)
        or name == "softarm_common.ros"
    )


def test_logic_modules_never_reach_rclpy() -> None:
    seen: dict[str, bool] = {}
    wrong = sorted(
        str(module.path.relative_to(ROOT))
        for name, module in MODULES.items()
        if not _ros_allowed(name) and _reaches_ros(name, seen)
    )
    assert not wrong, "these modules import rclpy (directly or through ours):\n" + "\n".join(wrong)


def test_the_rclpy_check_can_fail() -> None:
    """The analysis sees a node module's rclpy, and a logic module that imports a node."""
    seen: dict[str, bool] = {}
    assert _reaches_ros("softarm_driver.valve_bridge_node", seen)
    assert _reaches_ros("softarm_tools.topic", seen)  # through softarm_common.ros.command
    assert not _reaches_ros("softarm_driver.valves.safety", seen)


#: Modules that train or compare models: the only ones that may import torch.
TRAINING_PREFIXES = ("softarm_ik.learn", "softarm_ik.evaluation", "softarm_bringup.demo")


def test_the_wearable_install_needs_no_torch() -> None:
    """Nodes, controller, recording and datasets run from requirements-runtime.txt."""
    seen: dict[str, bool] = {}
    wrong = sorted(
        str(module.path.relative_to(ROOT))
        for name, module in MODULES.items()
        if not name.startswith(TRAINING_PREFIXES) and _reaches(name, frozenset({"torch"}), seen)
    )
    assert not wrong, "these modules import torch (directly or through ours):\n" + "\n".join(wrong)
    assert _reaches("softarm_ik.learn.train", frozenset({"torch"}), {})


def _pins(path: Path) -> dict[str, str]:
    lines = (line.strip() for line in path.read_text().splitlines())
    pairs = (line.split("==", 1) for line in lines if line and not line.startswith("#"))
    return {name.lower(): version for name, version in pairs}


def test_runtime_requirements_are_the_full_pins_without_training() -> None:
    full, runtime = _pins(ROOT / "requirements.txt"), _pins(ROOT / "requirements-runtime.txt")
    assert "torch" in full and "torch" not in runtime
    differ = {name: (version, full.get(name)) for name, version in runtime.items()}
    assert all(version == pinned for version, pinned in differ.values()), differ
    for needed in ("numpy", "pyyaml", "pymodbus", "pyserial", "mcap", "rosbags"):
        assert needed in runtime


def test_node_files_follow_one_naming_convention() -> None:
    """A module that defines a node is named ``*_node.py``; every executable says which."""
    for module in MODULES.values():
        source = module.path.read_text()
        if "(Node):" in source:
            assert module.name.endswith("_node"), f"{module.path} defines a Node"


def _declared(package: str) -> set[str]:
    tree = ET.parse(SRC / package / "package.xml")
    tags = ("depend", "exec_depend", "build_export_depend")
    return {element.text.strip() for tag in tags for element in tree.iter(tag) if element.text}


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_package_xml_declares_what_the_package_imports(package: str) -> None:
    """So that rosdep on a real Jazzy install finds every dependency."""
    declared = _declared(package)
    needed: dict[str, str] = {}
    unknown: set[str] = set()
    for module in MODULES.values():
        if module.package != package:
            continue
        for target in module.imports:
            top = _top(target)
            if not top or top in sys.stdlib_module_names or top == package:
                continue
            if top in LAYER:
                needed.setdefault(top, str(module.path.relative_to(ROOT)))
            elif top in ROSDEP_KEYS:
                needed.setdefault(ROSDEP_KEYS[top], str(module.path.relative_to(ROOT)))
            else:
                unknown.add(top)
    for config in sorted((SRC / package / "config").glob("*.yaml")):
        # A node set runs other packages' executables: those are dependencies too.
        for node in (yaml.safe_load(config.read_text()) or {}).get("nodes", []):
            needed.setdefault(node["package"], str(config.relative_to(ROOT)))
    for launch_file in sorted((SRC / package / "launch").glob("*.py")):
        for target in _imports(launch_file, "launch_file"):
            if _top(target) in ROSDEP_KEYS:
                needed.setdefault(ROSDEP_KEYS[_top(target)], str(launch_file.relative_to(ROOT)))
    assert not unknown, f"{package}: map these imports to rosdep keys here: {sorted(unknown)}"
    missing = {key: where for key, where in needed.items() if key not in declared}
    assert not missing, f"{package}/package.xml lacks: " + ", ".join(
        f"{key} (imported in {where})" for key, where in sorted(missing.items())
    )


def test_test_files_have_unique_names() -> None:
    # pytest (rootdir-relative, no packages) cannot collect two test modules of one name.
    seen: dict[str, Path] = {}
    for path in sorted(
        [*(ROOT / "tests").glob("test_*.py"), *(ROOT / "src").glob("*/test/test_*.py")]
    ):
        assert path.name not in seen, f"{path} and {seen[path.name]} share a name"
        seen[path.name] = path
