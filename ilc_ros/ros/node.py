"""What every node shares: sim time, steady timers, the executor and the main() shape."""

import functools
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


def use_sample_time(node):
    """Run the node on sim time that the node sets itself, without /clock; True if it does.

    For a node whose input samples carry the sim time in their stamps (a trial controller): the
    node's clock is ROS time (``use_sim_time`` true, as with :func:`use_sim_time`), but rclpy's
    time source does not subscribe ``/clock`` (in lockstep the plant publishes it with every
    sample: a second message per sample to receive, decode and dispatch); the node sets the
    time (:meth:`rclpy.clock.ROSClock.set_ros_time_override`) from the stamps of the samples it
    handles. A ``use_sim_time`` of the node's parameters is rclpy's as usual (true: /clock;
    false: wall time), and so is one set later: False is returned then.
    """
    if 'use_sim_time' in node._parameter_overrides:
        return False
    node.set_parameters([Parameter('use_sim_time', value=True)])
    source = node._time_source
    if source._clock_sub is not None:       # rclpy's time source just subscribed /clock
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None
    return True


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


def _has_rcl_node(node):
    """Return whether ``node`` holds a live rcl node (Node.__init__ ran; not destroyed)."""
    try:
        with node.handle:
            return True
    except Exception:               # noqa: B902 -- AttributeError, InvalidHandle
        return False


def destroyed_on_error(init):
    """Decorate a node class's ``__init__``: a constructor that raises destroys its node first.

    The rcl node (and its DDS participant, publishers of latched topics included) exists once
    ``Node.__init__`` has returned; a caller that gets the exception has no object to destroy,
    and in a process that goes on (a test run, a composition) the node would serve its latched
    messages until the garbage collector happened to find it.
    """
    @functools.wraps(init)
    def wrapper(self, *args, **kwargs):
        try:
            init(self, *args, **kwargs)
        except BaseException:
            if _has_rcl_node(self):
                try:
                    self.destroy_node()
                except Exception:   # noqa: B902 -- best effort: the original error matters
                    pass
            raise
    return wrapper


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

    def restart(self):
        """Put the next deadline a period from now (the grid starts again here)."""
        self.next_ns = time.monotonic_ns() + self.period_ns
        if not self._driven:
            self._timer.reset()

    def cancel(self):
        """Stop for good."""
        tickers = self._node.__dict__.get('_steady_tickers', [])
        if self in tickers:
            tickers.remove(self)
        if not self._driven:
            self._timer.cancel()


_GC_FREEZE = []          # [True] once a process has declared the collector its own


def own_gc():
    """Let :func:`freeze_gc` act in this process: call it only in a process a node owns.

    :func:`run` does (a node's executable); so may a benchmark that runs nodes in its own
    process. A node inside someone else's process (the test suite, ``ilc_experiment``'s
    recorder, a user's composition) leaves that process's collector alone: ``gc.freeze()``
    makes every object alive at that moment immortal, among them whatever the host has
    dropped but not yet collected (an rclpy node never destroyed keeps its DDS participant
    and serves its latched messages to whoever joins that domain later).
    """
    if not _GC_FREEZE:
        _GC_FREEZE.append(True)


def freeze_gc():
    """Move every object alive now out of the garbage collector's reach (``gc.freeze()``).

    Call it when start-up (or a trial's set-up) is over: a full collection then scans only what
    was allocated since, 0.01 ms instead of 13-57 ms (measured on this package's nodes, about
    40 000 tracked objects), so no collection pauses a realtime loop for more than a period.
    Only in a process that :func:`own_gc` declared a node's own (elsewhere nothing happens);
    ``ILC_ROS_GC_FREEZE=0`` turns it off. Returns whether it froze.
    """
    if _GC_FREEZE and os.environ.get('ILC_ROS_GC_FREEZE', '1') != '0':
        gc.freeze()
        return True
    return False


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
    first = next(iter(classes.values()))
    factory.SYSTEM = getattr(first, 'SYSTEM', None)
    factory.ROLE = getattr(first, 'ROLE', None)
    # The DDS profile is chosen before the parameter is read: the large one if any class needs it.
    factory.LARGE_MESSAGES = any(getattr(c, 'LARGE_MESSAGES', False) for c in classes.values())
    return factory


def check_start_parameters(node_class, name, context=None):
    """Return the one line naming a start-up parameter no node declares (None if all are known).

    Reads what the node would be given (its parameter file sections and ``-p``, rclpy's
    overrides) with a short-lived node of the same name, before the node is built: a typo
    (``-p betta:=0.5``) stops the start instead of being dropped without a word. The names
    of the system's other nodes and of the recorder are known too (a shared ``/**`` section
    gives every node all of them).
    """
    from ilc_ros.core.params import RECORDER_PARAMS
    from ilc_ros.ros.parameters import unknown_parameter
    from ilc_ros.systems import DEFAULT, get, names
    probe = rclpy.create_node(name, context=context, start_parameter_services=False,
                              enable_rosout=False)
    try:
        given = dict(probe._parameter_overrides)
    finally:
        probe.destroy_node()
    recorder = {s.name for s in RECORDER_PARAMS}
    system = getattr(node_class, 'SYSTEM', None)
    if name == 'trial_recorder':
        chosen = given.get('system')
        chosen = chosen.value if chosen is not None else DEFAULT
        system = get(chosen) if chosen in names() else None
        own = recorder
    elif system is not None:
        role = getattr(node_class, 'ROLE', None)
        own = {s.name for n in system.nodes if n.role == role for s in n.table}
    else:
        return None
    others = recorder | {s.name for n in (system.nodes if system else ()) for s in n.table}
    return unknown_parameter(given, own, others)


def _wants_help(args):
    """Whether ``-h`` / ``--help`` is among the node's own arguments (before ``--ros-args``)."""
    argv = list(sys.argv if args is None else args)[1:]
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    return any(a in ('-h', '--help') for a in argv)


def usage(name):
    """Return the ``--help`` text of the node executable ``name``: what it is, its parameters."""
    from ilc_ros.core.params import RECORDER_PARAMS
    from ilc_ros.systems import all_systems
    description, table = '', ()
    if name == 'trial_recorder':
        description = ('records the topics of one system (parameter system) to an MCAP bag in '
                       "rosbag2's layout")
        table = RECORDER_PARAMS
    for system in all_systems(check=False):
        for spec in system.nodes:
            if spec.executable == name:
                description = f'{system.name}: {spec.description}'
                table = spec.table
    what = f': {description}.' if description else '.'
    lines = [f'usage: {name} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] '
             '[-r FROM:=TO ...]]', '', f'ROS 2 node {name}{what}', '',
             'ROS parameters (-p NAME:=VALUE, or a --params-file YAML):']
    for spec in table:
        lines.append(f'  {spec.name} (default {spec.default!r})')
        lines.append(f'      {spec.description}')
    lines.append('')
    lines.append('Exits 0 when done, 1 on a bad parameter or argument, 2 on a memory or setting '
                 'unfit for the run.')
    return '\n'.join(lines)


def apply_dds_profile(node_class, environ=None):
    """Point Fast DDS at the shipped profile for ``node_class``'s process (see ilc_ros.ros.dds).

    The large-message profile for a class with ``LARGE_MESSAGES`` true (the trial plants, which
    publish messages over 512 KB, and the camera route's nodes), the base one (the writers'
    100 ms heartbeat) for every other; a profile or RMW the user chose is kept. Returns the
    path applied, or None.
    """
    from ilc_ros.ros.dds import use_shipped_profile
    return use_shipped_profile(environ, bool(getattr(node_class, 'LARGE_MESSAGES', False)))


def run(node_class, args=None):
    """Run the main() of a node: init, construct, spin, clean up; exit code 1 on a config error.

    The process's Fast DDS profile is applied first (:func:`apply_dds_profile`).
    ``-h`` / ``--help`` (before any ``--ros-args``) prints the usage and the node's parameters
    and returns 0 without starting ROS. A user's mistake (a parameter no node declares, checked
    before the node is built, a bad parameter value or type, an unreadable parameter file, bad
    ROS arguments, an unusable memory file) ends with one line naming it and exit code 1, never
    a traceback. SIGINT and SIGTERM only raise a flag: the callback running at that moment
    finishes, then the node is closed and destroyed cleanly (no publish on a dead context).
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl
    from rclpy.signals import SignalHandlerOptions
    name = _node_name(node_class)
    if _wants_help(args):
        print(usage(name))
        return 0
    if not rclpy.ok():
        apply_dds_profile(node_class)   # before rclpy creates the participant
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _impl.RCLError as exc:
        print(f'[{name}] error: bad ROS arguments: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 1
    try:
        reason = check_start_parameters(node_class, name)
    except _impl.RCLError as exc:
        reason = str(exc).splitlines()[0]
    if reason:
        print(f'[{name}] error: {reason}', file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    node = None
    code = 0
    try:
        set_cpu_affinity()
        set_realtime_priority()
        own_gc()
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
