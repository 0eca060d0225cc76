"""The layering: every module outside the ROS glue imports no ROS client or message package."""

import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Modules that may import rclpy: the ROS glue, the command-line tools and each system's nodes.
ROS_ALLOWED = ('ilc_ros.ros', 'ilc_ros.cli', 'ilc_ros.systems.*.nodes')


def _may_use_ros(module):
    parts = module.split('.')
    for pattern in ROS_ALLOWED:
        want = pattern.split('.')
        if len(parts) >= len(want) and all(w in ('*', p) for w, p in zip(want, parts)):
            return True
    return False


def walk_modules():
    """Every module of the package, found by walking its folders (no hand-kept list)."""
    out = []
    for path in sorted((ROOT / 'ilc_ros').rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out.append('.'.join(parts))
    return out


MODULES = [m for m in walk_modules() if not _may_use_ros(m)]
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


def test_the_walk_finds_every_system_core():
    """The walk sees each registered system's core, params and analysis as ROS-free."""
    from ilc_ros.systems import names
    for name in names():
        assert f'ilc_ros.systems.{name}.params' in MODULES
        assert f'ilc_ros.systems.{name}.analysis' in MODULES
        assert any(m.startswith(f'ilc_ros.systems.{name}.core') for m in MODULES), name
        assert f'ilc_ros.systems.{name}.nodes.plant' not in MODULES
    assert 'ilc_ros.core.models.puma560' in MODULES and 'ilc_ros.bag.writer' in MODULES


def test_ros_free_modules_import_without_rclpy():
    """Every module outside ros/, cli/ and the systems' nodes/ imports no ROS package at all."""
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
    result = _probe(['ilc_ros.ros.node'])
    assert result['rclpy'] is True and 'rclpy' in result['attempts']
