"""Native ROS 2 installs: the four nodes of ``vabh bench`` with the same params file.

    ros2 launch vabh_ros bench.launch.py params_file:=params/nominal.yaml

(``vabh bench`` does the same without ``launch``, which PyPI does not carry, and
adds the schedule, the loopback namespace and the analysis.)
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

EXECUTABLES = ("vabh_controller", "plant_simulator", "excitation_generator", "bag_recorder")


def generate_launch_description() -> LaunchDescription:
    params = LaunchConfiguration("params_file")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value="params/nominal.yaml"),
        *[Node(package="vabh_ros", executable=exe, name=exe, parameters=[params],
               output="screen") for exe in EXECUTABLES],
    ])
