"""The closed loop on a full ROS 2 install: sim, controller and allocator nodes.

Mirrors ``modular-vtol run`` (which starts the same processes where ``ros2 launch`` is
not available)::

    ros2 launch modular_vtol_sim closed_loop.launch.py \
        vehicle_file:=$PWD/config/vehicles/planar3.yaml params_dir:=$PWD/config/params mode:=fa

The three are managed (lifecycle) nodes. With ``autostart:=true`` (the default here)
each configures and activates itself; with ``autostart:=false`` they wait unconfigured
for ``ros2 lifecycle set /vtol/<node> configure`` and then ``activate``.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    vehicle = LaunchConfiguration('vehicle_file')
    scenario = LaunchConfiguration('scenario_file')
    params = LaunchConfiguration('params_dir')
    mode = LaunchConfiguration('mode')
    namespace = LaunchConfiguration('namespace')
    autostart = LaunchConfiguration('autostart')
    common = {'use_sim_time': True, 'vehicle_file': vehicle, 'autostart': autostart}

    def node(package: str, executable: str, params_file: str, extra: dict) -> Node:
        return Node(
            package=package,
            executable=executable,
            name=executable,
            namespace=namespace,
            output='screen',
            parameters=[PathJoinSubstitution([params, params_file]), common | extra],
        )

    return LaunchDescription(
        [
            DeclareLaunchArgument('vehicle_file', description='vehicle YAML file'),
            DeclareLaunchArgument('scenario_file', default_value='', description='scenario YAML file'),
            DeclareLaunchArgument('params_dir', description='directory of sim.yaml, controller.yaml, allocator.yaml'),
            DeclareLaunchArgument('mode', default_value='fa', description='fa or vt'),
            DeclareLaunchArgument('namespace', default_value='vtol'),
            DeclareLaunchArgument(
                'autostart', default_value='true', description='configure and activate the managed nodes at start'
            ),
            node('modular_vtol_sim', 'sim_node', 'sim.yaml', {'scenario_file': scenario}),
            node('modular_vtol_allocator', 'controller_node', 'controller.yaml', {'mode': mode}),
            node('modular_vtol_allocator', 'allocator_node', 'allocator.yaml', {'mode': mode}),
        ]
    )
