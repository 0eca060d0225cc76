"""What every node shares: sim time, steady timers, the executor and the main() shape."""

import gc
import os
import signal
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter

from ilc_ros.core.errors import IlcError
from ilc_ros.core.trials import LogRate  # noqa: F401 -- re-exported for the node bases


def message_class(msgtype):
    """Return the message class of ``pkg/msg/Type`` (IlcError naming an unknown one)."""
    import importlib
    package, sep, name = msgtype.replace('/msg/', '/').partition('/')
    try:
        if not sep or not name.isidentifier():
            raise ValueError('not of the form pkg/msg/Type')
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (AttributeError, ImportError, ValueError) as exc:
        raise IlcError(f'unknown message type {msgtype!r}: {exc}') from None


def use_sim_time(node):
    """Run the node on sim time (/clock) unless its parameters say otherwise."""
    if 'use_sim_time' not in node._parameter_overrides:
        node.set_parameters([Parameter('use_sim_time', value=True)])


def steady_timer(node, period, callback):
    """Create a timer on the steady (wall) clock: it fires even while sim time stands still."""
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def make_executor(context=None, kind=None):
    """Create an executor: ``events`` (rclpy's EventsExecutor, faster) or ``single``.

    The default comes from ``ILC_ROS_EXECUTOR`` (``events`` if unset).
    """
    kind = kind or os.environ.get('ILC_ROS_EXECUTOR', 'events')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'ILC_ROS_EXECUTOR must be events or single; got {kind!r}')


def spin_until_done(node, executor, period=0.1, stop=None):
    """Spin in bounded steps until the node is done or ``stop()`` is true.

    (EventsExecutor.spin() busy-loops and ignores SIGTERM in this rclpy wheel.) The node's
    :class:`SteadyTicker` s are driven by this loop at their deadlines (see there).
    """
    while node.context.ok() and not getattr(node, 'done', False) and not (stop and stop()):
        tickers = getattr(node, '_steady_tickers', None)
        if tickers:
            _spin_to_deadline(executor, tickers, period)
        else:
            executor.spin_once(timeout_sec=period)


TICK_SPIN_NS = 100_000      # the last 0.1 ms before a deadline: polled, not slept


def _spin_to_deadline(executor, tickers, period):
    """Handle callbacks until the earliest ticker is due, then run it (one step of the loop)."""
    due = None
    for ticker in tickers:
        ticker.take_over()
        if due is None or ticker.next_ns < due.next_ns:
            due = ticker
    if due is None:
        executor.spin_once(timeout_sec=period)
        return
    rest = due.next_ns - time.monotonic_ns() - TICK_SPIN_NS
    if rest > 0:
        # Returns after one callback, or at the timeout: then the deadline is near.
        executor.spin_once(timeout_sec=min(period, rest * 1e-9))
        return
    while time.monotonic_ns() < due.next_ns:
        executor.spin_once(timeout_sec=0.0)     # what arrives now (a command) does not wait
    due.fire()


class SteadyTicker:
    """A periodic callback on the steady clock, driven at its deadlines when it can be.

    Created like :func:`steady_timer`. Until a :func:`spin_until_done` loop spins its node it is
    an rclpy wall timer; that loop takes it over (the rclpy timer is cancelled) and runs the
    callback itself when it is due: callbacks are handled as they come until 0.1 ms before the
    deadline, which is then polled for without sleeping (one thread wake-up per tick instead of
    the timer thread's and the executor's; less jitter, see ``bench/bench_realtime.py``).
    Either way the deadlines are on the grid start + i period, as rcl's: a callback
    late by more than a period skips the deadlines that passed.
    """

    def __init__(self, node, period, callback):
        self.period_ns = int(round(period * 1e9))
        self.callback = callback
        self.next_ns = time.monotonic_ns() + self.period_ns
        self._node = node
        self._timer = steady_timer(node, period, self.fire)
        self._driven = False
        node.__dict__.setdefault('_steady_tickers', []).append(self)

    def take_over(self):
        """Let the spin loop drive the callback (cancels the rclpy timer)."""
        if not self._driven:
            self._driven = True
            self._timer.cancel()
            self._node.destroy_timer(self._timer)

    def fire(self):
        """Run the callback for the deadline due and schedule the next one."""
        self.next_ns += self.period_ns
        now = time.monotonic_ns()
        if self.next_ns < now:
            self.next_ns += self.period_ns * ((now - self.next_ns) // self.period_ns + 1)
        self.callback()

    def cancel(self):
        """Stop for good."""
        tickers = self._node.__dict__.get('_steady_tickers', [])
        if self in tickers:
            tickers.remove(self)
        if not self._driven:
            self._timer.cancel()


def freeze_gc():
    """Move every object alive now out of the garbage collector's reach (``gc.freeze()``).

    Call it when start-up (or a trial's set-up) is over: a full collection then scans only what
    was allocated since, 0.01 ms instead of 13-57 ms (measured on this package's nodes, about
    40 000 tracked objects), so no collection pauses a realtime loop for more than a period.
    ``ILC_ROS_GC_FREEZE=0`` turns it off.
    """
    if os.environ.get('ILC_ROS_GC_FREEZE', '1') != '0':
        gc.freeze()


def _threads():
    """Return the ids of this process's threads (DDS has started some by now)."""
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def set_cpu_affinity(spec=None):
    """Pin this process to the CPUs of ``spec`` (``"1"``, ``"0,1"``; default ``ILC_ROS_CPUS``).

    Every thread of the process, and those started later. Nothing happens for an empty spec.
    Returns the CPUs pinned to, or None.
    """
    spec = os.environ.get('ILC_ROS_CPUS', '') if spec is None else spec
    if not spec.strip():
        return None
    try:
        cpus = {int(c) for c in spec.split(',') if c.strip()}
        for tid in _threads():
            os.sched_setaffinity(tid, cpus)
    except (ValueError, OSError) as exc:
        raise IlcError(f'ILC_ROS_CPUS must list CPUs of this machine, like 1 or 0,1; got '
                       f'{spec!r} ({exc})') from None
    return cpus


def set_realtime_priority(priority=None):
    """Run this process under SCHED_FIFO at ``priority`` (default ``ILC_ROS_RT_PRIORITY``).

    What a realtime robot loop runs with (ros2_control's does): no process of normal priority
    delays it. Needs the privilege (root or CAP_SYS_NICE; IlcError otherwise). Every thread
    of the process, and those started later. Nothing happens for an empty or 0 value.
    """
    value = os.environ.get('ILC_ROS_RT_PRIORITY', '') if priority is None else str(priority)
    if not value.strip() or value.strip() == '0':
        return None
    try:
        prio = int(value)
        for tid in _threads():
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
    except (ValueError, OSError) as exc:
        raise IlcError(f'ILC_ROS_RT_PRIORITY must be a SCHED_FIFO priority (1-99) this process '
                       f'may take; got {value!r} ({exc})') from None
    return prio


def _node_name(node_class):
    system = getattr(node_class, 'SYSTEM', None)
    if system is not None:
        return system.node(node_class.ROLE).executable
    return getattr(node_class, 'NODE_NAME', node_class.__name__)


def by_parameter(name, parameter, classes, default):
    """Return a node factory that picks its class by a start-up parameter (params file or -p).

    A node whose parameter chooses what it is (``arm_controller``'s ``interface``: the trial
    protocol, or a ros2_control robot) reads it from the start-up arguments with a short-lived
    node of the same name (so the same YAML section and ``-p`` overrides apply), then builds
    ``classes[value]``. An unknown value is an IlcConfigError naming the choices.
    """
    def factory(**kwargs):
        probe = rclpy.create_node(name, start_parameter_services=False, **kwargs)
        try:
            # Read, never declare: the other overrides are the real node's to check.
            given = probe._parameter_overrides.get(parameter)
            value = given.value if given is not None else default
        finally:
            probe.destroy_node()
        if value not in classes:
            raise IlcError(f'invalid parameter: {parameter} must be one of {list(classes)}; '
                           f'got {value!r}')
        return classes[value](**kwargs)
    factory.NODE_NAME = name
    return factory


def run(node_class, args=None):
    """Run the main() of a node: init, construct, spin, clean up; exit code 1 on a config error.

    A user's mistake (a bad parameter value or type, an unreadable parameter file, bad ROS
    arguments, an unusable memory file) ends with one line naming it and exit code 1, never a
    traceback. SIGINT and SIGTERM only raise a flag: the callback running at that moment
    finishes, then the node is closed and destroyed cleanly (no publish on a dead context).
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl
    from rclpy.signals import SignalHandlerOptions
    name = _node_name(node_class)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _impl.RCLError as exc:
        print(f'[{name}] error: bad ROS arguments: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 1
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    node = None
    code = 0
    try:
        set_cpu_affinity()
        set_realtime_priority()
        node = node_class()
        freeze_gc()
        executor = make_executor()
        executor.add_node(node)
        spin_until_done(node, executor, stop=lambda: bool(stopping))
        code = getattr(node, 'exit_code', 0)
    except IlcError as exc:
        print(f'[{name}] error: {exc}', file=sys.stderr)
        code = 1
    except _impl.RCLError as exc:
        print(f'[{name}] error: {str(exc).splitlines()[0]}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
