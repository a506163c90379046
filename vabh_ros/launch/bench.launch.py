"""Native ROS 2 installs: the four nodes of a vabh loop with the same params files.

    ros2 launch vabh_ros bench.launch.py                      # installed nominal + by_hand
    ros2 launch vabh_ros bench.launch.py params_file:=my.yaml run_file:=my_run.yaml
    ros2 launch vabh_ros bench.launch.py monitor:=true        # + vabh_monitor (live FRF)

Every node gets ``params_file`` (the setup) then ``run_file`` (the run keys:
``wait_for_subscribers``, ``use_sim_time``, ``duration_s``, ``bag_path``), as
when they are started by hand. (``vabh bench`` does the same without
``launch``, which PyPI does not carry, and adds the schedule, the loopback
namespace and the analysis.)
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

EXECUTABLES = ("bag_recorder", "vabh_controller", "plant_simulator", "excitation_generator")


def generate_launch_description() -> LaunchDescription:
    share = os.path.join(get_package_share_directory("vabh_ros"), "params")
    params = LaunchConfiguration("params_file")
    run = LaunchConfiguration("run_file")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "nominal.yaml")),
        DeclareLaunchArgument("run_file", default_value=os.path.join(share, "by_hand.yaml")),
        DeclareLaunchArgument("monitor", default_value="false"),
        *[Node(package="vabh_ros", executable=exe, name=exe, parameters=[params, run],
               output="screen") for exe in EXECUTABLES],
        # the live monitor: it reads the params file's excitation_generator section itself
        Node(package="vabh_ros", executable="vabh_monitor", name="vabh_monitor",
             parameters=[params], output="screen",
             condition=IfCondition(LaunchConfiguration("monitor"))),
    ])
