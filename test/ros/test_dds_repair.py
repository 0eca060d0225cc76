"""A message lost once is repaired in a fraction of a second, not at 3 s (issue 17).

A reliable Fast DDS reader asks for what it missed only when the writer's heartbeat tells it
what was sent, every 3 s by default. In lockstep nothing else follows a lost message (the other
side waits for it), so one drop stalled the loop past the plant's 2 s ``command_timeout``: CI
saw ``test_experiment_under_a_flood_from_another_process`` lose a trial ("no command for sample
0 (t = 6.005 s) within 2.0 s"). The shipped profiles (``config/fastdds.xml``, and
``config/fastdds_large_messages.xml`` for the plants) set the writers' heartbeat to 100 ms, and
every node executable applies one (:func:`ilc_ros.ros.node.apply_dds_profile`).

Measured with two processes: the reader's process is stopped while 1000 messages are published
(its receive queue holds 512; the rest are dropped), then let go. The control is the same
profile without the heartbeat: the reader holds the first 512, then stalls until the 3 s
heartbeat (2.6-5.8 s here); if it does not stall, nothing was lost and the test skips. With the
shipped profile the repair overlaps the reader's catching up: all there 0.17-0.34 s after it
went on, with no stall.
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
NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def heartbeat_s(path):
    """Return the default writer profile's heartbeat period in the profile at ``path`` (s)."""
    writers = [w for w in ET.parse(path).getroot().iterfind('p:data_writer', NS)
               if w.get('is_default_profile') == 'true']
    assert len(writers) == 1, path
    period = writers[0].find('p:times/p:heartbeatPeriod', NS)
    return int(period.findtext('p:sec', namespaces=NS)) \
        + int(period.findtext('p:nanosec', namespaces=NS)) * 1e-9


def without_heartbeat(path, out):
    """Write the profile at ``path`` without its writers' heartbeat to ``out``; return ``out``.

    The control: the same transports and segment, Fast DDS's default 3 s heartbeat. 'none'
    (Fast DDS's defaults, ``ILC_ROS_DDS_PROFILE=none``) if nothing else is left: Fast DDS
    refuses an empty profiles file.
    """
    ET.register_namespace('', NS['p'])
    tree = ET.parse(path)
    root = tree.getroot()
    for writer in root.findall('p:data_writer', NS):
        root.remove(writer)
    if not len(root):
        return 'none'
    tree.write(out, encoding='UTF-8', xml_declaration=True)
    return str(out)


def repair(domain_id, profile, large=False):
    """Lose messages and let them be repaired: ``(seconds until all held, stall, held before)``.

    ``profile``: None for the one the node executables apply (``large``: a plant's), 'none'
    for Fast DDS's defaults, or a profile file's path (as a user's choice, kept). The seconds
    are None if the reader never held all N (15 s).
    """
    env = {k: v for k, v in os.environ.items()
           if k not in (dds.ENV, dds.ENV_FASTDDS, dds.ENV_OFF)}
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp', DDS_REPAIR_LARGE='1' if large else '0',
               PYTHONPATH=str(ROOT) + os.pathsep + env.get('PYTHONPATH', ''))
    if profile == 'none':
        env[dds.ENV_OFF] = 'none'
    elif profile is not None:
        env[dds.ENV] = profile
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
    # The reader's last line: complete T stall G after K | incomplete K' stall G after K
    # (Fast DDS may print its own log lines before it).
    words = [line for line in out.splitlines() if line.startswith(('complete', 'incomplete'))]
    assert words, out + err
    words = words[-1].split()
    stall, before = float(words[3]), int(words[5])
    took = float(words[1]) - continued if words[0] == 'complete' else None
    return took, stall, before


def test_every_shipped_profile_sets_a_short_heartbeat():
    for large in (False, True):
        period = heartbeat_s(dds.profile_path(large))
        assert 0 < period <= 0.2      # well inside the 1 s resend and the 2 s command_timeout


@pytest.mark.slow
@pytest.mark.parametrize('large', [False, True], ids=['base', 'large'])
def test_a_lost_message_is_repaired_in_a_fraction_of_a_second(large, domain_id, tmp_path):
    control = without_heartbeat(dds.profile_path(large), tmp_path / 'control.xml')
    took, stall, before = repair(domain_id, control)
    if stall < 1.0:
        pytest.skip(f'nothing was lost without the heartbeat (longest stall {stall:.3f} s; all '
                    f'there after {took} s): the repair cannot be shown on this machine')
    assert before < N                  # the stall: what followed the lost messages waited
    fixed = repair(domain_id, None, large)
    assert fixed[0] is not None and fixed[0] < 1.5, (fixed, (took, stall, before))
    assert fixed[1] < 0.5, fixed       # no stall of a heartbeat period's order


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


@pytest.fixture
def environment_kept():
    """Fail a test that leaves a Fast DDS profile variable changed in this process."""
    names = (dds.ENV, dds.ENV_FASTDDS, dds.ENV_OFF, 'RMW_IMPLEMENTATION')
    before = {name: os.environ.get(name) for name in names}
    yield
    assert {name: os.environ.get(name) for name in names} == before


@pytest.mark.parametrize('executable,entry,large', node_executables(),
                         ids=[e for e, _, _ in node_executables()])
def test_every_node_executable_applies_its_profile_before_rclpy(environment_kept, executable,
                                                                entry, large, monkeypatch):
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
    assert os.environ[dds.ENV_FASTDDS] == seen[0]      # Fast DDS 3's name too
    assert (seen[0].endswith(dds.PROFILE) if large else seen[0].endswith(dds.BASE_PROFILE))


def test_a_profile_or_rmw_the_user_chose_is_kept():
    class Plant:
        LARGE_MESSAGES = True
    for chosen in ({dds.ENV: '/my/profile.xml'}, {dds.ENV: ''},
                   {dds.ENV_FASTDDS: '/my/profile.xml'},
                   {dds.ENV: dds.profile_path(True), dds.ENV_FASTDDS: '/my/profile.xml'},
                   {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, {dds.ENV_OFF: 'none'},
                   {dds.ENV_OFF: 'OFF'}):
        for cls in (Plant, object):
            env = dict(chosen)
            assert apply_dds_profile(cls, env) is None and env == chosen
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert apply_dds_profile(Plant, env) == dds.profile_path(True) == env[dds.ENV] \
        == env[dds.ENV_FASTDDS]


def test_a_shipped_profile_in_the_environment_is_chosen_again():
    """Inherited from a process of ours (a controller's environment): a plant gets its own."""
    class Plant:
        LARGE_MESSAGES = True
    base, large = dds.profile_path(False), dds.profile_path(True)
    env = {dds.ENV: base, dds.ENV_FASTDDS: base}
    assert apply_dds_profile(Plant, env) == large
    assert env == {dds.ENV: large, dds.ENV_FASTDDS: large}
    env = {dds.ENV: os.path.join(os.path.dirname(large), '..', 'config',
                                 os.path.basename(large))}       # another spelling of it
    assert apply_dds_profile(object, env) == base and env[dds.ENV] == base
