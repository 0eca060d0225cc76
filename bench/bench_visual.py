"""Visual-servoing lockstep rate over DDS, exact features and rendered images, vs a ping-pong.

    python bench/bench_visual.py [--rounds 5] [--trials 3] [--route exact|images|both]
                                 [--realtime-trials 3]

jiang2002_plant and jiang2002_controller run as separate processes; for the images route the
plant renders 640x480 bgr8 frames (``publish_image:=true``, ``publish_features:=false``) and
``jiang2002_features`` extracts the markers between plant and controller. Samples per second
are timed between trial ends (251-sample trials; the first trial, with the start-up, is not
timed). The baseline, measured in the same round, is bench_lockstep.py's bare rclpy ping-pong
of JointStates between two processes. Each round measures the baseline, the compute floor (the
same trials run in one process without ROS, ``run_visual_batch``: the tool, the camera and the
learning law alone; a loop over DDS cannot beat it) and then each route; printed: every round's
figures, and min/median/max of the per-round ratios to the baseline (target for the exact
features: median >= 0.8). Then each route runs once in realtime mode (the plant steps on a wall
timer at the servo rate, 50 Hz, holding the latest command; ``--realtime-trials``): printed, the
trials complete and the ticks without a fresh command. A route whose trials abort is reported as
such (with the plant's reason) and the bench goes on; it never ends in a traceback.
The node executables apply the shipped Fast DDS profiles themselves (the camera route's nodes
the large-message one, with its 8 MB segment; every profile the writers' 100 ms heartbeat;
``ilc_ros/ros/dds.py``) unless FASTRTPS_DEFAULT_PROFILES_FILE names another file.
"""

import argparse
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

N_SAMPLES = 251
ROUTES = {'exact': 'exact features', 'images': 'rendered images + jiang2002_features'}


def visual_rate(context, executor, trials, env, route):
    """Return the samples per second of one route's lockstep loop (RuntimeError: incomplete)."""
    from bench_lockstep import timed_trials
    cfg = os.path.join(ROOT, 'config', 'jiang2002.yaml')
    plant_extra = ['-p', f'n_trials:={trials + 1}', '-p', 'exit_when_done:=true']
    if route == 'images':
        plant_extra += ['-p', 'publish_image:=true', '-p', 'publish_features:=false']
    # The plant first: the watcher sees its status writer before the controller (which the
    # plant waits for) starts. A 251-sample trial takes a fraction of a second, so a watcher
    # that matched the writer after the first trials got only the latched last verdict.
    nodes = [('jiang2002_plant', plant_extra)]
    if route == 'images':
        nodes.append(('jiang2002_features', []))
    nodes.append(('jiang2002_controller', []))
    return N_SAMPLES / timed_trials(context, executor, nodes, cfg, trials, env)


def realtime_check(context, executor, trials, env, route):
    """Run a route in realtime mode (the plant steps on a wall timer at dt); return the counts.

    Returns ``(trials complete, trials run, ticks without a fresh command, ticks, late
    commands)`` over the trials after the first (its start-up is not counted); a tick without
    a fresh command is one where the command for that sample had not arrived in time.
    """
    import time
    import rclpy
    from bench_lockstep import start_node, stop_nodes
    from diagnostic_msgs.msg import DiagnosticArray
    from ilc_ros.ros import conversions as conv
    from ilc_ros.ros import qos
    cfg = os.path.join(ROOT, 'config', 'jiang2002.yaml')
    plant_extra = ['-p', f'n_trials:={trials + 1}', '-p', 'exit_when_done:=true',
                   '-p', 'mode:=realtime']
    nodes = [('jiang2002_controller', [])]
    if route == 'images':
        plant_extra += ['-p', 'publish_image:=true', '-p', 'publish_features:=false']
        nodes.append(('jiang2002_features', []))
    nodes.append(('jiang2002_plant', plant_extra))
    node = rclpy.create_node('bench_watch_rt', context=context)
    got = {}
    node.create_subscription(
        DiagnosticArray, '/ilc/trial_status',
        lambda m: got.update((v['trial'], (s.message, v)) for s in m.status
                             if s.name.endswith('/trial') for v in [conv.parse_values(s)]),
        qos.PER_TRIAL_READER)
    executor.add_node(node)
    procs = []
    try:
        for n, extra in nodes:
            procs.append(start_node(n, cfg, extra, env))
        end = time.monotonic() + 60 + 10 * trials
        while trials + 1 not in got and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        stop_nodes(procs)
        executor.remove_node(node)
        node.destroy_node()
    timed = [got[t] for t in sorted(got) if t > 1]
    if not timed:
        raise RuntimeError(f'no verdict after the first trial: {sorted(got)}')
    complete = sum(m == 'complete' for m, _ in timed)
    missing = sum(v.get('missing_commands', 0) for _, v in timed)
    ticks = sum(v.get('samples', 0) for _, v in timed)
    late = sum(v.get('late_commands', 0) for _, v in timed)
    return complete, len(timed), missing, ticks, late


def compute_rate(trials):
    """Return the samples per second of the batch run (no ROS; trials after the first)."""
    import time
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    run_visual_batch(VisualExperiment(n_iterations=1))          # imports, first-call costs
    t0 = time.perf_counter()
    run_visual_batch(VisualExperiment(n_iterations=trials))
    return trials * N_SAMPLES / (time.perf_counter() - t0)


def failure_text(exc):
    """One line for a route that did not complete (the first abort's reason if there is one)."""
    text = str(exc)
    if 'aborted: ' in text:
        return 'aborted: ' + text.split('aborted: ', 1)[1].split("')", 1)[0]
    return text.splitlines()[0][:200] if text else type(exc).__name__


def spread(values):
    """Return 'min a, median b, max c' of a list (or 'none' if empty)."""
    import numpy as np
    if not values:
        return 'none'
    return (f'min {min(values):.2f}, median {float(np.median(values)):.2f}, '
            f'max {max(values):.2f}')


def measure(args, env, report):
    """Run the rounds; ``report(line)`` is called as figures come in. Return the results."""
    import rclpy
    from bench_lockstep import pingpong_rate
    from ilc_ros.ros.node import make_executor
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    executor = make_executor(context)
    bases, floors = [], []
    rates = {r: [] for r in args.routes}
    failures = {r: [] for r in args.routes}
    try:
        for i in range(args.rounds):
            pong = subprocess.Popen([sys.executable, os.path.join(HERE, 'pingpong.py')],
                                    env=env)
            try:
                base = pingpong_rate(context, executor)
            finally:
                pong.terminate()
                pong.wait(timeout=10)
            bases.append(base)
            floors.append(compute_rate(args.trials))
            line = (f'round {i + 1}: ping-pong {base:6.0f}/s; compute floor {floors[-1]:6.0f}/s '
                    f'(ratio {floors[-1] / base:.2f})')
            for route in args.routes:
                try:
                    rate = visual_rate(context, executor, args.trials, env, route)
                except RuntimeError as exc:
                    rates[route].append(None)
                    failures[route].append(failure_text(exc))
                    line += f'; {route}: {failures[route][-1]}'
                else:
                    rates[route].append(rate)
                    line += f'; {route} {rate:6.1f}/s (ratio {rate / base:.3f})'
            report(line)
        realtime = {}
        for route in args.routes if args.realtime_trials else ():
            try:
                realtime[route] = realtime_check(context, executor, args.realtime_trials, env,
                                                 route)
            except RuntimeError as exc:
                realtime[route] = failure_text(exc)
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return bases, floors, rates, failures, realtime


def main():
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rounds', type=int, default=5,
                        help='rounds of baseline + routes (min/median/max reported)')
    parser.add_argument('--trials', type=int, default=3, help='timed trials per route and round')
    parser.add_argument('--route', choices=('exact', 'images', 'both'), default='both')
    parser.add_argument('--realtime-trials', type=int, default=3,
                        help='then each route in realtime mode at the servo rate for this many '
                        'trials after the first (0: skip)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one of $ILC_TEST_DOMAINS, '
                        'locked against test runs; test/domain_ids.py)')
    args = parser.parse_args()
    if args.rounds < 1 or args.trials < 1 or args.realtime_trials < 0:
        print('error: --rounds and --trials must be at least 1, --realtime-trials at least 0',
              file=sys.stderr)
        return 2
    args.routes = list(ROUTES) if args.route == 'both' else [args.route]
    try:
        if args.domain_id is None:
            sys.path.insert(0, os.path.join(ROOT, 'test'))
            from domain_ids import DomainError, process_domain_id
            try:
                args.domain_id = process_domain_id()
            except DomainError as exc:
                print(f'error: {exc}', file=sys.stderr)
                return 2
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
        os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # loopback only
        env = dict(os.environ, PYTHONPATH=ROOT)
        load = os.getloadavg()
        print(f'load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} '
              f'({os.cpu_count()} CPUs); {args.rounds} rounds of {args.trials} timed trials '
              f'({N_SAMPLES} samples each)', flush=True)
        bases, floors, rates, failures, realtime = measure(
            args, env, lambda line: print(line, flush=True))
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    import numpy as np
    load = os.getloadavg()
    print(f'load average at end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}')
    print(f'bare rclpy ping-pong (JointState, 2 processes): median {np.median(bases):.0f} '
          f'round trips/s {[round(b) for b in bases]}')
    print(f'compute floor (the trials without ROS, one process): median {np.median(floors):.0f} '
          f'samples/s; ratio to ping-pong {spread([f / b for f, b in zip(floors, bases)])}')
    for route in args.routes:
        done = [(r, b) for r, b in zip(rates[route], bases) if r is not None]
        name = f'visual lockstep, {ROUTES[route]}'
        if not done:
            print(f'{name}: every round aborted ({failures[route][0]})')
            continue
        med = float(np.median([r for r, _ in done]))
        print(f'{name}: median {med:.1f} samples/s ({1e3 / med:.2f} ms each) '
              f'{[None if r is None else round(r, 1) for r in rates[route]]}')
        print(f'  ratio to ping-pong: {spread([r / b for r, b in done])} over {len(done)} '
              f'rounds' + (' (target: median >= 0.8)' if route == 'exact' else ''))
        if failures[route]:
            print(f'  {len(failures[route])} of {args.rounds} rounds incomplete, the first: '
                  f'{failures[route][0]}')
    from ilc_ros.systems.jiang2002.params import PLANT_PARAMS
    dt = next(p.default for p in PLANT_PARAMS if p.name == 'dt')
    for route, result in realtime.items():
        name = f'realtime at the servo rate ({1 / dt:.0f} Hz, dt {dt} s), {ROUTES[route]}'
        if isinstance(result, str):
            print(f'{name}: {result}')
            continue
        complete, n, missing, ticks, late = result
        print(f'{name}: {complete} of {n} trials complete; {missing} of {ticks} ticks without '
              f'a fresh command ({100 * missing / max(ticks, 1):.2f} %), {late} late commands')
    return 0


if __name__ == '__main__':
    sys.exit(main())
