"""arm_plant: the user's robot (a URDF) simulated with Pinocchio or MuJoCo, as a ROS 2 node.

Publishes (names relative to the node's namespace)
    robot_description (std_msgs/String, transient local): the URDF, once, as
        robot_state_publisher publishes it.
    joint_states (sensor_msgs/JointState, STREAM): the controlled joints, with the URDF's
        names: position, velocity, and effort = the torque applied over the previous sample
        (after the effort limits; 0 at a trial's first sample); stamp = sim time.
    /clock, ilc/reference, ilc/trial_status: the trial protocol (:mod:`ilc_ros.interface`).
Subscribes
    joint_commands (sensor_msgs/JointState, STREAM): effort per controlled joint, stamped with
        the sample it answers. Clipped to the effort limits, whatever it says.
ROS parameters
    :data:`ilc_ros.systems.arm.params.PLANT_PARAMS`.

The trajectory is checked against the robot's position, velocity and effort limits before any
trial (refused with the joint, the time and the value). A trial in which a joint leaves its
position or velocity limit is aborted at that sample (a safety stop), with the joint and the
value in the verdict.
"""

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ilc_ros.core.errors import IlcValueError
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import by_parameter, run
from ilc_ros.ros.trial_plant import TrialPlantNode
from ilc_ros.systems.arm import SYSTEM
from ilc_ros.systems.arm.core.setup import reference_from, robot_from, substeps_for


class ArmPlantNode(TrialPlantNode):
    """The arm simulator; see the module docstring for its interface."""

    SYSTEM = SYSTEM

    def create_publishers(self):
        """Load the robot; create robot_description and joint_states."""
        self.arm = robot_from(self.params.values)
        self.names = list(self.arm.joint_names)
        self._state_msg = cdr.JointStateEncoder(self.names)
        self.pub_state = self.create_publisher(JointState, 'joint_states', qos.STREAM)
        self.pub_description = self.create_publisher(String, 'robot_description', qos.LATCHED)
        self.pub_description.publish(String(data=self.arm.description or self.arm.urdf))
        self.get_logger().info(
            f'robot {self.arm.name}: joints {self.names}'
            + (f', locked {self.arm.locked}' if self.arm.locked else '')
            + f'; effort limits {np.round(self.arm.effort_limits, 4).tolist()}')

    def configure(self, p):
        """Build the reference (checked against the limits) and the plant."""
        from ilc_ros.core.engines import make_plant
        self.reference, self.waypoints = reference_from(p, self.arm)
        for note in self.waypoints.notes:
            self.get_logger().info(f'trajectory: {note}')
        self.substeps = substeps_for(p, self.arm)
        self.plant = make_plant(self.arm, p['engine'], p['dt'], self.substeps)
        self._applied = np.zeros(len(self.names))
        self.ref_msg = None

    def reset_trial(self, trial):
        """Put the arm at q_d(0), dq_d(0)."""
        self.plant.reset(self.reference.q[0], self.reference.dq[0])
        self._applied = np.zeros(len(self.names))

    def reference_msg(self, start_ns):
        """Return the (cached) reference message stamped ``start_ns``."""
        if self.ref_msg is None:
            self.ref_msg = conv.reference_msg(start_ns, self.names, self.reference)
        self.ref_msg.header.stamp = conv.to_time(start_ns)
        return self.ref_msg

    def publish_state(self, ns):
        """Publish joint_states (effort = the torque applied over the previous sample)."""
        self.pub_state.publish(self._state_msg(ns, self.plant.q, self.plant.dq, self._applied))

    def command_reader(self):
        """Read the stream's valid commands in one pass (the others: :meth:`parse_command`)."""
        return self.joint_command_reader(self.names)

    def parse_command(self, msg):
        """Check a joint_commands message; return its effort."""
        _, fields = conv.parse_joint_state(msg, self.names, ('effort',), 'command')
        return fields['effort']

    def apply_command(self, effort):
        """Hold the torque (clipped to the limits) over one sample; stop at a limit."""
        self._applied, saturated = self.plant.step(effort)
        self.stats['saturated_samples'] += int(saturated.any())
        violation = self.plant.limit_violation()
        if violation is not None:
            raise IlcValueError(f'safety stop: {violation}')

    def zero_command(self):
        """Return zero effort."""
        return np.zeros(len(self.names))

    def trial_values(self):
        """Return the engine and the robot's digest."""
        return {'engine': self.config['engine'], 'robot': self.arm.name,
                'robot_digest': self.arm.digest, 'substeps': self.substeps}


def main(args=None):
    """Console script ``arm_plant`` (its ``interface`` parameter picks the node)."""
    from ilc_ros.systems.arm.nodes.robot import ArmRobotNode
    return run(by_parameter('arm_plant', 'interface', {
        'trial': ArmPlantNode, 'ros2_control': ArmRobotNode, 'jtc': ArmRobotNode}, 'trial'),
        args)


if __name__ == '__main__':
    raise SystemExit(main())
