"""Echo side of the bare rclpy ping-pong baselines (run by bench_lockstep.py).

    python bench/pingpong.py [raw]

Default: JointState messages, the answer built the cheapest way rclpy allows. ``raw``: the
subscription takes the serialized bytes and publishes them back unchanged (the floor of one
rclpy hop: no conversion to or from Python objects at all).
"""

import array
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState

from ilc_ros.ros import qos
from ilc_ros.ros.node import make_executor, set_realtime_priority


def main():
    """Answer every /bench/ping JointState with a JointState on /bench/pong."""
    raw = sys.argv[1:] == ['raw']
    rclpy.init()
    set_realtime_priority()        # ILC_ROS_RT_PRIORITY, as the nodes (bench_lockstep.py)
    node = rclpy.create_node('bench_pong')
    pub = node.create_publisher(JointState, '/bench/pong', qos.STREAM)

    def echo(msg):
        # The cheapest rclpy message construction (array.array skips per-element checks).
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.name = msg.name
        out.effort = array.array('d', msg.position)
        pub.publish(out)

    if raw:
        node.create_subscription(JointState, '/bench/ping', pub.publish, qos.STREAM, raw=True)
    else:
        node.create_subscription(JointState, '/bench/ping', echo, qos.STREAM)
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass     # SIGINT, or SIGTERM from bench_lockstep.py: rclpy shuts the context down
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
