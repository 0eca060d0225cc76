"""ilc_replay: publish the messages of a bag again, with their recorded timing.

The exact recorded CDR bytes are published (rclpy's ``Publisher.publish(bytes)``), one publisher
per topic, with the QoS its system declares (:mod:`ilc_ros.systems`: the recorded system's topics,
matched by name and type, relative names resolved in the recorded namespace), else reliable,
keep-last 100, volatile. Replay on another ``ROS_DOMAIN_ID`` than a running experiment: a
replayed stream is indistinguishable from the live one.

Timing: a message logged ``dt`` seconds after the first replayed one (after ``--start-offset``)
is published ``dt / rate`` wall seconds after the replay started, paced with
:func:`time.monotonic`; ``--rate 0`` publishes as fast as possible. The replay sleeps in short
slices, so SIGINT and SIGTERM stop it within a fraction of a second; it never busy-waits.

With ``--clock``, /clock (``rosgraph_msgs/msg/Clock``) is published from the bag's log times
(before every message and at about 40 Hz during waits, like ``ros2 bag play --clock``) and a
/clock topic recorded in the bag is not replayed.

Usage::

    ilc_replay BAG [--rate R] [--topics T ...] [--loop] [--start-offset S]
               [--allow-truncated] [--clock | --no-clock] [--wait-subscribers W]

Exit codes: 0 after a complete (or signal-stopped) replay, 2 on a bad argument or a bag that
cannot be replayed (missing, not an MCAP, truncated, not ROS 2, message type not importable).
"""

import argparse
import importlib
import math
import signal
import sys
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ilc_ros.bag import BagReader, normalize_msgtype, open_bag
from ilc_ros.core.errors import BagError, IlcConfigError, IlcError, IlcValueError
from ilc_ros.ros import qos

__all__ = ['DEFAULT_QOS', 'Replayer', 'main', 'message_class', 'qos_for', 'schedule']

NODE_NAME = 'ilc_replay'
DEFAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
SLICE = 0.05            # longest single sleep (s): bounds the reaction time to a stop
CLOCK_PERIOD = 0.025    # /clock period during waits with --clock (s), 40 Hz
ACK_TIMEOUT = 2.0       # how long the end of a replay waits for reliable deliveries (s)


def check_rate(rate):
    """Return ``rate`` as a float after checking it is finite and not negative.

    Parameters
    ----------
    rate : float
        Replay speed factor; 0 means as fast as possible.

    Returns
    -------
    float
        The rate.

    Raises
    ------
    IlcValueError
        If the rate is negative, not finite or not a number.
    """
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise IlcValueError(f'rate must be a number >= 0, got {rate!r}') from None
    if not math.isfinite(value) or value < 0:
        raise IlcValueError(f'rate must be finite and >= 0 (0: as fast as possible), '
                            f'got {rate!r}')
    return value


def _offset(log_time_ns, origin_ns, rate):
    """Wall seconds after the start at which a message logged at ``log_time_ns`` is due."""
    if rate == 0:
        return 0.0
    return max(0.0, (log_time_ns - origin_ns) / 1e9 / rate)


def schedule(log_times_ns, rate, origin_ns=None):
    """Return the wall-clock offsets at which messages are due in a replay.

    Parameters
    ----------
    log_times_ns : iterable of int
        Log times (ns) of the messages.
    rate : float
        Speed factor: offsets are the log-time gaps divided by ``rate``; 0 gives all zeros.
    origin_ns : int, optional
        Log time that maps to offset 0 (default: the earliest of ``log_times_ns``); earlier
        messages get offset 0.

    Returns
    -------
    list of float
        Offsets in seconds from the start of the replay, one per log time.

    Raises
    ------
    IlcValueError
        If ``rate`` is negative or not finite (also a ValueError).
    """
    rate = check_rate(rate)
    times = [int(t) for t in log_times_ns]
    if not times:
        return []
    origin = min(times) if origin_ns is None else int(origin_ns)
    return [_offset(t, origin, rate) for t in times]


def message_class(msgtype):
    """Import the rclpy message class of a type name.

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type`` (or ``pkg/Type``).

    Returns
    -------
    type
        The class ``Type`` of module ``pkg.msg``.

    Raises
    ------
    BagError
        If the name is malformed or the class cannot be imported.
    """
    pkg, _, name = normalize_msgtype(msgtype).split('/')
    try:
        cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f'cannot import message type {msgtype} ({pkg}.msg.{name}): {exc}; '
                       'source the workspace that provides it') from None
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise BagError(f'{pkg}.msg.{name} is not a ROS 2 message class')
    return cls


def qos_for(topic, msgtype, system=None, namespace='/'):
    """Return the QoS to publish ``topic`` with.

    Parameters
    ----------
    topic : str
        Topic name (as recorded: absolute).
    msgtype : str
        Its ``pkg/msg/Type`` in the bag.
    system : str, optional
        The recorded system (its declared topics are searched first), else every system.
    namespace : str, optional
        The recorded namespace (relative declared names are resolved in it).

    Returns
    -------
    rclpy.qos.QoSProfile
        The profile a system declares for this topic and type, else :data:`DEFAULT_QOS`.
    """
    from ilc_ros import systems
    msgtype = normalize_msgtype(msgtype)
    names = [system] if system in systems.names() else list(systems.names())
    ns = namespace.rstrip('/')
    for name in names:
        for spec in systems.get(name).topics:
            resolved = spec.name if spec.name.startswith('/') else f'{ns}/{spec.name}'
            if resolved == topic and spec.msgtype == msgtype:
                return qos.publisher(spec.qos)
    return DEFAULT_QOS


class Replayer:
    """Publishes the messages of a bag with their recorded timing (see the module docstring).

    The bag is opened and every message type imported before the node is created, so a bag
    that cannot be replayed fails without touching the ROS graph.

    Parameters
    ----------
    bag : str or os.PathLike or BagReader
        Bag folder, ``.mcap`` file or an open reader.
    context : rclpy.context.Context
        Initialized context the node ``ilc_replay`` is created in.
    rate : float, optional
        Speed factor (0: as fast as possible).
    topics : iterable of str, optional
        Only these topics (default: all of the bag).
    loop : bool, optional
        Start again at the end, until :meth:`stop`.
    start_offset : float, optional
        Skip the first ``start_offset`` seconds (log time) after the first selected message.
    clock : bool, optional
        Publish /clock from the log times (the bag's own /clock is then not replayed).
    wait_subscribers : float, optional
        Seconds to wait, at most, for every publisher to match a subscriber before starting.
    allow_truncated : bool, optional
        Replay a killed recording up to its last complete chunk.
    node_name : str, optional
        Node name.

    Attributes
    ----------
    counts : dict of str to int
        Messages published per topic (the /clock of ``clock`` not included).
    clock_count : int
        /clock messages published by ``clock``.
    loops : int
        Passes through the bag completed.
    wall_duration : float
        Wall seconds of the last :meth:`run` (waiting for subscribers not included).
    matched : bool or None
        Whether every publisher had a subscriber when the replay started.

    Raises
    ------
    BagError
        If the bag cannot be read or holds a message type that cannot be imported.
    IlcValueError
        On a negative rate, start offset or wait.
    IlcConfigError
        If ``topics`` names a topic the bag does not hold.
    """

    def __init__(self, bag, context, rate=1.0, topics=None, loop=False, start_offset=0.0,
                 clock=False, wait_subscribers=2.0, allow_truncated=False,
                 node_name=NODE_NAME):
        self.rate = check_rate(rate)
        self.start_offset = self._non_negative('start offset', start_offset)
        self.wait_subscribers = self._non_negative('wait for subscribers', wait_subscribers)
        self.loop = bool(loop)
        self.reader = bag if isinstance(bag, BagReader) else open_bag(
            bag, allow_truncated=allow_truncated)
        available = self.reader.topics
        if topics is None:
            selected = dict(sorted(available.items()))
        else:
            topics = list(dict.fromkeys([topics] if isinstance(topics, str) else topics))
            unknown = [t for t in topics if t not in available]
            if unknown:
                raise IlcConfigError(f'topics not in the bag: {unknown}; it holds '
                                     f'{sorted(available)}')
            selected = {t: available[t] for t in topics}
        self.skipped = []
        if clock and '/clock' in selected:
            del selected['/clock']
            self.skipped.append('/clock')
        classes = {t: message_class(mt) for t, mt in selected.items()}
        self.topics = selected
        self.counts = dict.fromkeys(selected, 0)
        self.clock_count = 0
        self.loops = 0
        self.wall_duration = 0.0
        self.matched = None
        self._stop = False
        self._context = context
        self.node = Node(node_name, context=context, start_parameter_services=False)
        system = self.reader.custom_data.get('ilc_ros.system')
        namespace = self.reader.custom_data.get('ilc_ros.namespace', '/') or '/'
        self.publishers = {t: self.node.create_publisher(classes[t], t,
                                                         qos_for(t, mt, system, namespace))
                           for t, mt in selected.items()}
        self._clock_pub = None
        if clock:
            self._clock_pub = self.node.create_publisher(Clock, '/clock', qos.STREAM)
        self._last_clock = None

    @staticmethod
    def _non_negative(what, value):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise IlcValueError(f'{what} must be a number >= 0, got {value!r}') from None
        if not math.isfinite(value) or value < 0:
            raise IlcValueError(f'{what} must be finite and >= 0, got {value!r}')
        return value

    # ------------------------------------------------------------------ control

    def stop(self):
        """Make a running replay end soon (safe from signal handlers and other threads)."""
        self._stop = True

    @property
    def stopped(self):
        """Whether :meth:`stop` was called or the context was shut down."""
        return self._stop or not self._context.ok()

    def _pause(self, seconds, executor):
        """Sleep (or spin ``executor``) for at most ``seconds``, never longer than SLICE."""
        seconds = min(max(seconds, 0.0), SLICE)
        if executor is not None:
            executor.spin_once(timeout_sec=seconds)
        else:
            time.sleep(seconds)

    def wait_for_subscribers(self, timeout, executor=None):
        """Wait until every publisher has matched a subscriber, at most ``timeout`` seconds.

        Parameters
        ----------
        timeout : float
            Longest wait (s).
        executor : rclpy.executors.Executor, optional
            Spun while waiting (else the thread sleeps).

        Returns
        -------
        bool
            True if all publishers matched.
        """
        pubs = list(self.publishers.values())
        if self._clock_pub is not None:
            pubs.append(self._clock_pub)
        deadline = time.monotonic() + timeout
        while True:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self.stopped:
                return False
            self._pause(remaining, executor)

    # ------------------------------------------------------------------ replay

    def _publish_clock(self, log_time_ns):
        if self._clock_pub is None or (self._last_clock is not None
                                       and log_time_ns <= self._last_clock):
            return
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(log_time_ns), 10**9)
        self._clock_pub.publish(msg)
        self._last_clock = int(log_time_ns)
        self.clock_count += 1

    def _wait_until(self, due, start, origin_ns, executor):
        """Wait for wall time ``due`` (monotonic), publishing /clock on the way if asked."""
        next_clock = time.monotonic()
        while not self.stopped:
            now = time.monotonic()
            remaining = due - now
            if remaining <= 0:
                return
            if self._clock_pub is not None:
                if now >= next_clock:
                    self._publish_clock(origin_ns + int((now - start) * self.rate * 1e9))
                    next_clock = now + CLOCK_PERIOD
                remaining = min(remaining, max(next_clock - now, 0.001))
            self._pause(remaining, executor)

    def _play_once(self, executor):
        """One pass through the bag; returns the number of messages published."""
        start = time.monotonic()
        origin = None
        published = 0
        self._last_clock = None
        if not self.topics:
            return 0
        for topic, _msgtype, log_time, data in self.reader.raw_messages(list(self.topics)):
            if self.stopped:
                break
            if origin is None:
                origin = log_time + int(round(self.start_offset * 1e9))
            if log_time < origin:
                continue
            self._wait_until(start + _offset(log_time, origin, self.rate), start, origin,
                             executor)
            if self.stopped:
                break
            self._publish_clock(log_time)
            self.publishers[topic].publish(bytes(data))
            self.counts[topic] += 1
            published += 1
        return published

    def run(self, executor=None):
        """Wait for subscribers, replay (once, or until stopped with ``loop``), flush.

        Parameters
        ----------
        executor : rclpy.executors.Executor, optional
            Spun in the waits instead of sleeping (e.g. to serve subscribers in the same
            executor); it is never spun for longer than a short slice.

        Returns
        -------
        dict of str to int
            Messages published per topic.

        Raises
        ------
        BagError
            If the bag turns out to be unreadable while replaying.
        """
        self.matched = self.wait_for_subscribers(self.wait_subscribers, executor)
        self.node.get_logger().info(
            f'replaying {len(self.topics)} topics '
            f'({sum(self.reader.message_counts[t] for t in self.topics)} messages) from '
            f'{self.reader.path} at rate {self.rate:g}{" in a loop" if self.loop else ""}')
        start = time.monotonic()
        while not self.stopped:
            published = self._play_once(executor)
            if self.stopped:
                break
            self.loops += 1
            if not self.loop or published == 0:
                break
        self.wall_duration = time.monotonic() - start
        self.flush()
        return dict(self.counts)

    def flush(self, timeout=ACK_TIMEOUT):
        """Wait (bounded) until matched reliable subscribers acknowledged every message.

        Parameters
        ----------
        timeout : float, optional
            Longest total wait (s).

        Returns
        -------
        bool
            True if everything was acknowledged in time.
        """
        if not self._context.ok():
            return False
        deadline = time.monotonic() + timeout
        pubs = list(self.publishers.values())
        if self._clock_pub is not None:
            pubs.append(self._clock_pub)
        ok = True
        for pub in pubs:
            remaining = max(0.0, deadline - time.monotonic())
            ok = pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))) and ok
        return ok

    def summary(self):
        """Return the one-line summary of the replay.

        Returns
        -------
        str
            Messages per topic, total, wall duration, loops and whether it was stopped.
        """
        total = sum(self.counts.values())
        per_topic = ', '.join(f'{t} {n}' for t, n in self.counts.items()) or 'no topics'
        extra = []
        if self._clock_pub is not None:
            extra.append(f'/clock {self.clock_count} generated')
        if self.skipped:
            extra.append(f'not replayed: {" ".join(self.skipped)}')
        if self.loop:
            extra.append(f'{self.loops} loops')
        if self.matched is False:
            extra.append('started without all subscribers')
        if self._stop:
            extra.append('stopped')
        tail = f' [{"; ".join(extra)}]' if extra else ''
        return (f'{NODE_NAME}: published {total} messages in {self.wall_duration:.3f} s '
                f'(rate {self.rate:g}): {per_topic}{tail}')

    def close(self):
        """Destroy the node and its publishers (idempotent)."""
        if self.node is not None:
            self.node.destroy_node()
            self.node = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()


# ---------------------------------------------------------------------------- command line


def _parser():
    parser = argparse.ArgumentParser(
        prog='ilc_replay', description='Replay a ROS 2 MCAP bag with its recorded timing.')
    parser.add_argument('bag', help='bag folder or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='speed factor (default 1; 0: as fast as possible)')
    parser.add_argument('--topics', nargs='+', metavar='T', help='only these topics')
    parser.add_argument('--loop', action='store_true', help='replay until stopped')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the bag')
    parser.add_argument('--allow-truncated', action='store_true',
                        help='replay a killed recording up to its last complete chunk')
    parser.add_argument('--clock', action=argparse.BooleanOptionalAction, default=False,
                        help='publish /clock from the log times (default: no)')
    parser.add_argument('--wait-subscribers', type=float, default=2.0, metavar='W',
                        help='wait up to W s for subscribers before starting (default 2)')
    return parser


def main(argv=None):
    """Console script ``ilc_replay``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success or a signal stop, 2 on an error, 130 on an early Ctrl-C.
    """
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:       # argparse has printed usage or help
        return exc.code
    context = None
    replayer = None
    previous = {}
    try:
        check_rate(args.rate)
        context = Context()
        try:
            rclpy.init(context=context)
        except _rclpy.RCLError as exc:      # e.g. a malformed ROS_DOMAIN_ID
            context = None
            raise IlcConfigError(f'cannot initialize ROS: {exc}') from None
        replayer = Replayer(args.bag, context, rate=args.rate, topics=args.topics,
                            loop=args.loop, start_offset=args.start_offset, clock=args.clock,
                            wait_subscribers=args.wait_subscribers,
                            allow_truncated=args.allow_truncated)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, lambda *_: replayer.stop())
        replayer.run()
        print(replayer.summary(), flush=True)
        return 0
    except IlcError as exc:
        print(f'{NODE_NAME}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if replayer is not None:
            replayer.close()
        if context is not None:
            context.try_shutdown()


if __name__ == '__main__':
    raise SystemExit(main())
