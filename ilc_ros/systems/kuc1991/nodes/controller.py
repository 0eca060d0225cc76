"""kuc1991_controller: the Kuc-Nam-Lee learning controller as a ROS 2 node.

Subscribes (names relative to the node's namespace)
    joint_states (sensor_msgs/JointState, STREAM): the plant's samples.
    ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE): the trial's desired trajectory;
        its header stamp is the trial start.
    ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): the plant's verdict on each
        trial; only a trial the plant reports complete (and that the controller saw whole) is
        learned from.
Publishes
    joint_commands (sensor_msgs/JointState, STREAM): effort = T_e + H for each sample, stamped
        with the stamp of the sample it answers.
    effort_controller/commands (std_msgs/Float64MultiArray), if publish_effort_controller.
    ilc/metrics (diagnostic_msgs/DiagnosticArray, PER_TRIAL): ``kuc1991_controller/iteration``
        figures (JSON values) and the ``kuc1991_controller/convergence`` report;
    ilc/metrics_values (std_msgs/Float64MultiArray): the iteration figures as numbers.
Services
    ~/save_memory, ~/reset_memory (std_srvs/Trigger).
ROS parameters
    :data:`ilc_ros.systems.kuc1991.params.CONTROLLER_PARAMS`. Gain changes take effect at the
    next trial. ``law`` selects the learning law (kuc, norm_optimal, pd_q;
    :mod:`ilc_ros.core.joint_space.laws`); changes of its weights and gains take effect at
    the next update that follows a trial started after them.

The node is the house's joint-space controller
(:class:`ilc_ros.ros.joint_controller.JointControllerNode`) on the paper's PUMA 560: the
norm-optimal law's model (about a second) is built in a worker thread and the pd_q convergence
check (several seconds) in a worker process, so the first sample is answered at once.

Bad samples (NaN/Inf, unknown or missing joints, wrong lengths, stamps outside the trial or off
its sample grid, duplicates, out of order) are logged with the reason and answered with nothing.
The trial machinery is :class:`ilc_ros.ros.trial_controller.TrialControllerNode`.
"""

from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.ros.joint_controller import JointControllerNode
from ilc_ros.ros.node import run
from ilc_ros.systems.kuc1991 import SYSTEM


class Kuc1991ControllerNode(JointControllerNode):
    """The Kuc-Nam-Lee learning controller; see the module docstring for its interface."""

    SYSTEM = SYSTEM

    def nominal_model(self):
        """Return the PUMA 560 joints 1-3 without payload (the laws' and the Theorem's model)."""
        return build_model(0.0)

    def torque_limits(self):
        """Return Table I's actuator limits (N m)."""
        return PUMA560_KUC.torque_limits


def main(args=None):
    """Console script ``kuc1991_controller``."""
    return run(Kuc1991ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
