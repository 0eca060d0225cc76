"""Standard ROS diagnostics: every node's reports on ``/diagnostics``, as diagnostic_updater does.

Each node of the package publishes ``diagnostic_msgs/DiagnosticArray`` on the absolute topic
``/diagnostics`` (where rqt_robot_monitor, the diagnostic aggregator and Foxglove's diagnostics
panels look), besides the protocol's own topics (``ilc/trial_status``, ``ilc/metrics`` and the
plottable ``ilc/metrics_values``, which stay as they are):

- every report as it happens (a trial's verdict, an iteration's figures, a stop, the run's end):
  level OK / WARN / ERROR, the message, the key figures as ``KeyValue`` pairs (JSON values, as on
  the protocol's topics), ``hardware_id`` the system's name;
- a heartbeat about once a second (steady clock, so also while sim time stands still): a
  ``<node>: state`` status summarising the node (trial, counts, the last problem) followed by the
  latest report of each kind again, so a monitor never marks them stale.

Status names follow diagnostic_updater: ``<node>: <kind>``, where ``<node>`` is the node's fully
qualified name without the leading slash (``r1/kuc1991_plant: trial``), so two namespaced robots
on one ``/diagnostics`` stay apart.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ilc_ros.ros import conversions as conv
from ilc_ros.ros.node import steady_timer

TOPIC = '/diagnostics'
HEARTBEAT_PERIOD = 1.0           # s, steady clock (diagnostic_updater's default period)
OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]

# Reliable, with a history deep enough that a burst of per-trial reports reaches a recorder
# whole; transient local, so every subscriber matches (diagnostic_updater's volatile readers, and
# a recorder's transient-local one, which then also gets what was published before it joined).
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                 reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


def status_prefix(node):
    """Return ``<namespace>/<name>`` of a node without the leading slash (the status prefix)."""
    return node.get_fully_qualified_name().lstrip('/')


def kind_of(name):
    """Return the report kind of a status name: ``'r1/kuc1991_plant: trial'`` -> ``'trial'``."""
    return str(name).rsplit(': ', 1)[-1]


class Diagnostics:
    """A node's ``/diagnostics`` publisher: its reports as they happen, and a heartbeat.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that publishes.
    hardware_id : str
        ``hardware_id`` of every status (the system's name).
    summary : callable, optional
        ``summary() -> (level, message, {key: value})``: the heartbeat's ``<node>: state``
        status. Without it the heartbeat says ``running`` at level OK.
    period : float, optional
        Heartbeat period (s, steady clock); 0 for none.
    """

    def __init__(self, node, hardware_id, summary=None, period=HEARTBEAT_PERIOD):
        self.node = node
        self.hardware_id = str(hardware_id)
        self.summary = summary
        self.prefix = status_prefix(node)
        self.pub = node.create_publisher(DiagnosticArray, TOPIC, QOS)
        self.latest = {}             # kind -> the latest (level, name, message, hw, values)
        self.n_published = 0
        self.timer = steady_timer(node, period, self.heartbeat) if period else None

    def _item(self, level, kind, message, values):
        return (int(level), f'{self.prefix}: {kind}', str(message), self.hardware_id,
                dict(values))

    def _stamp(self):
        return self.node.get_clock().now().nanoseconds

    def report(self, level, kind, message, values, stamp_ns=None):
        """Publish one report ``<node>: <kind>`` now and keep it for the heartbeat."""
        self.publish_items([(level, kind, message, values)], stamp_ns)

    def publish_items(self, items, stamp_ns=None):
        """Publish ``[(level, kind, message, values)]`` in one array, keeping each for later."""
        statuses = [self._item(*item) for item in items]
        for status, item in zip(statuses, items):
            self.latest[item[1]] = status
        self._publish(statuses, stamp_ns)

    def forward(self, statuses, stamp_ns=None):
        """Publish statuses built for a protocol topic (``conv.diagnostic_msg`` tuples).

        Their names (``<node>/<kind>``) become ``<node>: <kind>``; level, message, hardware_id
        and values stay.
        """
        from ilc_ros import interface
        self.publish_items([(level, interface.status_kind(name), message, values)
                            for level, name, message, _hw, values in statuses], stamp_ns)

    def heartbeat(self):
        """Publish the node's state and the latest report of each kind (the timer calls it)."""
        if not self.node.context.ok():
            return
        if self.summary is None:
            level, message, values = OK, 'running', {}
        else:
            level, message, values = self.summary()
        self._publish([self._item(level, 'state', message, values)]
                      + list(self.latest.values()), None)

    def _publish(self, statuses, stamp_ns):
        stamp_ns = self._stamp() if stamp_ns is None else stamp_ns
        self.pub.publish(conv.diagnostic_msg(stamp_ns, statuses))
        self.n_published += 1
