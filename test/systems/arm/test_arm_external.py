"""arm_controller on robots that know nothing of trials (interface ros2_control and jtc).

In-process over DDS on wall time: the package's simulated ros2_control robot, and a robot
stand-in written here independently of the controller (a few lines of rclpy around a MuJoCo
model of the URDF: it publishes every joint in its own order plus a joint the controller does
not know, and takes efforts as forward_command_controller does). Faults: NaN and missing
joints never learned from; a robot that stops publishing or never settles ends the run held.
"""

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros.ros import qos
from ilc_ros.systems.arm.nodes.external import ExternalControllerNode
from ilc_ros.systems.arm.nodes.robot import ArmRobotNode

pytestmark = pytest.mark.slow


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def controller(ros, **kw):
    base = {'robot': 'planar3', 'interface': 'ros2_control', 'n_trials': 4, 't_f': 1.0,
            'exit_when_done': True, 'settle_time': 0.2, 'home_timeout': 5.0}
    return ros.add(ExternalControllerNode(context=ros.context, parameter_overrides=params(
        **{**base, **kw})))


def learned_errors(ctrl):
    return [float(np.max(e)) for e in ctrl.memory.history['rms_e']]


def n_learned(ctrl):
    """Trials learned from so far (the ros2_control law's memory, or the jtc reference ILC)."""
    ilc = getattr(ctrl, 'ilc', None)
    return len(ilc.rms_e) if ilc is not None else len(ctrl.memory.history['rms_e'])


def learn(ros, ctrl, n, timeout=150):
    """Spin until the controller learned from ``n`` trials (or its run ended).

    A trial with stale ticks or gaps is rightly not learned from; on a loaded machine some
    are. The run is given more trials than ``n`` so that ``n`` learned ones are what a test
    asserts on, however many attempts they took.
    """
    ros.spin_until(lambda: ctrl.done or n_learned(ctrl) >= n, timeout=timeout)


def test_learns_on_the_simulated_ros2_control_robot(ros):
    """At 250 Hz: 3 trials learned, the error shrinking; the robot left held at the end."""
    robot = ros.add(ArmRobotNode(context=ros.context, parameter_overrides=params(
        robot='planar3', interface='ros2_control', rate=250.0)))
    ctrl = controller(ros, n_trials=8)
    learn(ros, ctrl, 3)
    e = learned_errors(ctrl)
    assert len(e) >= 3 and e[2] < 0.5 * e[0], (e, ctrl.session.phase)
    ctrl.session.n_trials = ctrl.session.trial      # the run ends with the running trial
    assert ros.spin_until(lambda: ctrl.done, timeout=30), ctrl.session.phase
    assert ctrl.session.phase == 'holding'
    assert robot.stats['refused_commands'] == 0
    assert np.all(np.isfinite(robot.effort)) and np.any(robot.effort != 0)   # held, not 0


def test_learns_on_the_simulated_jtc_robot(ros):
    """The reference is learned through joint_trajectory_controller's interpolation."""
    ros.add(ArmRobotNode(context=ros.context, parameter_overrides=params(
        robot='planar3', interface='jtc', rate=250.0)))
    ctrl = controller(ros, interface='jtc', n_trials=8, t_f=0.0)   # ends at rest, as JTC wants
    learn(ros, ctrl, 3)
    rms = ctrl.ilc.rms_e
    assert len(rms) >= 3 and rms[2] < 0.3 * rms[0], (rms, ctrl.session.phase)


class MujocoStandIn:
    """A robot written without the controller's code: MuJoCo on the URDF, FCC-style efforts."""

    def __init__(self, ros, rate=500.0, stop_after=None, nan_after=None):
        import mujoco
        from ilc_ros.core.models.robot import load_arm
        arm = load_arm(robot='planar3')
        self.model = mujoco.MjModel.from_xml_string(arm.urdf)
        self.model.opt.timestep = 1.0 / rate
        self.model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        self.model.jnt_limited[:] = 0
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = [0.3, -0.2, 0.1]
        self.names = [self.model.joint(i).name for i in range(self.model.njnt)]
        self.mujoco, self.effort = mujoco, np.zeros(self.model.nv)
        self.node = ros.add(__import__('rclpy').create_node('stand_in', context=ros.context))
        self.pub = self.node.create_publisher(JointState, 'joint_states', qos.STREAM)
        self.node.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                      self.on_command, qos.STREAM)
        self.ticks, self.stop_after, self.nan_after = 0, stop_after, nan_after
        self.node.create_timer(1.0 / rate, self.tick)

    def on_command(self, msg):
        if len(msg.data) == self.model.nv:
            self.effort = np.array(msg.data)

    def tick(self):
        self.ticks += 1
        if self.stop_after is not None and self.ticks > self.stop_after:
            return                               # the driver died: nothing is published
        self.data.qfrc_applied[:] = self.effort
        self.mujoco.mj_step(self.model, self.data)
        msg = JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        q, v = self.data.qpos.copy(), self.data.qvel.copy()
        if self.nan_after is not None and self.ticks > self.nan_after:
            q[1] = np.nan
        # Its own order (reversed), and a joint the controller knows nothing of.
        msg.name = self.names[::-1] + ['gripper']
        msg.position = q[::-1].tolist() + [0.0]
        msg.velocity = v[::-1].tolist() + [0.0]
        self.pub.publish(msg)


def test_learns_on_an_independent_mujoco_robot(ros):
    """Names matched in any order, extra joints ignored; learning on a robot of its own."""
    MujocoStandIn(ros)
    ctrl = controller(ros, n_trials=8)
    learn(ros, ctrl, 3)
    e = learned_errors(ctrl)
    assert len(e) >= 3 and e[2] < 0.5 * e[0], (e, ctrl.session.phase)
    assert ctrl.rejected == 0


def test_a_robot_that_stops_publishing_ends_the_run_held(ros):
    stand_in = MujocoStandIn(ros, stop_after=2500)     # 5 s: inside the first trials
    ctrl = controller(ros, n_trials=10)
    assert ros.spin_until(lambda: ctrl.done, timeout=60)
    assert ctrl.session.phase == 'failed' and 'joint_states stopped' in ctrl.session.reason
    assert ctrl.exit_code == 1
    assert np.all(np.isfinite(stand_in.effort))


def test_nan_states_are_refused_and_never_learned_from(ros):
    """From 3 s on a joint reads NaN: refused (counted), the run ends held, nothing learned."""
    stand_in = MujocoStandIn(ros, nan_after=1500)
    ctrl = controller(ros, n_trials=10)
    assert ros.spin_until(lambda: ctrl.done, timeout=60)
    assert ctrl.rejected > 10 and 'joint_states stopped' in str(ctrl.session.reason)
    assert all(np.all(np.isfinite(e)) for e in ctrl.memory.history['rms_e'])
    assert np.all(np.isfinite(stand_in.effort))


def test_a_robot_that_never_settles_fails_the_homing_with_the_reason(ros):
    """Nobody takes the commands (no effort controller): homing times out, reported, held."""
    robot = ros.add(ArmRobotNode(context=ros.context, parameter_overrides=params(
        robot='planar3', interface='ros2_control', rate=250.0,
        command_controller='other_controller')))
    ctrl = controller(ros, home_timeout=1.0)
    assert ros.spin_until(lambda: ctrl.done, timeout=60)
    assert ctrl.session.phase == 'failed' and 'did not settle' in ctrl.session.reason
    assert robot.stats['commands'] == 0


def test_a_managed_controller_holds_when_deactivated_and_goes_on_when_activated(ros):
    """Lifecycle on a ros2_control robot: held when deactivated, learning when activated.

    Nothing is sent until it is active; deactivated mid-trial, that trial is not learned from
    and the robot is held; activated again, the next trial is learned from.
    """
    from lifecycle_msgs.msg import State
    from rclpy.lifecycle import TransitionCallbackReturn as Rc
    robot = ros.add(ArmRobotNode(context=ros.context, parameter_overrides=params(
        robot='planar3', interface='ros2_control', rate=250.0)))
    ctrl = controller(ros, managed=True, n_trials=8, exit_when_done=False)
    assert ctrl.session is None
    assert ctrl.trigger_configure() == Rc.SUCCESS
    ros.spin_for(1.0)
    assert robot.stats['commands'] == 0 and ctrl.session.phase == 'waiting'   # left alone
    assert ctrl.trigger_activate() == Rc.SUCCESS
    assert ros.spin_until(lambda: ctrl.session.phase == 'trial', timeout=30), ctrl.session.phase
    ros.spin_for(0.3)
    assert ctrl.trigger_deactivate() == Rc.SUCCESS
    assert ctrl._state_machine.current_state[0] == State.PRIMARY_STATE_INACTIVE
    assert ctrl.session.phase == 'paused' and ctrl.session.aborted == 1
    assert n_learned(ctrl) == 0
    sent = robot.stats['commands']
    ros.spin_for(0.5)
    assert robot.stats['commands'] > sent                  # the hold goes on while inactive
    assert np.all(np.isfinite(robot.effort)) and np.any(robot.effort != 0)
    assert ctrl.session.phase == 'paused'                  # and no trial starts
    assert ctrl.trigger_activate() == Rc.SUCCESS
    learn(ros, ctrl, 1, timeout=60)
    assert n_learned(ctrl) >= 1 and ctrl.session.trial >= 2, ctrl.session.phase
    assert ctrl.trigger_shutdown() == Rc.SUCCESS and ctrl.done
    assert np.all(np.isfinite(robot.effort))
