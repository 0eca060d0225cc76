"""The launch description of a system, for ``ros2 launch`` on a full ROS 2 install.

One generic launch file serves every system, ``launch/system.launch.py system:=NAME``;
``launch/<system>.launch.py`` are thin wrappers that fix ``system``. It starts the system's
experiment nodes (from the registry) and a ``trial_recorder``, each with the same parameter file
(default: the installed ``config/<system>.yaml``, else one generated from the system's tables),
in an optional namespace. ``launch`` and ``launch_ros`` are imported only when it is called (no
registry serves them to a pip install).
"""


def _params_file(system):
    """Return the installed parameter file of ``system``, or one generated from its tables."""
    import os
    import tempfile

    from ament_index_python.packages import get_package_share_directory
    path = os.path.join(get_package_share_directory('ilc_ros'), 'config', system.config_file)
    if os.path.exists(path):
        return path
    path = os.path.join(tempfile.mkdtemp(prefix=f'ilc_ros-{system.name}-'), system.config_file)
    with open(path, 'w', encoding='utf-8') as f:
        f.write(system.config_text())
    return path


def _nodes(context, fixed=None):
    """Build the nodes once the launch arguments are known (an OpaqueFunction)."""
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from ilc_ros.systems import get
    name = fixed or LaunchConfiguration('system').perform(context)
    system = get(name)
    params = LaunchConfiguration('params_file').perform(context) or _params_file(system)
    namespace = LaunchConfiguration('namespace')
    nodes = [Node(package='ilc_ros', executable='trial_recorder', name='trial_recorder',
                  namespace=namespace, output='screen',
                  parameters=[params, {'bag_path': LaunchConfiguration('bag_path'),
                                       'system': name}])]
    for node in system.experiment_nodes:
        extra = {'min_subscribers': 2} if node.role == 'plant' else {}
        nodes.append(Node(package='ilc_ros', executable=node.executable, name=node.executable,
                          namespace=namespace, output='screen', parameters=[params, extra]))
    return nodes


def system_launch_description(name=None):
    """Return the LaunchDescription of system ``name`` (None: the ``system`` argument).

    Arguments: ``system`` (when ``name`` is None), ``params_file``, ``bag_path``,
    ``namespace``.
    """
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from ilc_ros.systems import DEFAULT, names
    arguments = []
    if name is None:
        arguments.append(DeclareLaunchArgument(
            'system', default_value=DEFAULT, choices=list(names()),
            description='The system to run (a name of the registry)'))
    arguments += [
        DeclareLaunchArgument('params_file', default_value='',
                              description="Parameter YAML for every node ('' = the system's "
                              'installed config, or one generated from its tables)'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description="Bag folder ('' = bags/<date>_<system>)"),
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of every node (and topic)'),
    ]
    return LaunchDescription([*arguments,
                              OpaqueFunction(function=lambda context: _nodes(context, name))])
