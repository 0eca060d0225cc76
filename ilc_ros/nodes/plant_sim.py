"""plant_sim: the simulated PUMA 560 (joints 1-3) as a ROS 2 node.

Publishes
    /clock (rosgraph_msgs/Clock): sim time of each sample.
    /joint_states (sensor_msgs/JointState, qos STREAM): position, velocity, and effort = the
        torque applied over the previous sample (0 at a trial's first sample); stamp = sim time.
    /ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE: reliable, transient local): at
        every trial start, stamped with the start time, one point per sample.
    /ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): at every trial end, level OK
        (complete) or ERROR (aborted, with the reason); ``plant_sim/run`` when all trials ran.
Subscribes
    /joint_commands (sensor_msgs/JointState, STREAM): effort = commanded torque, stamped with the
        sample it answers. Clipped to the torque limits, whatever it says.
ROS parameters
    see :data:`ilc_ros.params.PLANT_PARAMS` (``--ros-args --params-file config/puma560_kuc.yaml``).
    Changes take effect at the next trial start.

Lockstep: sample k is published, and the plant integrates only when the command stamped t_k
arrives; without one for ``command_timeout`` s the trial is aborted and the next one starts.
Realtime: a wall timer steps the plant every dt with the latest command; late and missing
commands are counted. Sim time never goes backwards: trial i owns the time slot
[start_i, start_i + t_f], and trial i + 1 starts one sample after that slot (also when trial i
was aborted early), so stamps of two trials never mix.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import conversions as conv
from ilc_ros import qos
from ilc_ros.core.errors import IlcError
from ilc_ros.core.plant import ManipulatorPlant, PayloadSchedule, SinusoidalDisturbance
from ilc_ros.core.puma560 import build_model
from ilc_ros.core.trajectory import sample_reference
from ilc_ros.nodes.common import ParameterTable, run, steady_timer
from ilc_ros.params import PLANT_PARAMS

OK, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.ERROR[0]


def _plant_cross_check(v):
    n = round(v['t_f'] / v['dt'])
    if abs(n * v['dt'] - v['t_f']) > 1e-9 * max(1.0, v['t_f']):
        return f't_f ({v["t_f"]} s) must be a whole number of samples dt ({v["dt"]} s)'
    if abs(round(v['dt'] * 1e9) - v['dt'] * 1e9) > 1e-3:
        return f'dt ({v["dt"]} s) must be a whole number of nanoseconds'
    return None


class PlantSimNode(Node):
    """The plant simulator; see the module docstring for its interface."""

    NODE_NAME = 'plant_sim'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = ParameterTable(self, PLANT_PARAMS, _plant_cross_check,
                                     on_change=self._params_changed)
        self.names = list(self.params['joint_names'])
        self.pub_clock = self.create_publisher(Clock, '/clock', qos.STREAM)
        self._clock_msg = conv.ClockFiller()
        self._state_msg = conv.JointStateFiller(self.names)
        self.pub_state = self.create_publisher(JointState, '/joint_states', qos.STREAM)
        self.pub_ref = self.create_publisher(JointTrajectory, '/ilc/reference', qos.REFERENCE)
        self.pub_status = self.create_publisher(DiagnosticArray, '/ilc/trial_status',
                                                qos.PER_TRIAL)
        self.create_subscription(JointState, '/joint_commands', self._on_command, qos.STREAM)
        self.done = False
        self.exit_code = 0
        self.trial = 0                 # number of the running (or last) trial, 1-based
        self.n_complete = 0
        self.n_aborted = 0
        self.n_states = 0              # /joint_states messages published
        self.n_commands = 0            # valid /joint_commands messages received
        self.next_start_ns = 0
        self.k = None                  # sample published last in the running trial
        self._config = None
        self.last_abort_reason = None
        self._configure()
        self._t_wait_start = time.monotonic()
        self._t_published = None
        self._held = None              # realtime: latest command (stamp_ns, effort)
        self._watch = steady_timer(self, 0.05, self._watchdog)
        self._tick_timer = None
        self.get_logger().info(
            f'plant ready: mode {self._config["mode"]}, dt {self._config["dt"]} s, t_f '
            f'{self._config["t_f"]} s, {self._config["n_trials"]} trials; waiting for '
            f'{self._config["min_subscribers"]} subscriber(s) on /joint_states')

    # ---------------------------------------------------------------- configuration
    def _params_changed(self, names):
        self._config_stale = True

    def _configure(self):
        """Snapshot the parameters; called at start-up and at trial boundaries."""
        p = dict(self.params.values)
        self._config = p
        self._config_stale = False
        self.reference = sample_reference(p['trajectory'], p['t_f'], p['dt'])
        self.dt_ns = conv.seconds_to_ns(p['dt'])
        self.payload = PayloadSchedule(p['payload_mass'], p['payload_first_trial'])
        dist = SinusoidalDisturbance(tuple(p['disturbance_amplitude']),
                                     tuple(p['disturbance_frequency']),
                                     tuple(p['disturbance_phase']),
                                     tuple(p['disturbance_offset']))
        self.plant = ManipulatorPlant(build_model(0.0), p['torque_limits'], p['dt'],
                                      p['substeps'], dist)
        self.ref_msg = None            # the /ilc/reference message, built at the first trial

    # ---------------------------------------------------------------- trial flow
    def _ready_to_start(self):
        want = self._config['min_subscribers']
        have = self.count_subscribers('/joint_states')
        if have >= want and (want == 0 or self.count_publishers('/joint_commands') > 0):
            return True
        timeout = self._config['startup_timeout']
        if timeout > 0 and time.monotonic() - self._t_wait_start > timeout:
            self.get_logger().warning(
                f'starting after {timeout} s with {have} of {want} subscribers')
            return True
        return False

    def _start_trial(self):
        if self._config_stale:
            self._configure()
        cfg = self._config
        if cfg['n_trials'] and self.trial >= cfg['n_trials']:
            self._finish_run()
            return
        self.trial += 1
        self.plant.set_model(build_model(self.payload.mass_at(self.trial)))
        self.plant.reset(self.reference.q[0], self.reference.dq[0])
        self.start_ns = self.next_start_ns
        self.n_samples = self.reference.n_samples
        self.stats = {'late_commands': 0, 'missing_commands': 0, 'saturated_samples': 0,
                      'stale_commands': 0}
        self._applied = np.zeros(len(self.names))
        if self.ref_msg is None:        # built once per configuration; only its stamp changes
            self.ref_msg = conv.reference_msg(self.start_ns, self.names, self.reference)
        self.ref_msg.header.stamp = conv.to_time(self.start_ns)
        self.pub_ref.publish(self.ref_msg)
        self.k = 0
        self._held = None
        self._publish_sample()
        if cfg['mode'] == 'realtime' and self._tick_timer is None:
            self._tick_period = cfg['dt']
            self._tick_timer = steady_timer(self, cfg['dt'], self._tick)
            self._tick_times = []

    def _sample_ns(self, k):
        return self.start_ns + k * self.dt_ns

    def _publish_sample(self):
        ns = self._sample_ns(self.k)
        self.pub_state.publish(self._state_msg(ns, self.plant.q, self.plant.dq, self._applied))
        # /clock after the sample: the controller answers the sample first and updates its
        # clock while the plant waits for the answer (the two overlap instead of adding up).
        self.pub_clock.publish(self._clock_msg(ns))
        self.n_states += 1
        self._t_published = time.monotonic()

    def _apply(self, effort):
        self._applied, saturated = self.plant.step(effort)
        self.stats['saturated_samples'] += int(np.any(saturated))

    def _end_trial(self, reason=None):
        last_ns = self._sample_ns(self.k)
        # Each trial owns the time slot [start, start + t_f]; the next starts one sample after
        # it, also after an abort, so no stamp of the next trial falls inside this one.
        self.next_start_ns = self._sample_ns(self.n_samples)
        values = {'trial': self.trial, 'start_ns': self.start_ns, 'end_ns': last_ns,
                  'samples': self.k + 1, 'n_samples': self.n_samples,
                  'payload_mass': self.payload.mass_at(self.trial), **self.stats}
        if reason is None:
            self.n_complete += 1
            status = (OK, 'plant_sim/trial', 'complete', 'puma560', values)
            self.get_logger().info(f'trial {self.trial} complete', throttle_duration_sec=5.0)
        else:
            self.n_aborted += 1
            values['reason'] = reason
            self.last_abort_reason = reason
            status = (ERROR, 'plant_sim/trial', f'aborted: {reason}', 'puma560', values)
            self.get_logger().error(f'trial {self.trial} aborted at sample {self.k}: {reason}')
        self.pub_status.publish(conv.diagnostic_msg(last_ns, [status]))
        self.k = None
        self._start_trial()

    def _finish_run(self):
        if self.done:
            return
        values = {'trials': self.trial, 'complete': self.n_complete,
                  'aborted': self.n_aborted, 'states_published': self.n_states,
                  'commands_received': self.n_commands}
        self.pub_status.publish(conv.diagnostic_msg(self.next_start_ns, [
            (OK, 'plant_sim/run', 'done', 'puma560', values)]))
        self.get_logger().info(f'all {self.trial} trials ran ({self.n_complete} complete, '
                               f'{self.n_aborted} aborted)')
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self.k = None
        if self._config['exit_when_done']:
            self.done = True
        self._run_finished = True

    # ---------------------------------------------------------------- callbacks
    def _watchdog(self):
        if getattr(self, '_run_finished', False):
            return
        if self.k is None:
            if self._ready_to_start():
                self._start_trial()
            return
        if self._config['mode'] == 'lockstep':
            waited = time.monotonic() - self._t_published
            if waited > self._config['command_timeout']:
                self._end_trial(f'no command for sample {self.k} (t = '
                                f'{self._sample_ns(self.k) / 1e9:.3f} s) within '
                                f'{self._config["command_timeout"]} s')

    def _on_command(self, msg):
        if self.k is None:
            return
        try:
            stamp, fields = conv.parse_joint_state(msg, self.names, ('effort',), 'command')
        except IlcError as exc:
            self._end_trial(f'rejected command: {exc}')
            return
        effort = fields['effort']
        self.n_commands += 1
        expected = self._sample_ns(self.k)
        if self._config['mode'] == 'realtime':
            if stamp < expected:
                self.stats['late_commands'] += 1
            if self._held is None or stamp > self._held[0]:
                self._held = (stamp, effort)
            return
        if stamp != expected:
            self.stats['stale_commands'] += 1
            self.get_logger().warning(
                f'ignored command stamped {stamp} ns: waiting for sample {self.k} at '
                f'{expected} ns', throttle_duration_sec=1.0)
            return
        if self.k == self.n_samples - 1:
            self._end_trial()
            return
        self._apply(effort)
        self.k += 1
        self._publish_sample()

    def _tick(self):
        """Realtime mode: one sample period has passed (wall clock)."""
        if self.k is None:
            return
        self._tick_times.append(time.monotonic())
        expected = self._sample_ns(self.k)
        held = self._held
        if held is None or held[0] != expected:
            self.stats['missing_commands'] += 1
        if self.k == self.n_samples - 1:
            self._end_trial()
            return
        self._apply(held[1] if held is not None else np.zeros(len(self.names)))
        self.k += 1
        self._publish_sample()

    def tick_intervals(self):
        """Wall intervals between realtime ticks (s)."""
        return np.diff(np.asarray(getattr(self, '_tick_times', [])))


def main(args=None):
    """Console script ``plant_sim``."""
    return run(PlantSimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
