"""Realtime mode: plant_sim steps on a 1 kHz wall timer for 60 s with ilc_controller.

    python bench/bench_realtime.py [--seconds 60] [--rate 1000] [--cpus 0:1]
                                   [--timer] [--no-prestep] [--no-armed-start] [--no-gc-freeze]
                                   [--rt-priority N] [--no-dds-profile]

Runs plant_sim in-process (so its tick times can be read) with mode realtime, dt = 1/rate, and
ilc_controller as a separate process. Prints the tick-interval jitter (|interval - dt|, p50 and
p99 and the max), and the late and missing commands the plant counted, per trial and in total,
and the two ratios the issue's targets are about (``ratio p99 jitter / empty timer p99`` and
``stale ticks``: the ticks without a fresh command). Baselines in the same run: an empty rclpy
timer at the same rate in the same executor kind, and a plain Python sleep-and-spin loop without
ROS (what the machine's scheduling allows). Where the time goes, in the plant's process: the
garbage collector's pauses (``gc.callbacks``), the collections per tick (a measure of the
allocation per tick), and where in the trials the stale ticks fall.

The levers, each switchable for a measurement of its effect: ``--timer`` (the plant's tick on an
rclpy timer instead of the spin loop's deadline, :class:`ilc_ros.ros.node.SteadyTicker`),
``--no-prestep`` (step the physics at the tick instead of when the command arrives),
``--no-armed-start`` (a trial's ticks start with its first sample, not when the controller has
answered it: ``TrialPlantNode.ARMED_START``),
``--no-gc-freeze`` (both processes; ``ILC_ROS_GC_FREEZE=0``), ``--cpus P:C`` (pin the plant
to CPUs P and the controller to C; ``ILC_ROS_CPUS``), ``--rt-priority N`` (both processes
under SCHED_FIFO; ``ILC_ROS_RT_PRIORITY``), ``--executor``, ``--no-dds-profile`` (both
processes without the shipped Fast DDS profiles that the node executables apply,
:mod:`ilc_ros.ros.dds`, ``ILC_ROS_DDS_PROFILE=none``: at 1 kHz the 672 KB reference then makes
the shared-memory transport drop the trial verdict sent just before it, repaired at the next
heartbeat 3 s later).
"""

import argparse
import gc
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
    parser.add_argument('--baseline-seconds', type=float, default=10.0,
                        help='duration of each baseline (at most --seconds)')
    parser.add_argument('--timer', action='store_true',
                        help="tick on an rclpy timer (the plant's spin loop not driving it)")
    parser.add_argument('--no-prestep', action='store_true',
                        help='step the physics at the tick, not when the command arrives')
    parser.add_argument('--no-armed-start', action='store_true',
                        help="start a trial's ticks with its first sample, not its first command")
    parser.add_argument('--no-gc-freeze', action='store_true',
                        help='no gc.freeze() in either process')
    parser.add_argument('--cpus', default='',
                        help='PLANT:CONTROLLER CPU lists to pin the processes to, e.g. 0:1')
    parser.add_argument('--rt-priority', type=int, default=0,
                        help='SCHED_FIFO priority of both processes (0: normal scheduling; '
                        'needs root or CAP_SYS_NICE; ILC_ROS_RT_PRIORITY)')
    parser.add_argument('--executor', choices=('events', 'single'), default=None,
                        help='executor kind of both processes (default: $ILC_ROS_EXECUTOR)')
    parser.add_argument('--no-dds-profile', action='store_true',
                        help='both processes on Fast DDS defaults, not the shipped profiles '
                        '(ILC_ROS_DDS_PROFILE=none)')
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
    if args.no_gc_freeze:
        os.environ['ILC_ROS_GC_FREEZE'] = '0'
    if args.executor:
        os.environ['ILC_ROS_EXECUTOR'] = args.executor
    plant_cpus, _, ctrl_cpus = args.cpus.partition(':')
    from ilc_ros.ros.dds import ENV_OFF, use_shipped_profile
    if args.no_dds_profile:
        os.environ[ENV_OFF] = 'none'     # the controller's process applies none either
    profile = use_shipped_profile(large_messages=True)     # the plant's, as kuc1991_plant
    import rclpy
    from rclpy.parameter import Parameter
    from ilc_ros.ros.node import (freeze_gc, make_executor, own_gc, set_cpu_affinity,
                                  set_realtime_priority, spin_until_done)
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

    dt = 1.0 / args.rate
    t_f = 6.0
    n_trials = max(1, int(round(args.seconds / t_f)))
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    set_cpu_affinity(plant_cpus)   # the baselines too
    set_realtime_priority(args.rt_priority)
    own_gc()                       # the plant's process, as run() makes a node's executable
    base_seconds = min(args.baseline_seconds, args.seconds)
    base = bare_timer_jitter(context, args.rate, base_seconds)
    floor = sleep_loop_jitter(args.rate, base_seconds)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ctrl = subprocess.Popen(
        [sys.executable, '-m', 'ilc_ros.systems.kuc1991.nodes.controller', '--ros-args',
         '--params-file',
         os.path.join(root, 'config', 'kuc1991.yaml')],
        env=dict(os.environ, PYTHONPATH=root, ILC_ROS_CPUS=ctrl_cpus,
                 ILC_ROS_RT_PRIORITY=str(args.rt_priority)), stdout=subprocess.DEVNULL,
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
    if args.no_prestep:
        plant.PRESTEP = False
    if args.no_armed_start:
        plant.ARMED_START = False
    stale_at = []                  # (trial, sample index) of each tick without a fresh command
    orig_tick = plant._tick

    def tick():
        k, missing = plant.k, plant.stats.get('missing_commands', 0)
        orig_tick()
        if plant.stats.get('missing_commands', 0) > missing:
            stale_at.append((plant.trial, k))
    plant._tick = tick
    waits = []                     # command arrival - publication of the latest sample (s)
    orig_command = plant._on_raw_command

    def on_command(data):
        if plant._t_published is not None:
            waits.append(time.monotonic() - plant._t_published)
        orig_command(data)
    for sub in plant.subscriptions:
        if sub.callback == plant._on_raw_command:
            sub.callback = on_command
    pauses = {0: [], 1: [], 2: []}
    gc_start = []

    def on_gc(phase, info):
        if phase == 'start':
            gc_start.append(time.perf_counter())
        elif gc_start:
            pauses[info['generation']].append(time.perf_counter() - gc_start.pop())
    ex = make_executor(context)
    ex.add_node(plant)
    freeze_gc()                    # as run() does after constructing a node
    gc.callbacks.append(on_gc)
    try:
        end = time.monotonic() + args.seconds + 60
        if args.timer:
            while not plant.done and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
        else:
            spin_until_done(plant, ex, stop=lambda: time.monotonic() > end)
    finally:
        gc.callbacks.remove(on_gc)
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
    if waits:
        w = np.asarray(waits)
        print(f'the wait on the command (its arrival after the sample was published): p50 '
              f'{1e6 * np.median(w):.0f} us, p90 {1e6 * np.percentile(w, 90):.0f} us, p99 '
              f'{1e6 * np.percentile(w, 99):.0f} us')
    first = sum(k < 200 for _, k in stale_at)
    print(f'stale ticks by sample: {first} in the first 200 samples of a trial, '
          f'{len(stale_at) - first} after them')
    for trial in sorted({t for t, _ in stale_at})[:3] + sorted({t for t, _ in stale_at})[3:][-1:]:
        ks = [k for t, k in stale_at if t == trial]
        runs = []
        for k in ks:
            if runs and k == runs[-1][1] + 1:
                runs[-1][1] = k
            else:
                runs.append([k, k])
        text = ', '.join(f'{a}' if a == b else f'{a}-{b}' for a, b in runs[:12])
        print(f'  trial {trial}: stale at samples {text}{" ..." if len(runs) > 12 else ""}')
    for g in (0, 1, 2):
        p = np.asarray(pauses[g])
        if len(p):
            per_tick = len(p) / max(1, len(intervals))
            print(f'plant gc generation {g}: {len(p)} collections ({per_tick:.4f} per tick), '
                  f'pauses p50 {1e6 * np.median(p):.0f} us, max {1e6 * p.max():.0f} us')
        else:
            print(f'plant gc generation {g}: no collections')
    lever = ', '.join(f'{k} {v}' for k, v in (
        ('tick', 'rclpy timer' if args.timer else 'spin-loop deadline'),
        ('prestep', not args.no_prestep), ('armed start', not args.no_armed_start),
        ('gc.freeze', not args.no_gc_freeze),
        ('cpus', args.cpus or 'any'), ('SCHED_FIFO', args.rt_priority or 'no'),
        ('executor', os.environ.get('ILC_ROS_EXECUTOR', 'events')),
        ('dds profile', os.path.basename(profile) if profile else
         'none' if args.no_dds_profile else 'chosen by the user')))
    print(f'levers: {lever}')
    print(f'ratio p99 jitter / empty timer p99: '
          f'{np.percentile(jitter, 99) / max(np.percentile(base, 99), 1e-9):.2f} (target <= 1.5)')
    target = 0.5 if args.rate > 500 else 0.05
    print(f'stale ticks: {100.0 * missing / samples:.3f} % (target < {target} %)')
    if len(statuses) > 1:
        later = sum(s['missing_commands'] for s in statuses[1:])
        per = samples // n_trials
        print('stale ticks after the first trial (its start includes the set-up of the '
              f'controller): {100.0 * later / (samples - per):.3f} %')
    return 0


if __name__ == '__main__':
    sys.exit(main())
