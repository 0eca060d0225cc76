"""trial_recorder: records every ilc_ros topic to an MCAP bag in rosbag2's layout.

Subscribes (raw CDR, so the bag holds the exact bytes that crossed DDS) to the topics of
:data:`TOPICS` with the QoS their publishers offer. Log times come from the node clock, which
runs on sim time (/clock) unless ``use_sim_time`` is set false. The run's settings (the
parameters of plant_sim and ilc_controller, fetched from their parameter services) go into
metadata.yaml as custom data. The bag is closed on shutdown; a recorder killed outright leaves a
bag readable up to its last complete chunk.
"""

import json
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
from rcl_interfaces.srv import GetParameters
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import qos
from ilc_ros.nodes.common import ParameterTable, run, steady_timer, use_sim_time
from ilc_ros.params import (CONTROLLER_PARAMS, PLANT_PARAMS, RECORDER_PARAMS,
                            VISUAL_CONTROLLER_PARAMS, VISUAL_PLANT_PARAMS)
from ilc_ros.recording import BagWriter

# topic -> (type name, message class, QoS)
TOPICS = {
    '/clock': ('rosgraph_msgs/msg/Clock', Clock, qos.STREAM),
    '/joint_states': ('sensor_msgs/msg/JointState', JointState, qos.STREAM),
    '/joint_commands': ('sensor_msgs/msg/JointState', JointState, qos.STREAM),
    '/effort_controller/commands': ('std_msgs/msg/Float64MultiArray', Float64MultiArray,
                                    qos.STREAM),
    '/ilc/reference': ('trajectory_msgs/msg/JointTrajectory', JointTrajectory, qos.REFERENCE),
    '/ilc/trial_status': ('diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
                          qos.PER_TRIAL),
    '/ilc/metrics': ('diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray, qos.PER_TRIAL),
    # visual servoing (Jiang-Unbehauen)
    '/camera/features': ('geometry_msgs/msg/PolygonStamped', PolygonStamped, qos.STREAM),
    '/tool_pose': ('geometry_msgs/msg/PoseStamped', PoseStamped, qos.STREAM),
    '/servo_node/delta_twist_cmds': ('geometry_msgs/msg/TwistStamped', TwistStamped,
                                     qos.STREAM),
}
# Parameter tables tried, in order, for each node (one per scenario); the node answers only a
# request whose names it all declares.
SETTINGS_OF = {
    'plant_sim': (PLANT_PARAMS, VISUAL_PLANT_PARAMS),
    'ilc_controller': (CONTROLLER_PARAMS, VISUAL_CONTROLLER_PARAMS),
}


def default_bag_path(tag='ilc'):
    """``bags/<YYYYmmdd-HHMMSS>_<tag>`` under the current directory."""
    return os.path.join('bags', f'{time.strftime("%Y%m%d-%H%M%S")}_{tag}')


class TrialRecorderNode(Node):
    """Records :data:`TOPICS` into a bag; see the module docstring."""

    NODE_NAME = 'trial_recorder'

    def __init__(self, custom_data=None, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        use_sim_time(self)
        self.params = ParameterTable(self, RECORDER_PARAMS)
        self.done = False
        self.exit_code = 0
        path = self.params['bag_path'] or default_bag_path()
        self.writer = BagWriter(path, custom_data=custom_data,
                                chunk_size=self.params['chunk_size'])
        self.bag_path = str(self.writer.path)
        self.run_status = None           # values of the plant's 'plant_sim/run' status
        self.on_metrics = None           # optional hook(bytes) for the experiment's progress
        self.n_iterations = 0            # 'ilc_controller/iteration' reports recorded
        for topic, (type_name, cls, profile) in TOPICS.items():
            self.writer.add_topic(topic, type_name, qos.as_dict(profile))
            self.create_subscription(cls, topic, self._callback(topic), profile, raw=True)
        self._settings_pending = {node: list(tables) for node, tables in SETTINGS_OF.items()}
        self._settings_clients = {
            node: self.create_client(GetParameters, f'/{node}/get_parameters')
            for node in SETTINGS_OF}
        self._settings_timer = steady_timer(self, 0.2, self._fetch_settings)
        self.get_logger().info(f'recording {len(TOPICS)} topics to {self.bag_path}')

    def _callback(self, topic):
        writer = self.writer
        clock = self.get_clock()
        if topic == '/ilc/trial_status':
            def cb(data):
                writer.write(topic, data, clock.now().nanoseconds)
                self._check_run_status(data)
        elif topic == '/ilc/metrics':
            def cb(data):
                writer.write(topic, data, clock.now().nanoseconds)
                self._count_iterations(data)
                if self.on_metrics is not None:
                    self.on_metrics(data)
        else:
            def cb(data):
                writer.write(topic, data, clock.now().nanoseconds)
        return cb

    def _count_iterations(self, data):
        from rclpy.serialization import deserialize_message
        msg = deserialize_message(data, DiagnosticArray)
        self.n_iterations += sum(s.name == 'ilc_controller/iteration' for s in msg.status)

    def _check_run_status(self, data):
        from rclpy.serialization import deserialize_message
        from ilc_ros.conversions import parse_values
        msg = deserialize_message(data, DiagnosticArray)
        for status in msg.status:
            if status.name == 'plant_sim/run':
                self.run_status = parse_values(status)

    def _fetch_settings(self):
        for node, tables in list(self._settings_pending.items()):
            client = self._settings_clients[node]
            if not client.service_is_ready() or getattr(client, '_ilc_busy', False):
                continue
            if not tables:
                self._settings_pending.pop(node)
                continue
            specs = tables[0]
            request = GetParameters.Request(names=[s.name for s in specs])
            client._ilc_busy = True
            future = client.call_async(request)
            future.add_done_callback(lambda f, node=node, specs=specs:
                                     self._got_settings(node, specs, f))
        if not self._settings_pending:
            self._settings_timer.cancel()

    def _got_settings(self, node, specs, future):
        self._settings_clients[node]._ilc_busy = False
        try:
            values = future.result().values
        except Exception as exc:  # noqa: B902 -- a failed service call only loses metadata
            self.get_logger().warning(f'could not read the settings of {node}: {exc}')
            return
        if len(values) != len(specs):       # not this scenario's table: try the next one
            tables = self._settings_pending.get(node)
            if tables:
                tables.pop(0)
            return
        from rclpy.parameter import parameter_value_to_python
        settings = {s.name: parameter_value_to_python(v) for s, v in zip(specs, values)}
        self.writer.set_custom_data(f'{node}.parameters', json.dumps(settings))
        self._settings_pending.pop(node, None)

    @property
    def settings_recorded(self):
        """Whether the parameters of every node went into the bag's custom data."""
        return not self._settings_pending

    @property
    def counts(self):
        """Messages recorded per topic."""
        return self.writer.message_counts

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
