"""toy_pendulum_controller: PD-type ILC on the shared trial machinery."""

import numpy as np
from sensor_msgs.msg import JointState
from toysys import SYSTEM
from toysys.core import load_memory, PdTypeIlc, save_memory, ToyMemory

from ilc_ros.core.errors import IlcError
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_controller import TrialControllerNode

NAMES = ['pendulum']


class ToyControllerNode(TrialControllerNode):
    """The learning controller."""

    SYSTEM = SYSTEM

    def create_io(self):
        """Create joint_commands and joint_states."""
        self.pub_cmd = self.create_publisher(JointState, 'joint_commands', qos.STREAM)
        self._command_msg = cdr.JointStateEncoder(NAMES)
        self._decode = cdr.JointStateDecoder()
        self.create_subscription(JointState, 'joint_states', self._on_state, qos.STREAM,
                                 raw=True)

    def _on_state(self, data):
        try:
            stamp, fields = conv.parse_joint_state(self._decode(data), NAMES)
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self.on_sample(stamp, (float(fields['position'][0]), float(fields['velocity'][0])))

    def parse_reference(self, msg):
        """Parse the reference."""
        return conv.parse_reference(msg, NAMES)

    def load_memory_file(self, path):
        """Read a memory."""
        return load_memory(path)

    def save_memory_file(self, memory, path):
        """Write a memory."""
        save_memory(memory, path)

    def new_memory(self, reference):
        """Return an empty memory."""
        return ToyMemory(np.zeros(reference.n_samples))

    def make_controller(self, reference, memory):
        """Build the learning core from the memory."""
        return PdTypeIlc(reference, self.params['kp'], self.params['kd'], self.params['beta'],
                         memory.u_ff, memory.iteration)

    def compute(self, k, sample):
        """Return the torque for sample k."""
        return self.ctrl.command(k, *sample, allow_gap=True)

    def stop_command(self):
        """Return zero torque."""
        return np.zeros(1)

    def publish_command(self, stamp, command):
        """Publish joint_commands."""
        self.pub_cmd.publish(self._command_msg(stamp, effort=command))

    def learn(self, record, start_ns):
        """Learn; return the figures."""
        self.ctrl.learn(record, update=self.params['learning_enabled'])
        rms = float(np.sqrt(np.mean(record.e ** 2)))
        self.memory.u_ff, self.memory.iteration = self.ctrl.u_ff.copy(), self.ctrl.iteration
        self.memory.rms.append(rms)
        return {'rms_e': rms}


def main(args=None):
    """Console entry."""
    return run(ToyControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
