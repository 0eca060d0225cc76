"""What every node shares: parameter declaration and checks, executor, main() shape."""

import os
import signal
import sys

from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.params import check_value, descriptor, spec_table


class ParameterTable:
    """Declares a node's parameters from a spec table and guards every later change.

    ``cross_check(values) -> reason or None`` validates combinations; ``on_change(names)`` runs
    after an accepted set. Unknown names are never rejected (rclpy's advice).
    """

    def __init__(self, node, specs, cross_check=None, on_change=None):
        self._node = node
        self._specs = spec_table(specs)
        self._cross_check = cross_check
        self._on_change = on_change
        values = {}
        for spec in specs:
            value = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
            reason = check_value(spec, value)
            if reason:
                raise IlcConfigError(f'invalid parameter: {reason}')
            values[spec.name] = value
        if cross_check is not None:
            reason = cross_check(values)
            if reason:
                raise IlcConfigError(f'invalid parameters: {reason}')
        self.values = values
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._accepted)

    def _validate(self, params):
        candidate = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue
            if p.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} cannot be undeclared')
            reason = check_value(spec, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = p.value
        if self._cross_check is not None:
            reason = self._cross_check(candidate)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _accepted(self, params):
        changed = []
        for p in params:
            if p.name in self._specs:
                self.values[p.name] = p.value
                changed.append(p.name)
        if changed and self._on_change is not None:
            self._on_change(changed)

    def __getitem__(self, name):
        return self.values[name]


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

    (EventsExecutor.spin() busy-loops and ignores SIGTERM in this rclpy wheel.)
    """
    while node.context.ok() and not getattr(node, 'done', False) and not (stop and stop()):
        executor.spin_once(timeout_sec=period)


def run(node_class, args=None):
    """Run the main() of a node: init, construct, spin, clean up; exit code 1 on a config error.

    SIGINT and SIGTERM only raise a flag: the callback running at that moment finishes, then
    the node is closed and destroyed cleanly (no publish on a dead context).
    """
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    node = None
    code = 0
    try:
        node = node_class()
        executor = make_executor()
        executor.add_node(node)
        spin_until_done(node, executor, stop=lambda: bool(stopping))
        code = getattr(node, 'exit_code', 0)
    except IlcError as exc:
        print(f'[{node_class.NODE_NAME}] error: {exc}', file=sys.stderr)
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
