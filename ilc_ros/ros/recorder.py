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

Besides the system's topics, every bag holds what ROS viewers read (:meth:`_add_viewer_topics`):
``/diagnostics`` (the nodes' standard diagnostics, :mod:`ilc_ros.ros.diagnostics`; only this
namespace's statuses) and, for a system with a ``robot_description``, ``/tf_static`` and ``/tf``
(tf2_msgs/msg/TFMessage) computed here from the URDF and the recorded joint states
(:class:`ilc_ros.core.tf.TreePoses`: what robot_state_publisher would publish), at most every
:data:`TF_PERIOD_NS` of sim time, so Foxglove's 3D panel shows the arm moving in the bag.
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
from ilc_ros.ros.node import destroyed_on_error, run, steady_timer, use_sim_time
from ilc_ros.ros.parameters import ParameterTable
from ilc_ros.ros.services import AskAgain
from ilc_ros.systems import get as get_system

SETTINGS_ANSWER_TIMEOUT = 1.0  # s without an answer to a settings request: asked again
TF_PERIOD_NS = 20_000_000        # /tf at most every 20 ms of sim time (50 Hz: a smooth 3D view)


def viewer_topics(system):
    """Return the topics a bag of ``system`` holds besides the declared ones (absolute names)."""
    arm = any(t.name == 'robot_description' for t in system.topics)
    return ('/diagnostics',) + (('/tf', '/tf_static') if arm else ())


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

    @destroyed_on_error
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
        self._settings_calls = {      # a lost reply is asked again (AskAgain)
            exe: AskAgain(self.create_client(GetParameters, f'{exe}/get_parameters'),
                          SETTINGS_ANSWER_TIMEOUT) for exe in self._nodes}
        self._settings_timer = steady_timer(self, 0.2, self._fetch_settings)
        self._add_viewer_topics()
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

        if spec.name == 'robot_description':
            def cb(data):
                write(data)
                self._description(data, clock.now().nanoseconds)
        elif spec.name == self.system.sample_topic and 'robot_description' in self.resolved:
            def cb(data):
                write(data)
                self._tf(data)
        elif spec.name == interface.TRIAL_STATUS:
            def cb(data):
                write(data)
                self._statuses(data)
        elif spec.name == interface.METRICS:
            def cb(data):
                write(data)
                self._metrics(data)
        else:
            cb = write

        def guarded(data):
            if not self.writer.closed:   # a message taken just before close(): dropped
                cb(data)
        return guarded

    # ---------------------------------------------------------------- viewer topics
    def _add_viewer_topics(self):
        """Record /diagnostics; write /tf and /tf_static once a robot_description arrives."""
        from diagnostic_msgs.msg import DiagnosticArray
        from ilc_ros.ros import diagnostics
        self.diagnostics = diagnostics.Diagnostics(self, self.system.name, self._diagnostic_state)
        ns = self.get_namespace().strip('/')
        self._own_status = (lambda name: name.startswith(ns + '/')) if ns else \
            (lambda name: '/' not in name.split(': ', 1)[0])
        self._diagnostics_added = False
        if diagnostics.TOPIC not in self.resolved:     # (a system may declare it: recorded so)
            self.create_subscription(DiagnosticArray, diagnostics.TOPIC, self._on_diagnostics,
                                     diagnostics.QOS, raw=True)
        self.tree = None                 # TreePoses of the robot_description, once it came
        self._tf_next = None
        self._decode_state = None

    def _on_diagnostics(self, data):
        if self.writer.closed:
            return
        from diagnostic_msgs.msg import DiagnosticArray
        from ilc_ros.ros import diagnostics
        from rclpy.serialization import deserialize_message
        msg = deserialize_message(data, DiagnosticArray)
        if not any(self._own_status(s.name) for s in msg.status):
            return                       # another namespace's nodes: not this run's
        if not self._diagnostics_added:
            self.writer.add_topic(diagnostics.TOPIC, 'diagnostic_msgs/msg/DiagnosticArray',
                                  qos.as_dict(diagnostics.QOS))
            self._diagnostics_added = True
        self.writer.write(diagnostics.TOPIC, data, self.get_clock().now().nanoseconds)

    def _diagnostic_state(self):
        from ilc_ros.ros.diagnostics import OK
        return OK, f'recording to {self.bag_path}', {
            'messages': self.writer.message_count, 'iterations': self.n_iterations}

    def _description(self, data, log_ns):
        """Build the TF tree of a robot_description and write its fixed joints to /tf_static."""
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String
        from ilc_ros.bag.tf import TF_TYPE, tf_message_bytes
        from ilc_ros.core.errors import IlcError
        from ilc_ros.core.tf import TreePoses
        from ilc_ros.ros import cdr
        try:
            tree = TreePoses(deserialize_message(data, String).data)
        except (IlcError, ValueError, RuntimeError) as exc:
            self.get_logger().warning(f'no /tf in the bag: robot_description unusable: {exc}')
            return
        if self.tree is None:
            self.writer.add_topic('/tf', TF_TYPE, qos.as_dict(qos.publisher('stream')))
            self.writer.add_topic('/tf_static', TF_TYPE, qos.as_dict(qos.LATCHED))
        self.tree, self._tf_next = tree, None
        self._decode_state = cdr.JointStateDecoder()
        self.writer.write('/tf_static', tf_message_bytes(log_ns, tree.static()), log_ns)

    def _tf(self, data):
        """Write /tf for a recorded joint state (at most every TF_PERIOD_NS of its stamps)."""
        if self.tree is None:
            return
        from ilc_ros.bag.tf import tf_message_bytes
        from ilc_ros.core.errors import IlcError
        try:
            msg = self._decode_state(data)
        except IlcError:
            return                       # junk: recorded as it came, no pose from it
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._tf_next is not None and self._tf_next - TF_PERIOD_NS <= stamp < self._tf_next:
            return
        self._tf_next = stamp + TF_PERIOD_NS
        transforms = self.tree.moving(msg.name, msg.position)
        self.writer.write('/tf', tf_message_bytes(stamp, transforms),
                          self.get_clock().now().nanoseconds)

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
        for exe in self._nodes:
            if exe in self._settings_pending or exe not in self._fetched:
                names = [s.name for s in self._nodes[exe].table]
                self._settings_calls[exe].poll(
                    lambda names=names: GetParameters.Request(names=names),
                    lambda f, exe=exe, names=names: self._got_settings(exe, names, f))
        if not self._settings_pending and len(self._fetched) == len(self._nodes):
            self._settings_timer.cancel()

    @property
    def _fetched(self):
        return {k.split('.')[0] for k in self.writer.custom_data if k.endswith('.parameters')}

    def _got_settings(self, exe, names, future):
        if self.writer.closed or future.cancelled():
            return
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
    def settings_missing(self):
        """Return the experiment nodes whose parameters the bag does not have (yet)."""
        return set(self._settings_pending)

    @property
    def counts(self):
        """Messages recorded per declared topic name (relative, as the system declares it)."""
        by_resolved = self.writer.message_counts
        return {name: by_resolved.get(res, 0) for name, res in self.resolved.items()}

    def close(self):
        """Finish the bag (idempotent); nothing more arrives (subscriptions and timers end)."""
        for sub in list(self.subscriptions):
            self.destroy_subscription(sub)
        for timer in list(self.timers):
            self.destroy_timer(timer)
        self.writer.close()
        self.get_logger().info(f'bag closed: {self.bag_path} '
                               f'({self.writer.message_count} messages)')


def main(args=None):
    """Console script ``trial_recorder``."""
    return run(TrialRecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
