"""toy_pendulum_plant: the pendulum on the shared trial protocol."""

import numpy as np
from sensor_msgs.msg import JointState
from toysys import SYSTEM
from toysys.core import Pendulum, reference

from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_plant import TrialPlantNode

NAMES = ['pendulum']


class ToyPlantNode(TrialPlantNode):
    """The pendulum simulator."""

    SYSTEM = SYSTEM

    def create_publishers(self):
        """Create joint_states."""
        self._state_msg = cdr.JointStateEncoder(NAMES)
        self.pub_state = self.create_publisher(JointState, 'joint_states', qos.STREAM)

    def configure(self, p):
        """Build the reference and the pendulum."""
        self.reference = reference(p['t_f'], p['dt'])
        self.plant = Pendulum(p['mass'], p['length'], p['damping'], p['dt'])
        self._applied = np.zeros(1)

    def reset_trial(self, trial):
        """Start at the reference's first sample."""
        self.plant.reset(self.reference.q[0], self.reference.dq[0])
        self._applied = np.zeros(1)

    def reference_msg(self, start_ns):
        """Return the reference stamped ``start_ns``."""
        return conv.reference_msg(start_ns, NAMES, self.reference)

    def publish_state(self, ns):
        """Publish the sample."""
        self.pub_state.publish(self._state_msg(ns, self.plant.q, self.plant.dq, self._applied))

    def parse_command(self, msg):
        """Return the command's effort."""
        return conv.parse_joint_state(msg, NAMES, ('effort',), 'command')[1]['effort']

    def apply_command(self, effort):
        """Hold the torque over one sample."""
        self.plant.step(effort)
        self._applied = np.asarray(effort, dtype=float)

    def zero_command(self):
        """Return zero torque."""
        return np.zeros(1)


def main(args=None):
    """Console entry."""
    return run(ToyPlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
