"""The realtime loop's levers keep the results: ahead-stepping, restamped bytes, the ticker."""

import json
import time

import numpy as np
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory

from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros.node import spin_until_done, SteadyTicker
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

NAMES = ['joint1', 'joint2', 'joint3']


def test_restamped_reference_bytes_are_the_serialized_message_with_that_stamp():
    msg = conv.reference_msg(0, NAMES, sample_reference('kuc1991', 0.2, 0.01))
    data = serialize_message(msg)
    for ns in (0, 1, 999_999_999, 6_001_000_000, 2**31 * 1_000_000_000 - 1):
        msg.header.stamp = conv.to_time(ns)
        # (Compared as messages: the serializer leaves its padding bytes uninitialised.)
        assert deserialize_message(cdr.restamp(data, ns), JointTrajectory) == msg
        assert cdr.stamp_of(cdr.restamp(data, ns)) == ns
        assert cdr.restamp(data, ns)[12:] == data[12:]


def _realtime_plant(ros, prestep):
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=[
        Parameter('mode', value='realtime'), Parameter('dt', value=0.01),
        Parameter('t_f', value=0.5), Parameter('min_subscribers', value=0),
        Parameter('payload_first_trial', value=0)]))
    plant.PRESTEP = prestep
    published = []
    orig = plant.publish_state

    def publish_state(ns):
        published.append((ns, plant.plant.q.tobytes(), plant.plant.dq.tobytes(),
                          np.asarray(plant._applied).tobytes()))
        orig(ns)
    plant.publish_state = publish_state
    plant._start_trial()
    plant._tick_timer.cancel()     # the test ticks by hand: no tick is ever due
    plant._tick_timer = None
    plant.n_prestepped = 0
    orig_prestep = plant._prestep

    def prestep(command):
        plant.n_prestepped += 1
        orig_prestep(command)
    plant._prestep = prestep
    return plant, published


def test_stepping_when_the_command_arrives_publishes_what_stepping_at_the_tick_does(ros):
    # Fresh commands, missing ones, late ones and a duplicate, in the same order for both.
    rng = np.random.default_rng(5)
    encode = cdr.JointStateEncoder(NAMES)
    runs = []
    for prestep in (True, False):
        plant, published = _realtime_plant(ros, prestep)
        rng = np.random.default_rng(5)
        statuses = []
        orig_end = plant._end_trial

        def end_trial(reason=None, start_next=True, plant=plant, statuses=statuses,
                      orig_end=orig_end):
            statuses.append((reason, dict(plant.stats)))
            orig_end(reason, start_next=False)
        plant._end_trial = end_trial
        while plant.k is not None:
            k = plant.k
            what = rng.choice(['fresh', 'fresh', 'fresh', 'none', 'late', 'twice'])
            tau = rng.uniform(-150, 150, 3)      # some beyond the limits: saturated
            if what in ('fresh', 'twice'):
                plant._on_raw_command(encode(plant._sample_ns(k), effort=tau))
            if what == 'twice':
                plant._on_raw_command(encode(plant._sample_ns(k), effort=-tau))
            if what == 'late' and k > 0:
                plant._on_raw_command(encode(plant._sample_ns(k - 1), effort=tau))
            plant._tick()
        runs.append((published, statuses))
        assert (plant.n_prestepped > 20) == prestep
    (ahead, ahead_status), (at_tick, at_tick_status) = runs
    assert len(ahead) == len(at_tick) == 51
    assert ahead == at_tick                              # bit for bit
    assert ahead_status == at_tick_status
    stats = ahead_status[0][1]
    assert ahead_status[0][0] is None and stats['missing_commands'] > 5
    assert stats['late_commands'] > 0 and stats['saturated_samples'] > 0


def test_an_error_stepping_ahead_aborts_the_trial_at_the_tick(ros):
    from ilc_ros.core.errors import IlcValueError
    plant, published = _realtime_plant(ros, True)
    reasons = []
    plant._end_trial = lambda reason=None, start_next=True: reasons.append((reason, plant.k))

    def broken(command):
        raise IlcValueError('the arm hit the table')
    plant.apply_command = broken
    plant._on_raw_command(cdr.JointStateEncoder(NAMES)(plant._sample_ns(0), effort=[1, 2, 3]))
    assert reasons == [] and len(published) == 1     # nothing happens before the tick
    plant._tick()
    assert reasons == [('the arm hit the table', 0)] and len(published) == 1


def test_no_step_ahead_when_the_tick_is_about_due(ros):
    plant, published = _realtime_plant(ros, True)
    plant._tick_timer = SteadyTicker(plant, 0.01, lambda: None)
    encode = cdr.JointStateEncoder(NAMES)
    plant._on_raw_command(encode(plant._sample_ns(0), effort=[1.0, 2.0, 3.0]))
    assert plant.n_prestepped == 1         # it started the trial's clock: a tick a period away
    plant._tick()
    plant._tick_timer.next_ns = time.monotonic_ns() + plant.PRESTEP_MARGIN_NS // 2
    plant._on_raw_command(encode(plant._sample_ns(1), effort=[1.0, 2.0, 3.0]))
    assert plant.n_prestepped == 1 and plant._held is not None   # held for the tick
    plant._tick_timer.next_ns = time.monotonic_ns() + 10 * plant.PRESTEP_MARGIN_NS
    plant._tick()
    plant._on_raw_command(encode(plant._sample_ns(2), effort=[1.0, 2.0, 3.0]))
    assert plant.n_prestepped == 2 and len(published) == 3
    assert plant.stats['missing_commands'] == 0
    plant._tick_timer.cancel()


def test_a_realtime_trial_starts_its_clock_at_its_first_command(ros):
    """Ticks before the first command wait; after command_timeout the trial runs without it."""
    encode = cdr.JointStateEncoder(NAMES)
    plant, published = _realtime_plant(ros, True)
    plant._tick()
    plant._tick()
    assert plant.k == 0 and plant.stats['missing_commands'] == 0 and len(published) == 1
    plant._tick_timer = SteadyTicker(plant, 0.01, lambda: None)
    plant._tick_timer.next_ns = time.monotonic_ns()             # due now
    plant._on_raw_command(encode(plant._sample_ns(0), effort=[1.0, 2.0, 3.0]))
    assert plant._tick_timer.next_ns - time.monotonic_ns() > 5_000_000     # the grid restarted
    plant._tick()
    assert plant.k == 1 and plant.stats['missing_commands'] == 0 and len(published) == 2
    plant._tick_timer.cancel()
    plant, published = _realtime_plant(ros, True)
    plant._t_sample -= plant._config['command_timeout'] + 0.1        # nothing came
    plant._tick()
    assert plant.k == 1 and plant.stats['missing_commands'] == 1 and len(published) == 2
    plant.ARMED_START = False
    plant._end_trial = lambda reason=None, start_next=True: None
    plant.k = None
    plant._start_trial()                   # switched off: the ticks count from the start
    plant._tick()
    assert plant.stats['missing_commands'] == 1 and plant.k == 1


def test_a_ticker_fires_on_its_grid_as_a_timer_and_when_the_spin_loop_drives_it(ros):
    import rclpy
    node = ros.add(rclpy.create_node('ticker_test', context=ros.context))
    ticks = []
    ticker = SteadyTicker(node, 0.005, lambda: ticks.append(time.monotonic()))
    ros.spin_for(0.2)                                # a plain spin: the rclpy timer
    assert 20 <= len(ticks) <= 41
    as_timer = len(ticks)
    end = time.monotonic() + 0.3
    spin_until_done(node, ros.executor, stop=lambda: time.monotonic() > end)
    driven = np.asarray(ticks[as_timer + 1:])    # from the first driven tick on
    assert 30 <= len(driven) <= 61                   # about 60: a loaded machine skips some
    # On the grid (a late tick shortens the next interval): the period, on the median and
    # on the mean.
    assert abs(np.median(np.diff(driven)) - 0.005) < 0.0005
    assert 0.0045 < (driven[-1] - driven[0]) / (len(driven) - 1) < 0.0075   # some skipped
    ticker.cancel()
    n = len(ticks)
    end = time.monotonic() + 0.05
    spin_until_done(node, ros.executor, period=0.01, stop=lambda: time.monotonic() > end)
    ros.spin_for(0.05)
    assert len(ticks) == n


def test_the_kuc_convergence_check_runs_beside_the_loop_and_reports_the_same():
    """The kuc check (1.1 s at 1 kHz) in a worker process: running at once, the same outcome."""
    from ilc_ros.core.joint_space import ConvergenceCheck, JointGains, LawSettings
    from ilc_ros.core.models.puma560 import build_model
    reference = sample_reference('kuc1991', 0.5, 0.01)
    gains = JointGains.create([100.0, 200.0, 100.0], [30.0, 70.0, 30.0], [0.6, 0.6, 0.6])
    model = build_model(0.0)
    settings = LawSettings()
    assert settings.law == 'kuc'
    want = ConvergenceCheck(settings, reference, gains, model, background=False).poll()
    check = ConvergenceCheck(settings, reference, gains, model)
    assert check.running                     # the constructor did not wait for the outcome
    end = time.monotonic() + 60.0
    while (got := check.poll()) is None and time.monotonic() < end:
        time.sleep(0.01)
    assert got is not None and not check.running
    assert (got.law, got.holds, got.summary) == (want.law, want.holds, want.summary)
    assert json.dumps(got.values, sort_keys=True) == json.dumps(want.values, sort_keys=True)
    assert check.poll() is None                # once
    check.stop()


def test_a_controller_takes_its_sim_time_from_the_samples_it_answers(ros):
    """No /clock subscription: the clock says the last answered sample's stamp; given, rclpy's."""
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    assert '/clock' not in [s.topic_name for s in ctrl.subscriptions]
    assert ctrl.get_parameter('use_sim_time').value is True
    assert ctrl.get_clock().ros_time_is_active and ctrl.get_clock().now().nanoseconds == 0
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=[
        Parameter('t_f', value=0.2), Parameter('dt', value=0.01), Parameter('n_trials', value=2),
        Parameter('payload_first_trial', value=0), Parameter('exit_when_done', value=True)]))
    assert ros.spin_until(lambda: plant.done, timeout=60)
    assert plant.n_complete == 2, plant.last_abort_reason
    last = plant.next_start_ns - plant.dt_ns        # the last sample of the last trial
    assert ctrl.router.last_answered == last
    assert ctrl.get_clock().now().nanoseconds == last
    given = ros.add(Kuc1991ControllerNode(context=ros.context, namespace='other',
                                          parameter_overrides=[
                                              Parameter('use_sim_time', value=True)]))
    assert '/clock' in [s.topic_name for s in given.subscriptions]     # rclpy's time source


def test_the_plant_publishes_clock_to_its_readers_only(ros):
    """/clock (volatile) is written when a reader matched: every sample's, none without one."""
    import rclpy
    from rosgraph_msgs.msg import Clock
    from ilc_ros.ros import qos
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=[
        Parameter('t_f', value=0.2), Parameter('dt', value=0.01), Parameter('n_trials', value=0),
        Parameter('payload_first_trial', value=0)]))
    written, states = [], []
    publish, publish_state = plant.pub_clock.publish, plant.publish_state
    plant.pub_clock.publish = lambda data: (written.append(cdr.stamp_of(data)), publish(data))
    plant.publish_state = lambda ns: (states.append(ns), publish_state(ns))
    assert ros.spin_until(lambda: len(states) > 50, timeout=60)
    assert written == []                       # no reader: nothing written
    reader = ros.add(rclpy.create_node('clock_reader', context=ros.context))
    got = []
    reader.create_subscription(Clock, '/clock', lambda data: got.append(cdr.stamp_of(data)),
                               qos.STREAM, raw=True)
    assert ros.spin_until(lambda: plant.pub_clock.get_subscription_count() > 0, timeout=10)
    n0 = len(states)
    assert ros.spin_until(lambda: len(states) > n0 + 60, timeout=60)
    tail = states[n0 + 1:n0 + 60]              # samples published once the reader matched
    i = written.index(tail[0])
    assert written[i:i + len(tail)] == tail    # each one's /clock, in order
    assert ros.spin_until(lambda: tail[-1] in got, timeout=10)
    i = got.index(tail[0])
    assert got[i:i + len(tail)] == tail        # and they arrived
