"""``bringup CONFIG.yaml``: start a node set from a configuration and supervise it.

On the wearable computer this is the one command that brings the arm up: the
configuration names the nodes (valve bridge with the board's address and limits,
mocap node with the body names, recorder, collector or controller) and, once, the
arm (its top-level ``arm:``: every node that needs the arm gets it). Ctrl-C stops the
command source first, then the valve bridge, which vents, then the recorder, which
closes the bag with the vent in it.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import yaml

from softarm_bringup.supervisor import Supervisor, load_config, print_to_stderr, say_safely
from softarm_common.cli import command_main
from softarm_common.errors import SoftarmError


def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, object]]:
    """Parse ``node.parameter=value`` items (values read as YAML) into per-node maps."""
    overrides: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, parameter = key.partition(".")
        if not sep or not dot or not node or not parameter:
            raise SoftarmError(f"--set takes node.parameter=value, got {item!r}")
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as error:
            problem = str(error).splitlines()[0]
            raise SoftarmError(
                f"--set {item}: the value {value!r} is not YAML ({problem}); quote text "
                "that holds ':', '{', '[' or '#'"
            ) from None
        overrides.setdefault(node, {})[parameter] = parsed
    return overrides


@command_main("bringup")
def main(argv: Sequence[str] | None = None) -> int:
    """Run the bringup command line."""
    parser = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    parser.add_argument("config", type=Path, help="bringup YAML (see config/ for examples)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override one node parameter (repeatable)",
    )
    parser.add_argument(
        "--arm",
        default=None,
        help="the arm of the run (description or simulator file), instead of the "
        "configuration's top-level arm:",
    )
    parser.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        help="where node logs go (default: log/bringup-<time>)",
    )
    parser.add_argument("--quiet", action="store_true", help="do not echo node output")
    args = parser.parse_args(list(argv) if argv is not None else sys.argv[1:])
    log_dir = args.log_dir or Path("log") / time.strftime("bringup-%Y%m%d-%H%M%S")
    specs = load_config(args.config, parse_overrides(args.overrides), arm=args.arm)
    supervisor = Supervisor(specs, log_dir, echo=None if args.quiet else print_to_stderr)
    say_safely(f"bringup: {len(specs)} nodes from {args.config}, logs in {log_dir}")
    code = supervisor.run()
    say_safely(f"bringup: stopped; exit codes {supervisor.exit_codes}")
    return code


if __name__ == "__main__":
    sys.exit(main())
