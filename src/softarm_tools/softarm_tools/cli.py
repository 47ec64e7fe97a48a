"""``softarm``: bags and topics from the command line, where the ``ros2`` CLI is missing.

``softarm bag info BAG``, ``softarm bag play BAG``, ``softarm topic list``,
``softarm topic echo TOPIC`` and ``softarm topic hz TOPIC`` do what their
``ros2`` namesakes do (see the README), and so do ``softarm service call|list``,
``softarm param list|get|set|describe`` and ``softarm node list``;
``softarm valves enable|disable|vent|status`` drive the valve bridge and
``softarm mocap check`` looks at a VRPN stream (see docs/operator.md).
Arguments after ``--ros-args`` go to rclpy. ROS is started only by the
subcommands that need it, so ``bag info`` and ``mocap check`` work without a
ROS environment.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from softarm_common.cli import command_main
from softarm_common.errors import SoftarmError

#: ``softarm valves``' verbs (kept here: the parser must not import rclpy).
VALVE_VERBS = ("enable", "disable", "vent", "status")
#: ``ros2 bag play --clock``'s default /clock frequency.
DEFAULT_CLOCK_HZ = 40.0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="softarm", description="Bags and topics from the command line."
    )
    commands = parser.add_subparsers(dest="group", required=True)

    bag = commands.add_parser("bag", help="inspect and play rosbag2 MCAP bags")
    bag_commands = bag.add_subparsers(dest="command", required=True)
    info = bag_commands.add_parser("info", help="what a bag holds (like ros2 bag info)")
    info.add_argument("bag", type=Path, help="bag directory, or a lone .mcap file")
    info.add_argument(
        "--check",
        action="store_true",
        help="also read every message and check every chunk's CRC (exit 2 if one fails)",
    )

    play = bag_commands.add_parser("play", help="publish a bag's messages (like ros2 bag play)")
    play.add_argument("bag", type=Path, help="bag directory, or a lone .mcap file")
    play.add_argument("-r", "--rate", type=float, default=1.0, help="speed factor (default 1)")
    play.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=DEFAULT_CLOCK_HZ,
        default=None,
        metavar="HZ",
        help=f"publish /clock from the bag's time at HZ (default {DEFAULT_CLOCK_HZ:g})",
    )
    play.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="play only these")
    play.add_argument(
        "--remap", nargs="+", default=[], metavar="OLD:=NEW", help="publish OLD as NEW"
    )
    play.add_argument(
        "--start-offset", type=float, default=0.0, metavar="S", help="skip the first S seconds"
    )
    play.add_argument("-l", "--loop", action="store_true", help="play again and again")
    play.add_argument(
        "-d", "--delay", type=float, default=0.0, metavar="S", help="wait S seconds first"
    )
    play.add_argument("--allow-actuation", action="store_true", help="play PressureCommand too")
    play.add_argument(
        "--wait-for-subscribers",
        action="store_true",
        help="start only once every played topic (and /clock) has a subscriber",
    )

    topic = commands.add_parser("topic", help="look at live topics")
    topic_commands = topic.add_subparsers(dest="command", required=True)
    listing = topic_commands.add_parser("list", help="topics and their types")
    listing.add_argument(
        "--spin-time", type=float, default=6.0, metavar="S", help="longest discovery wait"
    )
    for name, text in (("echo", "print messages"), ("hz", "measure the rate")):
        sub = topic_commands.add_parser(name, help=text)
        sub.add_argument("topic", help="topic name")
        sub.add_argument("type", nargs="?", help="message type pkg/msg/Type (default: detect)")
        sub.add_argument(
            "--timeout",
            type=float,
            default=10.0,
            metavar="S",
            help="how long to wait for a publisher when the type is not given",
        )
    echo = topic_commands.choices["echo"]
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("-n", "--count", type=int, metavar="N", help="print N messages and exit")
    rate = topic_commands.choices["hz"]
    rate.add_argument("-w", "--window", type=int, default=10_000, help="intervals averaged")
    rate.add_argument("-n", "--count", type=int, metavar="N", help="print N reports and exit")
    _add_operator_commands(commands)
    return parser


def _add_operator_commands(commands: argparse._SubParsersAction) -> None:
    """``service``, ``param``, ``node``, ``valves`` and ``mocap``: the running stack."""
    timeout = {"type": float, "default": 5.0, "metavar": "S"}
    service = commands.add_parser("service", help="call and list services")
    service_commands = service.add_subparsers(dest="command", required=True)
    service_call = service_commands.add_parser("call", help="call a service (like ros2)")
    service_call.add_argument("name", help="service name, e.g. /softarm/enable")
    service_call.add_argument("type", help="service type pkg/srv/Type, e.g. std_srvs/srv/SetBool")
    service_call.add_argument("values", nargs="?", help='request fields as YAML: "{data: true}"')
    service_call.add_argument(
        "--timeout", **timeout, help="wait this long for the service, and for its answer"
    )
    service_list = service_commands.add_parser("list", help="services on the graph")
    service_list.add_argument("-t", "--show-types", action="store_true", help="with types")
    service_list.add_argument(
        "--spin-time", type=float, default=6.0, metavar="S", help="longest discovery wait"
    )

    param = commands.add_parser("param", help="a running node's parameters")
    param_commands = param.add_subparsers(dest="command", required=True)
    for verb, text in (
        ("list", "the node's parameter names"),
        ("get", "one parameter's value"),
        ("set", "set one parameter (VALUE as YAML)"),
        ("describe", "type, description, range, read-only"),
    ):
        sub = param_commands.add_parser(verb, help=text)
        sub.add_argument("node", help="node name, e.g. /softarm/valve_bridge")
        if verb != "list":
            sub.add_argument("name", help="parameter name")
        if verb == "set":
            sub.add_argument("value", help="new value, read as YAML (2.5, true, [1, 2], text)")
        sub.add_argument("--timeout", **timeout, help="wait this long for the node")

    node = commands.add_parser("node", help="nodes on the graph")
    node_commands = node.add_subparsers(dest="command", required=True)
    node_list = node_commands.add_parser("list", help="fully qualified node names")
    node_list.add_argument(
        "--spin-time", type=float, default=6.0, metavar="S", help="longest discovery wait"
    )

    valves = commands.add_parser("valves", help="enable, disable, vent the valve bridge")
    valves.add_argument("command", choices=VALVE_VERBS, help="what to do")
    valves.add_argument(
        "--namespace", default="/softarm", help="the bridge's namespace (default /softarm)"
    )
    valves.add_argument("--timeout", **timeout, help="wait this long for the bridge (default 5)")

    mocap = commands.add_parser("mocap", help="check a VRPN (XINGYING) stream; no ROS needed")
    mocap_commands = mocap.add_subparsers(dest="command", required=True)
    check = mocap_commands.add_parser(
        "check", help="bodies, rates, positions, base-to-tip, and a position_scale verdict"
    )
    check.add_argument("--host", default="127.0.0.1", help="VRPN server (default 127.0.0.1)")
    check.add_argument("--port", type=int, default=3883, help="VRPN port (default 3883)")
    check.add_argument(
        "--seconds", type=float, default=3.0, metavar="S", help="listen this long (default 3)"
    )
    check.add_argument(
        "--position-scale",
        type=float,
        default=1.0,
        metavar="S",
        help="mocap_node's position_scale (1.0: metres, 0.001: mm)",
    )
    check.add_argument(
        "--up-axis", choices=["y", "z", "y_up", "z_up"], default="z", help="mocap_node's up_axis"
    )
    check.add_argument("--base", default="arm_base", help="base body name (default arm_base)")
    check.add_argument("--tip", default="arm_tip", help="tip body name (default arm_tip)")


def _check_arguments(args: argparse.Namespace) -> None:
    """Refuse, in one line, numbers no subcommand can use (before ROS starts)."""
    checks: list[tuple[str, str, bool]] = []  # (flag, what it must be, holds)
    for name, flag in (
        ("delay", "--delay"),
        ("start_offset", "--start-offset"),
        ("spin_time", "--spin-time"),
        ("timeout", "--timeout"),
    ):
        value = getattr(args, name, None)
        if value is not None:
            checks.append(
                (
                    f"{flag} {value:g}",
                    "a finite number of seconds, 0 or more",
                    math.isfinite(value) and value >= 0,
                )
            )
    window = getattr(args, "window", None)
    if window is not None:
        checks.append((f"-w/--window {window}", "1 or more intervals", window >= 1))
    count = getattr(args, "count", None)
    if count is not None:
        checks.append((f"-n/--count {count}", "1 or more", count >= 1))
    for what, must, holds in checks:
        if not holds:
            raise SoftarmError(f"{what}: must be {must}")


def _run(args: argparse.Namespace, ros_args: list[str]) -> int:
    if args.group == "bag" and args.command == "info":
        from softarm_bag.info import check_bag, format_info, read_info  # noqa: PLC0415

        sys.stdout.write(format_info(read_info(args.bag)))
        if args.check:
            sys.stdout.write(check_bag(args.bag))
        return 0
    if args.group == "bag":
        from softarm_bag.play.player import PlayOptions, play  # noqa: PLC0415 (rclpy only when needed)

        options = PlayOptions(
            bag=args.bag,
            rate=args.rate,
            clock_hz=args.clock,
            topics=args.topics,
            remaps=args.remap,
            start_offset_s=args.start_offset,
            loop=args.loop,
            delay_s=args.delay,
            wait_for_subscribers=args.wait_for_subscribers,
            allow_actuation=args.allow_actuation,
        )
        return play(options, ros_args)
    if args.group == "mocap":
        return _mocap_check(args)
    from softarm_common.ros.command import CommandNode  # noqa: PLC0415 (rclpy only when needed)

    if args.group in ("service", "param", "node", "valves"):
        with CommandNode(f"_softarm_{args.group}", ros_args) as ros:
            return _run_operator(ros, args)
    from softarm_tools import topic  # noqa: PLC0415 (rclpy only when needed)

    with CommandNode("_softarm_topic", ros_args) as ros:
        if args.command == "list":
            return topic.list_topics(ros, args.spin_time)
        if args.command == "echo":
            count = 1 if args.once else args.count
            return topic.echo(ros, args.topic, args.type, count=count, timeout_s=args.timeout)
        return topic.hz(
            ros,
            args.topic,
            args.type,
            window=args.window,
            reports=args.count,
            timeout_s=args.timeout,
        )


def _mocap_check(args: argparse.Namespace) -> int:
    from softarm_mocap.frames import WorldFrame  # noqa: PLC0415 (numpy only when needed)
    from softarm_tools.mocap_check import check  # noqa: PLC0415

    if not math.isfinite(args.seconds) or args.seconds <= 0:
        raise SoftarmError(f"--seconds must be a finite number above 0, got {args.seconds:g}")
    if not 0 < args.port < 65536:
        raise SoftarmError(f"--port must be 1..65535, got {args.port}")
    frame = WorldFrame(args.position_scale, args.up_axis[0])
    return check(args.host, args.port, args.seconds, frame=frame, base=args.base, tip=args.tip)


def _run_operator(ros: object, args: argparse.Namespace) -> int:
    """The ROS verbs of ``service``, ``param``, ``node`` and ``valves``."""
    from softarm_tools import graph, param, service, valves  # noqa: PLC0415 (rclpy)

    if args.group == "service" and args.command == "call":
        return service.call_command(ros, args.name, args.type, args.values, args.timeout)
    if args.group == "service":
        return service.list_services(ros, args.spin_time, args.show_types)
    if args.group == "node":
        return graph.list_nodes(ros, args.spin_time)
    if args.group == "valves":
        return valves.run(ros, args.command, args.namespace, args.timeout)
    if args.command == "list":
        return param.list_parameters(ros, args.node, args.timeout)
    if args.command == "get":
        return param.get_parameter(ros, args.node, args.name, args.timeout)
    if args.command == "set":
        return param.set_parameter(ros, args.node, args.name, args.value, args.timeout)
    return param.describe_parameter(ros, args.node, args.name, args.timeout)


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the command's own arguments and ``--ros-args ...`` for rclpy."""
    argv = list(argv)
    if "--ros-args" in argv:
        index = argv.index("--ros-args")
        return argv[:index], argv[index:]
    return argv, []


@command_main("softarm")
def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``softarm`` subcommand; return its exit code (2 for a usage or input error)."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    _check_arguments(args)
    return _run(args, ros_args)
