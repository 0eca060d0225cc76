"""plant_sim and ilc_controller in-process, each test on its own Context and domain."""

import math

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.core.joint_space.memory import load_memory
from ilc_ros.core.models.manipulator import PayloadSchedule
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference
from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

NAMES = ['joint1', 'joint2', 'joint3']


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def short_plant(ros, **kw):
    """Add a plant with short trials (0.5 s) so tests run fast."""
    base = {'t_f': 0.5, 'n_trials': 3, 'min_subscribers': 1, 'payload_first_trial': 0}
    base.update(kw)
    return ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(**base)))


class Probe:
    """A test node side: publishes what a test needs, records what the nodes publish."""

    def __init__(self, ros):
        self.node = ros.add(ros.context and __import__('rclpy').create_node(
            'probe', context=ros.context))
        self.commands, self.states, self.statuses, self.metrics = [], [], [], []
        n = self.node
        n.create_subscription(JointState, '/joint_commands', self.commands.append, qos.STREAM)
        n.create_subscription(JointState, '/joint_states', self.states.append, qos.STREAM)
        n.create_subscription(DiagnosticArray, '/ilc/trial_status',
                              lambda m: self.statuses.extend(m.status), qos.PER_TRIAL_READER)
        n.create_subscription(DiagnosticArray, '/ilc/metrics',
                              lambda m: self.metrics.extend(
                                  s for s in m.status if s.name == 'kuc1991_controller/iteration'),
                              qos.PER_TRIAL_READER)
        self.pub_state = n.create_publisher(JointState, '/joint_states', qos.STREAM)
        self.pub_cmd = n.create_publisher(JointState, '/joint_commands', qos.STREAM)
        self.pub_ref = n.create_publisher(JointTrajectory, '/ilc/reference', qos.REFERENCE)
        self.pub_status = n.create_publisher(DiagnosticArray, '/ilc/trial_status',
                                             qos.PER_TRIAL)

    def trial_statuses(self):
        return [s for s in self.statuses if s.name == 'kuc1991_plant/trial']


def test_lockstep_in_process_equals_batch(ros):
    """Over DDS, lockstep, the per-iteration errors equal the batch run's (rel < 1e-9)."""
    plant = short_plant(ros, t_f=1.0, n_trials=4, payload_first_trial=3)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 4, timeout=60)
    exp = KucExperiment(t_f=1.0, n_iterations=4, payload=PayloadSchedule(5.0, 3))
    batch = run_batch(exp)
    h = ctrl.memory.history
    for i, ref in enumerate(batch):
        for name in ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2'):
            np.testing.assert_allclose(h[name][i], ref[name], rtol=1e-9, atol=0)
    assert plant.n_aborted == 0


def test_controller_rejects_bad_samples(ros):
    """NaN, unknown/missing names, wrong lengths, bad stamps: an error, and no command."""
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    probe = Probe(ros)
    ref = sample_reference(t_f=0.5, dt=0.005)
    start = 10 * conv.NS
    ros.spin_until(lambda: ctrl.count_publishers('/ilc/reference') > 0, timeout=5)
    probe.pub_ref.publish(conv.reference_msg(start, NAMES, ref))
    assert ros.spin_until(lambda: start in ctrl.pending_refs, timeout=10)
    q0, dq0 = ref.q[0], ref.dq[0]
    dt_ns = 5_000_000

    def send(msg, expect_reason):
        n_cmd = len(probe.commands)
        n_rej = ctrl.stats['rejected_samples']
        probe.pub_state.publish(msg)
        assert ros.spin_until(lambda: ctrl.stats['rejected_samples'] > n_rej, timeout=5), \
            f'not rejected: {expect_reason}'
        ros.spin_for(0.1)
        assert len(probe.commands) == n_cmd, 'a command was published from a bad sample'
        assert expect_reason.lower() in ctrl.last_rejection.lower(), ctrl.last_rejection

    nan_q = q0.copy()
    nan_q[1] = math.nan
    send(conv.joint_state_msg(start, NAMES, nan_q, dq0), 'NaN')
    send(conv.joint_state_msg(start, NAMES, q0, [0.0, math.inf, 0.0]), 'NaN or Inf')
    send(conv.joint_state_msg(start, ['joint1', 'joint2', 'elbow'], q0, dq0), 'unknown')
    send(conv.joint_state_msg(start, NAMES[:2], q0[:2], dq0[:2]), 'missing')
    send(conv.joint_state_msg(start, NAMES, q0[:2], dq0), '2 values for 3 joints')
    assert ctrl.trial is None            # only a good sample of it makes the reference a trial
    # A good sample is answered, with the same stamp, and the duplicate is rejected.
    probe.pub_state.publish(conv.joint_state_msg(start, NAMES, q0, dq0))
    assert ros.spin_until(lambda: len(probe.commands) == 1, timeout=5)
    assert conv.stamp_ns(probe.commands[0].header.stamp) == start
    assert all(math.isfinite(x) for x in probe.commands[0].effort)
    send(conv.joint_state_msg(start - dt_ns, NAMES, q0, dq0), 'before the running trial')
    send(conv.joint_state_msg(start + dt_ns // 2, NAMES, q0, dq0), 'off the sample grid')
    # The plant's one resend of sample 0 (its command lost) is answered again, not rejected;
    # a second copy is junk.
    n_rej = ctrl.stats['rejected_samples']
    probe.pub_state.publish(conv.joint_state_msg(start, NAMES, q0, dq0))
    assert ros.spin_until(lambda: len(probe.commands) == 2, timeout=5)
    assert list(probe.commands[1].effort) == list(probe.commands[0].effort)
    assert ctrl.stats['rejected_samples'] == n_rej
    send(conv.joint_state_msg(start, NAMES, q0, dq0), 'duplicate or out-of-order')
    probe.pub_state.publish(conv.joint_state_msg(start + dt_ns, NAMES, ref.q[1], ref.dq[1]))
    assert ros.spin_until(lambda: len(probe.commands) == 3, timeout=5)
    send(conv.joint_state_msg(start, NAMES, q0, dq0), 'duplicate or out-of-order')
    # Reordered names are accepted and mapped.
    order = [2, 0, 1]
    probe.pub_state.publish(conv.joint_state_msg(start + 2 * dt_ns, [NAMES[i] for i in order],
                                                 ref.q[2][order], ref.dq[2][order]))
    assert ros.spin_until(lambda: len(probe.commands) == 4, timeout=5)


def test_plant_aborts_on_a_nan_command_for_the_awaited_sample(ros):
    """A NaN command stamped for the awaited sample aborts the trial with the reason."""
    plant = short_plant(ros, n_trials=2, min_subscribers=0, command_timeout=5.0)
    probe = Probe(ros)

    def answer(msg):
        stamp = conv.stamp_ns(msg.header.stamp)
        k = (stamp - plant.start_ns) // 5_000_000 if plant.k is not None else -1
        tau = [0.0, math.nan, 0.0] if k == 20 and plant.trial == 1 else [0.0, 0.0, 0.0]
        probe.pub_cmd.publish(conv.joint_state_msg(stamp, NAMES, effort=tau))
    probe.node.create_subscription(JointState, '/joint_states', answer, qos.STREAM)
    assert ros.spin_until(lambda: plant.n_aborted == 1, timeout=30)
    assert 'NaN' in plant.last_abort_reason and 'sample 20' in plant.last_abort_reason
    assert ros.spin_until(lambda: plant.n_complete == 1, timeout=30)   # the next trial runs


def test_controller_does_not_learn_from_an_aborted_trial(ros):
    """The plant aborts trial 1 (a NaN command): the controller learns only trial 2."""
    plant = short_plant(ros, n_trials=2)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    publish = ctrl.publish_command

    def bad_at_20(stamp, tau):
        if plant.trial == 1 and stamp == plant.start_ns + 20 * 5_000_000:
            tau = np.array([0.0, math.nan, 0.0])
        publish(stamp, tau)
    ctrl.publish_command = bad_at_20
    assert ros.spin_until(lambda: plant.trial >= 2 and plant.k is None, timeout=30)
    assert plant.n_aborted == 1
    assert 'NaN' in plant.last_abort_reason
    ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=10)
    assert ctrl.stats['learned'] == 1 and ctrl.stats['discarded'] == 1
    assert ctrl.memory.n_completed == 1
    assert list(ctrl.memory.history['iterations']) == [1]


def test_plant_wrong_names_and_lengths_abort(ros):
    """Commands with wrong joint names or lengths abort the running trial."""
    plant = short_plant(ros, n_trials=3, min_subscribers=0, command_timeout=5.0)
    probe = Probe(ros)
    assert ros.spin_until(lambda: plant.k is not None, timeout=10)
    stamp = plant.start_ns
    probe.pub_cmd.publish(conv.joint_state_msg(stamp, ['a', 'b', 'c'], effort=[0.0] * 3))
    assert ros.spin_until(lambda: plant.n_aborted == 1, timeout=5)
    assert 'do not match' in plant.last_abort_reason
    assert ros.spin_until(lambda: plant.k is not None, timeout=5)
    probe.pub_cmd.publish(conv.joint_state_msg(plant.start_ns, NAMES, effort=[0.0] * 2))
    assert ros.spin_until(lambda: plant.n_aborted == 2, timeout=5)
    assert '2 values for 3 joints' in plant.last_abort_reason


def test_lockstep_timeout_aborts_and_time_moves_on(ros):
    """Without a controller the plant aborts each trial after the timeout and never hangs."""
    plant = short_plant(ros, n_trials=2, min_subscribers=0, command_timeout=0.2,
                        exit_when_done=True)
    probe = Probe(ros)
    assert ros.spin_until(lambda: plant.done, timeout=10)
    st = probe.trial_statuses()
    ros.spin_until(lambda: len(probe.trial_statuses()) >= 2, timeout=2)
    st = probe.trial_statuses()
    assert len(st) == 2 and all('no command for sample 0' in s.message for s in st)
    starts = [conv.parse_values(s)['start_ns'] for s in st]
    assert starts[1] > starts[0]
    stamps = [conv.stamp_ns(m.header.stamp) for m in probe.states]
    assert stamps == sorted(stamps)
    # Only a trial's first sample is ever published twice (once more at half the timeout).
    assert sorted(set(stamps)) == sorted(set(starts))
    assert all(stamps.count(s) == 2 for s in starts)


def test_torque_limits_enforced_by_plant(ros):
    """A huge (finite) command is clipped: the effort reported is the limit."""
    plant = short_plant(ros, n_trials=1, min_subscribers=0, command_timeout=5.0)
    probe = Probe(ros)
    assert ros.spin_until(lambda: plant.k == 0, timeout=10)
    probe.pub_cmd.publish(conv.joint_state_msg(plant.start_ns, NAMES,
                                               effort=[1e6, -1e6, 1e9]))
    assert ros.spin_until(lambda: len(probe.states) >= 2, timeout=5)
    np.testing.assert_array_equal(probe.states[1].effort, [97.6, -186.4, 89.4])


def test_invalid_parameters_rejected_with_reason(ros):
    """A beta outside (0, 2), negative gain, wrong length, dt <= 0: rejected, named, old kept."""
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = short_plant(ros, min_subscribers=5)
    cases = [(ctrl, 'beta', [0.6, 2.5, 0.6], 'beta'), (ctrl, 'beta', [0.0, 0.6, 0.6], 'beta'),
             (ctrl, 'K', [100.0, -1.0, 100.0], 'K'), (ctrl, 'L', [30.0, 70.0], 'L'),
             (plant, 'dt', 0.0, 'dt'), (plant, 'dt', -0.005, 'dt'),
             (plant, 't_f', 0.5003, 't_f'), (ctrl, 'shift', -1, 'shift')]
    for node, name, value, word in cases:
        old = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, (name, value)
        assert word in result.reason, result.reason
        assert np.array_equal(np.asarray(node.get_parameter(name).value), np.asarray(old))
    ok = ctrl.set_parameters([Parameter('beta', value=[0.5, 0.5, 0.5])])[0]
    assert ok.successful


def test_construction_fails_on_invalid_yaml_values(ros):
    """An invalid value at start-up refuses to build the node, naming the parameter."""
    from ilc_ros.core.errors import IlcConfigError
    with pytest.raises(IlcConfigError, match='beta'):
        Kuc1991ControllerNode(context=ros.context,
                              parameter_overrides=params(beta=[0.6, 0.6, 3.0]))
    with pytest.raises(IlcConfigError, match='K'):
        Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(K=[1.0, 2.0]))


def test_gain_change_takes_effect_at_next_trial(ros):
    """A K set mid-trial is used from the next trial on, never inside the running one."""
    plant = short_plant(ros, n_trials=3)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    probe = Probe(ros)
    assert ros.spin_until(lambda: ctrl.ctrl is not None and ctrl.ctrl.in_trial
                          and ctrl.ctrl.next_sample > 10, timeout=20)
    ctrl.set_parameters([Parameter('K', value=[150.0, 250.0, 150.0])])
    assert list(ctrl.ctrl.gains.K) == [100.0, 200.0, 100.0]
    assert ros.spin_until(lambda: len(probe.metrics) >= 2, timeout=30)
    k_used = [conv.parse_values(m)['K'] for m in probe.metrics]
    assert k_used[0] == [100.0, 200.0, 100.0]
    assert k_used[1] == [150.0, 250.0, 150.0]
    assert plant.n_aborted == 0


def test_memory_resume_and_restart(ros, tmp_path):
    """Memory is saved after every trial; a new controller on the file resumes."""
    path = str(tmp_path / 'mem.npz')
    short_plant(ros, n_trials=2)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context,
                                         parameter_overrides=params(memory_path=path)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=30)
    mem = load_memory(path)
    assert mem.iteration == 3 and mem.n_completed == 2
    np.testing.assert_array_equal(mem.H, ctrl.ctrl.H)
    ctrl2 = Kuc1991ControllerNode(
        context=ros.context, parameter_overrides=params(memory_path=path, memory_mode='resume'))
    try:
        assert ctrl2.memory.iteration == 3
    finally:
        ctrl2.destroy_node()


def test_memory_errors_leave_file_untouched(ros, tmp_path):
    """Missing (resume), corrupt, or foreign memory: a clear error; the file is not changed."""
    from ilc_ros.core.errors import MemoryFileError
    from ilc_ros.core.joint_space.memory import LearningMemory, save_memory
    with pytest.raises(MemoryFileError, match='does not exist'):
        Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
            memory_path=str(tmp_path / 'none.npz'), memory_mode='resume'))
    bad = tmp_path / 'bad.npz'
    bad.write_bytes(b'PK\x03\x04 this is not a zip')
    with pytest.raises(MemoryFileError, match='corrupt'):
        Kuc1991ControllerNode(context=ros.context,
                              parameter_overrides=params(memory_path=str(bad)))
    assert bad.read_bytes() == b'PK\x03\x04 this is not a zip'
    foreign = tmp_path / 'foreign.npz'
    save_memory(LearningMemory.empty(sample_reference(t_f=0.5, dt=0.01), NAMES), str(foreign))
    before = foreign.read_bytes()
    short_plant(ros, n_trials=1)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context,
                                         parameter_overrides=params(memory_path=str(foreign))))
    assert ros.spin_until(lambda: ctrl.done, timeout=10)
    assert ctrl.exit_code == 2
    assert foreign.read_bytes() == before


def test_services_save_and_reset(ros, tmp_path):
    """~/save_memory writes the file; ~/reset_memory keeps a backup and restarts at 1."""
    from std_srvs.srv import Trigger
    path = tmp_path / 'mem.npz'
    short_plant(ros, n_trials=1)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context,
                                         parameter_overrides=params(memory_path=str(path))))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=20)
    client_node = ros.add(__import__('rclpy').create_node('client', context=ros.context))

    def call(name):
        cli = client_node.create_client(Trigger, f'/kuc1991_controller/{name}')
        assert cli.wait_for_service(timeout_sec=5)
        fut = cli.call_async(Trigger.Request())
        assert ros.spin_until(fut.done, timeout=5)
        return fut.result()
    res = call('save_memory')
    assert res.success and path.exists()
    res = call('reset_memory')
    assert res.success and 'before-reset' in res.message
    assert list(tmp_path.glob('mem.npz.before-reset-*.npz'))
    assert load_memory(str(path)).iteration == 1
    assert ctrl.ctrl.iteration == 1 and not ctrl.ctrl.H.any()


def test_realtime_mode_counts_and_learns(ros):
    """Realtime: the plant steps on a wall timer; trials complete and are learned from."""
    plant = short_plant(ros, n_trials=2, mode='realtime', dt=0.005, exit_when_done=True)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    assert ros.spin_until(lambda: plant.done, timeout=30)
    ros.spin_until(lambda: ctrl.stats['learned'] + ctrl.stats['discarded'] >= 2, timeout=5)
    assert plant.n_complete == 2
    assert ctrl.stats['learned'] == 2 and ctrl.stats['discarded'] == 0
    assert 'missing_commands' in plant.stats and 'late_commands' in plant.stats


def test_missing_samples_keep_commanding_but_do_not_learn(ros):
    """A gap in the samples: the controller still answers later ones, and does not learn."""
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    probe = Probe(ros)
    ref = sample_reference(t_f=0.05, dt=0.005)
    start = 3 * conv.NS
    dt_ns = 5_000_000
    probe.pub_ref.publish(conv.reference_msg(start, NAMES, ref))
    assert ros.spin_until(lambda: start in ctrl.pending_refs, timeout=10)
    for k in [0, 1, 2, 5, 6, 7, 8, 9, 10]:            # 3 and 4 lost
        probe.pub_state.publish(conv.joint_state_msg(start + k * dt_ns, NAMES, ref.q[k],
                                                     ref.dq[k]))
    assert ros.spin_until(lambda: len(probe.commands) == 9, timeout=5)
    assert [conv.stamp_ns(c.header.stamp) for c in probe.commands][3] == start + 5 * dt_ns
    ros.spin_for(0.2)
    assert ctrl.stats['discarded'] == 1 and ctrl.awaiting is None
    assert ctrl.stats['learned'] == 0 and ctrl.ctrl.iteration == 1


def test_reset_while_awaiting_status_is_not_undone(ros, tmp_path):
    """A reset between a trial's end and its status: that trial is not learned afterwards."""
    from std_srvs.srv import Trigger
    path = tmp_path / 'mem.npz'
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context,
                                         parameter_overrides=params(memory_path=str(path))))
    probe = Probe(ros)
    ref = sample_reference(t_f=0.02, dt=0.005)
    start = 2 * conv.NS
    probe.pub_ref.publish(conv.reference_msg(start, NAMES, ref))
    assert ros.spin_until(lambda: start in ctrl.pending_refs, timeout=10)
    for k in range(ref.n_samples):
        probe.pub_state.publish(conv.joint_state_msg(start + k * 5_000_000, NAMES,
                                                     ref.q[k] + 0.01, ref.dq[k]))
    assert ros.spin_until(lambda: ctrl.awaiting is not None, timeout=5)
    client = ros.add(__import__('rclpy').create_node('client', context=ros.context))
    cli = client.create_client(Trigger, '/kuc1991_controller/reset_memory')
    assert cli.wait_for_service(timeout_sec=5)
    fut = cli.call_async(Trigger.Request())
    assert ros.spin_until(fut.done, timeout=5) and fut.result().success
    probe.pub_status.publish(conv.diagnostic_msg(start, [
        (0, 'kuc1991_plant/trial', 'complete', 'kuc1991', {'start_ns': start})]))
    ros.spin_for(0.3)
    assert ctrl.stats['learned'] == 0
    assert ctrl.ctrl.iteration == 1 and not ctrl.ctrl.H.any()
    assert load_memory(str(path)).iteration == 1
