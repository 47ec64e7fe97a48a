"""``softarm``: bags and topics from the command line, where the ``ros2`` CLI is missing.

``softarm bag info BAG``, ``softarm bag play BAG``, ``softarm topic list``,
``softarm topic echo TOPIC`` and ``softarm topic hz TOPIC`` do what their
``ros2`` namesakes do (see the README). Arguments after ``--ros-args`` go to
rclpy. ROS is started only by the subcommands that need it, so ``bag info``
works without a ROS environment.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from softarm_common.errors import SoftarmError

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
    return parser


def _run(args: argparse.Namespace, ros_args: list[str]) -> int:
    if args.group == "bag" and args.command == "info":
        from softarm_bag.info import format_info, read_info  # noqa: PLC0415 (rclpy only when needed)

        sys.stdout.write(format_info(read_info(args.bag)))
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
    from softarm_common.ros.command import Session  # noqa: PLC0415 (rclpy only when needed)
    from softarm_tools import topic  # noqa: PLC0415 (rclpy only when needed)

    with Session("_softarm_topic", ros_args) as session:
        if args.command == "list":
            return topic.list_topics(session, args.spin_time)
        if args.command == "echo":
            count = 1 if args.once else args.count
            return topic.echo(session, args.topic, args.type, count=count, timeout_s=args.timeout)
        return topic.hz(
            session,
            args.topic,
            args.type,
            window=args.window,
            reports=args.count,
            timeout_s=args.timeout,
        )


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the command's own arguments and ``--ros-args ...`` for rclpy."""
    argv = list(argv)
    if "--ros-args" in argv:
        index = argv.index("--ros-args")
        return argv[:index], argv[index:]
    return argv, []


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``softarm`` subcommand; return its exit code (2 for a usage or input error)."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    try:
        return _run(args, ros_args)
    except SoftarmError as error:
        print(f"softarm: error: {error}", file=sys.stderr, flush=True)
        return 2
    except BrokenPipeError:
        return 0
