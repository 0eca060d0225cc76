"""The two processes of ``test_dds_repair.py``: a reader made to lose messages, and their writer.

``python test/dds_repair_peer.py read N TIMEOUT``: subscribes ``dds_repair`` (std_msgs/UInt32,
reliable, keep-last 10000, as the package's sample topics) and prints ``complete T stall G
after K`` (T on ``time.monotonic``, one clock for every process on Linux) once it holds all of
0..N-1, or ``incomplete K' stall G after K`` after TIMEOUT s; G is the longest time between two
arrivals and K how many had arrived before it (a lost message shows as a stall: a reliable
reader delivers in order, so what follows a gap waits for its repair).

``python test/dds_repair_peer.py write N PID``: waits until the reader matched, stops the reader's
process (SIGSTOP), publishes 0..N-1 at once (more than its receive queue holds: Fast DDS drops
what does not fit, and the reliable writer repairs it when its heartbeat tells the reader what it
missed), waits 0.3 s, lets the reader go on (SIGCONT) and prints ``continued T``; then it spins
(answering the reader's requests for what it lost) until the reader has gone, at most 8 s.
Exit code 3 if no reader matched within 20 s.

Both apply the Fast DDS profile as the package's node executables do
(:func:`ilc_ros.ros.node.apply_dds_profile` of a controller, or of a plant with
``DDS_REPAIR_LARGE=1``), or the one ``FASTRTPS_DEFAULT_PROFILES_FILE`` names.
"""

import os
import signal
import sys
import time


class _Controller:
    LARGE_MESSAGES = False


class _Plant:
    LARGE_MESSAGES = True


def _node(kind):
    from ilc_ros.ros.node import apply_dds_profile
    apply_dds_profile(_Plant if os.environ.get('DDS_REPAIR_LARGE') == '1' else _Controller)
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node(f'dds_repair_{kind}')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                     reliability=ReliabilityPolicy.RELIABLE)
    return rclpy, node, qos


def read(n, timeout):
    """Receive 0..n-1; print when all arrived."""
    from std_msgs.msg import UInt32
    rclpy, node, qos = _node('reader')
    got = set()
    times = []                          # arrival of each message (the largest gap: a stall)

    def take(msg):
        got.add(msg.data)
        times.append(time.monotonic())

    node.create_subscription(UInt32, 'dds_repair', take, qos)
    t0 = time.monotonic()
    while len(got) < n and time.monotonic() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.005)
    done = time.monotonic()
    gaps = [b - a for a, b in zip(times, times[1:])] or [0.0]
    i = max(range(len(gaps)), key=gaps.__getitem__)
    stall = f'stall {gaps[i]!r} after {i + 1}'
    print(f'complete {done!r} {stall}' if len(got) >= n else f'incomplete {len(got)} {stall}',
          flush=True)
    node.destroy_node()
    rclpy.shutdown()


def write(n, pid):
    """Publish 0..n-1 while the reader's process is stopped; print when it went on."""
    from std_msgs.msg import UInt32
    rclpy, node, qos = _node('writer')
    pub = node.create_publisher(UInt32, 'dds_repair', qos)
    t0 = time.monotonic()
    while pub.get_subscription_count() == 0 and time.monotonic() - t0 < 20:
        rclpy.spin_once(node, timeout_sec=0.05)
    if pub.get_subscription_count() == 0:
        print('no reader matched within 20 s', file=sys.stderr, flush=True)
        sys.exit(3)
    time.sleep(1.0)                     # the reader's side of the match settles too
    os.kill(pid, signal.SIGSTOP)
    try:
        for i in range(n):
            pub.publish(UInt32(data=i))
        time.sleep(0.3)
    finally:
        os.kill(pid, signal.SIGCONT)
    print(f'continued {time.monotonic()!r}', flush=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 8.0 and pub.get_subscription_count() > 0:
        rclpy.spin_once(node, timeout_sec=0.05)     # until the reader is done and gone
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    role, count, arg = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    read(count, float(arg)) if role == 'read' else write(count, int(arg))
