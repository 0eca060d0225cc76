"""ilc_experiment: run a system's learning experiment over ROS 2, recorded, with a figure.

    ilc_experiment [SYSTEM] [options]        (SYSTEM: kuc1991 when none is given)

The system's plant and controller run as separate processes that talk over DDS (on their own
``ROS_DOMAIN_ID``, discovery kept on loopback); an in-process ``trial_recorder`` writes every
topic of the system into a bag under ``bags/``; a progress bar shows each iteration's figures.
Then the bag is analysed: the per-iteration table, the paper's claims as measured, a CSV and
the figure, beside the bag.

Exit codes: 0 every trial completed; 1 some trial did not complete (aborted by the plant,
stopped by the controller, not learned from) or the plant stopped the run, while at least one
completed (the last lines give the count and each reason); 2 a user's mistake, or a run in
which no trial completed (one line naming it); 130 interrupted.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

from ilc_ros import systems
from ilc_ros.cli.common import (choose_domain_id, find_params_file, main_wrapper, node_params,
                                output_options, params_yaml, parse_set, Progress,
                                read_params_file, ros_environment, ros_options, run_options,
                                set_by_executable, split_system, table_params, UsageError)
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.systems.base import load


def ros_value(v):
    """Format a value in ``-p name:=value`` syntax (JSON is valid YAML)."""
    if isinstance(v, tuple):
        v = list(v)
    return json.dumps(v)


def node_command(node, params_file, overrides, namespace=None):
    """Build the argv of a node process from its :class:`NodeSpec`."""
    module = node.entry.partition(':')[0]
    cmd = [sys.executable, '-m', module, '--ros-args', '--params-file', params_file]
    for k, v in overrides.items():
        cmd += ['-p', f'{k}:={ros_value(v)}']
    if namespace:
        ns = namespace.strip('/')
        # /clock is absolute (rclpy's time source listens there): each namespaced run gets its
        # own, or two sim-time runs on one graph would share one clock.
        cmd += ['-r', f'__ns:=/{ns}', '-r', f'/clock:=/{ns}/clock']
    return cmd


def _merge(*dicts):
    out = {}
    for d in dicts:
        for who, values in (d or {}).items():
            out.setdefault(who, {}).update(values)
    return out


def _by_executable(system, overrides):
    return set_by_executable(system, overrides)


def check_settings(system, file_params, overrides):
    """Validate the parameter file and the overrides against the tables; return the settings.

    ``file_params`` is :func:`~ilc_ros.cli.common.node_params`'s (rclpy's own parameters are
    passed to the nodes, not checked here).
    """
    known = {n.executable for n in system.nodes}
    from_file = {exe: table_params(values) for exe, values in file_params.items()
                 if exe in known}
    overrides = set_by_executable(system, overrides)
    try:
        settings = system.settings(_merge(from_file, overrides))
        if system.validate:
            load(system.validate)(settings)
    except IlcConfigError as exc:
        raise UsageError(str(exc)) from None
    for node in system.experiment_nodes:
        reason = node_cross_check(system, node, settings[node.executable])
        if reason:
            raise UsageError(f'{node.executable}: {reason}')
    return settings


def node_cross_check(system, node, values):
    """Return why a node would refuse ``values`` at start-up by its own check, or None.

    The check across rows a node class adds to its table (``cross_check``: the plant's time
    slots, a controller's gains and law), run here before anything starts, so a bad ``--set``
    leaves no bag behind. A class whose check needs its running state is left to the node.
    """
    import importlib
    module = importlib.import_module(node.entry.split(':')[0])
    classes = [c for c in vars(module).values() if isinstance(c, type)
               and getattr(c, 'SYSTEM', None) is system and getattr(c, 'ROLE', None) == node.role
               and callable(getattr(c, 'cross_check', None))]
    for cls in classes:
        try:
            reason = cls.cross_check(cls.__new__(cls), dict(values))
        except IlcConfigError as exc:
            reason = str(exc)
        except Exception:  # noqa: B902 -- a check that needs the node's state: the node runs it
            reason = None
        if reason:
            return reason
    return None


def _refuse_a_shared_graph(recorder, executables, namespace, domain_id):
    """Raise UsageError if another run's nodes of our names share this domain and namespace.

    Two experiments in one domain and namespace answer each other's samples and record each
    other's topics; the trials of both are then worthless. Discovery names a node that was
    there before this run within about 2 s on loopback, so the run checks every 0.5 s over its
    first 6 s.
    """
    ns = '/' + (namespace or '').strip('/')
    names = [n for n, node_ns in recorder.get_node_names_and_namespaces() if node_ns == ns]
    twice = sorted({exe for exe in [*executables, recorder.get_name()] if names.count(exe) > 1})
    if twice:
        raise UsageError(f'another run uses ROS_DOMAIN_ID {domain_id} in namespace {ns}: '
                         f'{", ".join(twice)} run twice there; pick a free --domain-id or '
                         'another --namespace')


def run_experiment(system, params_file, bag_path, overrides, domain_id, progress=True,
                   namespace=None, timeout_per_trial=60.0, custom_data=None, roles=None):
    """Run the system's nodes as processes and record the bag.

    Parameters
    ----------
    system : SystemSpec or str
        The system (or its registry name).
    params_file : str
        The parameter YAML (any key form: ``/**/node``, bare names, a ``ros2 param dump``'s
        ``/ns/node``). It is resolved for the namespace first (UsageError naming an unknown
        section or parameter, before anything starts); each node is given exactly its
        resolved values (``parameters.yaml`` in the bag, keyed by the node's full name).
    bag_path : str
        Bag folder to create.
    overrides : dict
        ``{role or executable: {param: value}}``, passed as ``-p`` to the nodes.
    domain_id : int
        ROS_DOMAIN_ID of the run.
    progress : bool
        Show a progress bar.
    namespace : str, optional
        Namespace of every node and of the recorder.
    timeout_per_trial : float, optional
        Wall seconds without a finished trial after which the run is given up.
    custom_data : dict, optional
        Extra ``custom_data`` entries for the bag's metadata.
    roles : sequence of str, optional
        Start only the nodes of these roles (default: every experiment node). Without the
        plant the controller frames the trials itself (a robot that knows nothing of trials);
        its ``n_trials`` counts them.

    Returns
    -------
    (str, dict)
        The bag folder and the plant's run status values (with ``message`` and ``level``).
    """
    import rclpy
    from rclpy.parameter import Parameter

    from ilc_ros.ros.node import make_executor
    from ilc_ros.ros.recorder import TrialRecorderNode

    if isinstance(system, str):
        system = systems.get(system)
    per_exe = _by_executable(system, overrides)
    plant_exe = system.node('plant').executable
    nodes = [n for n in system.experiment_nodes if roles is None or n.role in roles]
    counter = plant_exe if any(n.role == 'plant' for n in nodes) and (
        roles is None) else system.node('controller').executable
    resolved = node_params(system, read_params_file(params_file), namespace, params_file)
    n_trials = int(per_exe.get(counter, {}).get('n_trials', 0))
    with open(params_file, encoding='utf-8') as f:
        params_text = f.read()
    effective = params_yaml({n.executable: resolved[n.executable] for n in nodes}, namespace)
    custom = {
        'experiment.params_file': os.path.abspath(params_file),
        'experiment.params_yaml': params_text,
        'experiment.params_resolved': effective,
        'experiment.overrides': json.dumps(per_exe),
        'experiment.ros_domain_id': str(domain_id),
        'experiment.command': ' '.join(sys.argv),
        **(custom_data or {}),
    }
    env = ros_environment(domain_id)
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        os.environ[key] = env[key]
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    recorder = None
    executor = None
    procs, logs = {}, {}
    bar = Progress(n_trials, load(system.cli).progress_text, progress)
    try:
        remap = ['--ros-args', '-r', f'/clock:=/{namespace.strip("/")}/clock'] \
            if namespace else None
        chunk = {k: v for k, v in resolved['trial_recorder'].items() if k == 'chunk_size'}
        recorder = TrialRecorderNode(
            custom_data=custom, context=context, namespace=namespace or '', cli_args=remap,
            parameter_overrides=[Parameter('bag_path', value=bag_path),
                                 Parameter('system', value=system.name)] + [
                Parameter(k, value=v) for k, v in chunk.items()])
        bag_path = recorder.bag_path
        params_file = os.path.join(bag_path, 'parameters.yaml')
        with open(params_file, 'w', encoding='utf-8') as f:
            f.write(effective)
        recorder.on_metrics = bar.on_metrics
        recorder.on_status = bar.on_status
        executor = make_executor(context)
        executor.add_node(recorder)
        if roles is None:
            per_exe[plant_exe] = dict(per_exe.get(plant_exe, {}), exit_when_done=True,
                                      min_subscribers=2)
        command_topic = system.command_topic
        for node in nodes:
            logs[node.executable] = open(os.path.join(bag_path, f'{node.executable}.log'), 'w',
                                         encoding='utf-8')
            procs[node.executable] = subprocess.Popen(
                node_command(node, params_file, per_exe.get(node.executable, {}), namespace),
                env=env, stdout=logs[node.executable], stderr=subprocess.STDOUT)
            if node.role == 'controller':
                # The recorder must have matched the controller's publishers (DDS-level, not
                # only seen them in the graph) before the first sample, or the first commands
                # (volatile) and figures never reach the bag.
                # A controller that frames its own trials records the grid states as well.
                watched = [command_topic, 'ilc/metrics'] + (
                    [system.grid_topic] if roles is not None and system.grid_topic else [])
                t_wait = time.monotonic() + 60.0
                while time.monotonic() < t_wait and procs[node.executable].poll() is None and (
                        any(recorder.matched(t) < 1 for t in watched)):
                    executor.spin_once(timeout_sec=0.05)
        ours = [n.executable for n in nodes]
        graph_checks = [time.monotonic() + 0.5 * k for k in range(12)]
        deadline = time.monotonic() + 60.0 + timeout_per_trial * max(n_trials, 1)
        last_progress = (time.monotonic(), -1)
        exited_at = None
        while recorder.run_status is None:
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if graph_checks and now >= graph_checks[0]:
                graph_checks = [t for t in graph_checks if t > now]
                _refuse_a_shared_graph(recorder, ours, namespace, domain_id)
            dead = {exe: p.returncode for exe, p in procs.items() if p.poll() is not None}
            if dead and exited_at is None:
                exited_at = now           # let its last messages (the run status) arrive
            if dead and now - exited_at > 2.0:
                exe, code = next(iter(dead.items()))
                raise UsageError(f'{exe} exited with code {code}: '
                                 f'{_last_line(os.path.join(bag_path, exe + ".log"))}')
            if bar.trials != last_progress[1]:
                last_progress = (now, bar.trials)
            elif now - last_progress[0] > timeout_per_trial:
                raise UsageError(f'no trial finished for {timeout_per_trial} s; see the logs in '
                                 f'{bag_path}')
            if now > deadline:
                raise UsageError('the experiment took too long')
        run_status = dict(recorder.run_status, level=recorder.run_level)
        # Drain: wait until every published sample and the last trial's figures are in the bag.
        want_states = run_status.get('states_published', 0)
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
            counts = recorder.counts
            if counts.get(system.sample_topic, 0) >= want_states and \
                    counts.get(command_topic, 0) >= run_status.get('commands_received', 0) \
                    and recorder.n_iterations >= run_status.get('complete', 0) \
                    and recorder.settings_recorded:
                break
        if not recorder.settings_recorded:
            recorder.get_logger().warning(
                'the settings of ' + ', '.join(sorted(recorder.settings_missing)) + ' could not '
                'be read back; the bag has what they were started with '
                '(experiment.params_resolved)')
    finally:
        bar.close()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if executor is not None:
            for _ in range(10):
                executor.spin_once(timeout_sec=0.02)
        if recorder is not None:
            recorder.close()
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.destroy_node()
        rclpy.try_shutdown(context=context)
        for f in logs.values():
            f.close()
    return bag_path, run_status


def not_completed(system, bag, run_status=None):
    """Return ``(trials, [(trial, reason)])``: the trials of a run and those that did not complete.

    A trial completed when the plant reported it complete, the controller did not stop it and
    learned from it (published its figures); the reasons are the plant's abort messages and the
    controller's stop reports. Trials the plant counted (``run_status``) that left nothing in
    the bag (aborted before their first sample) are counted too, with the number ``None``.
    """
    from ilc_ros.bag.trials import load_trials
    try:
        trials = load_trials(bag, allow_truncated=True,
                             sample_topic=system.sample_topics).trials
    except IlcError as exc:
        trials, missing = [], [(None, f'the bag is unusable: {exc}')]
    else:
        missing = [(t.index, t.reason or 'not learned from by the controller')
                   for t in trials if t.reason or t.figures is None]
    ran = int((run_status or {}).get('trials') or 0)
    missing += [(None, 'a trial the plant ran left no sample in the bag (aborted before it)')
                ] * max(0, ran - len(trials))
    return max(ran, len(trials)), missing


def outcome_lines(system, bag, run_status):
    """Return ``(exit code, last lines)``: the count and the reasons of the incomplete trials."""
    n, missing = not_completed(system, bag, run_status)
    stopped = run_status.get('level') not in (None, 0) and str(
        run_status.get('message', '')).startswith('stopped')
    if not missing and not stopped:
        return 0, [f'ilc_experiment: all {n} trials completed']
    lines = [f'ilc_experiment: {len(missing)} of {n} trials did not complete' +
             (f'; the plant {run_status.get("message")}' if stopped else '') + ':']
    for index, reason in missing[:20]:
        lines.append(f'  trial {index}: {reason}' if index is not None else f'  {reason}')
    if len(missing) > 20:
        lines.append(f'  ... and {len(missing) - 20} more (table.txt in the bag)')
    return 1, lines


def _last_line(path):
    try:
        with open(path, encoding='utf-8', errors='replace') as f:
            lines = [ln.strip() for ln in f if ln.strip()]
    except OSError:
        return '(no log)'
    return lines[-1] if lines else '(empty log)'


def build_parser(system):
    """Return the argument parser of ``ilc_experiment`` for one system."""
    names = ', '.join(systems.names())
    parser = argparse.ArgumentParser(
        prog='ilc_experiment', usage='ilc_experiment [SYSTEM] [options]',
        description=f'{__doc__.splitlines()[0].split(": ", 1)[1]} Systems: {names} (default '
        f'{systems.DEFAULT}). This help shows the options of {system.name}: {system.title}.',
        parents=[run_options(), output_options(), ros_options()])
    load(system.cli).add_arguments(parser.add_argument_group(f'{system.name} options'))
    return parser


def overrides_from(system, args, file_params):
    """``{role: {param: value}}`` from the options (shared, the system's, ``--set``)."""
    plant_exe = system.node('plant').executable
    table = {s.name: s.default for s in system.node('plant').table}
    n_trials = args.iterations if args.iterations is not None else \
        file_params.get(plant_exe, {}).get('n_trials', table['n_trials'])
    if args.iterations is not None and args.iterations < 1:
        raise UsageError(f'--iterations must be >= 1; got {args.iterations}')
    shared = {'plant': {'n_trials': n_trials}, 'controller': {}}
    if args.mode:
        shared['plant']['mode'] = args.mode
    if args.no_learning:
        shared['controller']['learning_enabled'] = False
    return _merge(shared, load(system.cli).overrides(args), parse_set(args.set))


def _main(argv):
    name, rest = split_system(argv)
    system = systems.get(name)
    args = build_parser(system).parse_args(rest)
    from ilc_ros.ros.recorder import default_bag_path

    params_file = args.params or find_params_file(system.config_file, system)
    file_params = node_params(system, read_params_file(params_file), args.namespace,
                              params_file)
    overrides = overrides_from(system, args, file_params)
    bag = args.bag or default_bag_path(system.name)
    if os.path.exists(bag) and (not os.path.isdir(bag) or os.listdir(bag)):
        raise UsageError(f'bag folder {bag} exists and is not empty')
    if any(s.name == 'memory_path' for s in system.node('controller').table):
        overrides.setdefault('controller', {})['memory_path'] = os.path.join(bag, 'memory.npz')
    settings = check_settings(system, file_params, overrides)
    cli = load(system.cli)
    roles = cli.roles(args) if hasattr(cli, 'roles') else None
    counter = system.node('plant' if roles is None else 'controller').executable
    n = settings[counter]['n_trials']
    domain = choose_domain_id(args.domain_id)
    print(f'ilc_experiment: {system.name}, {n} trials, parameters {params_file}, '
          f'ROS_DOMAIN_ID={domain}, bag {bag}', flush=True)
    bag, status = run_experiment(system, params_file, bag, overrides, domain,
                                 progress=not args.no_progress, namespace=args.namespace,
                                 roles=roles)
    print(f'run: {status.get("message")} ({status.get("complete", 0)} complete, '
          f'{status.get("aborted", 0)} aborted of {status.get("trials", 0)} trials)')
    from ilc_ros.cli.analyze import analyse
    code, lines = outcome_lines(system, bag, status)
    try:
        analyse(system, bag, figure=not args.no_figure)
    except IlcError:
        print('\n'.join(lines[1:]), flush=True)   # the reasons, then the one-line error
        raise
    print(f'bag: {bag}')
    print('\n'.join(lines))
    return code


def main(argv=None):
    """Console script ``ilc_experiment``."""
    return main_wrapper('ilc_experiment', _main, argv)


if __name__ == '__main__':
    raise SystemExit(main())
