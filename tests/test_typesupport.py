"""Type support without the interface code generator (``softarm_common.ros.typesupport``).

Each check runs in a fresh interpreter: this one has imported ``rosidl_generator_py``
whole long ago.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

#: Imported by ``rosidl_generator_py``'s ``__init__`` only for its code generator.
GENERATOR_ONLY = ("lark", "em", "rosidl_pycommon", "rosidl_generator_py.generate_py_impl")

#: Every module whose ``main`` starts a node process through ``run_node``.
NODE_MODULES = (
    "softarm_bag.recorder_node",
    "softarm_driver.valve_bridge_node",
    "softarm_ik.collector_node",
    "softarm_ik.ik_controller_node",
    "softarm_ik.task_node",
    "softarm_mocap.mocap_node",
    "softarm_sim.fake_hardware_node",
    "softarm_sim.fake_valve_board_node",
)


def run_python(code: str) -> str:
    """Run ``code`` in a new interpreter of this environment; its stdout."""
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_messages_go_over_dds_without_the_generator_which_stays_reachable() -> None:
    out = run_python(
        f"""
        import sys, threading
        from softarm_common.ros.typesupport import without_interface_generator
        assert without_interface_generator()
        assert not without_interface_generator()  # a second call changes nothing
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from geometry_msgs.msg import PoseStamped
        from std_srvs.srv import Trigger
        rclpy.init()
        node = rclpy.create_node("typesupport_check")
        got = threading.Event()
        node.create_subscription(PoseStamped, "pose", lambda m: got.set(), 10)
        publisher = node.create_publisher(PoseStamped, "pose", 10)
        node.create_service(Trigger, "check", lambda request, response: response)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        message = PoseStamped()
        message.pose.position.x = 0.25
        for _ in range(200):
            publisher.publish(message)
            executor.spin_once(timeout_sec=0.05)
            if got.is_set():
                break
        assert got.is_set(), "no PoseStamped came back"
        print("loaded:", [m for m in {GENERATOR_ONLY!r} if m in sys.modules])
        from rosidl_generator_py import generate_py
        print("generate_py:", generate_py.__module__)
        node.destroy_node()
        rclpy.shutdown()
        """
    )
    assert "loaded: []" in out
    assert "generate_py: rosidl_generator_py.generate_py_impl" in out


def test_the_package_imported_first_is_left_whole() -> None:
    out = run_python(
        """
        import rosidl_generator_py
        from softarm_common.ros.typesupport import without_interface_generator
        print(without_interface_generator(), hasattr(rosidl_generator_py, "generate_py"))
        """
    )
    assert out.split() == ["False", "True"]


def test_no_node_module_loads_type_support_before_run_node() -> None:
    """Else the generator would load at import, before ``run_node`` could defer it."""
    out = run_python(
        f"""
        import importlib, sys
        for name in {NODE_MODULES!r}:
            importlib.import_module(name)
        print("imported:", "rosidl_generator_py" in sys.modules)
        """
    )
    assert "imported: False" in out
