"""``ros2 param set`` tells the truth, and the controllers are managed nodes.

Through rclpy clients of the nodes' services, as ``ros2 param`` and ``ros2 lifecycle`` call them
(CI has no ros2cli): a gain set between trials takes effect at the next trial and is recorded
with it; a start-only row is refused with the reason; ``describe`` says when a change takes
effect; the lifecycle services configure, activate, deactivate (the running trial ends safely,
the memory stays), clean up and shut down a controller.
"""

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import DescribeParameters, SetParameters
import rclpy
from rclpy.parameter import Parameter

from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos


def params(**values):
    """Parameter overrides."""
    return [Parameter(k, value=v) for k, v in values.items()]


class Tool:
    """What ``ros2 param`` and ``ros2 lifecycle`` do, through rclpy clients; and a listener."""

    def __init__(self, ros):
        self.ros = ros
        self.node = ros.add(rclpy.create_node('tool', context=ros.context))
        self.reports = []          # (kind, values) from ilc/metrics and ilc/trial_status
        for topic in ('ilc/metrics', 'ilc/trial_status'):
            self.node.create_subscription(DiagnosticArray, topic, self._on_status,
                                          qos.PER_TRIAL_READER)

    def _on_status(self, msg):
        for status in msg.status:
            self.reports.append((status.name, conv.parse_values(status)))

    def call(self, srv_type, name, request):
        client = self.node.create_client(srv_type, name)
        assert self.ros.spin_until(client.service_is_ready, timeout=10), name
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, timeout=10), name
        self.node.destroy_client(client)
        return future.result()

    def set_params(self, node, **values):
        """``ros2 param set``: return the results, one per value."""
        request = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        return self.call(SetParameters, f'/{node}/set_parameters', request).results

    def describe(self, node, name):
        """``ros2 param describe``."""
        return self.call(DescribeParameters, f'/{node}/describe_parameters',
                         DescribeParameters.Request(names=[name])).descriptors[0]

    def state(self, node):
        """``ros2 lifecycle get``: the state's id."""
        return self.call(GetState, f'/{node}/get_state', GetState.Request()).current_state.id

    def transition(self, node, transition_id):
        """``ros2 lifecycle set``: whether the transition succeeded."""
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self.call(ChangeState, f'/{node}/change_state', request).success

    def of(self, suffix):
        """Return the values of every report whose name ends with ``suffix``."""
        return [v for name, v in self.reports if name.endswith(suffix)]


def run_more(ros, tool, plant, node, n_trials, **changes):
    """Set ``changes`` on ``node`` after the run ended, then n_trials on the plant: run on."""
    results = tool.set_params(node, **changes)
    assert all(r.successful for r in results), [r.reason for r in results]
    assert tool.set_params(plant.get_name(), n_trials=n_trials)[0].successful
    assert ros.spin_until(lambda: plant.trial == n_trials and plant.k is None, timeout=60), \
        plant.last_abort_reason


def test_kuc1991_gain_between_trials_start_only_refused_and_described(ros, tmp_path):
    """K set after trial 1 runs from trial 2, recorded with it; t_f refused with the reason."""
    from ilc_ros.bag.reader import open_bag
    from ilc_ros.bag.trials import load_trials
    from ilc_ros.ros.recorder import TrialRecorderNode
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    tool = Tool(ros)
    bag = str(tmp_path / 'bag')
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=bag)))
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
        check_convergence=False)))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.2, n_trials=1, payload_first_trial=0)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=30)
    refused = tool.set_params('kuc1991_plant', t_f=0.3)[0]
    assert not refused.successful and refused.reason.startswith(
        't_f is read-only while running: the trial grid is fixed'), refused.reason
    assert plant.params['t_f'] == 0.2
    run_more(ros, tool, plant, 'kuc1991_controller', 2, K=[150.0, 250.0, 150.0])
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=10)
    assert ros.spin_until(lambda: len(tool.of('/iteration')) >= 2 and tool.of(
        'kuc1991_controller/parameters') and len(tool.of('kuc1991_plant/trial')) >= 2,
        timeout=10), tool.reports
    iterations = {v['iteration']: v for v in tool.of('/iteration')}
    assert iterations[1]['K'] == [100.0, 200.0, 100.0]
    assert iterations[2]['K'] == [150.0, 250.0, 150.0]
    report, = tool.of('kuc1991_controller/parameters')
    assert report['iteration'] == 2 and report['parameters'] == {'K': [150.0, 250.0, 150.0]}
    trials = {v['trial']: v for v in tool.of('kuc1991_plant/trial')}
    assert 'parameters' not in trials[1]
    assert trials[2]['parameters'] == {'n_trials': 2} and report['start_ns'] == \
        trials[2]['start_ns']
    rec.close()                                     # and in the bag, with trial 2
    reader = open_bag(bag)
    recorded = [conv.parse_values(st) for _, _, _, m in reader.messages(['/ilc/metrics'])
                for st in m.status if st.name.endswith('/parameters')]
    assert recorded == [report]
    trials = load_trials(bag, sample_topic='joint_states').trials
    assert 'parameters' not in trials[0].status_values
    assert trials[1].status_values['parameters'] == {'n_trials': 2}
    assert trials[1].start_ns == report['start_ns']
    d = tool.describe('kuc1991_controller', 'K')
    assert not d.read_only and 'takes effect at the next trial boundary' in \
        d.additional_constraints
    d = tool.describe('kuc1991_controller', 'memory_path')
    assert d.read_only and 'read-only while running' in d.additional_constraints
    d = tool.describe('kuc1991_controller', 'gap_timeout')
    assert 'takes effect at once' in d.additional_constraints


def test_jiang2002_gain_between_trials(ros):
    """The learning gain F (read-only before) set between trials runs from the next one."""
    from ilc_ros.systems.jiang2002.nodes.controller import Jiang2002ControllerNode
    from ilc_ros.systems.jiang2002.nodes.plant import Jiang2002PlantNode
    tool = Tool(ros)
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context))
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.4, n_trials=1)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=30)
    before = ctrl.ctrl
    assert tool.set_params('jiang2002_controller', coordinates='pixel')[0].reason.startswith(
        'coordinates is read-only while running')
    run_more(ros, tool, plant, 'jiang2002_controller', 2, gain=5.0, Kd=8.0)
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=10)
    assert ctrl.ctrl is not before and (ctrl.ctrl.cfg.gain, ctrl.ctrl.cfg.Kd) == (5.0, 8.0)
    assert ctrl.ctrl.iteration == 3 and ctrl.memory.n_completed == 2
    assert ros.spin_until(lambda: tool.of('jiang2002_controller/parameters'), timeout=10), \
        tool.reports
    report, = tool.of('jiang2002_controller/parameters')
    assert report['iteration'] == 2 and report['parameters'] == {'Kd': 8.0, 'gain': 5.0}


def test_spacearm_gain_between_trials_and_t_f_refused(ros):
    """spacearm: the ILC beta set between trials runs from the next; t_f refused, loop intact."""
    from ilc_ros.systems.spacearm.nodes.controller import SpaceArmControllerNode
    from ilc_ros.systems.spacearm.nodes.plant import SpaceArmPlantNode
    tool = Tool(ros)
    ctrl = ros.add(SpaceArmControllerNode(context=ros.context, parameter_overrides=params(
        monitor=False, controller='ilc')))
    plant = ros.add(SpaceArmPlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=1)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=30), plant.last_abort_reason
    refused = tool.set_params('spacearm_plant', t_f=1.0)[0]
    assert not refused.successful and 't_f is read-only while running' in refused.reason
    beta = ctrl.session.gains.beta.copy()
    run_more(ros, tool, plant, 'spacearm_controller', 3, beta=[0.3])
    assert plant.n_aborted == 0 and plant.n_complete == 3
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 3, timeout=10)
    assert list(beta) != [0.3] * beta.size and list(ctrl.session.gains.beta) == \
        [0.3] * beta.size and ctrl.ctrl.gains.beta.tolist() == [0.3] * beta.size
    assert ctrl.memory.n_completed == 3 and ctrl.ctrl.iteration == 4
    assert ros.spin_until(lambda: tool.of('spacearm_controller/parameters'), timeout=10), \
        tool.reports
    report, = tool.of('spacearm_controller/parameters')
    assert report['iteration'] == 2 and report['parameters'] == {'beta': [0.3]}


def test_controller_lifecycle(ros, tmp_path):
    """A managed controller goes through every state as ros2 lifecycle set drives it.

    unconfigured -> configure (the plant waits) -> activate (learns) -> deactivate (the plant
    waits, memory kept) -> activate (learns on) -> cleanup -> configure (the memory file read
    back) -> shutdown.
    """
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    tool = Tool(ros)
    name = 'kuc1991_controller'
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
        managed=True, check_convergence=False, memory_path=str(tmp_path / 'memory.npz'))))
    assert tool.state(name) == State.PRIMARY_STATE_UNCONFIGURED and ctrl.router is None
    assert tool.transition(name, Transition.TRANSITION_CONFIGURE)
    assert tool.state(name) == State.PRIMARY_STATE_INACTIVE
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.2, n_trials=1, payload_first_trial=0)))
    # No trial while the controller is inactive: the plant waits for it.
    assert ros.spin_until(lambda: plant.waiting_for_controller == 'inactive', timeout=10)
    ros.spin_for(0.3)
    assert plant.trial == 0
    assert tool.transition(name, Transition.TRANSITION_ACTIVATE)
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=30)
    assert plant.waiting_for_controller is None
    assert tool.transition(name, Transition.TRANSITION_DEACTIVATE)
    assert tool.state(name) == State.PRIMARY_STATE_INACTIVE
    H = ctrl.ctrl.H.copy()
    assert tool.set_params('kuc1991_plant', n_trials=2)[0].successful
    assert ros.spin_until(lambda: plant.waiting_for_controller == 'inactive', timeout=10)
    ros.spin_for(0.3)
    assert plant.trial == 1 and plant.n_aborted == 0
    assert ctrl.stats['learned'] == 1 and (ctrl.ctrl.H == H).all()
    assert tool.transition(name, Transition.TRANSITION_ACTIVATE)
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=30)
    assert plant.n_complete == 2 and ctrl.memory.n_completed == 2
    assert tool.transition(name, Transition.TRANSITION_DEACTIVATE)
    assert tool.transition(name, Transition.TRANSITION_CLEANUP)
    assert tool.state(name) == State.PRIMARY_STATE_UNCONFIGURED and ctrl.router is None
    assert '/kuc1991_controller/save_memory' not in dict(tool.node.get_service_names_and_types())
    assert ros.spin_until(lambda: plant.controller_state.label == 'unconfigured', timeout=10)
    assert tool.transition(name, Transition.TRANSITION_CONFIGURE)
    assert tool.state(name) == State.PRIMARY_STATE_INACTIVE and ctrl.memory.n_completed == 2
    assert tool.transition(name, Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert tool.state(name) == State.PRIMARY_STATE_FINALIZED and ctrl.done


def test_deactivating_mid_trial_aborts_it_and_the_plant_waits(ros):
    """Deactivated during trial 2: aborted (not a consecutive abort), none learned; on later."""
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
        check_convergence=False)))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=6.0, n_trials=3, payload_first_trial=0, max_consecutive_aborts=1)))
    assert ros.spin_until(lambda: plant.trial == 2 and plant.k is not None and plant.k > 10,
                          timeout=60)
    ctrl.trigger_deactivate()
    assert ros.spin_until(lambda: plant.n_aborted == 1, timeout=10), plant.last_abort_reason
    assert plant.last_abort_reason == 'the controller became inactive'
    assert plant.consecutive_aborts == 0 and plant.run_stopped is None   # limit 1: not hit
    assert ros.spin_until(lambda: plant.waiting_for_controller == 'inactive', timeout=10)
    ros.spin_for(0.3)
    assert plant.trial == 2 and plant.k is None and ctrl.stats['learned'] == 1
    ctrl.trigger_activate()
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=60)
    assert ros.spin_until(lambda: plant.trial == 3 and plant.k is None, timeout=30)
    assert plant.n_complete == 2 and plant.n_aborted == 1


def test_unmanaged_controller_starts_active(ros):
    """Unmanaged (ros2 run): active at once; a managed one left unconfigured closes cleanly."""
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    tool = Tool(ros)
    ros.add(Kuc1991ControllerNode(context=ros.context))
    assert tool.state('kuc1991_controller') == State.PRIMARY_STATE_ACTIVE
    idle = Kuc1991ControllerNode(context=ros.context, namespace='idle',
                                 parameter_overrides=params(managed=True))
    idle.close()
    idle.destroy_node()


def test_nodes_outside_the_trial_bases_tell_the_truth(ros, tmp_path):
    """Extractor: at the next image; laser grid: at the next image; recorder: start-only."""
    from ilc_ros.ros.recorder import TrialRecorderNode
    from ilc_ros.systems.jiang2002.nodes.features import Jiang2002FeaturesNode
    from ilc_ros.systems.tseng1991.nodes.laser_grid import Tseng1991LaserGridNode
    tool = Tool(ros)
    features = ros.add(Jiang2002FeaturesNode(context=ros.context))
    assert tool.set_params('jiang2002_features', threshold=80)[0].successful
    assert features.extractor.threshold == 80
    assert 'takes effect at once' in tool.describe('jiang2002_features',
                                                   'threshold').additional_constraints
    grid = ros.add(Tseng1991LaserGridNode(context=ros.context))
    name = grid.get_name()
    assert 'takes effect at once' in tool.describe(name, 'marker_lifetime').additional_constraints
    assert tool.set_params(name, marker_lifetime=2.0)[0].successful and grid._stale
    assert grid.params.changes == {'marker_lifetime': 2.0}
    recorder = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=str(tmp_path / 'bag'))))
    refused = tool.set_params(recorder.get_name(), bag_path='elsewhere')[0]
    assert refused.reason == ('bag_path is read-only while running: the bag is created at '
                              'start-up; set it at start-up (YAML or -p)')
    recorder.close()


def test_external_arm_controller_lifecycle_services_and_start_rows(ros):
    """The ros2_control interface managed through ros2 lifecycle; its gains are start-only."""
    from ilc_ros.systems.arm.nodes.external import ExternalControllerNode
    base = {'robot': 'planar3', 'interface': 'ros2_control', 't_f': 1.0}
    tool = Tool(ros)
    managed = ros.add(ExternalControllerNode(context=ros.context, namespace='m',
                                             parameter_overrides=params(managed=True, **base)))
    assert tool.state('m/arm_controller') == State.PRIMARY_STATE_UNCONFIGURED
    assert managed.session is None
    assert tool.transition('m/arm_controller', Transition.TRANSITION_CONFIGURE)
    assert tool.state('m/arm_controller') == State.PRIMARY_STATE_INACTIVE
    assert tool.transition('m/arm_controller', Transition.TRANSITION_ACTIVATE)
    assert tool.state('m/arm_controller') == State.PRIMARY_STATE_ACTIVE and managed.active
    assert tool.transition('m/arm_controller', Transition.TRANSITION_DEACTIVATE)
    assert tool.transition('m/arm_controller', Transition.TRANSITION_CLEANUP)
    assert tool.state('m/arm_controller') == State.PRIMARY_STATE_UNCONFIGURED
    assert managed.session is None
    ros.add(ExternalControllerNode(context=ros.context, parameter_overrides=params(**base)))
    assert tool.state('arm_controller') == State.PRIMARY_STATE_ACTIVE
    refused = tool.set_params('arm_controller', beta=[0.3])[0]
    assert refused.reason.startswith('beta is read-only while running: this node reads it at '
                                     'start-up only')
    assert not tool.set_params('arm_controller', learning_enabled=False)[0].successful
    assert tool.set_params('arm_controller', memory_keep_trials=2)[0].successful
