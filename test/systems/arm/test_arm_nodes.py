"""arm_plant and arm_controller in-process over DDS (each test on its own Context and domain).

Lockstep equals the batch run on both engines; robot_description is published latched; the
recorded effort is the torque that acted; a joint leaving its range is a safety stop; a memory
of another robot is refused.
"""

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ilc_ros.core.joint_space import LearningMemory, save_memory
from ilc_ros.ros import qos
from ilc_ros.systems.arm import SYSTEM
from ilc_ros.systems.arm.core.batch import run
from ilc_ros.systems.arm.nodes.controller import ArmControllerNode
from ilc_ros.systems.arm.nodes.plant import ArmPlantNode


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def pair(ros, plant=None, ctrl=None, both=None):
    both = {'robot': 'planar3', **(both or {})}
    c = ros.add(ArmControllerNode(context=ros.context, parameter_overrides=params(
        **both, **(ctrl or {}))))
    p = ros.add(ArmPlantNode(context=ros.context, parameter_overrides=params(
        **both, **{'t_f': 1.0, 'n_trials': 3, 'min_subscribers': 1, **(plant or {})})))
    return p, c


def test_lockstep_equals_the_batch_run_on_both_engines(ros):
    for engine in ('pinocchio', 'mujoco'):
        plant, ctrl = pair(ros, {'engine': engine})
        assert ros.spin_until(lambda: ctrl.stats['learned'] == 3, timeout=60), engine
        batch = run(SYSTEM.settings({'plant': {'robot': 'planar3', 'engine': engine,
                                               't_f': 1.0},
                                     'controller': {'robot': 'planar3'}}), iterations=3)
        h = ctrl.memory.history
        for i, ref in enumerate(batch):
            for name in ('rms_e', 'rms_de', 'sum_Te2'):
                np.testing.assert_allclose(h[name][i], ref[name], rtol=1e-9, atol=0)
        assert plant.n_aborted == 0
        for node in (plant, ctrl):
            ros.executor.remove_node(node)
            node.destroy_node()
            ros.nodes.remove(node)


def test_robot_description_latched_and_effort_is_the_applied_torque(ros):
    """A late subscriber gets the URDF; effort(k + 1) = the command of k, clipped."""
    plant, ctrl = pair(ros, {'n_trials': 1})
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    states, commands, urdf = {}, {}, []
    probe.create_subscription(JointState, 'joint_states',
                              lambda m: states.setdefault(m.header.stamp.nanosec
                                                          + 10**9 * m.header.stamp.sec, m),
                              qos.STREAM)
    probe.create_subscription(JointState, 'joint_commands',
                              lambda m: commands.setdefault(m.header.stamp.nanosec
                                                            + 10**9 * m.header.stamp.sec, m),
                              qos.STREAM)
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=60)
    late = ros.add(__import__('rclpy').create_node('late', context=ros.context))
    late.create_subscription(String, 'robot_description', lambda m: urdf.append(m.data),
                             qos.LATCHED_READER)
    assert ros.spin_until(lambda: urdf, timeout=5)
    assert '<robot' in urdf[0] and 'planar3' in urdf[0]
    stamps = sorted(states)
    limits = plant.arm.effort_limits
    checked = 0
    for a, b in zip(stamps, stamps[1:]):
        if a in commands:
            want = np.clip(commands[a].effort, -limits, limits)
            np.testing.assert_array_equal(np.asarray(states[b].effort), want)
            checked += 1
    assert checked > 90


def test_a_joint_leaving_its_range_stops_the_trial_safely(ros, tmp_path):
    """Commands that drive a joint out of its range: the trial is aborted, naming the joint."""
    from importlib import resources
    text = resources.files('ilc_ros.core.models.bundled').joinpath('planar3.urdf').read_text()
    narrow = text.replace('lower="-2.9" upper="2.9" effort="30"', 'lower="-0.3" upper="0.3" '
                          'effort="30"', 1)
    assert narrow != text, 'the test expects planar3.urdf limits of +-2.9 rad'
    plant, ctrl = pair(ros, {'n_trials': 1}, {'K': [1.0, 1.0, 1.0], 'L': [0.1, 0.1, 0.1]},
                       {'robot_description': narrow, 'robot': ''})
    # Weak feedback: gravity pulls joint 1 out of +-0.3 rad.
    assert ros.spin_until(lambda: plant.n_aborted + plant.n_complete == 1, timeout=60)
    assert plant.n_aborted == 1, plant.last_abort_reason
    assert 'safety stop' in plant.last_abort_reason and 'joint' in plant.last_abort_reason


def test_a_memory_of_another_robot_is_refused(ros, tmp_path):
    from ilc_ros.systems.arm.core.setup import reference_from, robot_from
    other = robot_from({'robot': 'planar3', 'armature': [0.1, 0.1, 0.1]})
    ref, _ = reference_from({'trajectory': 'default', 'dt': 0.005, 't_f': 1.0}, other)
    path = str(tmp_path / 'mem.npz')
    save_memory(LearningMemory.empty(ref, other.joint_names, {'robot': other.digest}), path)
    before = open(path, 'rb').read()
    plant, ctrl = pair(ros, ctrl={'memory_path': path})
    assert ros.spin_until(lambda: ctrl.done, timeout=30)
    assert ctrl.exit_code == 2
    assert open(path, 'rb').read() == before          # the other robot's memory is untouched


def test_raw_mujoco_re_simulates_every_recorded_sample_from_the_bag(ros, tmp_path):
    """A check a user would write: the bag's URDF in plain MuJoCo, every sample re-simulated.

    The Pinocchio plant runs one trial, recorded. Read back with mcap_ros2 (not this package's
    reader): the robot_description, and joint_states. From each recorded state (q, dq)_k and
    the effort recorded with sample k + 1 (the torque that acted over the sample), plain MuJoCo
    (RK4 at the plant's substeps, contacts and limits off, the URDF's damping) must land on the
    recorded state k + 1.
    """
    import mujoco
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from ilc_ros.ros.recorder import TrialRecorderNode
    bag = tmp_path / 'resim'
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=str(bag), system='arm')))
    plant, ctrl = pair(ros, {'n_trials': 1, 'min_subscribers': 2, 'exit_when_done': True},
                       both={'initial_feedforward': 'gravity'})
    assert ros.spin_until(lambda: rec.run_status is not None, timeout=60)
    rec.close()
    substeps, dt = plant.substeps, plant.params['dt']
    (mcap_file,) = bag.glob('*.mcap')
    urdf, states = None, []
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(
                topics=['/robot_description', '/joint_states']):
            if channel.topic == '/robot_description':
                urdf = msg.data
            else:
                states.append(msg)
    assert urdf and len(states) > 150
    model = mujoco.MjModel.from_xml_string(urdf)
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.timestep = dt / substeps
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT
                                  | mujoco.mjtDisableBit.mjDSBL_LIMIT)
    data = mujoco.MjData(model)
    names = list(states[0].name)
    adr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
           for n in names]
    worst, checked = 0.0, 0
    for a, b in zip(states, states[1:]):
        t_a = a.header.stamp.sec + 1e-9 * a.header.stamp.nanosec
        t_b = b.header.stamp.sec + 1e-9 * b.header.stamp.nanosec
        if abs(t_b - t_a - dt) > 1e-9:
            continue                        # between trials: not one sample apart
        mujoco.mj_resetData(model, data)
        data.qpos[adr], data.qvel[adr] = a.position, a.velocity
        data.qfrc_applied[adr] = b.effort
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        worst = max(worst, float(np.max(np.abs(data.qpos[adr] - np.asarray(b.position)))))
        checked += 1
    assert checked >= 150
    print(f'{checked} samples re-simulated, worst |q| error {worst:.2e} rad')
    assert worst < 1e-10, worst
