"""Batch runs of the three controllers, the adaptive memory file, resuming, ROS-freedom."""

import json
import os
from pathlib import Path
import pkgutil
import subprocess
import sys

import numpy as np
import pytest

from ilc_ros.core.errors import MemoryFileError
from ilc_ros.core.joint_space import memory as kuc_memory
from ilc_ros.systems.spacearm.core import memory as adaptive_memory
from ilc_ros.systems.spacearm.core.batch import make_setup, run_batch, SpaceArmExperiment

ROOT = Path(__file__).resolve().parents[3]
SHORT = {'t_f': 1.0, 'arm_delta': (0.005, -0.04, 0.05), 'monitor': False}


@pytest.mark.parametrize('controller', ['adaptive', 'computed_torque', 'ilc'])
def test_batch_reports_every_figure(controller):
    """Each controller runs trials in-process; the figures are finite and of the right shape."""
    results = run_batch(SpaceArmExperiment(controller=controller, n_iterations=2, **SHORT))
    assert [r['iteration'] for r in results] == [1, 2]
    for r in results:
        assert r['peak_wheel_speed'].shape == (3,) and r['peak_arm_torque'].shape == (3,)
        assert r['rms_arm_error'].shape == (3,)
        for key in ('rms_arm_error_total', 'rms_attitude_error', 'max_attitude_error',
                    'angular_momentum_drift', 'linear_momentum_drift'):
            assert np.isfinite(r[key])
        assert r['angular_momentum_drift'] < 1e-9 and r['linear_momentum_drift'] < 1e-9
        if controller == 'ilc':
            assert np.all(np.isfinite(r['sum_H2']))
        else:
            assert 0.0 <= r['model_torque_error'] < 1.0 and r['bounded']
    if controller == 'computed_torque':     # nothing learned: identical trials
        assert results[0]['rms_arm_error_total'] == results[1]['rms_arm_error_total']
    else:
        assert results[1]['rms_arm_error_total'] < results[0]['rms_arm_error_total']


def test_adaptive_memory_persists_resumes_and_equals_an_uninterrupted_run(tmp_path):
    """Two runs of 2 trials through the memory file equal one run of 4 trials."""
    path = str(tmp_path / 'spacearm.npz')
    exp2 = SpaceArmExperiment(controller='adaptive', n_iterations=2, **SHORT)
    run_batch(exp2, memory_path=path)
    memory = adaptive_memory.load_memory(path)
    assert memory.iteration == 3 and memory.n_completed == 2
    resumed = run_batch(exp2, memory_path=path)
    straight = run_batch(SpaceArmExperiment(controller='adaptive', n_iterations=4, **SHORT))
    assert [r['iteration'] for r in resumed] == [3, 4]
    for a, b in zip(resumed, straight[2:]):
        assert a['rms_arm_error_total'] == b['rms_arm_error_total']
    memory = adaptive_memory.load_memory(path)
    assert memory.n_completed == 4
    np.testing.assert_array_equal(memory.theta, memory.history['theta_end'][-1])
    assert memory.history['rms_e'].shape == (4, 6)


def test_ilc_memory_is_the_kuc_memory(tmp_path):
    """The ilc controller stores its H in the Kuc memory format, channels named by y."""
    path = str(tmp_path / 'ilc.npz')
    run_batch(SpaceArmExperiment(controller='ilc', n_iterations=2, **SHORT), memory_path=path)
    memory = kuc_memory.load_memory(path)
    assert memory.iteration == 3
    assert memory.joint_names[:3] == ('base_yaw', 'base_pitch', 'base_roll')
    assert memory.H.shape == (201, 6) and np.abs(memory.H).max() > 0


def test_memory_file_damage_and_mismatch_are_refused(tmp_path):
    """A corrupt file, a foreign system or another experiment is refused with the reason."""
    exp = SpaceArmExperiment(controller='adaptive', n_iterations=1, **SHORT)
    setup = make_setup(exp)
    memory = adaptive_memory.AdaptiveMemory.empty(setup.reference, setup.model,
                                                  setup.theta_nominal)
    path = tmp_path / 'm.npz'
    adaptive_memory.save_memory(memory, str(path))
    loaded = adaptive_memory.load_memory(str(path))
    np.testing.assert_array_equal(loaded.theta, memory.theta)
    assert loaded.channel_names == ('base_yaw', 'base_pitch', 'base_roll', 'arm_joint1',
                                    'arm_joint2', 'arm_joint3')
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    bad = tmp_path / 'bad.npz'
    bad.write_bytes(bytes(blob))
    with pytest.raises(MemoryFileError):
        adaptive_memory.load_memory(str(bad))
    kuc_path = tmp_path / 'kuc.npz'
    kuc_memory.save_memory(kuc_memory.LearningMemory.empty(setup.reference, ['a'] * 6),
                           str(kuc_path))
    with pytest.raises(MemoryFileError):
        adaptive_memory.load_memory(str(kuc_path))
    other = make_setup(SpaceArmExperiment(controller='adaptive', n_iterations=1,
                                          **dict(SHORT, t_f=2.0)))
    with pytest.raises(MemoryFileError, match='trajectory fingerprint'):
        loaded.check_compatible(other.reference, other.model)
    measured = make_setup(SpaceArmExperiment(controller='adaptive', formulation='measured_base',
                                             n_iterations=1, **SHORT))
    with pytest.raises(MemoryFileError, match='formulation reduced'):
        loaded.check_compatible(measured.reference, measured.model)


def test_core_modules_import_without_ros():
    """Every module of spacearm/core (found by walking the package) imports no ROS package."""
    import ilc_ros.systems.spacearm.core as core
    modules = [core.__name__] + [f'{core.__name__}.{m.name}' for m in
                                 pkgutil.iter_modules(core.__path__)]
    assert len(modules) >= 10
    probe = ('import importlib, json, sys\n'
             'for m in sys.argv[1].split(","): importlib.import_module(m)\n'
             'ros = ("rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "nav_msgs", '
             '"geometry_msgs", "builtin_interfaces", "rosidl_runtime_py")\n'
             'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ros)))\n')
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, '-c', probe, ','.join(modules)], env=env,
                         capture_output=True, text=True, timeout=120, cwd=str(ROOT))
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
