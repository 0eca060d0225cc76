"""Per-sample cost of the kuc1991 lockstep loop's own code, in one process (no transport).

    python bench/profile_lockstep.py [--trials 4] [--tree DIR]

The plant node and the controller node of the bench (``config/kuc1991.yaml``) run in one
process. The trial protocol (reference, statuses, controller state) travels over DDS as usual,
but the per-sample messages do not: the plant's ``joint_states`` bytes and the controller's
``joint_commands`` bytes are handed to the other node's subscription callback directly, so what
is timed is each node's own Python per sample (median µs over the samples of the timed trials):

- plant: the command callback as a whole, and inside it reading the command, ``apply_command``
  (the RK4 step), encoding the state, the ``/clock`` bytes and their publish (no reader);
- controller: the state callback as a whole, and inside it reading the state, the router, the
  law's ``compute``, encoding the command.

The per-sample publishes of the two are replaced by the hand-off (``publish state`` /
``publish command`` below are that hand-off's cost, not DDS's). A real publish to a waiting
reader is what ``bench/bench_lockstep.py`` measures as a whole against the ping-pong.
"""

import argparse
import collections
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TREE = sys.argv[sys.argv.index('--tree') + 1] if '--tree' in sys.argv else os.path.dirname(HERE)
sys.path.insert(0, TREE)


class Timer:
    """Per-call times by name (s), recorded only while ``on``."""

    def __init__(self):
        self.times = collections.defaultdict(list)
        self.order = []
        self.on = False

    def wrap(self, name, fn):
        times = self.times[name]
        self.order.append(name)
        perf = time.perf_counter

        def timed(*args, **kwargs):
            if not self.on:
                return fn(*args, **kwargs)
            t0 = perf()
            out = fn(*args, **kwargs)
            times.append(perf() - t0)
            return out
        return timed


def profile(trials):
    """Run ``trials + 1`` trials (the first not timed); return the Timer."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    cfg = os.path.join(TREE, 'config', 'kuc1991.yaml')
    rclpy.init(domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    base = ['--ros-args', '--params-file', cfg]
    plant = Kuc1991PlantNode(cli_args=base + ['-p', f'n_trials:={trials + 1}',
                                              '-p', 'payload_first_trial:=0'])
    ctrl = Kuc1991ControllerNode(cli_args=base)
    ex = SingleThreadedExecutor()
    ex.add_node(plant)
    ex.add_node(ctrl)
    tm = Timer()
    queue = collections.deque()
    # The per-sample hand-off: bytes to the other node's callback, through the queue.
    plant.pub_state.publish = tm.wrap('plant: publish state (hand-off)',
                                      lambda data: queue.append((ctrl_cb, data)))
    ctrl.pub_cmd.publish = tm.wrap('ctrl: publish command (hand-off)',
                                   lambda data: queue.append((plant_cb, data)))
    # Inner stages (wrapped where the callbacks look them up).
    if plant._read_command is not None:
        plant._read_command = tm.wrap('plant: read command', plant._read_command)
    plant.apply_command = tm.wrap('plant: apply_command (RK4 step)', plant.apply_command)
    plant._state_msg = tm.wrap('plant: encode state', plant._state_msg)
    plant._clock_bytes = tm.wrap('plant: clock bytes', plant._clock_bytes)
    plant.pub_clock.publish = tm.wrap('plant: publish /clock (no reader)',
                                      plant.pub_clock.publish)
    ctrl._read_state = tm.wrap('ctrl: read state', ctrl._read_state)
    ctrl.compute = tm.wrap('ctrl: compute (law)', ctrl.compute)
    ctrl._command_msg = tm.wrap('ctrl: encode command', ctrl._command_msg)
    plant_cb = tm.wrap('plant: command callback (total)', plant._on_raw_command)
    ctrl_cb = tm.wrap('ctrl: state callback (total)', ctrl._on_state)
    end = time.monotonic() + 60 + 10 * trials
    try:
        while plant.trial <= trials + 1 and not plant._run_finished \
                and time.monotonic() < end:
            tm.on = plant.trial >= 2
            if queue:
                fn, data = queue.popleft()
                fn(data)
            else:
                ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        ctrl.close()
        plant.destroy_node()
        ctrl.destroy_node()
        rclpy.try_shutdown()
    if not plant._run_finished:
        raise RuntimeError(f'run incomplete: trial {plant.trial}, {plant.n_complete} complete')
    return tm, plant.n_complete


def main():
    """Profile and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--trials', type=int, default=4, help='timed trials')
    parser.add_argument('--tree', default=TREE, help='the checkout whose ilc_ros is profiled')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    load = os.getloadavg()
    tm, complete = profile(args.trials)
    print(f'{args.tree}: load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; '
          f'{complete} trials complete; median us per call (calls)')
    for name in sorted(tm.order, key=lambda n: (n.split(':')[0], 'total' not in n)):
        t = tm.times[name]
        us = float(np.median(t)) * 1e6 if t else float('nan')
        print(f'  {name:44s} {us:8.1f}  ({len(t)})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
