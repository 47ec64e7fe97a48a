"""Start a softarm node set on a Jazzy install: ``ros2 launch softarm_bringup softarm.launch.py``.

Reads the same bringup YAML as the ``bringup`` command (``config:=<file or name>``,
default ``sim_tracking.yaml``), so both start the same nodes with the same
parameters. A required node's exit (the ``ends_run`` node's included) shuts the launch
down, as it stops a ``bringup`` set. ``ros2 launch`` stops nodes all at once on Ctrl-C;
the valve bridge vents on its own SIGINT either way. Where the stop order matters (the
recorder capturing the vent) or the exit code does, prefer
``ros2 run softarm_bringup bringup <config>``.
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from softarm_bringup.supervisor import config_path, load_config


def nodes_from_config(context: LaunchContext, *_args: object, **_kwargs: object) -> list[Node]:
    """Turn each entry of the configuration into a launch_ros Node."""
    config = config_path(LaunchConfiguration("config").perform(context))
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            namespace=spec.namespace,
            parameters=[spec.parameters],
            remappings=list(spec.remappings.items()),
            arguments=spec.arguments,
            output="screen",
            on_exit=[Shutdown(reason=f"{spec.label} exited")] if spec.required else None,
        )
        for spec in load_config(config)
    ]


def generate_launch_description() -> LaunchDescription:
    """The launch description: one argument, the configuration."""
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "config",
                default_value="sim_tracking.yaml",
                description="bringup YAML: a file, or a name in softarm_bringup/config",
            ),
            OpaqueFunction(function=nodes_from_config),
        ]
    )
