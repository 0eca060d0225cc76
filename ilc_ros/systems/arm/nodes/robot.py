"""arm_plant as a robot that knows nothing of trials (``interface: ros2_control | jtc``).

What a ros2_control robot (a driver, Gazebo or MuJoCo under ros2_control) looks like from
outside, simulated with either engine so the whole loop runs from the package alone. It
free-runs on the wall clock at ``rate``, whatever anyone does (its loop ticks on the period's
grid of the wall clock, a late timer callback running the ticks it missed, as a real-time
driver's loop would not be late: see ``_tick``):

* publishes ``joint_states`` as joint_state_broadcaster does: every joint (the controlled ones
  and the locked ones) in its own order (the URDF's, reversed: a controller must match names),
  stamped with its clock;
* ``ros2_control``: takes efforts as forward_command_controller does, ``std_msgs/
  Float64MultiArray`` on ``<command_controller>/commands``, one value per controlled joint in
  URDF order; a command of another length or with NaN is refused (logged) and the last good
  one is held; before the first, zero effort;
* ``jtc``: takes ``trajectory_msgs/JointTrajectory`` on ``<jtc_controller>/joint_trajectory``
  and follows it as joint_trajectory_controller does (its interpolation), with a PD plus gravity
  position drive at its rate (:class:`~ilc_ros.core.external.jtc.JtcEmulator`): there is a lag
  for the learning to remove.

The effort limits hold whatever is commanded. A joint leaving its range or speed limit is
stopped there (its velocity zeroed), as a driver's safety would, and logged. It cannot be
teleported: a controller must home it.
"""

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.errors import IlcError
from ilc_ros.core.trials import LogRate
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.diagnostics import Diagnostics, OK
from ilc_ros.ros.node import destroyed_on_error
from ilc_ros.ros.parameters import ParameterTable
from ilc_ros.systems.arm import SYSTEM
from ilc_ros.systems.arm.core.setup import robot_from, substeps_for


class ArmRobotNode(Node):
    """A simulated ros2_control robot; see the module docstring."""

    SYSTEM = SYSTEM
    ROLE = 'plant'

    @destroyed_on_error
    def __init__(self, **kwargs):
        from ilc_ros.core.engines import make_plant
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        self.params = ParameterTable(self, spec.table)
        v = self.params.values
        self.done, self.exit_code = False, 0
        self.mode = v['interface']
        self.arm = robot_from(v)
        self.names = list(self.arm.joint_names)
        n = len(self.names)
        # The robot's own loop: ticks at exact multiples of its period (what a real-time
        # driver's loop is), each physics step stamped with its tick's time.
        self.period_ns = int(round(1e9 / v['rate']))
        period = self.period_ns / 1e9
        self.dt = period
        self._next_ns = None
        self.plant = make_plant(self.arm, v['engine'], period,
                                substeps_for({'substeps': v['substeps'], 'dt': period}, self.arm))
        q0 = np.asarray(v['initial_positions'] or (
            self.arm.home if self.arm.home is not None else 0.5 * (
                np.where(np.isfinite(self.arm.lower), self.arm.lower, 0.0)
                + np.where(np.isfinite(self.arm.upper), self.arm.upper, 0.0))), dtype=float)
        if q0.shape != (n,):
            raise IlcError(f'invalid parameter: initial_positions must have {n} values')
        self.plant.reset(q0, np.zeros(n))
        self.effort = np.zeros(n)
        self.applied = np.zeros(n)
        self.locked = list(self.arm.locked.items())
        out = self.names[::-1] + [name for name, _ in self.locked]
        self._encode = cdr.JointStateEncoder(out)
        self._locked_q = np.array([p for _, p in self.locked], dtype=float)
        self.pub_state = self.create_publisher(JointState, 'joint_states', qos.STREAM)
        self.pub_desc = self.create_publisher(String, 'robot_description', qos.LATCHED)
        self.pub_desc.publish(String(data=self.arm.description or self.arm.urdf))
        self._log_due = LogRate(1.0)
        self.stats = {'commands': 0, 'refused_commands': 0, 'limit_stops': 0, 'ticks': 0,
                      'overruns': 0}
        self.diagnostics = Diagnostics(self, SYSTEM.name, lambda: (
            OK, f'{self.mode} robot {self.arm.name}', dict(self.stats)))
        if self.mode == 'ros2_control':
            self.create_subscription(Float64MultiArray, f'{v["command_controller"]}/commands',
                                     self._on_effort, qos.STREAM)
        else:
            from ilc_ros.core.external.jtc import JtcEmulator
            from ilc_ros.core.joint_space.gains import sized_pd_gains
            # The drive's PD, sized on the robot's inertia within its sampled loop's stability
            # (a light, coupled wrist gets a lower bandwidth than asked).
            kp, kd = sized_pd_gains(self.arm.model, q0, period, bandwidth=v['jtc_bandwidth'])
            self.jtc = JtcEmulator(self.arm, kp, kd, lookahead=period)
            self.create_subscription(JointTrajectory, f'{v["jtc_controller"]}/joint_trajectory',
                                     self._on_trajectory, qos.REFERENCE_READER)
        self.create_timer(period, self._tick)
        self.get_logger().info(f'robot {self.arm.name} ({v["engine"]}) free-running at '
                               f'{v["rate"]:g} Hz, {self.mode} interface; joints '
                               f'{", ".join(self.names)}')

    def _refuse(self, why):
        self.stats['refused_commands'] += 1
        if self._log_due('command'):
            self.get_logger().error(f'refused command: {why} ({self.stats["refused_commands"]} '
                                    'so far; logged at most once a second)')

    def _on_effort(self, msg):
        data = np.asarray(msg.data, dtype=float)
        if data.shape != self.effort.shape:
            self._refuse(f'{data.size} values for {len(self.names)} joints')
            return
        if not np.all(np.isfinite(data)):
            self._refuse('NaN or Inf')
            return
        self.effort = data
        self.stats['commands'] += 1

    def _on_trajectory(self, msg):
        try:
            times = [conv.stamp_ns(p.time_from_start) / 1e9 for p in msg.points]
            pos = [list(p.positions) for p in msg.points]
            vel = [list(p.velocities) for p in msg.points]
            vel = vel if all(len(x) for x in vel) else None
            start = conv.stamp_ns(msg.header.stamp) / 1e9
            self.jtc.set_trajectory(start, times, pos, vel, joint_names=list(msg.joint_names),
                                    now=self._now())
            self.stats['commands'] += 1
        except (IlcError, ValueError) as exc:
            self._refuse(str(exc))

    def _now(self):
        return self.get_clock().now().nanoseconds / 1e9

    def _tick(self):
        """Run every tick of the robot's loop that is due (a late timer catches up).

        A timer callback comes when the executor gets to it, late by up to milliseconds on a
        loaded machine; a real driver's loop does not. So each callback runs the ticks due
        since the last one, each stamped with its own time on the period's grid, and the
        state the robot reports is the physics at its stamp (the lateness shows as arrival
        delay, as it would on a real robot's network). More than ``MAX_CATCH_UP`` ticks
        behind (the process stalled): the robot's loop overran; its clock skips ahead (a gap
        in joint_states the controller sees) and this is logged.
        """
        now_ns = self.get_clock().now().nanoseconds
        if self._next_ns is None:
            # A little before the first callback (a quarter period, at most 0.5 ms): a callback
            # that comes a little earlier in its period than the first did still finds its
            # tick due, not a period later; one earlier still runs it with the next.
            self._next_ns = now_ns - min(self.period_ns // 4, 500_000)
        behind = (now_ns - self._next_ns) // self.period_ns
        if behind > self.MAX_CATCH_UP:
            self.stats['overruns'] += 1
            if self._log_due('overrun'):
                self.get_logger().warning(
                    f'the robot loop overran: {behind} ticks behind ({behind * self.dt:.3f} s); '
                    f'its clock skips ahead ({self.stats["overruns"]} overruns so far)')
            self._next_ns += behind * self.period_ns
        while self._next_ns <= now_ns:
            self._step(self._next_ns)
            self._next_ns += self.period_ns

    MAX_CATCH_UP = 25

    def _step(self, stamp):
        self.stats['ticks'] += 1
        q, dq = self.plant.q, self.plant.dq
        if self.mode == 'jtc':
            try:
                self.effort = self.jtc.effort(stamp / 1e9, q, dq)
            except IlcError as exc:
                self._refuse(str(exc))
        self.applied, _ = self.plant.step(self.effort)
        violation = self.plant.limit_violation()
        if violation is not None:
            self.stats['limit_stops'] += 1
            if self._log_due('limit'):
                self.get_logger().error(f'safety stop: {violation}; the joint is stopped there')
            q = np.clip(self.plant.q, self.arm.lower, self.arm.upper)
            self.plant.reset(q, np.zeros_like(q))
        pos = np.concatenate((self.plant.q[::-1], self._locked_q))
        vel = np.concatenate((self.plant.dq[::-1], np.zeros(len(self.locked))))
        eff = np.concatenate((self.applied[::-1], np.zeros(len(self.locked))))
        self.pub_state.publish(self._encode(stamp, pos, vel, eff))

    def close(self):
        """Nothing to flush."""
