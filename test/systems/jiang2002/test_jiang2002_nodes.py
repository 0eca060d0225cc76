"""visual_plant_sim and visual_ilc_controller in-process (own Context and domain per test)."""

import math

from geometry_msgs.msg import PolygonStamped, TwistStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter

from ilc_ros.ros import qos
from ilc_ros.systems.jiang2002.core.batch import (image_error_metrics, run_visual_batch,
                                                  VisualExperiment)
from ilc_ros.systems.jiang2002.core.memory import load_visual_memory
from ilc_ros.systems.jiang2002.nodes.controller import Jiang2002ControllerNode
from ilc_ros.systems.jiang2002.nodes.conversions import polygon_msg, twist_msg
from ilc_ros.systems.jiang2002.nodes.plant import Jiang2002PlantNode


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def test_visual_lockstep_equals_batch_and_resumes(ros, tmp_path):
    """4 trials over DDS equal the batch run (features travel as float32) and resume."""
    mem = str(tmp_path / 'vis.npz')
    plant = ros.add(Jiang2002PlantNode(context=ros.context,
                                       parameter_overrides=params(n_trials=4)))
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context,
                                           parameter_overrides=params(memory_path=mem)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 4, timeout=60)
    batch = [image_error_metrics(r, 0.02)['rms_px_after']
             for r in run_visual_batch(VisualExperiment(n_iterations=4, float32_features=True))]
    np.testing.assert_allclose(ctrl.memory.history['rms_px_after'], batch, rtol=1e-6)
    assert plant.n_aborted == 0
    saved = load_visual_memory(mem)
    assert saved.iteration == 5 and saved.n_completed == 4
    np.testing.assert_array_equal(saved.u_l, ctrl.ctrl.u_l)


def test_bad_twists_abort_and_are_not_learned(ros):
    """A twist with NaN or in another frame aborts the trial; the controller learns nothing."""
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=2, min_subscribers=0, command_timeout=5.0)))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    pub = probe.create_publisher(TwistStamped, '/servo_node/delta_twist_cmds', qos.STREAM)
    assert ros.spin_until(lambda: plant.k == 0, timeout=10)
    pub.publish(twist_msg(plant.start_ns, 'camera', [0.0, math.nan, 0, 0, 0, 0]))
    assert ros.spin_until(lambda: plant.n_aborted == 1, timeout=5)
    assert 'NaN' in plant.last_abort_reason
    assert ros.spin_until(lambda: plant.k == 0, timeout=5)
    pub.publish(twist_msg(plant.start_ns, 'world', [0.0] * 6))
    assert ros.spin_until(lambda: plant.n_aborted == 2, timeout=5)
    assert "frame_id 'world'" in plant.last_abort_reason


def test_point_leaving_the_image_aborts(ros):
    """Driving the cube out of view aborts the trial with the point named."""
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=1, min_subscribers=0, command_timeout=5.0)))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    pub = probe.create_publisher(TwistStamped, '/servo_node/delta_twist_cmds', qos.STREAM)
    for _ in range(60):
        if plant.n_aborted:
            break
        assert ros.spin_until(lambda: plant.k is not None or plant.n_aborted, timeout=5)
        if plant.k is None:
            break
        pub.publish(twist_msg(plant.start_ns + plant.k * plant.dt_ns, 'camera',
                              [2.0, 0, 0, 0, 0, 0]))
        k = plant.k
        ros.spin_until(lambda: plant.k != k, timeout=5)
    assert plant.n_aborted == 1 and 'left the image' in plant.last_abort_reason


def test_controller_rejects_bad_features(ros):
    """Reject NaN pixels or two points with the reason; publish no twist."""
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    pub = probe.create_publisher(PolygonStamped, '/camera/features', qos.STREAM)
    twists = []
    probe.create_subscription(TwistStamped, '/servo_node/delta_twist_cmds', twists.append,
                              qos.STREAM)
    ros.spin_until(lambda: ctrl.count_publishers('/camera/features') > 0, timeout=5)
    for px, why in (([[1.0, 2.0], [math.nan, 3.0], [4.0, 5.0]], 'NaN'),
                    ([[1.0, 2.0], [3.0, 4.0]], '2 points')):
        n = ctrl.stats['rejected_samples']
        pub.publish(polygon_msg(10**9, 'camera', px))
        assert ros.spin_until(lambda: ctrl.stats['rejected_samples'] > n, timeout=5)
        assert why in ctrl.last_rejection
    ros.spin_for(0.1)
    assert twists == []


def test_singular_jacobian_stops_safely(ros, tmp_path):
    """|det J-hat| below det_min: zero twists for the rest, not learned, memory intact."""
    mem = str(tmp_path / 'vis.npz')
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=2, exit_when_done=True)))
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context, parameter_overrides=params(
        det_min=1.0, memory_path=mem)))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    twists = []
    probe.create_subscription(TwistStamped, '/servo_node/delta_twist_cmds', twists.append,
                              qos.STREAM)
    assert ros.spin_until(lambda: plant.done, timeout=30)
    ros.spin_for(0.3)
    assert ctrl.stats['learned'] == 0 and ctrl.stats['discarded'] == 2
    assert 'det J-hat' in ctrl.last_stop and 't = 0.00 s' in ctrl.last_stop
    assert twists and all(t.twist.linear.x == 0.0 and t.twist.angular.z == 0.0
                          for t in twists)
    assert ctrl.ctrl.iteration == 1


def test_learning_on_extracted_features(ros):
    """Plant renders images, feature_extractor finds the markers, the controller learns."""
    from ilc_ros.systems.jiang2002.nodes.features import Jiang2002FeaturesNode
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=3, publish_features=False, publish_image=True)))
    ext = ros.add(Jiang2002FeaturesNode(context=ros.context))
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 3, timeout=120)
    assert plant.n_aborted == 0 and ext.n_failed == 0 and ext.n_published == 3 * 251
    exact = [image_error_metrics(r, 0.02)['rms_px_after']
             for r in run_visual_batch(VisualExperiment(n_iterations=3))]
    # Extraction errors of ~0.01 px change the figures only slightly.
    np.testing.assert_allclose(ctrl.memory.history['rms_px_after'], exact, rtol=0.05)


def test_puma_carrier_over_ros_publishes_joint_states(ros):
    """With carrier puma560 the arm carries the tool; /joint_states has joint1..6."""
    from sensor_msgs.msg import JointState
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=2, carrier='puma560')))
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    joints = []
    probe.create_subscription(JointState, '/joint_states', joints.append, qos.STREAM)
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=60)
    assert plant.n_aborted == 0
    assert joints and list(joints[-1].name) == [f'joint{i}' for i in range(1, 7)]
    h = ctrl.memory.history['rms_px_after']
    assert h[1] < 0.6 * h[0]


def test_visual_memory_errors_are_clear(tmp_path):
    """Missing, corrupt or foreign visual memories: MemoryFileError naming the problem."""
    import pytest
    from ilc_ros.core.errors import MemoryFileError
    from ilc_ros.core.trajectory import Reference
    from ilc_ros.systems.jiang2002.core.memory import save_visual_memory, VisualMemory
    with pytest.raises(MemoryFileError, match='does not exist'):
        load_visual_memory(str(tmp_path / 'none.npz'))
    bad = tmp_path / 'bad.npz'
    bad.write_bytes(b'not a memory')
    with pytest.raises(MemoryFileError, match='corrupt'):
        load_visual_memory(str(bad))
    ref = Reference(dt=0.02, q=np.zeros((11, 6)), dq=np.zeros((11, 6)), ddq=np.zeros((11, 6)))
    other = Reference(dt=0.04, q=np.zeros((11, 6)), dq=np.zeros((11, 6)),
                      ddq=np.zeros((11, 6)))
    mem = VisualMemory.empty(ref, np.zeros((3, 3)))
    path = tmp_path / 'm.npz'
    save_visual_memory(mem, str(path))
    loaded = load_visual_memory(str(path))
    assert loaded.history['s'].shape == (0, 11, 6)
    with pytest.raises(MemoryFileError, match='another taught trajectory'):
        loaded.check_compatible(other)


def test_visual_realtime_mode_runs_and_learns(ros):
    """Realtime (wall timer at the 50 Hz servo rate): trials complete and are learned from."""
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=2, mode='realtime', t_f=1.0, exit_when_done=True)))
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context))
    assert ros.spin_until(lambda: plant.done, timeout=30)
    ros.spin_until(lambda: ctrl.stats['learned'] + ctrl.stats['discarded'] >= 2, timeout=5)
    assert plant.n_complete == 2 and ctrl.stats['learned'] == 2


@pytest.mark.slow
@pytest.mark.parametrize('n', [15, pytest.param(60, marks=pytest.mark.long)])
def test_visual_variant_over_ros_matches_the_batch(ros, n):
    """Issue 9: the recommended variant (--robust) over DDS, float32 features (60 trials: long).

    Equal to the batch run with float32 features (1e-6), and within 5 % per trial of the
    batch run with exact features.
    """
    variant = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}
    ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(n_trials=n)))
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context,
                                           parameter_overrides=params(**variant)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == n, timeout=300)
    got = np.asarray(ctrl.memory.history['rms_px_after'])
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    for f32, rtol in ((True, 1e-6), (False, 0.05)):
        batch = [image_error_metrics(r, 0.02)['rms_px_after'] for r in run_visual_batch(
            VisualExperiment(config=VisualIlcConfig(**variant), n_iterations=n,
                             float32_features=f32))]
        np.testing.assert_allclose(got, batch, rtol=rtol)
    assert got[9:].max() <= 0.01
