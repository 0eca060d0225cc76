"""Lockstep closed-loop rate over DDS vs a bare rclpy ping-pong of the same messages.

    python bench/bench_lockstep.py [--trials 5] [--executor events|single] [--rt-priority N]

Both are measured in the same run, on the same domain, with the same executor kind and QoS:
- baseline: one process publishes a JointState (3 joints, position and velocity), a second
  process answers each with a JointState (effort), the first waits for the answer before the
  next one: round trips per second. Both sides build messages the cheapest way rclpy allows
  (``array.array`` for the float sequences), so the ratio shows what ilc_ros adds;
- lockstep: plant_sim and ilc_controller as separate processes (the paper's experiment, 6 s
  trials of 1201 samples): samples per second, from the wall time between trial ends.
- a second baseline, the raw-bytes ping-pong: the same exchange with the serialized bytes
  (``raw=True``) echoed back unchanged, the floor of an rclpy hop (the nodes' per-sample topics
  use raw bytes too, :mod:`ilc_ros.ros.cdr`).
Prints the rates and the ratios, min/median/max over the rounds (target: median >= 1.0 of the
message ping-pong, min >= 0.8, over >= 5 rounds). On a loaded machine ``--rt-priority N`` runs
every process of both (this one, the echo, the plant and the controller) under SCHED_FIFO, so
that the load of others weighs on neither (needs root or CAP_SYS_NICE).
"""

import argparse
import array
import itertools
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
CONTROLLER_EXTRA = os.environ.get('BENCH_CONTROLLER_ARGS', '').split()
sys.path.insert(0, os.path.dirname(HERE))


_PINGS = itertools.count()


def pingpong_rate(context, executor, n=3000, raw=False):
    """Round trips per second against bench/pingpong.py (``raw``: bytes both ways)."""
    import rclpy
    from sensor_msgs.msg import JointState
    from ilc_ros.ros import qos
    # A name per round: rcl's rosout keeps a destroyed node's name registered (a warning each).
    node = rclpy.create_node(f'bench_ping_{next(_PINGS)}', context=context)
    pub = node.create_publisher(JointState, '/bench/ping', qos.STREAM)
    got = []
    node.create_subscription(JointState, '/bench/pong', got.append, qos.STREAM, raw=raw)
    executor.add_node(node)
    end = time.monotonic() + 20
    # Matched by DDS, not only known to the graph: a ping sent before the echo's reader matched
    # is lost (the bench then waited for its answer for ever).
    while (pub.get_subscription_count() == 0 or
           node.count_publishers('/bench/pong') == 0) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    msg = JointState(name=['joint1', 'joint2', 'joint3'])
    from ilc_ros.ros.cdr import JointStateEncoder
    encode = JointStateEncoder(msg.name)

    def send(i):
        if raw:
            pub.publish(encode(i, (0.1 * i, 0.2, 0.3), (0.4, 0.5, 0.6)))
        else:
            msg.header.stamp.sec = i
            msg.position = array.array('d', (0.1 * i, 0.2, 0.3))
            msg.velocity = array.array('d', (0.4, 0.5, 0.6))
            pub.publish(msg)

    def one(i):
        send(i)
        want = len(got) + 1
        sent = time.monotonic()
        while len(got) < want:
            executor.spin_once(timeout_sec=0.1)
            if len(got) < want and time.monotonic() - sent > 1.0:
                send(i)                 # lost (in the warm-up, in practice): once more
                sent = time.monotonic()
    for i in range(200):          # warm-up
        one(i)
    t0 = time.perf_counter()
    for i in range(n):
        one(i)
    rate = n / (time.perf_counter() - t0)
    executor.remove_node(node)
    node.destroy_node()
    return rate


def module_of(executable):
    """Return the module of a node executable (from the system registry)."""
    from ilc_ros.systems import all_systems
    for system in all_systems():
        for node in system.nodes:
            if node.executable == executable:
                return node.entry.partition(':')[0]
    raise KeyError(executable)


def start_node(executable, config, extra, env):
    """Start one node executable of the registry as a process (output to $BENCH_LOG)."""
    return subprocess.Popen(
        [sys.executable, '-m', module_of(executable), '--ros-args', '--params-file', config]
        + extra, env=env, stdout=subprocess.DEVNULL,
        stderr=open(os.environ.get('BENCH_LOG', os.devnull), 'a'))


def stop_nodes(procs):
    """Terminate the processes still running; kill those that do not end within 10 s."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def timed_trials(context, executor, nodes, config, trials, env):
    """Run node processes for ``trials + 1`` trials; return the wall time per trial (s).

    ``nodes``: ``[(executable, extra ros args)]`` (node executables of the registry), started in
    that order with ``config``. The first trial includes start-up, so the trials after it are
    timed: by the verdicts' trial numbers, as this watcher may discover the plant's status
    writer only after the first verdicts (a latched topic then gives it just the latest).
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from ilc_ros.ros import conversions as conv
    from ilc_ros.ros import qos
    node = rclpy.create_node('bench_watch', context=context)
    ends = []
    node.create_subscription(
        DiagnosticArray, '/ilc/trial_status',
        lambda m: ends.extend((time.perf_counter(), conv.parse_values(s)['trial'], s.message)
                              for s in m.status if s.name.endswith('/trial')),
        qos.PER_TRIAL_READER)
    executor.add_node(node)
    procs = []
    try:
        for n, extra in nodes:
            procs.append(start_node(n, config, extra, env))
            if n.endswith('_plant'):
                # The plant waits for its controller; the watcher must see its status writer
                # before the trials run (a latched topic gives a late joiner the latest only).
                end = time.monotonic() + 30
                while node.count_publishers('/ilc/trial_status') == 0 and \
                        time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                end = time.monotonic() + 0.5
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 60 + 30 * trials
        while not (ends and ends[-1][1] == trials + 1) and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        stop_nodes(procs)
        executor.remove_node(node)
        node.destroy_node()
    if not ends or ends[-1][1] != trials + 1 or any(m != 'complete' for *_, m in ends):
        raise RuntimeError(f'run incomplete: {ends}')
    (t0, first, _), (t1, last, _) = ends[0], ends[-1]
    if last - first < max(1, trials // 2):
        raise RuntimeError(f'saw the verdicts of trials {first}..{last} only: {ends}')
    return (t1 - t0) / (last - first)


def lockstep_rate(context, executor, trials, env):
    """Measure the samples per second of the lockstep experiment (plant + controller processes)."""
    cfg = os.path.join(os.path.dirname(HERE), 'config', 'kuc1991.yaml')
    per_trial = timed_trials(context, executor, [
        ('kuc1991_plant', ['-p', f'n_trials:={trials + 1}', '-p', 'exit_when_done:=true',
                           '-p', 'payload_first_trial:=0']),
        ('kuc1991_controller', CONTROLLER_EXTRA)], cfg, trials, env)
    return 1201 / per_trial, per_trial


def main():
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--trials', type=int, default=4, help='timed trials per round')
    parser.add_argument('--rounds', type=int, default=5,
                        help='alternating baseline/lockstep measurements '
                        '(min/median/max reported)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--rt-priority', type=int, default=0,
                        help='SCHED_FIFO priority of every process (0: normal scheduling)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one of $ILC_TEST_DOMAINS, '
                        'locked against test runs; test/domain_ids.py)')
    args = parser.parse_args()
    if args.domain_id is None:
        sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'test'))
        from domain_ids import process_domain_id
        args.domain_id = process_domain_id()
    os.environ['ILC_ROS_EXECUTOR'] = args.executor
    os.environ['ILC_ROS_RT_PRIORITY'] = str(args.rt_priority)
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # loopback only
    env = dict(os.environ, PYTHONPATH=os.path.dirname(HERE))
    import numpy as np
    import rclpy
    from ilc_ros.ros.node import make_executor
    from ilc_ros.ros.node import set_realtime_priority
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    set_realtime_priority()
    executor = make_executor(context)
    bases, raws, rates = [], [], []
    for _ in range(args.rounds):
        for raw, out in ((False, bases), (True, raws)):
            pong = subprocess.Popen([sys.executable, os.path.join(HERE, 'pingpong.py')]
                                    + (['raw'] if raw else []), env=env)
            try:
                out.append(pingpong_rate(context, executor, raw=raw))
            finally:
                pong.terminate()
                pong.wait(timeout=10)
        rates.append(lockstep_rate(context, executor, args.trials, env)[0])
    executor.shutdown()
    rclpy.try_shutdown(context=context)
    base, rate = float(np.median(bases)), float(np.median(rates))
    ratios = [r / b for r, b in zip(rates, bases)]
    raw_ratios = [r / b for r, b in zip(rates, raws)]
    print(f'executor: {args.executor}; SCHED_FIFO {args.rt_priority or "no"}; {args.rounds} '
          'rounds, medians (all rounds in brackets)')
    print(f'bare rclpy ping-pong (JointState, 2 processes):     {base:8.0f} round trips/s '
          f'({1e3 / base:.3f} ms each) {[round(b) for b in bases]}')
    raw = float(np.median(raws))
    print(f'raw-bytes ping-pong (echo, no message objects):     {raw:8.0f} round trips/s '
          f'({1e3 / raw:.3f} ms each) {[round(b) for b in raws]}')
    print(f'lockstep kuc1991_plant <-> controller:            {rate:8.0f} samples/s '
          f'({1e3 / rate:.3f} ms each) {[round(r) for r in rates]}')
    print(f'ratio lockstep / ping-pong: min {min(ratios):.2f}, '
          f'median {float(np.median(ratios)):.2f}, max {max(ratios):.2f} '
          f'{[round(x, 2) for x in ratios]} (target: median >= 1.0, min >= 0.8)')
    print(f'ratio lockstep / raw-bytes ping-pong: min {min(raw_ratios):.2f}, '
          f'median {float(np.median(raw_ratios)):.2f}, max {max(raw_ratios):.2f} '
          f'{[round(x, 2) for x in raw_ratios]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
