"""``softarm_arm``: show an arm's identity, convert an old single-file arm configuration.

    softarm_arm show my_arm.yaml             # a description: name, fingerprint, fields
    softarm_arm show sim_arm.yaml --seed 3   # a simulator file: the simulated arm's record
    softarm_arm convert old_arm.yaml --name bench-arm --out-dir config/

``convert`` splits a configuration of the format before arm descriptions (one
``segment_length_m`` for both segments, geometry and simulator mechanics in one file)
into an arm description (``arm.yaml``) and a simulator file (``sim_arm.yaml``, which
names the description): the same geometry, the same mechanics. Neither is overwritten.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from softarm_common.arm import (
    ArmDescription,
    arm_label,
    is_legacy,
    load_arm,
    read_yaml_mapping,
    split_legacy,
)
from softarm_common.cli import command_main
from softarm_common.errors import ConfigError
from softarm_sim.config import SimulatorConfig

_DESCRIPTION_HEAD = (
    "# Arm description converted by softarm_arm from {source}.\n"
    "# Fields: softarm_common/config/arm.yaml documents each. Check name, tool_length_m\n"
    "# and board_channels: the old format had none of them.\n"
)
_SIMULATOR_HEAD = (
    "# Simulator file converted by softarm_arm from {source}: the old mechanics,\n"
    "# simulating the description beside it. softarm_sim/config/sim_arm.yaml documents\n"
    "# each field.\n"
)


def convert(source: Path, name: str, out_dir: Path) -> tuple[Path, Path]:
    """Write ``out_dir/arm.yaml`` and ``out_dir/sim_arm.yaml`` from a legacy file."""
    data = read_yaml_mapping(source, "arm configuration")
    if not is_legacy(data):
        raise ConfigError(
            f"{source} is not an old single-file arm configuration (no segment_length_m): "
            "nothing to convert"
        )
    description_fields, simulator_fields = split_legacy(data)
    description = ArmDescription.from_dict({**description_fields, "name": name}, str(source))
    simulator = SimulatorConfig.from_dict(simulator_fields, description, str(source))
    out_dir.mkdir(parents=True, exist_ok=True)
    arm_path, sim_path = out_dir / "arm.yaml", out_dir / "sim_arm.yaml"
    for path in (arm_path, sim_path):
        if path.exists():
            raise ConfigError(f"{path} exists already: choose another --out-dir")
    arm_path.write_text(
        _DESCRIPTION_HEAD.format(source=source)
        + yaml.safe_dump(description.to_dict(), sort_keys=False, default_flow_style=None)
    )
    sim_path.write_text(
        _SIMULATOR_HEAD.format(source=source)
        + yaml.safe_dump(
            {"arm": arm_path.name, **simulator.mechanics()},
            sort_keys=False,
            default_flow_style=None,
        )
    )
    return arm_path, sim_path


def show(path: str, seed: int | None) -> dict:
    """The record of what ``path`` names: a description, a simulator file, a record.

    A simulator file is simulated with ``seed`` (default 0); so is a description
    given a ``seed``.
    """
    if path.endswith(".json") or path.strip().startswith("{"):
        return load_arm(path)
    data = read_yaml_mapping(path, "arm file") if path else {}
    if "arm" in data or seed is not None:
        return SimulatorConfig.load(path).record(0 if seed is None else seed)
    return load_arm(path)


@command_main("softarm_arm")
def main(argv: Sequence[str] | None = None) -> int:
    """Run the softarm_arm command line."""
    parser = argparse.ArgumentParser(prog="softarm_arm", description=__doc__.split("\n\n")[0])
    verbs = parser.add_subparsers(dest="verb", required=True)
    shown = verbs.add_parser("show", help="an arm's name, fingerprint and record")
    shown.add_argument("file", help="arm description, simulator file or record (.json)")
    shown.add_argument(
        "--seed", type=int, default=None, help="simulated arm seed (simulator files; default 0)"
    )
    shown.add_argument("--json", action="store_true", help="print the record as JSON")
    converted = verbs.add_parser("convert", help="split an old single-file arm configuration")
    converted.add_argument("file", type=Path, help="old arm.yaml (one segment_length_m)")
    converted.add_argument("--name", required=True, help="name or serial of this arm")
    converted.add_argument(
        "--out-dir", type=Path, required=True, help="where arm.yaml and sim_arm.yaml go"
    )
    args = parser.parse_args(list(argv) if argv is not None else sys.argv[1:])
    if args.verb == "convert":
        arm_path, sim_path = convert(args.file, args.name, args.out_dir)
        print(f"wrote {arm_path} (arm description) and {sim_path} (simulator file)")
        print(f"arm {arm_label(ArmDescription.load(arm_path).record())}")
        return 0
    record = show(args.file, args.seed)
    if args.json:
        print(json.dumps(record, indent=1, sort_keys=True))
        return 0
    print(f"arm {arm_label(record)}")
    print(yaml.safe_dump(record["description"], sort_keys=False, default_flow_style=None), end="")
    if "simulator" in record:
        print("simulator:")
        for key, value in record["simulator"].items():
            print(f"  {key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
