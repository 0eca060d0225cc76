"""trial_recorder: records a system's topics to an MCAP bag in rosbag2's layout.

Which topics, with which type and QoS, comes from the system's descriptor (parameter ``system``,
a name of :mod:`ilc_ros.systems`): exactly the topics it declares, nothing of other systems.
Required topics get their channel at once; optional ones (``TopicSpec.optional``) when their
first message arrives, so a bag holds no empty channel of a feature that was off.

Subscriptions are raw (the bag holds the exact CDR bytes that crossed DDS). Log times come from
the node clock, which runs on sim time (/clock) unless ``use_sim_time`` is set false. The run's
settings (every parameter of the system's nodes, read back from their parameter services by
the names of their tables once each node has declared them: the values the nodes run with,
whatever the parameter file said) go into metadata.yaml as custom data, with the
system's name and the namespace. The bag is closed on shutdown; a recorder killed outright
leaves a bag readable up to its last complete chunk.
"""

import json
import os
import time

from rcl_interfaces.srv import GetParameters
from rclpy.node import Node

from ilc_ros import __version__, interface
from ilc_ros.bag import BagWriter
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import RECORDER_PARAMS
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run, steady_timer, use_sim_time
from ilc_ros.ros.parameters import ParameterTable
from ilc_ros.systems import get as get_system


def default_bag_path(tag='ilc'):
    """``bags/<YYYYmmdd-HHMMSS>_<tag>`` under the current directory."""
    return os.path.join('bags', f'{time.strftime("%Y%m%d-%H%M%S")}_{tag}')


def message_class(msgtype):
    """Import the rclpy message class of ``pkg/msg/Type``."""
    import importlib
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


class TrialRecorderNode(Node):
    """Records the topics of one system into a bag; see the module docstring."""

    NODE_NAME = 'trial_recorder'

    def __init__(self, custom_data=None, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        use_sim_time(self)
        self.params = ParameterTable(self, RECORDER_PARAMS)
        try:
            self.system = get_system(self.params['system'])
        except KeyError as exc:
            raise IlcConfigError(f'invalid parameter: system: {exc.args[0]}') from None
        self.done = False
        self.exit_code = 0
        path = self.params['bag_path'] or default_bag_path(self.system.name)
        custom = {'ilc_ros.version': __version__, 'ilc_ros.system': self.system.name,
                  'ilc_ros.namespace': self.get_namespace(), **(custom_data or {})}
        self.writer = BagWriter(path, custom_data=custom, chunk_size=self.params['chunk_size'])
        self.bag_path = str(self.writer.path)
        self.run_status = None           # values of the plant's run status
        self.run_level = None
        self.on_metrics = None           # optional hook(msg) for the experiment's progress
        self.on_status = None            # optional hook(status) for every trial status
        self.n_iterations = 0            # iteration reports recorded
        self.resolved = {}               # declared name -> resolved topic name
        self.subscriptions_by_topic = {}  # declared name -> its raw subscription
        for spec in self.system.topics:
            name = self.resolve_topic_name(spec.name)
            self.resolved[spec.name] = name
            if not spec.optional:
                self._add(spec, name)
            self.subscriptions_by_topic[spec.name] = self.create_subscription(
                message_class(spec.msgtype), spec.name, self._callback(spec, name),
                qos.subscriber(spec.qos), raw=True)
        self._nodes = {n.executable: n for n in self.system.nodes}
        self._settings_pending = {n.executable for n in self.system.nodes if n.in_experiment}
        self._settings_clients = {
            exe: self.create_client(GetParameters, f'{exe}/get_parameters')
            for exe in self._nodes}
        self._busy = set()
        self._settings_timer = steady_timer(self, 0.2, self._fetch_settings)
        self.get_logger().info(f'recording the {len(self.system.topics)} topics of '
                               f'{self.system.name} to {self.bag_path}')

    def _add(self, spec, name):
        self.writer.add_topic(name, spec.msgtype, qos.as_dict(qos.publisher(spec.qos)))

    def _callback(self, spec, name):
        writer = self.writer
        clock = self.get_clock()
        added = [not spec.optional]

        def write(data):
            if not added[0]:
                self._add(spec, name)
                added[0] = True
            writer.write(name, data, clock.now().nanoseconds)

        if spec.name == interface.TRIAL_STATUS:
            def cb(data):
                write(data)
                self._statuses(data)
        elif spec.name == interface.METRICS:
            def cb(data):
                write(data)
                self._metrics(data)
        else:
            cb = write
        return cb

    def _metrics(self, data):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
        msg = deserialize_message(data, DiagnosticArray)
        for status in msg.status:
            if status.hardware_id == self.system.name and \
                    interface.status_kind(status.name) == interface.ITERATION:
                self.n_iterations += 1
                if self.on_metrics is not None:
                    self.on_metrics(conv.parse_values(status))

    def _statuses(self, data):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
        msg = deserialize_message(data, DiagnosticArray)
        for status in msg.status:
            if status.hardware_id != self.system.name:
                continue            # another system's (or a stray) verdict: recorded, not used
            kind = interface.status_kind(status.name)
            if kind == interface.RUN:
                self.run_status = dict(conv.parse_values(status), message=status.message)
                self.run_level = conv.status_level(status)
            elif kind == interface.TRIAL and self.on_status is not None:
                self.on_status(conv.parse_values(status), conv.status_level(status))

    def _fetch_settings(self):
        wanted = [exe for exe in self._nodes if exe not in self._busy
                  and (exe in self._settings_pending or exe not in self._fetched)]
        for exe in wanted:
            client = self._settings_clients[exe]
            if not client.service_is_ready():
                continue
            names = [s.name for s in self._nodes[exe].table]
            self._busy.add(exe)
            future = client.call_async(GetParameters.Request(names=names))
            future.add_done_callback(lambda f, exe=exe, names=names:
                                     self._got_settings(exe, names, f))
        if not self._settings_pending and len(self._fetched) == len(self._nodes):
            self._settings_timer.cancel()

    @property
    def _fetched(self):
        return {k.split('.')[0] for k in self.writer.custom_data if k.endswith('.parameters')}

    def _got_settings(self, exe, names, future):
        self._busy.discard(exe)
        try:
            values = future.result().values
        except Exception as exc:  # noqa: B902 -- a failed service call only loses metadata
            self.get_logger().warning(f'could not read the settings of {exe}: {exc}')
            return
        if len(values) != len(names):
            self.get_logger().warning(f'{exe} answered {len(values)} of {len(names)} '
                                      'parameters; not its table?')
            return
        from rcl_interfaces.msg import ParameterType
        from rclpy.parameter import parameter_value_to_python
        if values and all(v.type == ParameterType.PARAMETER_NOT_SET for v in values):
            # Nothing declared yet (a node still being built, or declaring later): asked again
            # at the next tick, so what is recorded is what the node runs with. (One row alone
            # may stay unset: an automatic list given as [] in a file.)
            self.get_logger().debug(f'{exe} has not declared its parameters yet')
            return
        settings = {name: parameter_value_to_python(v) for name, v in zip(names, values)}
        self.writer.set_custom_data(f'{exe}.parameters', json.dumps(settings))
        self._settings_pending.discard(exe)

    def matched(self, name):
        """Return how many publishers DDS has matched to the recording of topic ``name``."""
        return self.subscriptions_by_topic[name].get_publisher_count()

    @property
    def settings_recorded(self):
        """Whether the parameters of every experiment node went into the bag's custom data."""
        return not self._settings_pending

    @property
    def counts(self):
        """Messages recorded per declared topic name (relative, as the system declares it)."""
        by_resolved = self.writer.message_counts
        return {name: by_resolved.get(res, 0) for name, res in self.resolved.items()}

    def close(self):
        """Finish the bag (idempotent)."""
        self.writer.close()
        self.get_logger().info(f'bag closed: {self.bag_path} '
                               f'({self.writer.message_count} messages)')


def main(args=None):
    """Console script ``trial_recorder``."""
    return run(TrialRecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
