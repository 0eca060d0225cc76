"""arm_controller: the joint-space learning controller on the user's robot, as a ROS 2 node.

The house's joint-space controller (:class:`ilc_ros.ros.joint_controller.JointControllerNode`:
topics, services, laws, convergence report) on the robot its parameters name (the same rows
as the plant's: ``robot_description``, ``urdf_path`` or ``robot``, ``joints``, ...). Gains
left unset are sized from the robot's model along the first trial's reference (a bandwidth and
damping ratio within the sampled loop's stability; the sizing is logged and reported). The
memory is keyed by the robot's model (a digest), the joints, the trajectory and the sample
time: another robot's or trajectory's memory is refused with the reason.

ROS parameters
    :data:`ilc_ros.systems.arm.params.CONTROLLER_PARAMS`.
"""

from ilc_ros.ros.joint_controller import JointControllerNode
from ilc_ros.ros.node import by_parameter, run
from ilc_ros.systems.arm import SYSTEM
from ilc_ros.systems.arm.core.setup import (gains_for, initial_feedforward, memory_identity,
                                            robot_from)
from ilc_ros.systems.arm.params import EXTERNAL_ROWS


class ArmControllerNode(JointControllerNode):
    """The learning controller of the arm system; see the module docstring."""

    SYSTEM = SYSTEM
    #: The rows of the ros2_control/jtc interface do nothing on the trial protocol.
    PARAM_APPLIES = {row.name: ('start_only', 'used by the ros2_control and jtc interfaces '
                                'only (interface trial ignores it)')
                     for row in EXTERNAL_ROWS if row.name != 'interface'}

    def joint_names(self, values):
        """Return the robot's controlled joints (the robot is loaded once)."""
        if getattr(self, 'arm', None) is None:
            self.arm = robot_from(values)
        return list(self.arm.joint_names)

    def gains_of(self, values):
        """Return the given gains, or None when they are sized from the trajectory."""
        if not values.get('K') and not values.get('L'):
            self.joint_names(values)
            return None
        n = len(self.joint_names(values))
        from ilc_ros.core.joint_space import JointGains
        beta = list(values.get('beta') or []) or [0.5]
        return JointGains.create(values['K'], values['L'], beta, values['shift'], n=n)

    def gains_for_reference(self, reference):
        """Size the unset gains on the robot's model along the reference; report the sizing."""
        gains, sizing = gains_for(self.params.values, self.arm, reference)
        if sizing is not None:
            text = (f'gains sized for {sizing["bandwidth_hz"]} Hz, damping ratio '
                    f'{sizing["damping"]:g} (sampled rate {sizing["sampled_rate"]:.3g}): K '
                    f'{[round(k, 4) for k in gains.K]}, L {[round(v, 4) for v in gains.L]}, '
                    f'beta {gains.beta.tolist()}')
            self.get_logger().info(text)
            self.publish_report(self.get_clock().now().nanoseconds, 'gains', text,
                                {**sizing, **gains.as_dict()})
        return gains

    def initial_feedforward(self, reference):
        """Return the first trial's H: zero, the model's gravity or inverse dynamics."""
        return initial_feedforward(self.params.values, self.arm, reference)

    def nominal_model(self):
        """Return the robot's Pinocchio model (the laws' and the convergence report's)."""
        return self.arm.model

    def torque_limits(self):
        """Return the robot's effort limits."""
        return self.arm.effort_limits

    def memory_identity(self):
        """Return the robot's digest: another robot's memory is refused."""
        return memory_identity(self.arm)


def main(args=None):
    """Console script ``arm_controller`` (its ``interface`` parameter picks the node)."""
    from ilc_ros.systems.arm.nodes.external import ExternalControllerNode
    return run(by_parameter('arm_controller', 'interface', {
        'trial': ArmControllerNode, 'ros2_control': ExternalControllerNode,
        'jtc': ExternalControllerNode}, 'trial'), args)


if __name__ == '__main__':
    raise SystemExit(main())
