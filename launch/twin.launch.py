"""One gas-turbine unit: twin_node, and optionally calibrator_node and recorder_node.

    ros2 launch gt_twin twin.launch.py namespace:=unit1 mode:=grid
    ros2 launch gt_twin twin.launch.py namespace:=unit2 calibrator:=false recorder:=true \
        bag_dir:=/data/unit2_bags params_file:=/etc/gt_twin/unit2_twin.yaml

twin_node and calibrator_node are managed (lifecycle) nodes: with ``autostart:=true``
(default) they configure and activate themselves; with ``autostart:=false`` they wait,
unconfigured, for a lifecycle manager (e.g. nav2_lifecycle_manager with node_names
[twin_node, calibrator_node] in the unit's namespace) to drive ``~/change_state``.

All nodes of the unit run in ``namespace``, so their relative topics (plant/inputs,
plant/measurements, twin/*) and services are the unit's. The recorder writes rosbag2 MCAP bags
into ``bag_dir``; the calibrator reads the same folder. Parameter files are ROS 2 params files
("/**" entries); the arguments given here override them.
"""

from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

PACKAGE = "gt_twin"
BOOL = ["true", "false"]


def generate_launch_description() -> LaunchDescription:
    """The launch description of one unit."""
    share = FindPackageShare(PACKAGE)
    ns = LaunchConfiguration("namespace")
    mode = LaunchConfiguration("mode")
    sim_time = LaunchConfiguration("use_sim_time")
    bag_dir = LaunchConfiguration("bag_dir")
    log_level = LaunchConfiguration("log_level")
    autostart = LaunchConfiguration("autostart")
    ros_args = ["--ros-args", "--log-level", log_level]
    args = [
        DeclareLaunchArgument("namespace", default_value="unit1",
                              description="ROS namespace of the unit (e.g. unit1)"),
        DeclareLaunchArgument("mode", default_value="grid", choices=["grid", "island"],
                              description="operating mode: grid (n in, Ngen out) or island"),
        DeclareLaunchArgument("params_file",
                              default_value=PathJoinSubstitution([share, "config", "twin.yaml"]),
                              description="params file of twin_node"),
        DeclareLaunchArgument("calibrator_params_file",
                              default_value=PathJoinSubstitution(
                                  [share, "config", "calibrator.yaml"]),
                              description="params file of calibrator_node"),
        DeclareLaunchArgument("twin", default_value="true", choices=BOOL,
                              description="start twin_node (false: the unit's twin runs "
                                          "elsewhere, e.g. in one twin_fleet process)"),
        DeclareLaunchArgument("calibrator", default_value="true", choices=BOOL,
                              description="start calibrator_node"),
        DeclareLaunchArgument("recorder", default_value="false", choices=BOOL,
                              description="start recorder_node (records plant/* to bag_dir)"),
        DeclareLaunchArgument("bag_dir", default_value="bags",
                              description="folder of the unit's bags (recorder out, "
                                          "calibrator in)"),
        DeclareLaunchArgument("split_duration", default_value="3600.0",
                              description="recorder: s of data per bag file; 0 = no split"),
        DeclareLaunchArgument("split_size", default_value="0",
                              description="recorder: bytes per bag file; 0 = no split"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=BOOL,
                              description="use /clock"),
        DeclareLaunchArgument("log_level", default_value="info",
                              description="log level of the nodes"),
        DeclareLaunchArgument("autostart", default_value="true", choices=BOOL,
                              description="twin and calibrator configure + activate "
                                          "themselves; false: wait for a lifecycle manager"),
    ]
    twin = Node(
        package=PACKAGE,
        executable="twin_node",
        name="twin_node",
        namespace=ns,
        parameters=[LaunchConfiguration("params_file"),
                    {"mode": mode, "use_sim_time": sim_time, "autostart": autostart}],
        arguments=ros_args,
        output="screen",
        condition=IfCondition(LaunchConfiguration("twin")),
    )
    calibrator = Node(
        package=PACKAGE,
        executable="calibrator_node",
        name="calibrator_node",
        namespace=ns,
        parameters=[LaunchConfiguration("calibrator_params_file"),
                    {"mode": mode, "bag_path": bag_dir, "target_node": "twin_node",
                     "use_sim_time": sim_time, "autostart": autostart}],
        arguments=ros_args,
        output="screen",
        condition=IfCondition(LaunchConfiguration("calibrator")),
    )
    recorder = Node(
        package=PACKAGE,
        executable="recorder_node",
        name="recorder_node",
        namespace=ns,
        parameters=[{"out_dir": bag_dir,
                     "max_bag_duration": LaunchConfiguration("split_duration"),
                     "max_bag_size": LaunchConfiguration("split_size"),
                     "use_sim_time": sim_time}],
        arguments=ros_args,
        output="screen",
        condition=IfCondition(LaunchConfiguration("recorder")),
    )
    return LaunchDescription([*args, twin, calibrator, recorder])
