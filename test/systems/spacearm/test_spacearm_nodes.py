"""spacearm_plant and spacearm_controller in-process, each test on its own Context and domain."""

import math

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.systems.spacearm import SYSTEM
from ilc_ros.systems.spacearm.core import memory as adaptive_memory
from ilc_ros.systems.spacearm.core.batch import run
from ilc_ros.systems.spacearm.core.trajectory import sample_reference
from ilc_ros.systems.spacearm.nodes.controller import SpaceArmControllerNode
from ilc_ros.systems.spacearm.nodes.conversions import imu_msg
from ilc_ros.systems.spacearm.nodes.plant import SpaceArmPlantNode

NAMES = ['arm_joint1', 'arm_joint2', 'arm_joint3', 'wheel_x', 'wheel_y', 'wheel_z']
CHANNELS = ['base_yaw', 'base_pitch', 'base_roll', 'arm_joint1', 'arm_joint2', 'arm_joint3']
DT_NS = 5_000_000
SHORT = {'t_f': 1.0, 'arm_delta': [0.005, -0.04, 0.05]}     # 201 samples, gentle motion


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def add_plant(ros, namespace='', **kw):
    values = dict(SHORT, n_trials=2, exit_when_done=True)
    values.update(kw)
    return ros.add(SpaceArmPlantNode(context=ros.context, namespace=namespace,
                                     parameter_overrides=params(**values)))


def add_controller(ros, namespace='', **kw):
    return ros.add(SpaceArmControllerNode(context=ros.context, namespace=namespace,
                                          parameter_overrides=params(**kw)))


class Probe:
    """Records the iteration and stop reports and the trial statuses; publishes test input."""

    def __init__(self, ros, namespace=''):
        import rclpy
        self.node = ros.add(rclpy.create_node('probe', context=ros.context,
                                              namespace=namespace))
        self.figures, self.stops, self.statuses, self.commands = [], [], [], []
        n = self.node
        n.create_subscription(DiagnosticArray, 'ilc/metrics', self._metrics,
                              qos.PER_TRIAL_READER)
        n.create_subscription(DiagnosticArray, 'ilc/trial_status',
                              lambda m: self.statuses.extend(
                                  conv.parse_values(s) | {'message': s.message}
                                  for s in m.status if s.name.endswith('/trial')),
                              qos.PER_TRIAL_READER)
        n.create_subscription(JointState, 'joint_commands', self.commands.append, qos.STREAM)
        self.pub_state = n.create_publisher(JointState, 'joint_states', qos.STREAM)
        self.pub_imu = n.create_publisher(Imu, 'base/imu', qos.STREAM)
        self.pub_cmd = n.create_publisher(JointState, 'joint_commands', qos.STREAM)
        self.pub_ref = n.create_publisher(JointTrajectory, 'ilc/reference', qos.REFERENCE)

    def _metrics(self, msg):
        for s in msg.status:
            if s.name.endswith('/iteration'):
                self.figures.append(conv.parse_values(s))
            elif s.name.endswith('/stop'):
                self.stops.append(conv.parse_values(s))


def settings(**controller):
    plant = dict(SHORT)
    return SYSTEM.settings({'plant': plant, 'controller': controller})


def assert_figures_equal(ros_figures, batch_figures, rtol=1e-9):
    assert [f['iteration'] for f in ros_figures] == [f['iteration'] for f in batch_figures]
    for got, want in zip(ros_figures, batch_figures):
        keys = [k for k, v in want.items() if not isinstance(v, (bool, str))]
        assert keys and set(keys) <= set(got), set(keys) - set(got)
        for key in keys:
            np.testing.assert_allclose(np.asarray(got[key], dtype=float),
                                       np.asarray(want[key], dtype=float), rtol=rtol,
                                       atol=1e-15, err_msg=key)


@pytest.mark.parametrize('controller, formulation', [
    ('adaptive', 'reduced'), ('adaptive', 'measured_base'), ('computed_torque', 'reduced'),
    ('ilc', 'reduced')])
def test_lockstep_in_process_equals_batch(ros, controller, formulation):
    """Lockstep over DDS: every published figure (V per sample too) equals the batch run's."""
    probe = Probe(ros)
    ctrl = add_controller(ros, controller=controller, formulation=formulation)
    plant = add_plant(ros, n_trials=2)
    assert ros.spin_until(lambda: len(probe.figures) == 2, timeout=60), ctrl.stats
    assert plant.n_aborted == 0 and ctrl.stats['rejected_samples'] == 0
    batch = run(settings(controller=controller, formulation=formulation), iterations=2)
    assert_figures_equal(probe.figures, batch)
    if controller != 'ilc':
        assert len(probe.figures[0]['V']) == 201 and probe.figures[0]['bounded'] is True
        assert 0.0 < probe.figures[0]['model_torque_error'] < 1.0
    # The plant reports conserved momentum (no force on the base) and no limit acting.
    assert ros.spin_until(lambda: len(probe.statuses) == 2, timeout=5)
    for status in probe.statuses:
        assert status['angular_momentum_drift'] < 1e-9 and status['linear_momentum_drift'] < 1e-9
        assert status['saturated_samples'] == 0 and status['speed_limited_samples'] == 0


def test_limits_hold_whatever_the_command(ros):
    """Huge commands: applied torques within the limits, wheels held at their speed limit."""
    probe = Probe(ros)
    states = []

    def answer(msg):
        states.append(msg)
        sign = 1.0 if len(states) % 40 < 30 else -1.0
        probe.pub_cmd.publish(conv.joint_state_msg(conv.stamp_ns(msg.header.stamp), NAMES,
                                                   effort=[sign * 1e4] * 3 + [1e6, -1e6, 1e6]))
    probe.node.create_subscription(JointState, 'joint_states', answer, qos.STREAM)
    plant = add_plant(ros, n_trials=1, t_f=0.5, wheel_speed_limit=5.0)
    assert ros.spin_until(lambda: plant.done, timeout=30)
    assert plant.n_complete == 1, plant.last_abort_reason
    effort = np.array([m.effort for m in states[1:]])
    rate = np.array([m.velocity for m in states])[:, 3:]
    assert np.all(np.abs(effort[:, :3]) <= 60.0) and np.all(np.abs(effort[:, 3:]) <= 10.0)
    assert np.abs(effort[:, 3:]).max() == 10.0            # the torque limit itself was reached
    # Beyond the limit only by one sample at full torque and the base's rotation (relative
    # rates); without the limit 10 N m would spin a wheel to about 20 rad/s in this trial.
    assert 5.0 <= np.abs(rate).max() < 5.0 + 1.0, np.abs(rate).max()
    assert ros.spin_until(lambda: len(probe.statuses) == 1, timeout=5)
    status = probe.statuses[0]
    assert status['saturated_samples'] == 100 and status['speed_limited_samples'] > 10


def test_runaway_stops_the_trial_keeps_the_memory_and_says_why(ros, tmp_path):
    """A learned trial writes the memory; a runaway adaptation then stops trials, keeps it."""
    path = str(tmp_path / 'memory.npz')
    first = Probe(ros, 'one')
    add_controller(ros, 'one', memory_path=path)
    add_plant(ros, 'one', n_trials=1)
    assert ros.spin_until(lambda: len(first.figures) == 1, timeout=30)
    saved = open(path, 'rb').read()
    assert adaptive_memory.load_memory(path).iteration == 2
    probe = Probe(ros, 'two')
    ctrl = add_controller(ros, 'two', memory_path=path, memory_mode='resume',
                          gamma=[1e13] * 4)
    plant = add_plant(ros, 'two', n_trials=2)
    assert ros.spin_until(lambda: plant.done and len(probe.stops) == 2, timeout=30)
    assert plant.n_complete == 2, plant.last_abort_reason     # stopped safely, not aborted
    assert ctrl.stats['learned'] == 0 and ctrl.stats['discarded'] == 2
    stop = probe.stops[0]
    assert stop['iteration'] == 2 and stop['kind'] == 'adaptation_runaway'
    assert 'group scales from its nominal' in stop['reason'] and stop['sample'] < 200
    assert open(path, 'rb').read() == saved                  # the last good memory
    assert ctrl.memory.iteration == 2
    last = probe.stops[1]
    tail = [c for c in probe.commands if conv.stamp_ns(c.header.stamp) >= last['start_ns']
            + last['sample'] * DT_NS]
    assert tail and all(max(abs(x) for x in c.effort) == 0.0 for c in tail)


def test_memory_resumes_where_it_stopped(ros, tmp_path):
    """Two runs of two trials through the memory file equal one batch run of four."""
    path = str(tmp_path / 'memory.npz')
    probes = []
    for ns in ('first', 'second'):
        probes.append(Probe(ros, ns))
        add_controller(ros, ns, memory_path=path)
        add_plant(ros, ns, n_trials=2)
        assert ros.spin_until(lambda: len(probes[-1].figures) == 2, timeout=60)
    batch = run(settings(), iterations=4)
    assert_figures_equal(probes[0].figures + probes[1].figures, batch)
    memory = adaptive_memory.load_memory(path)
    assert memory.iteration == 5 and memory.n_completed == 4


def test_controller_rejects_bad_samples(ros):
    """NaN, names, lengths, a bad quaternion, stamps: an error, and no command."""
    ctrl = add_controller(ros, monitor=False)
    probe = Probe(ros)
    ref = sample_reference(3, t_f=0.5, dt=0.005)
    start = 10 * conv.NS
    ros.spin_until(lambda: ctrl.count_publishers('ilc/reference') > 0, timeout=5)
    probe.pub_ref.publish(conv.reference_msg(start, CHANNELS, ref))
    assert ros.spin_until(lambda: start in ctrl.pending_refs, timeout=10)
    q0 = np.concatenate((ref.q[0, 3:], np.zeros(3)))
    unit, rate = [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0]

    def state(stamp, names=NAMES, q=q0, dq=np.zeros(6)):
        return conv.joint_state_msg(stamp, names, q, dq, np.zeros(len(q)))

    def imu(stamp, quat=unit):
        return imu_msg(stamp, 'base_link', quat, rate)

    def pair(stamp):
        probe.pub_state.publish(state(stamp))
        probe.pub_imu.publish(imu(stamp))

    def send(expect, msg=None, stamp=None):
        n_cmd, n_rej = len(probe.commands), ctrl.stats['rejected_samples']
        if msg is None:
            pair(stamp)
        else:
            (probe.pub_imu if isinstance(msg, Imu) else probe.pub_state).publish(msg)
        assert ros.spin_until(lambda: ctrl.stats['rejected_samples'] > n_rej, timeout=5), expect
        ros.spin_for(0.1)
        assert len(probe.commands) == n_cmd, f'a command from a bad sample ({expect})'
        assert expect.lower() in ctrl.last_rejection.lower(), ctrl.last_rejection

    bad = q0.copy()
    bad[1] = math.nan
    send('NaN', state(start, q=bad))
    send('NaN or Inf', state(start, dq=[0.0, math.inf, 0, 0, 0, 0]))
    send('unknown', state(start, names=NAMES[:5] + ['wheel_w']))
    send('missing', state(start, names=NAMES[:5], q=q0[:5], dq=np.zeros(5)))
    send('has 5 values for 6 joints', state(start, q=q0[:5]))
    send('orientation quaternion norm', imu(start, [0.0, 0.0, 0.1, 1.0]))
    send('NaN or Inf', imu(start, [0.0, math.nan, 0.0, 1.0]))
    absent = imu(start)
    absent.orientation_covariance[0] = -1.0
    send('not provided', absent)
    assert ctrl.trial is None            # only a good sample of it makes the reference a trial
    n_rej = ctrl.stats['rejected_samples']
    pair(start)                          # good: answered with its stamp
    assert ros.spin_until(lambda: len(probe.commands) == 1, timeout=5), ctrl.last_rejection
    assert conv.stamp_ns(probe.commands[0].header.stamp) == start
    assert list(probe.commands[0].name) == NAMES
    assert all(math.isfinite(x) for x in probe.commands[0].effort)
    # The plant's one resend of sample 0 (its command lost) is answered again, not rejected;
    # a second copy is junk.
    n_before = ctrl.stats['rejected_samples']
    pair(start)
    assert ros.spin_until(lambda: len(probe.commands) == 2, timeout=5), ctrl.last_rejection
    assert list(probe.commands[1].effort) == list(probe.commands[0].effort)
    assert ctrl.stats['rejected_samples'] == n_before
    send('duplicate or out-of-order', stamp=start)
    send('off the sample grid', stamp=start + DT_NS // 2)
    send('before the running trial', stamp=start - DT_NS)
    pair(start + DT_NS)                  # the next sample is answered
    assert ros.spin_until(lambda: len(probe.commands) == 3, timeout=5), ctrl.last_rejection
    assert ctrl.stats['rejected_samples'] > n_rej


def test_junk_flood_changes_nothing(ros):
    """A stray publisher floods every input: both trials complete, figures equal the batch's."""
    import rclpy
    probe = Probe(ros)
    ctrl = add_controller(ros)
    plant = add_plant(ros, n_trials=2, t_f=0.5)
    junk = ros.add(rclpy.create_node('stray', context=ros.context))
    pubs = {'state': junk.create_publisher(JointState, 'joint_states', qos.STREAM),
            'imu': junk.create_publisher(Imu, 'base/imu', qos.STREAM),
            'cmd': junk.create_publisher(JointState, 'joint_commands', qos.STREAM),
            'ref': junk.create_publisher(JointTrajectory, 'ilc/reference', qos.REFERENCE)}
    rng = np.random.default_rng(0)
    count = [0]

    def flood():
        i = count[0]
        count[0] += 1
        slot = 101 * DT_NS                                  # a trial's slot (0.5 s + dt)
        grid = (i % 3) * slot + (i % 97) * DT_NS
        q = rng.normal(size=6)
        kind = i % 5
        if kind == 0:                                       # on the grid, NaN
            q[2] = math.nan
            pubs['state'].publish(conv.joint_state_msg(grid, NAMES, q, q, q))
        elif kind == 1:                                     # valid but far in the future
            pubs['state'].publish(conv.joint_state_msg(10**6 * conv.NS + i, NAMES, q, q, q))
            pubs['imu'].publish(imu_msg(10**6 * conv.NS + i, 'b', [0, 0, 0, 1], q[:3]))
        elif kind == 2:                                     # a bad quaternion on the grid
            pubs['imu'].publish(imu_msg(grid, 'b', [0.0, 0.0, 2.0, 1.0], q[:3]))
        elif kind == 3:                                     # wrong names and lengths
            pubs['state'].publish(conv.joint_state_msg(grid, NAMES[:4], q[:4], q[:4]))
        else:                                               # off-grid command, a short ref
            pubs['cmd'].publish(conv.joint_state_msg(grid + 7, NAMES, effort=[1e3] * 6))
            short = JointTrajectory(joint_names=CHANNELS)
            short.header.stamp = conv.to_time(10**5 * conv.NS + i)
            pubs['ref'].publish(short)
    junk.create_timer(0.004, flood)
    assert ros.spin_until(lambda: len(probe.figures) == 2, timeout=90), ctrl.stats
    assert plant.n_complete == 2 and plant.n_aborted == 0, plant.last_abort_reason
    assert count[0] > 100 and ctrl.stats['rejected_samples'] > 50 and plant.n_ignored > 10
    assert ctrl.stats['ignored_references'] > 0
    batch = run(SYSTEM.settings({'plant': dict(SHORT, t_f=0.5)}), iterations=2)
    assert_figures_equal(probe.figures, batch)


def test_recorded_ilc_run_is_analysed(ros, tmp_path):
    """A recorded ilc run: table, claims (Kuc's conditions), CSV and figure from the bag."""
    from ilc_ros.ros.recorder import TrialRecorderNode
    from ilc_ros.systems.spacearm import analysis
    bag = str(tmp_path / 'bag')
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=bag, system='spacearm')))
    add_controller(ros, controller='ilc')
    add_plant(ros, n_trials=2, t_f=0.5, min_subscribers=2)
    assert ros.spin_until(lambda: rec.run_status is not None and rec.n_iterations == 2
                          and rec.settings_recorded, timeout=60)
    rec.close()
    data = analysis.load(bag)
    assert data.controller == 'ilc' and [t.iteration for t in data.learned()] == [1, 2]
    text = analysis.table(data)
    assert len(text.splitlines()) == 4 and 'sumH2' in text
    c = analysis.claims(data)
    assert c['learned'] == 2 and c['bag_vs_controller_rel'] == 0.0
    assert c['kuc']['holds'] is False and c['kuc']['l_a'] < 0     # the PUMA gains on this plant
    assert "Kuc's sufficient conditions" in analysis.format_claims(c)
    analysis.write_csv(data, str(tmp_path / 'table.csv'))
    assert len((tmp_path / 'table.csv').read_text().splitlines()) == 3
    assert analysis.figure(data, str(tmp_path / 'f.png')) and (tmp_path / 'f.png').stat().st_size


def test_cli_options_give_valid_settings():
    """--controller, --links 12, --payload: settings both tables accept, per-joint gains sized."""
    import argparse
    from ilc_ros.systems.spacearm import cli
    from ilc_ros.systems.spacearm.params import CONTROLLER_PARAMS, PLANT_PARAMS
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(['--controller', 'ilc', '--links', '12', '--payload', '5'])
    s = SYSTEM.settings(cli.overrides(args))
    plant, ctrl = s['spacearm_plant'], s['spacearm_controller']
    assert ctrl['controller'] == 'ilc' and plant['n_links'] == ctrl['n_links'] == 12
    assert plant['payload_mass'] == 5.0 and len(ctrl['KD_arm']) == 12 and len(ctrl['K']) == 15
    assert PLANT_PARAMS.check(plant) is None and CONTROLLER_PARAMS.check(ctrl) is None
    text = cli.progress_text({'iteration': 3, 'rms_arm_error_total': 1e-3,
                              'rms_attitude_error': 2e-3, 'model_torque_error': 0.1})
    assert text == 'it 3: rms arm error 1.00e-03 rad, attitude 2.00e-03 rad, model torque ' \
                   'error 0.100'
