"""A message lost once is repaired within about a tenth of a second, not at 3 s (issue 17).

A reliable Fast DDS reader asks for what it missed only when the writer's heartbeat tells it
what was sent, every 3 s by default. In lockstep nothing else follows a lost message (the other
side waits for it), so one drop stalled the loop past the plant's 2 s ``command_timeout``: CI
saw ``test_experiment_under_a_flood_from_another_process`` lose a trial ("no command for sample
0 (t = 6.005 s) within 2.0 s"). The shipped profiles (``config/fastdds.xml``, and
``config/fastdds_large_messages.xml`` for the plants) set the writers' heartbeat to 100 ms, and
every node executable applies one (:func:`ilc_ros.ros.node.apply_dds_profile`).

Measured here with two processes: the reader's process is stopped while 1000 messages are
published (more than its receive queue holds, so some are dropped), then let go; the time
until it holds all of them is the repair. Fast DDS's defaults are run first as the control:
if nothing was lost the test says so and skips, since nothing then shows the repair.
"""

import importlib
import os
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from ilc_ros.ros import dds
from ilc_ros.ros.node import apply_dds_profile

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
PEER = HERE.parent / 'dds_repair_peer.py'
N = 1000
ENV_AT_IMPORT = os.environ.get(dds.ENV)
NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def heartbeat_s(path):
    """Return the default writer profile's heartbeat period in the profile at ``path`` (s)."""
    writers = [w for w in ET.parse(path).getroot().iterfind('p:data_writer', NS)
               if w.get('is_default_profile') == 'true']
    assert len(writers) == 1, path
    period = writers[0].find('p:times/p:heartbeatPeriod', NS)
    return int(period.findtext('p:sec', namespaces=NS)) \
        + int(period.findtext('p:nanosec', namespaces=NS)) * 1e-9


def repair_time(domain_id, profile):
    """Return the seconds from the reader's SIGCONT until it held all N messages (None: never)."""
    env = {k: v for k, v in os.environ.items() if k not in (dds.ENV, dds.ENV_FASTDDS)}
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(ROOT) + os.pathsep + env.get('PYTHONPATH', ''))
    env.pop(dds.ENV_OFF, None)
    if profile == 'none':
        env[dds.ENV_OFF] = 'none'
    env['DDS_REPAIR_LARGE'] = '1' if profile == 'large' else '0'
    reader = subprocess.Popen([sys.executable, str(PEER), 'read', str(N), '15'], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        writer = subprocess.run([sys.executable, str(PEER), 'write', str(N), str(reader.pid)],
                                env=env, capture_output=True, text=True, timeout=60)
        out, err = reader.communicate(timeout=30)
    finally:
        if reader.poll() is None:
            reader.kill()
            reader.wait(timeout=10)
    assert writer.returncode == 0 and reader.returncode == 0, writer.stderr + err
    continued = float(writer.stdout.split('continued')[1])
    if not out.startswith('complete'):
        return None
    return float(out.split()[1]) - continued


def test_every_shipped_profile_sets_a_short_heartbeat():
    for large in (False, True):
        period = heartbeat_s(dds.profile_path(large))
        assert 0 < period <= 0.2      # well inside the 1 s resend and the 2 s command_timeout


@pytest.mark.slow
def test_a_lost_message_is_repaired_in_a_fraction_of_a_second(domain_id):
    control = repair_time(domain_id, 'none')
    if control is not None and control < 1.0:
        pytest.skip(f'nothing was lost with Fast DDS defaults ({control:.2f} s to receive all): '
                    'the repair cannot be shown on this machine')
    # The control: without the profile the loss costs at least one 3 s heartbeat.
    assert control is None or control > 2.5
    for profile in ('base', 'large'):
        took = repair_time(domain_id, profile)
        assert took is not None and took < 1.5, (profile, took, control)


def node_executables():
    """Return ``[(executable, 'module:function', large expected)]`` of every node executable."""
    from ilc_ros.systems import all_systems
    out = [('trial_recorder', 'ilc_ros.ros.recorder:main', False)]
    for system in all_systems(check=False):
        for spec in system.nodes:
            # What publishes large messages: every trial plant (the per-trial reference; the
            # scenes' images) and the camera route's nodes.
            out.append((spec.executable, spec.entry,
                        spec.role == 'plant' or system.name == 'jiang2002'))
    return out


@pytest.mark.parametrize('executable,entry,large', node_executables(),
                         ids=[e for e, _, _ in node_executables()])
def test_every_node_executable_applies_its_profile_before_rclpy(executable, entry, large,
                                                                monkeypatch):
    from rclpy.impl.implementation_singleton import rclpy_implementation as impl
    import ilc_ros.ros.node as node
    for name in (dds.ENV, dds.ENV_FASTDDS, dds.ENV_OFF, 'RMW_IMPLEMENTATION'):
        # set, then deleted: monkeypatch records the variable, so the profile that run() puts
        # into this process's environment is removed after the test (the later tests' node
        # processes inherit the environment and must choose their own profile)
        monkeypatch.setenv(name, 'x')
        monkeypatch.delenv(name)
    seen = []

    def init(**kwargs):              # what rclpy.init would start with; then stop the start
        seen.append(os.environ.get(dds.ENV))
        raise impl.RCLError('stopped by the test')

    monkeypatch.setattr(node.rclpy, 'ok', lambda: False)
    monkeypatch.setattr(node.rclpy, 'init', init)
    module, _, func = entry.partition(':')
    assert getattr(importlib.import_module(module), func)([]) == 1
    assert seen == [dds.profile_path(large)] and os.path.isfile(seen[0])
    assert (seen[0].endswith(dds.PROFILE) if large else seen[0].endswith(dds.BASE_PROFILE))


def test_the_environment_is_clean_after_the_node_executables_ran():
    assert dds.ENV not in os.environ or os.environ[dds.ENV] == ENV_AT_IMPORT


def test_a_profile_or_rmw_the_user_chose_is_kept():
    class Plant:
        LARGE_MESSAGES = True
    for chosen in ({dds.ENV: '/my/profile.xml'}, {dds.ENV: ''},
                   {dds.ENV_FASTDDS: '/my/profile.xml'},
                   {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, {dds.ENV_OFF: 'none'},
                   {dds.ENV_OFF: 'OFF'}):
        for cls in (Plant, object):
            env = dict(chosen)
            assert apply_dds_profile(cls, env) is None and env == chosen
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert apply_dds_profile(Plant, env) == dds.profile_path(True) == env[dds.ENV]
