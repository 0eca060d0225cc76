"""spacearm_plant: the free-floating space manipulator as a ROS 2 node.

Publishes (names relative to the node's namespace), every sample, all with the sample's stamp
    base/imu (sensor_msgs/Imu, STREAM): base attitude (quaternion x, y, z, w, base_link to
        world) and body rate (rad/s, base_link); no linear acceleration is measured
        (``linear_acceleration_covariance[0] = -1``).
    base/odom (nav_msgs/Odometry, STREAM): ground truth of the base for analysis: position (m)
        and attitude in ``world``, twist in ``base_link`` (m/s, rad/s). Only the measured_base
        option of the controller reads it.
    joint_states (sensor_msgs/JointState, STREAM): ``arm_joint1..n, wheel_x, wheel_y, wheel_z``;
        position (rad), velocity (rad/s; wheels relative to the base), effort = the torque
        applied over the previous sample after the limits (N m; 0 at a trial's first sample).
    /clock (rosgraph_msgs/Clock): sim time of each sample.
    ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE): at every trial start, the
        desired ``base_yaw, base_pitch, base_roll`` (held at the initial attitude: 0) and arm
        joints with rates and accelerations, one point per sample.
    ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): at every trial end, level OK
        (complete) or ERROR (aborted, with the reason), with ``saturated_samples`` (a torque
        clipped), ``speed_limited_samples`` (a wheel at its speed limit not driven faster),
        ``linear_momentum_drift`` (N s) and ``angular_momentum_drift`` (N m s);
        ``spacearm_plant/run`` when the run ends.
Subscribes
    joint_commands (sensor_msgs/JointState, STREAM): effort for the arm joints and the wheels
        (N m), stamped with the sample it answers. Whatever it says, the torque limits and the
        wheel speed limits hold.
ROS parameters
    :data:`ilc_ros.systems.spacearm.params.PLANT_PARAMS` (``--ros-args --params-file
    config/spacearm.yaml``). Changes take effect at the next trial start.

The trial protocol (lockstep and realtime, time slots, junk-robust command matching) is
:class:`ilc_ros.ros.trial_plant.TrialPlantNode`'s.
"""

import numpy as np
from sensor_msgs.msg import JointState

from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_plant import TrialPlantNode
from ilc_ros.systems.spacearm import SYSTEM
from ilc_ros.systems.spacearm.core.session import make_plant
from ilc_ros.systems.spacearm.nodes.conversions import imu_msg, odometry_msg

WORLD_FRAME = 'world'
BASE_FRAME = 'base_link'


class SpaceArmPlantNode(TrialPlantNode):
    """The space manipulator simulator; see the module docstring for its interface."""

    SYSTEM = SYSTEM

    def create_publishers(self):
        """Create base/imu, base/odom and joint_states."""
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu
        self.pub_imu = self.create_publisher(Imu, 'base/imu', qos.STREAM)
        self.pub_odom = self.create_publisher(Odometry, 'base/odom', qos.STREAM)
        self.pub_state = self.create_publisher(JointState, 'joint_states', qos.STREAM)
        self._imu_msg = None
        self._odom_msg = None

    def configure(self, p):
        """Build the plant (the true system, payload included) and the reference."""
        self.plant, self.reference = make_plant(p)
        self.names = list(self.plant.joint_names)
        self.channels = ['base_yaw', 'base_pitch', 'base_roll'] + self.names[:-3]
        self._state_msg = cdr.JointStateEncoder(self.names)
        self.ref_msg = None
        self._momentum_start = None

    def reset_trial(self, trial):
        """Put the arm at its reference start, the base at rest at the identity, wheels at 0."""
        ref = self.reference
        self.plant.reset(ref.q[0, 3:], ref.dq[0, 3:])
        self._momentum_start = self.plant.momentum()
        self.stats['speed_limited_samples'] = 0

    def reference_msg(self, start_ns):
        """Return the (cached) reference message stamped ``start_ns``."""
        if self.ref_msg is None:
            self.ref_msg = conv.reference_msg(start_ns, self.channels, self.reference)
        self.ref_msg.header.stamp = conv.to_time(start_ns)
        return self.ref_msg

    def publish_state(self, ns):
        """Publish base/imu, base/odom and joint_states of the current state."""
        plant = self.plant
        imu = plant.imu()
        self._imu_msg = imu_msg(ns, BASE_FRAME, imu['orientation'],
                                imu['angular_velocity'], msg=self._imu_msg)
        self.pub_imu.publish(self._imu_msg)
        odom = plant.odometry()
        self._odom_msg = odometry_msg(ns, WORLD_FRAME, BASE_FRAME, odom['position'],
                                      odom['orientation'], odom['linear_velocity'],
                                      odom['angular_velocity'], msg=self._odom_msg)
        self.pub_odom.publish(self._odom_msg)
        js = plant.joint_state()
        self.pub_state.publish(self._state_msg(ns, js['position'], js['velocity'],
                                               js['effort']))

    def command_reader(self):
        """Read the stream's valid commands in one pass (the others: :meth:`parse_command`)."""
        return self.joint_command_reader(self.names)

    def parse_command(self, msg):
        """Check a joint_commands message; return its effort ``[arm, wheels]``."""
        _, fields = conv.parse_joint_state(msg, self.names, ('effort',), 'command')
        return fields['effort']

    def apply_command(self, effort):
        """Hold the torque (limited) over one sample."""
        _, saturated, speed_limited = self.plant.step(effort)
        self.stats['saturated_samples'] += int(saturated.any())
        self.stats['speed_limited_samples'] += int(np.any(speed_limited))

    def zero_command(self):
        """Return zero torque."""
        return np.zeros(len(self.names))

    def trial_values(self):
        """Return the payload and the momentum drift of the trial (conserved: no base force)."""
        out = {'payload_mass': float(self.config['payload_mass'])}
        if self._momentum_start is not None:
            drift = self.plant.momentum() - self._momentum_start
            out.update(linear_momentum_drift=float(np.linalg.norm(drift[:3])),
                       angular_momentum_drift=float(np.linalg.norm(drift[3:])))
        return out


def main(args=None):
    """Console script ``spacearm_plant``."""
    return run(SpaceArmPlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
