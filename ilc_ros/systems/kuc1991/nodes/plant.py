"""kuc1991_plant: the simulated PUMA 560 (joints 1-3) as a ROS 2 node.

Publishes (names relative to the node's namespace)
    /clock (rosgraph_msgs/Clock): sim time of each sample.
    robot_description (std_msgs/String, transient local): the URDF of the arm
        (:func:`ilc_ros.core.models.bundled.puma.puma560_urdf`, joints named as joint_states
        names them), once, as robot_state_publisher publishes it: with the joint states it
        gives the TF of the arm (robot_state_publisher, Foxglove, RViz).
    joint_states (sensor_msgs/JointState, qos STREAM): position, velocity, and effort = the
        torque applied over the previous sample (0 at a trial's first sample); stamp = sim time.
    ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE: reliable, transient local): at
        every trial start, stamped with the start time, one point per sample.
    ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): at every trial end, level OK
        (complete) or ERROR (aborted, with the reason); ``kuc1991_plant/run`` when the run ends.
Subscribes
    joint_commands (sensor_msgs/JointState, STREAM): effort = commanded torque, stamped with the
        sample it answers. Clipped to the torque limits, whatever it says.
ROS parameters
    :data:`ilc_ros.systems.kuc1991.params.PLANT_PARAMS` (``--ros-args --params-file
    config/kuc1991.yaml``). Changes take effect at the next trial start.

Lockstep: sample k is published, and the plant integrates only when the command stamped t_k
arrives; without one for ``command_timeout`` s the trial is aborted and the next one starts (a
trial's first sample is sent once more at half the timeout, for a subscriber that matched late).
Realtime: a wall timer steps the plant every dt with the latest command; late and missing
commands are counted. Sim time never goes backwards: trial i owns the time slot
[start_i, start_i + t_f], and trial i + 1 starts one sample after that slot (also when trial i
was aborted early), so stamps of two trials never mix.
"""

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ilc_ros.core.models.bundled.puma import puma560_urdf
from ilc_ros.core.models.manipulator import (ManipulatorPlant, PayloadSchedule,
                                             SinusoidalDisturbance)
from ilc_ros.core.models.puma560 import build_model
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_plant import TrialPlantNode
from ilc_ros.systems.kuc1991 import SYSTEM
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference


class Kuc1991PlantNode(TrialPlantNode):
    """The PUMA 560 plant simulator; see the module docstring for its interface."""

    SYSTEM = SYSTEM

    def create_publishers(self):
        """Create robot_description and joint_states."""
        self.names = list(self.params['joint_names'])
        self._state_msg = cdr.JointStateEncoder(self.names)
        self.pub_state = self.create_publisher(JointState, 'joint_states', qos.STREAM)
        self.pub_description = self.create_publisher(String, 'robot_description', qos.LATCHED)
        self.pub_description.publish(String(data=self.description()))

    def description(self):
        """Return the URDF of the arm, its joints renamed to ``joint_names``."""
        urdf = puma560_urdf()
        for i in range(len(self.names)):       # two passes: a name may be another's default
            urdf = urdf.replace(f'<joint name="joint{i + 1}"', f'<joint name="\0{i}"')
        for i, name in enumerate(self.names):
            urdf = urdf.replace(f'<joint name="\0{i}"', f'<joint name="{name}"')
        return urdf

    def configure(self, p):
        """Build the reference, the payload schedule, the disturbance and the plant."""
        self.reference = sample_reference(p['trajectory'], p['t_f'], p['dt'])
        self.payload = PayloadSchedule(p['payload_mass'], p['payload_first_trial'])
        dist = SinusoidalDisturbance(tuple(p['disturbance_amplitude']),
                                     tuple(p['disturbance_frequency']),
                                     tuple(p['disturbance_phase']),
                                     tuple(p['disturbance_offset']))
        self.plant = ManipulatorPlant(build_model(0.0), p['torque_limits'], p['dt'],
                                      p['substeps'], dist)
        self.ref_msg = None            # the /ilc/reference message, built at the first trial

    def reset_trial(self, trial):
        """Set the payload of this trial and put the arm at q_d(0), dq_d(0)."""
        self.plant.set_model(build_model(self.payload.mass_at(trial)))
        self.plant.reset(self.reference.q[0], self.reference.dq[0])
        self._applied = (0.0,) * len(self.names)

    def reference_msg(self, start_ns):
        """Return the (cached) reference message stamped ``start_ns``."""
        if self.ref_msg is None:        # built once per configuration; only its stamp changes
            self.ref_msg = conv.reference_msg(start_ns, self.names, self.reference)
        self.ref_msg.header.stamp = conv.to_time(start_ns)
        return self.ref_msg

    def publish_state(self, ns):
        """Publish /joint_states (effort = the torque applied over the previous sample)."""
        # As tuples of floats: the encoder packs them in one struct (the same bytes).
        q, dq = self.plant.state_values()
        self.pub_state.publish(self._state_msg(ns, q, dq, self._applied))

    def command_reader(self):
        """Read the stream's valid commands in one pass (the others: :meth:`parse_command`)."""
        return self.joint_command_reader(self.names, floats=True)   # for plant.step_values

    def parse_command(self, msg):
        """Check a joint_commands message; return its effort."""
        _, fields = conv.parse_joint_state(msg, self.names, ('effort',), 'command')
        return fields['effort']

    def apply_command(self, effort):
        """Hold the torque (clipped to the limits) over one sample."""
        self._applied, saturated = self.plant.step_values(effort)   # floats or an ndarray
        if saturated:
            self.stats['saturated_samples'] += 1

    def zero_command(self):
        """Return zero torque."""
        return np.zeros(len(self.names))

    def trial_values(self):
        """Return the payload of the running trial."""
        return {'payload_mass': self.payload.mass_at(self.trial)}


def main(args=None):
    """Console script ``kuc1991_plant``."""
    return run(Kuc1991PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
