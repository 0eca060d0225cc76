"""ilc_experiment: the main job. Runs the Kuc-Nam-Lee PUMA 560 experiment over ROS 2.

Starts ``plant_sim`` and ``ilc_controller`` as separate processes (they talk over DDS), records
every topic into a bag under ``bags/`` with an in-process ``trial_recorder``, shows a progress
bar with each iteration's rms errors, then analyses the bag: table, paper claims, figure.

    ilc_experiment [--params config/puma560_kuc.yaml] [--iterations 80] [--shift 1] ...
"""

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time

from ilc_ros import __version__

NODES = ('plant_sim', 'ilc_controller')


def find_params_file(name='puma560_kuc.yaml'):
    """``config/<name>`` in the working directory, else the installed share/ilc_ros copy."""
    local = os.path.join('config', name)
    if os.path.exists(local):
        return local
    share = os.path.join(sys.prefix, 'share', 'ilc_ros', 'config', name)
    if os.path.exists(share):
        return share
    raise FileNotFoundError(f'parameter file {name} not found in ./config or {share}')


def ros_value(v):
    """Format a value in ``-p name:=value`` syntax (YAML)."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(ros_value(x) for x in v) + ']'
    return str(v)


SCENARIOS = {
    'kuc': {'plant_sim': 'plant_sim', 'ilc_controller': 'ilc_controller'},
    'visual': {'plant_sim': 'visual_plant_sim', 'ilc_controller': 'visual_ilc_controller'},
}


def node_command(node, params_file, overrides, scenario='kuc'):
    """Build the argv of a node process (``node`` is the role: plant_sim or ilc_controller)."""
    cmd = [sys.executable, '-m', f'ilc_ros.nodes.{SCENARIOS[scenario][node]}', '--ros-args',
           '--params-file', params_file]
    for k, v in overrides.items():
        cmd += ['-p', f'{k}:={ros_value(v)}']
    return cmd


def choose_domain_id(requested=None):
    """Return ``requested``, else $ROS_DOMAIN_ID, else a random id in 1..101 (not 0)."""
    if requested is not None:
        return requested
    env_domain = os.environ.get('ROS_DOMAIN_ID')
    return int(env_domain) if env_domain else random.randint(1, 101)


def child_env(domain_id):
    """Environment for the node processes."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Progress:
    """tqdm bar over trials; the postfix shows the last iteration's rms errors."""

    def __init__(self, total, enabled=True):
        self.total = total
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit='trial', dynamic_ncols=True,
                            bar_format='{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]'
                            ' {postfix}')
        self.trials = 0
        self.aborted = 0
        self.last = None

    def on_status(self, values, level):
        if values is None:
            return
        self.trials += 1
        if level != 0:
            self.aborted += 1
        if self.bar is not None:
            self.bar.update(1)

    def on_metrics(self, values):
        self.last = values
        if self.bar is None:
            return
        if 'rms_e' in values:
            e = ' '.join(f'{x:.2e}' for x in values['rms_e'])
            de = ' '.join(f'{x:.2e}' for x in values['rms_de'])
            text = f'it {values["iteration"]}: rms e [{e}] rad, rms de [{de}] rad/s'
        else:
            text = (f'it {values["iteration"]}: image error after 1 s '
                    f'{values["rms_px_after"]:.3g} px, min |det J| {values["min_det"]:.2g}')
        self.bar.set_postfix_str(text + (f', {self.aborted} aborted' if self.aborted else ''))

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run_experiment(params_file, bag_path, plant_overrides, controller_overrides,
                   domain_id, progress=True, timeout_per_trial=60.0, log=print,
                   scenario='kuc'):
    """Run plant and controller processes, record the bag; returns (bag_path, run_status)."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray

    from ilc_ros.conversions import parse_values, status_level
    from ilc_ros.nodes.common import make_executor
    from ilc_ros.nodes.trial_recorder import TrialRecorderNode

    n_trials = int(plant_overrides.get('n_trials', 80))
    with open(params_file, encoding='utf-8') as f:
        params_text = f.read()
    custom = {
        'ilc_ros.version': __version__,
        'experiment.params_file': os.path.abspath(params_file),
        'experiment.params_yaml': params_text,
        'experiment.plant_overrides': json.dumps(plant_overrides),
        'experiment.controller_overrides': json.dumps(controller_overrides),
        'experiment.ros_domain_id': str(domain_id),
        'experiment.command': ' '.join(sys.argv),
    }
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    recorder = TrialRecorderNode(
        custom_data=custom, context=context,
        parameter_overrides=[Parameter('bag_path', value=bag_path)])
    bag_path = recorder.bag_path
    bar = Progress(n_trials, progress)

    def on_metrics(data):
        msg = deserialize_message(data, DiagnosticArray)
        for s in msg.status:
            if s.name == 'ilc_controller/iteration':
                bar.on_metrics(parse_values(s))

    recorder.on_metrics = on_metrics
    status_sub = recorder.create_subscription(
        DiagnosticArray, '/ilc/trial_status',
        lambda msg: [bar.on_status(parse_values(s), status_level(s)) for s in msg.status
                     if s.name == 'plant_sim/trial'],
        __import__('ilc_ros.qos', fromlist=['PER_TRIAL']).PER_TRIAL)
    executor = make_executor(context)
    executor.add_node(recorder)
    env = child_env(domain_id)
    procs = {}
    logs = {}
    run_status = None
    try:
        overrides = {'plant_sim': dict(plant_overrides, exit_when_done=True, min_subscribers=2),
                     'ilc_controller': controller_overrides}
        sample_topic, command_topic = {
            'kuc': ('/joint_states', '/joint_commands'),
            'visual': ('/tool_pose', '/servo_node/delta_twist_cmds')}[scenario]
        for node in ('ilc_controller', 'plant_sim'):
            logs[node] = open(os.path.join(bag_path, f'{node}.log'), 'w', encoding='utf-8')
            procs[node] = subprocess.Popen(
                node_command(node, params_file, overrides[node], scenario), env=env,
                stdout=logs[node], stderr=subprocess.STDOUT)
            if node == 'ilc_controller':
                # The recorder must have matched the controller's publishers before the first
                # sample, or the first commands (volatile) never reach the bag.
                t_wait = time.monotonic() + 60.0
                while time.monotonic() < t_wait and procs[node].poll() is None and (
                        recorder.count_publishers(command_topic) < 1
                        or recorder.count_publishers('/ilc/metrics') < 1):
                    executor.spin_once(timeout_sec=0.05)
        deadline = time.monotonic() + 60.0 + timeout_per_trial * max(n_trials, 1)
        last_progress = (time.monotonic(), -1)
        while True:
            executor.spin_once(timeout_sec=0.05)
            if recorder.run_status is not None:
                run_status = recorder.run_status
                break
            for node, p in procs.items():
                if p.poll() is not None and not (node == 'plant_sim' and p.returncode == 0):
                    raise RuntimeError(f'{node} exited with code {p.returncode}; see '
                                       f'{os.path.join(bag_path, node + ".log")}')
            now = time.monotonic()
            if bar.trials != last_progress[1]:
                last_progress = (now, bar.trials)
            elif now - last_progress[0] > timeout_per_trial:
                raise RuntimeError(f'no trial finished for {timeout_per_trial} s')
            if now > deadline:
                raise RuntimeError('the experiment took too long')
        # Drain: wait until every published sample and the last trial's metrics are in the bag.
        want = run_status.get('states_published', 0)
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
            counts = recorder.counts
            if counts.get(sample_topic, 0) >= want and \
                    counts.get(command_topic, 0) >= run_status.get('commands_received', 0) \
                    and recorder.n_iterations >= run_status.get('complete', 0) \
                    and recorder.settings_recorded:
                break
    finally:
        bar.close()
        for node, p in procs.items():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for node, p in procs.items():
            try:
                p.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for _ in range(10):
            executor.spin_once(timeout_sec=0.02)
        recorder.destroy_subscription(status_sub)
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        rclpy.try_shutdown(context=context)
        for f in logs.values():
            f.close()
    return bag_path, run_status


def main(argv=None):
    """Console script ``ilc_experiment``."""
    parser = argparse.ArgumentParser(prog='ilc_experiment', description=__doc__.split('\n')[0])
    parser.add_argument('--params', help='parameter YAML (default config/puma560_kuc.yaml)')
    parser.add_argument('--bag', help='bag folder to create (default bags/<time>_puma560_kuc)')
    parser.add_argument('--iterations', type=int, help='number of trials (default: the YAML)')
    parser.add_argument('--shift', type=int, help='update time shift in samples (0 or 1)')
    parser.add_argument('--payload-trial', type=int, help='first trial with the payload')
    parser.add_argument('--mode', choices=('lockstep', 'realtime'))
    parser.add_argument('--no-learning', action='store_true', help='PD feedback only')
    parser.add_argument('--domain-id', type=int,
                        help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else a random 1..101)')
    parser.add_argument('--no-figure', action='store_true')
    parser.add_argument('--no-progress', action='store_true')
    args = parser.parse_args(argv)

    from ilc_ros.analysis import format_claims, format_table, load_bag, paper_claims, plot
    from ilc_ros.core.errors import BagError
    from ilc_ros.nodes.trial_recorder import default_bag_path

    params_file = args.params or find_params_file()
    plant, ctrl = {}, {}
    import yaml
    with open(params_file, encoding='utf-8') as f:
        yaml_params = yaml.safe_load(f) or {}
    plant['n_trials'] = (args.iterations if args.iterations is not None else
                         yaml_params.get('plant_sim', {}).get('ros__parameters', {})
                         .get('n_trials', 80))
    if args.payload_trial is not None:
        plant['payload_first_trial'] = args.payload_trial
    if args.mode:
        plant['mode'] = args.mode
    if args.shift is not None:
        ctrl['shift'] = args.shift
    if args.no_learning:
        ctrl['learning_enabled'] = False
    bag = args.bag or default_bag_path('puma560_kuc')
    ctrl['memory_path'] = os.path.join(bag, 'memory.npz')
    domain = choose_domain_id(args.domain_id)
    print(f'ilc_experiment: {plant["n_trials"]} trials, parameters {params_file}, '
          f'ROS_DOMAIN_ID={domain}, bag {bag}', flush=True)
    try:
        bag, status = run_experiment(params_file, bag, plant, ctrl, domain,
                                     progress=not args.no_progress)
    except (RuntimeError, OSError, BagError) as exc:
        print(f'ilc_experiment: error: {exc}', file=sys.stderr)
        return 1
    print(f'run: {status}')
    analysis = load_bag(bag)
    table = format_table(analysis)
    with open(os.path.join(bag, 'table.txt'), 'w', encoding='utf-8') as f:
        f.write(table + '\n')
    print(table)
    claims = paper_claims(analysis)
    if claims:
        print(format_claims(claims))
    if not args.no_figure:
        print(f'figure: {plot(analysis, os.path.join(bag, "figure.png"))}')
    print(f'bag: {bag}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
