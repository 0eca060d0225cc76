"""ilc_controller: the Kuc-Nam-Lee learning controller as a ROS 2 node.

Subscribes
    /joint_states (sensor_msgs/JointState, STREAM): the plant's samples.
    /ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE): the trial's desired trajectory;
        its header stamp is the trial start.
    /ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): the plant's verdict on each
        trial; only a trial the plant reports complete (and that the controller saw whole) is
        learned from.
Publishes
    /joint_commands (sensor_msgs/JointState, STREAM): effort = T_e + H for each sample, stamped
        with the stamp of the sample it answers.
    /effort_controller/commands (std_msgs/Float64MultiArray), if publish_effort_controller.
    /ilc/metrics (diagnostic_msgs/DiagnosticArray, PER_TRIAL): per-iteration figures, and the
        convergence-condition report.
Services
    ~/save_memory, ~/reset_memory (std_srvs/Trigger).
ROS parameters
    :data:`ilc_ros.params.CONTROLLER_PARAMS`. Gain changes take effect at the next trial.

Bad samples (NaN/Inf, unknown or missing joints, wrong lengths, stamps outside the trial or off
its sample grid, duplicates, out of order) are logged with the reason and answered with nothing.
"""

from collections import deque
import os
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import conversions as conv
from ilc_ros import qos
from ilc_ros.core.convergence import check_conditions
from ilc_ros.core.errors import IlcConfigError, IlcError, MemoryFileError
from ilc_ros.core.laws import KucGains, KucLearningController
from ilc_ros.core.memory import LearningMemory, load_memory, save_memory
from ilc_ros.core.metrics import METRIC_NAMES, record_metrics
from ilc_ros.core.puma560 import build_model, PUMA560_KUC
from ilc_ros.nodes.common import ParameterTable, run, steady_timer, use_sim_time
from ilc_ros.params import CONTROLLER_PARAMS

OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]
GAIN_PARAMS = ('K', 'L', 'beta', 'shift')


def gains_of(values):
    """:class:`KucGains` from parameter values (raises IlcConfigError naming the bad one)."""
    n = len(values['joint_names'])
    return KucGains.create(values['K'], values['L'], values['beta'], values['shift'], n=n)


def _controller_cross_check(values):
    try:
        gains_of(values)
    except IlcConfigError as exc:
        return str(exc)
    return None


class IlcControllerNode(Node):
    """The learning controller; see the module docstring for its interface."""

    NODE_NAME = 'ilc_controller'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        use_sim_time(self)
        self.params = ParameterTable(self, CONTROLLER_PARAMS, _controller_cross_check,
                                     on_change=self._params_changed)
        p = self.params
        self.names = list(p['joint_names'])
        self.gains = gains_of(p.values)
        self.done = False
        self.exit_code = 0
        self.memory = self._open_memory()
        self.ctrl = None              # KucLearningController, once the reference is known
        self.trial = None             # dict(start_ns, dt_ns, end_ns) of the active trial
        self.awaiting = None          # completed trial record waiting for the plant's status
        self.statuses = {}            # start_ns -> (level, message) from the plant
        self.pending_states = deque()  # (wall time, stamp_ns, q, dq) waiting for a trial
        self.pending_refs = deque()
        self._reset_requested = False
        self.last_rejection = None
        self.stats = {'rejected_samples': 0, 'learned': 0, 'discarded': 0, 'commands': 0}

        self.pub_cmd = self.create_publisher(JointState, '/joint_commands', qos.STREAM)
        self._command_msg = conv.JointStateFiller(self.names)
        self.pub_effort = None
        if p['publish_effort_controller']:
            self.pub_effort = self.create_publisher(Float64MultiArray,
                                                    '/effort_controller/commands', qos.STREAM)
        self.pub_metrics = self.create_publisher(DiagnosticArray, '/ilc/metrics', qos.PER_TRIAL)
        self.create_subscription(JointState, '/joint_states', self._on_state, qos.STREAM)
        self.create_subscription(JointTrajectory, '/ilc/reference', self._on_reference,
                                 qos.REFERENCE)
        self.create_subscription(DiagnosticArray, '/ilc/trial_status', self._on_status,
                                 qos.PER_TRIAL)
        self.create_service(Trigger, '~/save_memory', self._srv_save)
        self.create_service(Trigger, '~/reset_memory', self._srv_reset)
        steady_timer(self, 0.1, self._expire_pending)
        start = 1 if self.memory is None else self.memory.iteration
        self.get_logger().info(
            f'controller ready: K {self.gains.K.tolist()}, L {self.gains.L.tolist()}, beta '
            f'{self.gains.beta.tolist()}, shift {self.gains.shift}; next iteration {start}')

    # ---------------------------------------------------------------- memory
    def _open_memory(self):
        path, mode = self.params['memory_path'], self.params['memory_mode']
        if not path:
            return None
        exists = os.path.exists(path)
        if mode == 'resume' and not exists:
            raise MemoryFileError(f'memory_mode is resume but memory file {path} does not exist')
        if mode == 'new' and exists:
            raise MemoryFileError(f'memory_mode is new but memory file {path} exists; '
                                  'move it away or use memory_mode auto/resume')
        if not exists:
            self.get_logger().info(f'no memory at {path}: starting from H = 0')
            return None
        memory = load_memory(path)
        self.get_logger().info(f'resuming from {path}: {memory.n_completed} trials learned, '
                               f'next iteration {memory.iteration}')
        return memory

    def _save(self):
        path = self.params['memory_path']
        if path and self.memory is not None:
            save_memory(self.memory, path)

    def _srv_save(self, request, response):
        if not self.params['memory_path']:
            response.success, response.message = False, 'memory_path is empty: nothing to save to'
        elif self.memory is None:
            response.success, response.message = False, 'nothing learned yet'
        else:
            try:
                self._save()
                response.success = True
                response.message = (f'saved {self.memory.n_completed} trials to '
                                    f'{self.params["memory_path"]}')
            except OSError as exc:
                response.success, response.message = False, f'save failed: {exc}'
        return response

    def _srv_reset(self, request, response):
        path = self.params['memory_path']
        if path and os.path.exists(path):
            backup = f'{path}.before-reset-{time.strftime("%Y%m%d-%H%M%S")}.npz'
            os.replace(path, backup)
            note = f'; the old memory was kept as {backup}'
        else:
            note = ''
        self._reset_requested = True
        if self.ctrl is None or not self.ctrl.in_trial:
            self._apply_reset()
        response.success = True
        response.message = 'memory reset: H = 0 from the next trial, iteration 1' + note
        self.get_logger().warning(response.message)
        return response

    def _apply_reset(self):
        self._reset_requested = False
        if self.ctrl is not None:
            self.ctrl.reset()
            self.memory = LearningMemory.empty(self.ctrl.reference, self.names)
            self._save()
        else:
            self.memory = None

    # ---------------------------------------------------------------- parameters
    def _params_changed(self, names):
        if any(n in GAIN_PARAMS for n in names):
            self.gains = gains_of(self.params.values)
            if self.ctrl is not None:
                self.ctrl.set_gains(self.gains)
                when = 'at the next trial' if self.ctrl.in_trial else 'now'
                self.get_logger().info(f'new gains take effect {when}: K {self.gains.K.tolist()}, '
                                       f'L {self.gains.L.tolist()}, '
                                       f'beta {self.gains.beta.tolist()}, '
                                       f'shift {self.gains.shift}')
                self._check_convergence()

    def _check_convergence(self):
        if not self.params['check_convergence'] or self.ctrl is None:
            return None
        report = check_conditions(build_model(0.0), self.ctrl.reference, self.gains)
        log = self.get_logger().info if report.holds else self.get_logger().warning
        log(report.summary() + ('' if report.holds else
                                ' (they are sufficient, not necessary: running anyway)'))
        values = report.as_dict()
        values.update(K=self.gains.K.tolist(), L=self.gains.L.tolist(),
                      beta=self.gains.beta.tolist())
        self.pub_metrics.publish(conv.diagnostic_msg(self.get_clock().now().nanoseconds, [
            (OK if report.holds else WARN, 'ilc_controller/convergence', report.summary(),
             'ilc_controller', values)]))
        self.convergence = report
        return report

    # ---------------------------------------------------------------- reference / status
    def _on_reference(self, msg):
        try:
            start_ns, dt_ns, reference = conv.parse_reference(msg, self.names)
        except IlcError as exc:
            self.get_logger().error(f'rejected /ilc/reference: {exc}')
            return
        self.pending_refs.append((start_ns, dt_ns, reference))
        self._pump()

    def _on_status(self, msg):
        for status in msg.status:
            if status.name != 'plant_sim/trial':
                continue
            values = conv.parse_values(status)
            start = values.get('start_ns')
            if isinstance(start, int):
                self.statuses[start] = (conv.status_level(status), status.message)
                if len(self.statuses) > 1000:
                    self.statuses.pop(next(iter(self.statuses)))
        self._pump()

    def _activate(self, start_ns, dt_ns, reference):
        """Make a reference the active trial (first time: set up controller and memory)."""
        if self.ctrl is None:
            if self.memory is not None:
                try:
                    self.memory.check_compatible(reference, self.names)
                except MemoryFileError as exc:
                    self.get_logger().error(
                        f'{exc}. The memory file {self.params["memory_path"]} is left '
                        'untouched; stopping.')
                    self.done, self.exit_code = True, 2
                    return False
                H, iteration = self.memory.H, self.memory.iteration
            else:
                self.memory = LearningMemory.empty(reference, self.names)
                H, iteration = None, 1
            self.ctrl = KucLearningController(reference, self.gains, H=H, iteration=iteration)
            self._check_convergence()
        elif reference.fingerprint() != self.ctrl.reference.fingerprint():
            self.get_logger().error(
                'the reference changed (another trajectory or sample time): the learned memory '
                'does not apply to it; stopping without touching the memory')
            self.done, self.exit_code = True, 2
            return False
        if self.ctrl.in_trial:
            got = self.ctrl.next_sample - self.ctrl.missing_samples
            self._discard(f'incomplete: {got} of {self.ctrl.reference.n_samples} samples '
                          'before the next trial')
        if self._reset_requested:
            self._apply_reset()
        self.trial = {'start_ns': start_ns, 'dt_ns': dt_ns,
                      'end_ns': start_ns + (reference.n_samples - 1) * dt_ns}
        self.ctrl.begin_trial()
        return True

    def _discard(self, why):
        self.stats['discarded'] += 1
        self.get_logger().warning(f'trial (iteration {self.ctrl.iteration}) not learned from: '
                                  f'{why}')
        self.ctrl.abort_trial()

    def _pump(self):
        """Advance the trial state machine as far as the messages received allow."""
        while not self.done:
            if self.awaiting is not None:
                if not self._resolve_awaiting():
                    return
                continue
            if self.trial is not None and self.ctrl.in_trial:
                status = self.statuses.get(self.trial['start_ns'])
                if status is not None and status[0] != OK:
                    self._discard(f'the plant aborted it ({status[1]})')
            if self.pending_refs and (self.trial is None or not self.ctrl.in_trial
                                      or self.pending_refs[0][0] > self.trial['end_ns']):
                if not self._activate(*self.pending_refs.popleft()):
                    return
                continue
            if self.pending_states and self.trial is not None and self.ctrl.in_trial:
                _, stamp, q, dq = self.pending_states[0]
                if stamp <= self.trial['end_ns']:
                    self.pending_states.popleft()
                    self._process(stamp, q, dq)
                    continue
            return

    def _resolve_awaiting(self):
        record, start_ns, t_wait = self.awaiting
        status = self.statuses.get(start_ns)
        if status is None:
            return False
        self.awaiting = None
        if status[0] != OK:
            self.stats['discarded'] += 1
            self.get_logger().warning(f'iteration {record.iteration} not learned from: the plant '
                                      f'aborted the trial ({status[1]})')
            return True
        self._learn(record, start_ns)
        return True

    # ---------------------------------------------------------------- samples
    def _on_state(self, msg):
        try:
            stamp, fields = conv.parse_joint_state(msg, self.names)
        except IlcError as exc:
            self._reject(str(exc))
            return
        if self.trial is not None and self.ctrl.in_trial and stamp <= self.trial['end_ns'] \
                and self.awaiting is None and not self.pending_states:
            self._process(stamp, fields['position'], fields['velocity'])
            self._pump()
            return
        if self.trial is not None and stamp <= self.trial['end_ns']:
            self._reject(f'stamp {stamp} ns is outside the current trial '
                         f'[{self.trial["start_ns"]}, {self.trial["end_ns"]}] ns (already '
                         'complete or aborted)')
            return
        if len(self.pending_states) >= 1000:
            self._reject(f'stamp {stamp} ns: too many samples waiting for a trial; dropped')
            return
        self.pending_states.append((time.monotonic(), stamp, fields['position'],
                                    fields['velocity']))
        self._pump()

    def _reject(self, why):
        self.stats['rejected_samples'] += 1
        self.last_rejection = why
        self.get_logger().error(f'rejected /joint_states sample: {why}')

    def _process(self, stamp, q, dq):
        tr = self.trial
        offset = stamp - tr['start_ns']
        if offset < 0:
            self._reject(f'stamp {stamp} ns is outside the current trial '
                         f'[{tr["start_ns"]}, {tr["end_ns"]}] ns')
            return
        k, rem = divmod(offset, tr['dt_ns'])
        if rem:
            self._reject(f'stamp {stamp} ns is off the sample grid (dt {tr["dt_ns"]} ns, '
                         f'trial start {tr["start_ns"]} ns)')
            return
        expected = self.ctrl.next_sample
        if k < expected:
            self._reject(f'duplicate or out-of-order stamp {stamp} ns (sample {k}; expected '
                         f'sample {expected})')
            return
        if k > expected:
            # Lost or late-joined samples: keep the arm under feedback, but this trial will not
            # be learned from.
            self.get_logger().warning(
                f'samples {expected}..{k - 1} of iteration {self.ctrl.iteration} are missing '
                f'(before stamp {stamp} ns): still commanding, but this trial will not be '
                'learned from', throttle_duration_sec=1.0)
        try:
            tau = self.ctrl.command(int(k), q, dq, allow_gap=True)
        except IlcError as exc:
            self._reject(str(exc))
            return
        self.pub_cmd.publish(self._command_msg(stamp, effort=tau))
        self.stats['commands'] += 1
        if self.pub_effort is not None:
            self.pub_effort.publish(conv.float_array_msg(tau))
        if self.ctrl.trial_ended:
            if self.ctrl.missing_samples:
                self._discard(f'{self.ctrl.missing_samples} samples were missing')
                return
            record = self.ctrl.close_trial()
            self.awaiting = (record, tr['start_ns'], time.monotonic())

    def _learn(self, record, start_ns):
        ctrl = self.ctrl
        metrics = record_metrics(record, PUMA560_KUC.torque_limits)
        learn = self.params['learning_enabled']
        g = record.gains
        H_next = ctrl.learn(record, update=learn)
        self.memory.append(record, metrics, H_next, self.params['memory_keep_trials'])
        try:
            self._save()
        except OSError as exc:
            self.get_logger().error(f'could not save the memory: {exc}')
        self.stats['learned'] += 1
        values = {'iteration': record.iteration, 'start_ns': start_ns, 'learned': learn,
                  'commands_published': self.stats['commands']}
        for name in METRIC_NAMES:
            values[name] = metrics[name]
        values.update(K=g.K.tolist(), L=g.L.tolist(), beta=g.beta.tolist(), shift=g.shift)
        self.pub_metrics.publish(conv.diagnostic_msg(start_ns, [
            (OK, 'ilc_controller/iteration', f'iteration {record.iteration}', 'ilc_controller',
             values)]))
        fmt = lambda a: '[' + ', '.join(f'{x:.3e}' for x in a) + ']'  # noqa: E731
        self.get_logger().info(f'iteration {record.iteration}: rms e {fmt(metrics["rms_e"])} '
                               f'rad, rms de {fmt(metrics["rms_de"])} rad/s')

    def _expire_pending(self):
        limit = self.params['pending_timeout']
        now = time.monotonic()
        while self.pending_states and now - self.pending_states[0][0] > limit:
            _, stamp, _, _ = self.pending_states.popleft()
            where = ('no trial' if self.trial is None else
                     f'[{self.trial["start_ns"]}, {self.trial["end_ns"]}] ns')
            self._reject(f'stamp {stamp} ns is outside the current trial ({where}) and no '
                         f'reference for it arrived within {limit} s')
        if self.awaiting is not None and now - self.awaiting[2] > limit:
            record, start_ns, _ = self.awaiting
            self.awaiting = None
            self.stats['discarded'] += 1
            self.get_logger().error(f'iteration {record.iteration}: no trial status from the '
                                    f'plant within {limit} s; not learned from')
            self._pump()

    def close(self):
        """Nothing to flush: the memory is saved after every learned trial."""


def main(args=None):
    """Console script ``ilc_controller``."""
    return run(IlcControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
