"""A stray publisher that floods a system's input topics with junk (for the robustness tests).

At ``rate`` Hz it publishes one message on joint_states and one on joint_commands (cycling
through the kinds below), and at a tenth of it references and trial statuses; none of them a
real plant or controller could have sent:

* samples stamped far in the future, stamped just after the trial's slot but off the sample
  grid, on the grid but with NaN, with unknown joint names, with the wrong lengths, and
  serialized bytes cut short (the nodes read these topics as raw bytes);
* commands stamped for samples that do not exist (off the grid, far future), finite or NaN,
  and cut-short bytes;
* references that are malformed (one point) or of another trajectory (other joint values);
* trial statuses of trials that do not exist, or with values that are not JSON, and the run
  status of another system.

Run it as a process: ``python test/junk.py --rate 500`` (on the experiment's ROS_DOMAIN_ID).
"""

import argparse
import math
import sys

import numpy as np

NAMES = ['joint1', 'joint2', 'joint3']
NS = 1_000_000_000
DT = 5_000_000


def make_node(context=None, rate=500.0, seed=0, namespace=''):
    """Create the junk node (its timer publishes ``rate`` rounds of junk per second)."""
    import rclpy
    from rclpy.serialization import serialize_message
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ilc_ros.ros import conversions as conv
    from ilc_ros.ros import qos

    node = rclpy.create_node('stray_publisher', context=context, namespace=namespace)
    rng = np.random.default_rng(seed)
    pub_state = node.create_publisher(JointState, 'joint_states', qos.STREAM)
    pub_cmd = node.create_publisher(JointState, 'joint_commands', qos.STREAM)
    pub_ref = node.create_publisher(JointTrajectory, 'ilc/reference', qos.REFERENCE)
    pub_status = node.create_publisher(DiagnosticArray, 'ilc/trial_status', qos.PER_TRIAL)
    node.junk_count = 0
    state = {'i': 0}

    def state_msg(stamp, names=NAMES, n=3, bad=False):
        q = rng.normal(size=n)
        if bad:
            q[1] = math.nan
        return conv.joint_state_msg(stamp, names, q, rng.normal(size=n), rng.normal(size=n))

    def tick():
        i = state['i']
        state['i'] += 1
        now = node.get_clock().now().nanoseconds
        slot = 6 * NS + DT                          # a trial's slot at 1201 samples of 5 ms
        base = (i % 7) * slot
        kind = i % 7
        if kind == 0:
            msg = state_msg(10**6 * NS + i)                          # far future
        elif kind == 1:
            msg = state_msg(base + slot + DT // 3)                   # after a slot, off grid
        elif kind == 2:
            msg = state_msg(base + (i % 50) * DT, bad=True)          # on the grid, NaN
        elif kind == 3:
            msg = state_msg(base + (i % 50) * DT, ['a', 'b', 'c'])   # unknown names
        elif kind == 4:
            msg = state_msg(base + (i % 50) * DT, NAMES[:2], 2)      # wrong length
        elif kind == 5:
            msg = state_msg(now + 3600 * NS)                         # an hour ahead
        else:                                                        # bytes cut short
            msg = serialize_message(state_msg(base + (i % 50) * DT))[:4 + (i % 40)]
        pub_state.publish(msg)
        if i % 7 == 3:
            pub_cmd.publish(serialize_message(conv.joint_state_msg(
                base + (i % 50) * DT, NAMES, effort=[1.0] * 3))[:4 + (i % 60)])
        elif i % 2:
            pub_cmd.publish(conv.joint_state_msg(base + (i % 50) * DT + 7, NAMES,
                                                 effort=[1e3, -1e3, 1e3]))   # off grid, finite
        else:
            pub_cmd.publish(conv.joint_state_msg(10**6 * NS + i, NAMES,
                                                 effort=[math.nan] * 3))     # never a sample
        if i % 10 == 0:
            short = JointTrajectory(joint_names=NAMES)
            short.header.stamp = conv.to_time(10**5 * NS + i)
            short.points = [JointTrajectoryPoint(positions=[0.0] * 3, velocities=[0.0] * 3)]
            pub_ref.publish(short)                                      # malformed
            other = JointTrajectory(joint_names=NAMES)
            other.header.stamp = conv.to_time(10**5 * NS + i + 1)
            other.points = [JointTrajectoryPoint(positions=[float(k)] * 3,
                                                 velocities=[0.0] * 3,
                                                 time_from_start=conv.to_duration(k * DT))
                            for k in range(5)]
            pub_ref.publish(other)                                      # another trajectory
            arr = DiagnosticArray()
            arr.status = [
                DiagnosticStatus(level=DiagnosticStatus.ERROR, name='kuc1991_plant/trial',
                                 message='aborted: junk',
                                 values=[KeyValue(key='start_ns', value=str(10**5 * NS + i))]),
                DiagnosticStatus(level=DiagnosticStatus.ERROR, name='x/trial',
                                 message='aborted: junk',
                                 values=[KeyValue(key='start_ns', value='[not json')]),
                # Another system's run ending on the same domain.
                DiagnosticStatus(level=DiagnosticStatus.OK, name='jiang2002_plant/run',
                                 message='done', hardware_id='jiang2002',
                                 values=[KeyValue(key='complete', value='1')])]
            pub_status.publish(arr)
        node.junk_count += 1

    node.create_timer(1.0 / rate, tick)
    return node


def main(argv=None):
    """Run the stray publisher until interrupted."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rate', type=float, default=500.0)
    parser.add_argument('--namespace', default='')
    args = parser.parse_args(argv)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init()
    node = make_node(rate=args.rate, namespace=args.namespace)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
