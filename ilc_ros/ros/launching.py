"""The launch description of a system, for ``ros2 launch`` on a full ROS 2 install.

``launch/<system>.launch.py`` calls :func:`system_launch_description`: the system's experiment
nodes (from the registry) and a ``trial_recorder``, each with the same parameter file (default:
the installed ``config/<system>.yaml``), in an optional namespace. ``launch`` and ``launch_ros``
are imported only when it is called (no registry serves them to a pip install).
"""


def system_launch_description(name):
    """Return the LaunchDescription of system ``name`` (params_file, bag_path, namespace)."""
    import os

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from ilc_ros.systems import get
    system = get(name)
    default_params = os.path.join(get_package_share_directory('ilc_ros'), 'config',
                                  system.config_file)
    params = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    nodes = [Node(package='ilc_ros', executable='trial_recorder', name='trial_recorder',
                  namespace=namespace, output='screen',
                  parameters=[params, {'bag_path': LaunchConfiguration('bag_path'),
                                       'system': name}])]
    for node in system.experiment_nodes:
        extra = {'min_subscribers': 2} if node.role == 'plant' else {}
        nodes.append(Node(package='ilc_ros', executable=node.executable, name=node.executable,
                          namespace=namespace, output='screen', parameters=[params, extra]))
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Parameter YAML for every node'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description=f"Bag folder ('' = bags/<date>_{name})"),
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of every node (and topic)'),
        *nodes,
    ])
