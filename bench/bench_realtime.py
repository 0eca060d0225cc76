"""Realtime mode: plant_sim steps on a 1 kHz wall timer for 60 s with ilc_controller.

    python bench/bench_realtime.py [--seconds 60] [--rate 1000]

Runs plant_sim in-process (so its tick times can be read) with mode realtime, dt = 1/rate, and
ilc_controller as a separate process. Prints the tick-interval jitter (|interval - dt|, p50 and
p99 and the max), and the late and missing commands the plant counted, per trial and in total.
Baselines in the same run: an empty rclpy timer at the same rate in the same executor kind, and
a plain Python sleep-and-spin loop without ROS (what the machine's scheduling allows).
"""

import argparse
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def bare_timer_jitter(context, rate, seconds):
    """Jitter of an empty timer at ``rate`` Hz (s)."""
    import rclpy
    from ilc_ros.ros.node import make_executor, steady_timer
    node = rclpy.create_node('bench_timer', context=context)
    ticks = []
    steady_timer(node, 1.0 / rate, lambda: ticks.append(time.monotonic()))
    ex = make_executor(context)
    ex.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    ex.shutdown()
    node.destroy_node()
    return np.abs(np.diff(ticks) - 1.0 / rate)


def sleep_loop_jitter(rate, seconds, spin=2e-4):
    """Jitter of a plain Python loop (no ROS): sleep until ``spin`` s before each tick, then spin.

    What the machine's scheduling alone allows a Python process (s).
    """
    dt = 1.0 / rate
    ticks = []
    t_next = time.monotonic() + dt
    end = t_next + seconds
    while t_next < end:
        rest = t_next - time.monotonic() - spin
        if rest > 0:
            time.sleep(rest)
        while time.monotonic() < t_next:
            pass
        ticks.append(time.monotonic())
        t_next += dt
    return np.abs(np.diff(ticks) - dt)


def main():
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one of $ILC_TEST_DOMAINS, '
                        'locked against test runs; test/domain_ids.py)')
    args = parser.parse_args()
    if args.domain_id is None:
        sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(
            __file__))), 'test'))
        from domain_ids import process_domain_id
        args.domain_id = process_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # loopback only
    import rclpy
    from rclpy.parameter import Parameter
    from ilc_ros.ros.node import make_executor
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

    dt = 1.0 / args.rate
    t_f = 6.0
    n_trials = max(1, int(round(args.seconds / t_f)))
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    base = bare_timer_jitter(context, args.rate, min(10.0, args.seconds))
    floor = sleep_loop_jitter(args.rate, min(10.0, args.seconds))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ctrl = subprocess.Popen(
        [sys.executable, '-m', 'ilc_ros.systems.kuc1991.nodes.controller', '--ros-args',
         '--params-file',
         os.path.join(root, 'config', 'kuc1991.yaml')],
        env=dict(os.environ, PYTHONPATH=root), stdout=subprocess.DEVNULL,
        stderr=open(os.environ.get('BENCH_CONTROLLER_LOG', os.devnull), 'w'))
    plant = Kuc1991PlantNode(context=context, parameter_overrides=[
        Parameter('mode', value='realtime'), Parameter('dt', value=dt),
        Parameter('t_f', value=t_f), Parameter('n_trials', value=n_trials),
        Parameter('exit_when_done', value=True), Parameter('payload_first_trial', value=0)])
    statuses = []
    orig_end = plant._end_trial

    def end_trial(reason=None):
        statuses.append(dict(plant.stats, reason=reason))
        orig_end(reason)
    plant._end_trial = end_trial
    ex = make_executor(context)
    ex.add_node(plant)
    try:
        end = time.monotonic() + args.seconds + 60
        while not plant.done and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        ctrl.terminate()
        try:
            ctrl.wait(timeout=10)
        except subprocess.TimeoutExpired:
            ctrl.kill()
        ex.shutdown()
        intervals = plant.tick_intervals()
        plant.destroy_node()
        rclpy.try_shutdown(context=context)
    jitter = np.abs(intervals - dt)
    samples = n_trials * int(round(t_f / dt) + 1)
    late = sum(s['late_commands'] for s in statuses)
    missing = sum(s['missing_commands'] for s in statuses)
    print(f'realtime plant at {args.rate:.0f} Hz, {n_trials} trials of {t_f} s '
          f'({len(intervals) + 1} ticks, {samples} samples expected)')
    print(f'tick jitter |interval - dt|: p50 {1e6 * np.percentile(jitter, 50):.0f} us, '
          f'p99 {1e6 * np.percentile(jitter, 99):.0f} us, max {1e6 * jitter.max():.0f} us; '
          f'mean rate {1.0 / intervals.mean():.0f} Hz')
    print(f'baseline empty timer: p50 {1e6 * np.percentile(base, 50):.0f} us, '
          f'p99 {1e6 * np.percentile(base, 99):.0f} us')
    print(f'baseline plain Python sleep-and-spin loop (no ROS): p50 '
          f'{1e6 * np.percentile(floor, 50):.0f} us, p99 {1e6 * np.percentile(floor, 99):.0f} us '
          '(the scheduling floor of this machine)')
    print(f'commands: late {late}, missing {missing} of {samples} '
          f'({100.0 * missing / samples:.1f}% missing); per trial missing '
          f'{[s["missing_commands"] for s in statuses]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
