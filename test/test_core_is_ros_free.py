"""The ROS-free modules import without rclpy (or any ROS client or message package)."""

import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = ('ilc_ros', 'ilc_ros.core', 'ilc_ros.core.errors', 'ilc_ros.core.puma560',
           'ilc_ros.core.trajectory', 'ilc_ros.core.plant', 'ilc_ros.core.laws',
           'ilc_ros.core.metrics', 'ilc_ros.core.memory', 'ilc_ros.core.batch',
           'ilc_ros.core.convergence', 'ilc_ros.recording', 'ilc_ros.params',
           'ilc_ros.core.camera', 'ilc_ros.core.tool_plant', 'ilc_ros.core.visual_ilc',
           'ilc_ros.core.visual_batch', 'ilc_ros.core.render', 'ilc_ros.core.features',
           'ilc_ros.core.visual_memory', 'ilc_ros.core.robot_carrier')
# Top-level packages that only a ROS client (or its generated messages) would bring in.
ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'rosidl_parser', 'rpyutils',
                'builtin_interfaces', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs',
                'trajectory_msgs', 'std_srvs')

PROBE = textwrap.dedent("""
    import importlib
    import json
    import sys

    ROS = set(sys.argv[2].split(','))
    attempts = []

    class Spy:
        # Records every attempt to import a ROS package, even one caught by try/except.
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in ROS:
                attempts.append(name)
            return None

    sys.meta_path.insert(0, Spy())
    for module in sys.argv[1].split(','):
        importlib.import_module(module)
    loaded = sorted(m for m in sys.modules if m.split('.')[0] in ROS)
    print(json.dumps({'attempts': attempts, 'loaded': loaded,
                      'rclpy': 'rclpy' in sys.modules}))
""")


def _probe(modules):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    out = subprocess.run([sys.executable, '-c', PROBE, ','.join(modules), ','.join(ROS_PACKAGES)],
                         env=env, cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_core_recording_params_import_without_rclpy():
    """Importing the core, recording and params never imports (nor tries to import) rclpy."""
    result = _probe(MODULES)
    assert result['rclpy'] is False
    assert result['loaded'] == [], result
    assert result['attempts'] == [], result


def test_probe_detects_rclpy():
    """Self-check: the probe does see a module that imports rclpy (skipped without ROS)."""
    try:
        import rclpy  # noqa: F401
    except ImportError:
        pytest.skip('rclpy is not installed')
    result = _probe(('ilc_ros.nodes.common',))
    assert result['rclpy'] is True and 'rclpy' in result['attempts']
