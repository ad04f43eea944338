"""A fleet: one twin.launch.py (twin + calibrator, optionally a recorder) per unit.

    ros2 launch gt_twin fleet.launch.py count:=3                 # unit1 unit2 unit3
    ros2 launch gt_twin fleet.launch.py units:=gt11,gt12 recorder:=true bag_root:=/data/bags
    ros2 launch gt_twin fleet.launch.py count:=20 one_process:=true   # 20 twins, 1 process

Each unit gets its namespace and its own bag folder ``<bag_root>/<unit>``; the other
arguments are passed to every unit (``autostart:=false``: every managed node waits for a
lifecycle manager). By default each unit gets its own processes; with ``one_process:=true``
the twins of all units run in one ``twin_fleet`` process (one executor, gt_twin/nodes/fleet.py,
docs/twin.md "Fleet"), the calibrators and recorders per unit as before.
"""

from launch.actions import (
    DeclareLaunchArgument,
    GroupAction,
    IncludeLaunchDescription,
    OpaqueFunction,
)
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

PACKAGE = "gt_twin"
BOOL = ["true", "false"]
PASSED = ("mode", "calibrator", "recorder", "split_duration", "split_size", "use_sim_time",
          "log_level", "autostart")


def unit_names(units: str, count: str) -> list[str]:
    """``units`` (comma separated) when given, else unit1 .. unit<count>."""
    names = [u.strip().strip("/") for u in units.split(",") if u.strip().strip("/")]
    if names:
        if len(set(names)) != len(names):
            raise ValueError(f"units: duplicate namespaces in {units!r}")
        return names
    n = int(count)
    if n < 1:
        raise ValueError(f"count must be >= 1, got {count!r}")
    return [f"unit{i}" for i in range(1, n + 1)]


def _units(context, *_args, **_kwargs) -> list:
    conf = context.launch_configurations
    share = FindPackageShare(PACKAGE)
    unit_launch = PathJoinSubstitution([share, "launch", "twin.launch.py"])
    names = unit_names(conf["units"], conf["count"])
    one_process = conf["one_process"] == "true"
    actions = []
    if one_process:  # no `name=`: it would rename every node of the process
        actions.append(Node(
            package=PACKAGE, executable="twin_fleet",
            arguments=["--names", ",".join(names), "--ros-args", "--log-level",
                       LaunchConfiguration("log_level")],
            parameters=[PathJoinSubstitution([share, "config", "twin.yaml"]),
                        {"mode": LaunchConfiguration("mode"),
                         "use_sim_time": LaunchConfiguration("use_sim_time"),
                         "autostart": LaunchConfiguration("autostart")}],
            output="screen"))
    for unit in names:
        arguments = {key: conf[key] for key in PASSED}
        arguments.update(namespace=unit, bag_dir=f"{conf['bag_root'].rstrip('/')}/{unit}",
                         twin="false" if one_process else "true")
        include = IncludeLaunchDescription(PythonLaunchDescriptionSource(unit_launch),
                                           launch_arguments=arguments.items())
        actions.append(GroupAction([include], scoped=True))
    return actions


def generate_launch_description() -> LaunchDescription:
    """The launch description of the fleet."""
    return LaunchDescription([
        DeclareLaunchArgument("units", default_value="",
                              description="comma-separated unit namespaces; empty: count"),
        DeclareLaunchArgument("count", default_value="2",
                              description="number of units unit1..unitN when units is empty"),
        DeclareLaunchArgument("bag_root", default_value="bags",
                              description="bags of unit U go to <bag_root>/U"),
        DeclareLaunchArgument("mode", default_value="grid", choices=["grid", "island"]),
        DeclareLaunchArgument("calibrator", default_value="true", choices=BOOL),
        DeclareLaunchArgument("recorder", default_value="false", choices=BOOL),
        DeclareLaunchArgument("split_duration", default_value="3600.0"),
        DeclareLaunchArgument("split_size", default_value="0"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=BOOL),
        DeclareLaunchArgument("log_level", default_value="info"),
        DeclareLaunchArgument("autostart", default_value="true", choices=BOOL),
        DeclareLaunchArgument("one_process", default_value="false", choices=BOOL,
                              description="all units' twins in one twin_fleet process"),
        OpaqueFunction(function=_units),
    ])
