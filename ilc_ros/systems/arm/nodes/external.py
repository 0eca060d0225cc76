"""arm_controller on a robot that knows nothing of trials (``interface: ros2_control | jtc``).

The controller frames every trial itself (:mod:`ilc_ros.core.external.session`): it homes the
robot to the trajectory's start (PD plus gravity compensation, a settle test, a timeout), runs
the trial on its own clock, samples the robot's ``joint_states`` onto the trial's grid by their
stamps (late, missing, duplicated, out-of-order samples and clock jumps counted; a trial with a
hole is not learned from), learns between trials and saves the memory atomically. After the
last trial, on a fault (a robot that does not settle, joint_states that stop) and on SIGINT it
holds the robot (``on_stop``: PD plus gravity about where it is, or zero effort) and exits.

Lifecycle (``rclpy.lifecycle``, as ros2_control users expect of a controller): *configure*
loads the robot, the trajectory and the memory and creates the topics (nothing is sent to the
robot); *activate* starts (or resumes) the run: homing, then the trials; *deactivate* ends the
running trial (not learned from) and holds the robot (``on_stop``), the memory kept, until
activated again (homing to the start of the next trial); *cleanup* destroys what configure
made (the robot keeps its last command: the hold); *shutdown* holds and ends the node. With
``managed`` false (the default, ``ros2 run``) it configures and activates itself at start-up.

Subscribes
    joint_states (sensor_msgs/JointState): the robot's joints in any order, extra joints
        ignored, at its own rate, stamped with its clock (sim or wall time: set use_sim_time
        to match).
Publishes
    ros2_control: <command_controller>/commands (std_msgs/Float64MultiArray), one effort per
        controlled joint in the order of ``joints`` (its URDF order when unset), every ``dt``.
    jtc: <jtc_controller>/joint_trajectory (trajectory_msgs/JointTrajectory), one per trial
        (the learned reference r_i) and one per homing.
    ilc/reference, ilc/trial_status (``arm_controller/trial``, ``arm_controller/run``),
    ilc/metrics, ilc/metrics_values: the trial protocol's record, so bags and ``ilc_analyze``
        work as for every system; joint_commands (the commands, stamped on the grid) and
        ilc/grid_states (the robot's states interpolated onto the grid: what was learned from).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros import interface
from ilc_ros.core.arrayfile import read_arrays_checked, write_arrays_atomic
from ilc_ros.core.errors import IlcError, MemoryFileError
from ilc_ros.core.external.resample import JointOrder
from ilc_ros.core.external.session import EffortSession, HomingSettings, JtcSession
from ilc_ros.core.joint_space import (JointLearningController, LawSettings, LearningMemory,
                                      load_memory, METRIC_NAMES, record_metrics, save_memory)
from ilc_ros.core.trials import LogRate, MemoryStore
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import entities
from ilc_ros.ros import qos
from ilc_ros.ros.diagnostics import Diagnostics
from ilc_ros.ros.node import destroyed_on_error, steady_timer
from ilc_ros.ros.parameters import ParameterTable
from ilc_ros.systems.arm import SYSTEM
from ilc_ros.systems.arm.core.setup import (gains_for, initial_feedforward, memory_identity,
                                            reference_from, robot_from)

OK, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.ERROR[0]


class ExternalControllerNode(LifecycleNode):
    """The arm's learning controller on a ros2_control robot; see the module docstring."""

    SYSTEM = SYSTEM
    ROLE = 'controller'

    @destroyed_on_error
    def __init__(self, **kwargs):
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        # Read at every trial; the other rows at start-up (ParameterTable refuses them then).
        self.params = ParameterTable(self, spec.table, applies={
            name: ('immediately', '') for name in ('memory_keep_trials', 'exit_when_done')})
        self.done, self.exit_code = False, 0
        self.mode = self.params['interface']
        self.session = None
        self.active = False
        self._made = None
        self._configure_error = None
        entities.start(self)

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self, state):
        """Lifecycle configure: robot, trajectory, memory, topics; nothing sent to the robot."""
        return entities.configure(self, self._configure, self._release)

    def on_activate(self, state):
        """Lifecycle activate: start the run, or resume a paused one (homing first)."""
        if self.session.resume():
            self.get_logger().info(f'active again: homing to the start of trial '
                                   f'{self.session.trial + 1}')
        elif self.session.phase in ('holding', 'failed', 'done'):
            self.get_logger().info(f'active, but the run has ended ({self.session.phase}): '
                                   'the robot stays held')
        self.active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Lifecycle deactivate: end the running trial (not learned from), hold the robot."""
        self._pause('the controller was deactivated during it')
        self.get_logger().info('inactive: the robot is held'
                               + (f' ({self.params["on_stop"]})' if self.mode == 'ros2_control'
                                  else '') + '; the memory is kept')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        """Lifecycle cleanup: destroy what configure made (the robot keeps the hold command)."""
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """Lifecycle shutdown: hold the robot, release everything; the process then exits."""
        if self.session is not None:
            self._pause('the controller was shut down during it')
        self._release()
        self.done = True
        return TransitionCallbackReturn.SUCCESS

    def _pause(self, why):
        self.active = False
        command, events = self.session.pause(self._now(), why)
        self._send(command)
        for event in events:
            self._publish_event(event)

    def _release(self):
        if self._made is not None:
            self._made.destroy()
        self.session = None
        self.active = False

    def _configure(self):
        v = self.params.values
        self.arm = robot_from(v)
        self.names = list(self.arm.joint_names)
        order = list(v['joints']) or self.names
        self._out = np.array([self.names.index(j) for j in order])   # command order
        self.command_names = order
        self.reference, waypoints = reference_from(
            {'trajectory': v['trajectory'], 'dt': v['dt'], 't_f': v['t_f']}, self.arm)
        for note in waypoints.notes:
            self.get_logger().info(f'trajectory: {note}')
        homing = HomingSettings(bandwidth=v['home_bandwidth'],
                                pos_tol=v['settle_position_tolerance'],
                                vel_tol=v['settle_velocity_tolerance'],
                                settle_time=v['settle_time'], timeout=v['home_timeout'],
                                hold=v['on_stop'], state_timeout=v['state_timeout'],
                                max_skipped=v['max_late_ticks'])
        self.identity = {**memory_identity(self.arm), 'interface': self.mode}
        if self.mode == 'ros2_control':
            self.store = MemoryStore(v['memory_path'], v['memory_mode'], load_memory,
                                     save_memory)
            self.memory = self.store.open()
            self.gains, sizing = gains_for(v, self.arm, self.reference)
            if sizing is not None:
                self.get_logger().info(f'gains sized for {sizing["bandwidth_hz"]} Hz: K '
                                       f'{np.round(self.gains.K, 4).tolist()}, L '
                                       f'{np.round(self.gains.L, 4).tolist()}')
            if self.memory is None:
                self.memory = LearningMemory.empty(self.reference, self.names, self.identity)
            self.memory.check_compatible(self.reference, self.names, self.identity)
            H = self.memory.H if self.memory.n_completed else initial_feedforward(
                v, self.arm, self.reference)
            self.law = LawSettings.from_params(v, n=len(self.names))
            law = self.law.build(self.reference, self.gains, self.arm.model)
            self.ctrl = JointLearningController(self.reference, self.gains, H=H,
                                                iteration=self.memory.iteration, law=law)
            self.session = EffortSession(self.arm, self.ctrl, v['n_trials'], homing,
                                         learning=v['learning_enabled'])
            self.pub_cmd = self.create_publisher(
                Float64MultiArray, f'{v["command_controller"]}/commands', qos.STREAM)
            period = v['dt']
        else:
            from ilc_ros.core.external.reference_ilc import ReferenceIlc
            from ilc_ros.core.ilc.filters import ZeroPhaseLowpass
            q_filter = (ZeroPhaseLowpass(v['reference_cutoff'], v['dt'])
                        if v['reference_cutoff'] > 0 else None)
            self.ilc = ReferenceIlc(self.reference, [v['reference_gain']] * len(self.names),
                                    shift=v['shift'], q_filter=q_filter, joint_names=self.names)
            self.store = MemoryStore(v['memory_path'], v['memory_mode'],
                                     self._load_reference_memory, self._save_reference_memory)
            arrays = self.store.open()
            if arrays is not None:
                self.ilc.load_memory(arrays)
            self.session = JtcSession(self.arm, self.ilc, v['n_trials'], homing,
                                      stride=v['jtc_stride'])
            self.pub_traj = self.create_publisher(
                JointTrajectory, f'{v["jtc_controller"]}/joint_trajectory', qos.REFERENCE)
            period = 0.02
        self.pub_ref = self.create_publisher(JointTrajectory, interface.REFERENCE, qos.REFERENCE)
        self.pub_status = self.create_publisher(DiagnosticArray, interface.TRIAL_STATUS,
                                                qos.PER_TRIAL)
        self.pub_metrics = self.create_publisher(DiagnosticArray, interface.METRICS,
                                                 qos.PER_TRIAL)
        self.diagnostics = Diagnostics(self, SYSTEM.name)
        self.pub_values = self.create_publisher(Float64MultiArray, interface.METRICS_VALUES,
                                                qos.PER_TRIAL)
        self.pub_mirror = self.create_publisher(JointState, 'joint_commands', qos.STREAM)
        self.pub_grid = self.create_publisher(JointState, 'ilc/grid_states', qos.STREAM)
        self._mirror = cdr.JointStateEncoder(self.names)
        self._decode = cdr.JointStateDecoder()
        self._order = JointOrder(self.names)
        self._log_due = LogRate(1.0)
        self.rejected = 0
        self._mirrored = 0
        self._ref_msg = None
        self.create_subscription(JointState, 'joint_states', self._on_state, qos.STREAM,
                                 raw=True)
        self._timer = self.create_timer(period, self._tick)
        self._exit_timer = None
        self.get_logger().info(
            f'{self.mode} controller for {self.arm.name} ({", ".join(self.names)}): '
            f'{v["n_trials"]} trials of {self.reference.t_f:g} s at {v["dt"] * 1e3:g} ms, '
            f'commands on {self.resolve_topic_name(self._command_topic(v))}; waiting for '
            f'{self.resolve_topic_name("joint_states")}')

    def _command_topic(self, v):
        return (f'{v["command_controller"]}/commands' if self.mode == 'ros2_control'
                else f'{v["jtc_controller"]}/joint_trajectory')

    # ---------------------------------------------------------------- memory (jtc)
    def _load_reference_memory(self, path):
        from ilc_ros.core.external.reference_ilc import MEMORY_VERSION
        arrays = read_arrays_checked(path, MEMORY_VERSION)
        digest = str(arrays.get('robot', ''))
        if digest != self.arm.digest:
            raise MemoryFileError(f'memory file {path} belongs to another robot (digest '
                                  f'{digest[:12] or "none"}, this one {self.arm.digest[:12]})')
        return arrays

    def _save_reference_memory(self, arrays, path):
        write_arrays_atomic(path, {**arrays, 'robot': np.array(self.arm.digest)})

    # ---------------------------------------------------------------- input
    def _now(self):
        return self.get_clock().now().nanoseconds

    def _on_state(self, data):
        try:
            msg = self._decode(data)
            q, dq = self._order.pick(msg.name, msg.position, msg.velocity)
            stamp = conv.stamp_ns(msg.header.stamp)
            points = self.session.on_state(stamp, q, dq, now_ns=self._now())
        except IlcError as exc:
            self.rejected += 1
            if self._log_due('state'):
                self.get_logger().error(f'rejected joint_states: {exc} ({self.rejected} so '
                                        'far; logged at most once a second)')
            return
        for p in points:
            if not p.missing:
                self.pub_grid.publish(self._mirror(self.session.sampler.t_ns(p.k), p.q, p.dq))

    # ---------------------------------------------------------------- ticks
    def _tick(self):
        if self.done or self.session is None:
            return
        if not self.active and self.session.phase == 'waiting':
            return                      # configured, not yet active: the robot is left alone
        now = self._now()
        pub = self.pub_cmd if self.mode == 'ros2_control' else self.pub_traj
        if pub.get_subscription_count() == 0 and self._log_due('no_robot'):
            which = 'command_controller' if self.mode == 'ros2_control' else 'jtc_controller'
            self.get_logger().warning(f'nobody subscribes to {pub.topic_name}: is the robot '
                                      f'controller {self.params[which]} loaded and active?')
        try:
            command, events = self.session.tick(now)
        except IlcError as exc:     # a state the model cannot take: stop, held
            command, events = self.session.stop(now, f'controller error: {exc}')
        self._send(command)
        for event in events:
            self._publish_event(event)

    def _send(self, command):
        if command is None:
            return
        if self.mode == 'ros2_control':
            effort = np.asarray(command, dtype=float)
            self.pub_cmd.publish(cdr.float_array_bytes(effort[self._out]))
            s = self.session
            for k, acting in s.in_effect[self._mirrored:]:
                # The record of what acted over each grid point (a late tick: the held one).
                self.pub_mirror.publish(self._mirror(s.t0 + k * s.dt_ns, effort=acting))
            self._mirrored = len(s.in_effect)
        else:
            msg = JointTrajectory()
            msg.header.stamp = conv.to_time(command.stamp_ns)
            msg.joint_names = list(self.names)
            for t, p, v in zip(command.times, command.positions, command.velocities):
                msg.points.append(JointTrajectoryPoint(
                    positions=p.tolist(), velocities=v.tolist(),
                    time_from_start=conv.to_duration(int(round(t * 1e9)))))
            self.pub_traj.publish(msg)

    def _status(self, stamp, kind, level, message, values):
        self.pub_status.publish(conv.diagnostic_msg(stamp, [
            (level, interface.status_name(self.get_name(), kind), message, SYSTEM.name,
             values)]))
        self.diagnostics.report(level, kind, message, values, stamp)

    def _publish_event(self, event):
        log = self.get_logger()
        if event.kind == 'log':
            log.info(event.message)
        elif event.kind == 'trial_start':
            self._mirrored = 0
            if self._ref_msg is None:          # built once (1000s of points: tens of ms)
                self._ref_msg = conv.reference_msg(event.t_ns, self.names, self.reference)
            self._ref_msg.header.stamp = conv.to_time(event.t_ns)
            self.pub_ref.publish(self._ref_msg)
            if self.mode == 'jtc':             # the record of the commanded reference
                pos, vel = self.session.commanded
                dt_ns = self.session.dt_ns
                for k in range(len(pos)):
                    self.pub_mirror.publish(self._mirror(event.t_ns + k * dt_ns, pos[k], vel[k]))
            log.info(f'trial {event.values["trial"]} starts (iteration '
                     f'{event.values["iteration"]})')
        elif event.kind == 'trial_end':
            self._trial_end(event)
        elif event.kind == 'run_end':
            level = OK if 'reason' not in event.values else ERROR
            self._status(event.t_ns, interface.RUN, level, event.message, event.values)
            (log.info if level == OK else log.error)(
                f'run {event.message}: {event.values["complete"]} of {event.values["trials"]} '
                'trials learned from; holding the robot'
                + (f' ({self.params["on_stop"]})' if self.mode == 'ros2_control' else ''))
            self.exit_code = 0 if level == OK and not event.values.get('aborted') else 1
            if self.params['exit_when_done']:
                self._exit_timer = steady_timer(self, 0.5, self._exit)

    def _trial_end(self, event):
        v = event.values
        counts = v.get('counts', {})
        base = {'trial': v['trial'], 'start_ns': v.get('start_ns'),
                'end_ns': (v.get('start_ns') or 0) + (self.reference.n_samples - 1)
                * int(round(self.reference.dt * 1e9)), 'n_samples': self.reference.n_samples,
                **{k: counts[k] for k in ('missing', 'late', 'duplicates', 'out_of_order',
                                          'backwards_jumps', 'received') if k in counts},
                **{k: counts[k] for k in counts if k.endswith('_ns') and k[:6] in
                   ('period', 'delay_')}, 'skipped_ticks': v.get('skipped_ticks', 0)}
        if 'reason' in v:
            self._status(event.t_ns, interface.TRIAL, ERROR, event.message,
                         {**base, 'reason': v['reason']})
            self.get_logger().warning(f'trial {v["trial"]} not learned from: {v["reason"]}')
            return
        self._status(event.t_ns, interface.TRIAL, OK, 'complete', base)
        if self.mode == 'ros2_control':
            record = v['record']
            metrics = record_metrics(record, self.arm.effort_limits)
            self.memory.append(record, metrics, self.ctrl.H, self.params['memory_keep_trials'])
            figures = {name: metrics[name] for name in METRIC_NAMES}
            figures.update(K=record.gains.K.tolist(), L=record.gains.L.tolist(),
                           beta=record.gains.beta.tolist(), shift=record.gains.shift,
                           law=self.law.law, learned=self.params['learning_enabled'])
            iteration = record.iteration
        else:
            e, de = v['e'], v['de']
            figures = {'rms_e': np.sqrt(np.mean(e ** 2, axis=0)).tolist(),
                       'rms_de': np.sqrt(np.mean(de ** 2, axis=0)).tolist(),
                       'rms_offset': v['figures']['rms_offset'], 'learned': True,
                       'reference_gain': self.params['reference_gain']}
            iteration = v['figures']['iteration'] + 1
        try:
            self.store.save(self.memory if self.mode == 'ros2_control'
                            else self.ilc.memory_arrays())
        except OSError as exc:
            self.get_logger().error(f'could not save the memory: {exc}')
        grid = {f'grid_{k}': base[k] for k in base if k not in ('trial', 'start_ns')}
        values = {'iteration': iteration, 'start_ns': v['start_ns'], **figures,
                  'rejected_samples': self.rejected,
                  **grid}
        self.pub_metrics.publish(conv.diagnostic_msg(v['start_ns'], [
            (OK, interface.status_name(self.get_name(), interface.ITERATION),
             f'iteration {iteration}', SYSTEM.name, values)]))
        self.diagnostics.report(OK, interface.ITERATION, f'iteration {iteration}', values,
                                v['start_ns'])
        self.pub_values.publish(conv.metrics_values_msg(values))
        rms = np.asarray(figures['rms_e'])
        self.get_logger().info(f'iteration {iteration}: rms e '
                               f'[{", ".join(f"{x:.3e}" for x in rms)}] rad')

    def _exit(self):
        self._exit_timer.cancel()
        self.done = True

    def close(self):
        """Leave the robot held (or at zero effort): the last command it gets says so."""
        if self.session is None:
            return
        try:
            command, events = self.session.stop(self._now(), 'stopped (SIGINT or shutdown)')
            self._send(command)
            for event in events:
                if event.kind == 'trial_end':
                    self._trial_end(event)
        except Exception as exc:  # noqa: B902 -- shutting down: never raise from close
            self.get_logger().error(f'could not send the hold command: {exc}')
