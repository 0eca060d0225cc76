"""The launch description of a system, for ``ros2 launch`` on a full ROS 2 install.

One generic launch file serves every system, ``launch/system.launch.py system:=NAME``;
``launch/<system>.launch.py`` are thin wrappers that fix ``system``. It starts the system's
experiment nodes (from the registry; ``nodes:=`` picks others, e.g. ``jiang2002_features``) and
a ``trial_recorder``, in an optional namespace, and ends when the plant has run its trials.

What each node gets is resolved here, before anything starts, as ``ilc_experiment`` resolves
it: the parameter file (default: the installed ``config/<system>.yaml``, else one generated from
the system's tables; any key form, bare node names included, applies in the namespace) and the
run's arguments (``n_trials``, ``mode``, ``law``) on top, every value checked against the
system's tables. A missing file, an unknown section, parameter or launch argument, or a bad
value stops the launch with one line naming it (and the closest known name). In a namespace
every node, the recorder included, uses its own clock topic ``/<ns>/clock``, so two systems run
side by side on one domain. ``launch`` and ``launch_ros`` are imported only when it is called
(no registry serves them to a pip install).
"""

#: The launch arguments: name -> (default, description). ``system`` only in the generic file.
ARGUMENTS = {
    'system': ('', 'The system to run (a name of the registry)'),
    'namespace': ('', 'Namespace of every node and topic, e.g. r1 (each namespace gets its own '
                  'clock topic /<ns>/clock); empty: none'),
    'params_file': ('', 'Parameter YAML for every node (any key form: /**/<node>, /<ns>/<node>, '
                    "a bare node name, a 'ros2 param dump'); empty: the system's installed "
                    'config, else one generated from its tables. A missing file is refused'),
    'n_trials': ('', 'Trials the plant runs, then the launch ends (0: until stopped); empty: the '
                 "parameter file's"),
    'bag_path': ('', 'Bag folder the recorder creates; empty: bags/<date>-<time>_<system>'),
    'mode': ('', 'lockstep (the plant waits for each command) or realtime (it steps on a wall '
             "timer); empty: the parameter file's"),
    'law': ('', 'Learning law of the controller where the system has one (kuc1991, arm: law = '
            'kuc | norm_optimal | pd_q; spacearm: controller = adaptive | computed_torque | '
            "ilc); empty: the parameter file's"),
    'nodes': ('', 'Nodes to start, comma-separated roles or executables (e.g. features, or '
              "plant,controller,features; 'all': every node of the system); empty: the "
              "experiment's nodes"),
    'record': ('true', 'Start a trial_recorder (true or false)'),
    'domain_id': ('', "ROS_DOMAIN_ID of the nodes (0..101); empty: the environment's"),
}

#: The controller parameter ``law`` sets, by preference.
LAW_PARAMS = ('law', 'controller')


class LaunchError(Exception):
    """A launch argument or parameter file the launch refuses (one line)."""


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


def law_param(system):
    """Return the controller parameter the ``law`` argument sets (None: the system has none)."""
    table = {s.name for s in system.node('controller').table}
    return next((name for name in LAW_PARAMS if name in table), None)


def _chosen_nodes(system, text):
    """Return the NodeSpecs ``nodes:=`` names (roles or executables; '' the experiment's)."""
    if not text.strip():
        return list(system.experiment_nodes)
    if text.strip() == 'all':
        return list(system.nodes)
    from ilc_ros.cli.common import closest
    out = []
    for word in (w.strip() for w in text.split(',') if w.strip()):
        node = next((n for n in system.nodes if word in (n.role, n.executable)), None)
        if node is None:
            known = [n.role for n in system.nodes] + [n.executable for n in system.nodes]
            raise LaunchError(f'nodes:={text}: system {system.name} has no node {word!r} '
                              f'(closest known: {closest(word, known)!r})')
        if node not in out:
            out.append(node)
    return out


def _run_overrides(system, values):
    """Return ``{executable: {param: value}}`` of the run's arguments, checked."""
    from ilc_ros.core.errors import IlcConfigError
    plant = system.node('plant').executable
    controller = system.node('controller').executable
    out = {plant: {}, controller: {}}
    if values['n_trials']:
        try:
            out[plant]['n_trials'] = int(values['n_trials'])
        except ValueError:
            raise LaunchError(f"n_trials:={values['n_trials']}: not an integer") from None
    if values['mode']:
        out[plant]['mode'] = values['mode']
    if values['law']:
        name = law_param(system)
        if name is None:
            raise LaunchError(f"law:={values['law']}: system {system.name} has no learning "
                              'law to choose')
        out[controller][name] = values['law']
    try:
        system.settings({k: v for k, v in out.items() if v})
    except IlcConfigError as exc:
        raise LaunchError(str(exc)) from None
    return out


def resolve(system, values):
    """Return ``[(NodeSpec or None for the recorder, parameters, remappings)]`` of a launch.

    ``values`` holds every launch argument as text. Raises :class:`LaunchError` (one line)
    for a missing or unusable parameter file, an unknown name in it, a bad argument value.
    """
    import os

    from ilc_ros.cli.common import node_params, read_params_file, UsageError
    namespace = values['namespace'].strip('/')
    path = values['params_file'] or _params_file(system)
    if not os.path.isfile(path):
        raise LaunchError(f'params_file:={path}: no such file')
    try:
        from_file = node_params(system, read_params_file(path), namespace, path)
    except UsageError as exc:
        raise LaunchError(str(exc)) from None
    chosen = _chosen_nodes(system, values['nodes'])
    extra = _run_overrides(system, values)
    record = values['record'].strip().lower()
    if record not in ('true', 'false'):
        raise LaunchError(f"record:={values['record']}: expected true or false")
    if values['domain_id'] and not (values['domain_id'].isdigit()
                                    and 0 <= int(values['domain_id']) <= 101):
        raise LaunchError(f"domain_id:={values['domain_id']}: expected 0..101")
    remap = [('/clock', f'/{namespace}/clock')] if namespace else []
    plan = []
    if record == 'true':
        plan.append((None, dict(from_file['trial_recorder'], system=system.name,
                                bag_path=values['bag_path']), remap))
    for node in chosen:
        params = dict(from_file[node.executable], **extra.get(node.executable, {}))
        if node.role == 'plant':
            # Its samples' readers: the controller and the recorder, when they run.
            readers = (record == 'true') + any(n.role == 'controller' for n in chosen)
            params.update(exit_when_done=True, **({'min_subscribers': readers} if readers
                                                  else {}))
        plan.append((node, params, remap))
    return plan


def _known_arguments(fixed):
    return [name for name in ARGUMENTS if not (fixed and name == 'system')]


def _nodes(context, fixed=None, defaults=None):
    """Build the nodes once the launch arguments are known (an OpaqueFunction)."""
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch_ros.actions import Node

    from ilc_ros.cli.common import closest
    from ilc_ros.systems import get, names
    known = _known_arguments(fixed)
    given = dict(context.launch_configurations)
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise LaunchError(f'unknown launch argument {unknown[0]!r} (closest known: '
                          f'{closest(unknown[0], known)!r}); see --show-args')
    name = fixed or given.get('system', '')
    if name not in names():
        raise LaunchError(f'system:={name}: unknown system (closest known: '
                          f'{closest(name, names())!r})')
    system = get(name)
    defaults = dict({arg: ARGUMENTS[arg][0] for arg in known}, **(defaults or {}))
    values = {arg: given.get(arg, defaults[arg]) for arg in known}
    plan = resolve(system, values)
    env = {'ROS_DOMAIN_ID': values['domain_id']} if values['domain_id'] else None
    namespace = values['namespace'].strip('/')
    actions = []
    for node, params, remap in plan:
        executable = node.executable if node is not None else 'trial_recorder'
        action = Node(package='ilc_ros', executable=executable, name=executable,
                      namespace=namespace, output='screen', parameters=[params],
                      remappings=remap, additional_env=env)
        actions.append(action)
        if node is not None and node.role == 'plant':
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=action, on_exit=[EmitEvent(event=Shutdown(
                    reason=f'{executable} ran its trials'))])))
    return actions


def _checked(context, fixed, defaults):
    """Build the nodes; a refusal is one line (launch prints the exception's text)."""
    try:
        return _nodes(context, fixed, defaults)
    except LaunchError as exc:
        raise RuntimeError(f'ilc_ros launch refused: {exc}') from None


def system_launch_description(name=None, **defaults):
    """Return the LaunchDescription of system ``name`` (None: the ``system`` argument).

    Arguments (``ros2 launch ilc_ros system.launch.py --show-args``): see :data:`ARGUMENTS`;
    ``system`` only when ``name`` is None, ``law`` in a wrapper only when its system has one.
    ``defaults`` replace the arguments' defaults (``nodes='features'``).
    """
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from ilc_ros.systems import DEFAULT, get, names
    arguments = []
    for arg in _known_arguments(name):
        default, description = ARGUMENTS[arg]
        default = defaults.get(arg, default)
        kwargs = {}
        if arg == 'system':
            default, kwargs = DEFAULT, {'choices': list(names())}
        elif arg == 'law' and name is not None:
            param = law_param(get(name))
            if param is None:
                continue
            table = {s.name: s for s in get(name).node('controller').table}
            description = (f'Learning law (controller parameter {param}), one of '
                           f"{list(table[param].choices)}; empty: the parameter file's")
        elif arg == 'mode':
            kwargs = {'choices': ['', 'lockstep', 'realtime']}
        elif arg == 'record':
            kwargs = {'choices': ['true', 'false']}
        arguments.append(DeclareLaunchArgument(arg, default_value=default,
                                               description=description, **kwargs))
    return LaunchDescription([*arguments,
                              OpaqueFunction(function=lambda context: _checked(
                                  context, name, defaults))])
