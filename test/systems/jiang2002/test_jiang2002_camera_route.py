"""The camera route over DDS: rendered images -> jiang2002_features -> the controller, processes.

A 921 KB image does not fit Fast DDS's default shared-memory segment; the jiang2002 executables
apply the shipped profile themselves (ilc_ros/ros/dds.py), so the run below sets no profile.
"""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy

from ilc_ros.ros import conversions as conv
from ilc_ros.ros import dds
from ilc_ros.ros import qos

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..', '..'))
CONFIG = os.path.join(ROOT, 'config', 'jiang2002.yaml')
IMAGE_BYTES = 640 * 480 * 3


def test_shipped_profile_is_applied_unless_the_user_chose_one():
    env = {}
    path = dds.use_shipped_profile(env, large_messages=True)
    assert path is not None and env == {dds.ENV: path, dds.ENV_FASTDDS: path} \
        and os.path.isfile(path)
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    shm = [t for t in ET.parse(path).getroot().iterfind('.//p:transport_descriptor', ns)
           if t.findtext('p:type', namespaces=ns) == 'SHM']
    # The segment holds several whole frames (each sent as fragments of at most 64 KB).
    assert len(shm) == 1 and int(shm[0].findtext('p:segment_size', namespaces=ns)) \
        >= 8 * IMAGE_BYTES
    for chosen in ({dds.ENV: '/my/profile.xml'}, {dds.ENV: ''},
                   {dds.ENV_FASTDDS: '/my/profile.xml'},
                   {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}):
        env = dict(chosen)
        assert dds.use_shipped_profile(env, large_messages=True) is None and env == chosen


def test_rendered_images_through_the_extractor_hold_every_trial(ros):
    """4 trials of rendered 640x480 images through jiang2002_features, all complete."""
    env = {k: v for k, v in os.environ.items() if k not in (dds.ENV, dds.ENV_FASTDDS)}
    env.update(ROS_DOMAIN_ID=str(ros.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=ROOT + os.pathsep + env.get('PYTHONPATH', ''))
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    n_trials = 4
    verdicts, runs = [], []

    def on_status(msg):
        for s in msg.status:
            values = conv.parse_values(s)
            if s.name.endswith('/trial'):
                verdicts.append((values['trial'], s.message))
            elif s.name.endswith('/run'):
                runs.append((s.message, values))

    node = ros.add(rclpy.create_node('route_watch', context=ros.context))
    node.create_subscription(DiagnosticArray, '/ilc/trial_status', on_status,
                             qos.PER_TRIAL_READER)
    # 101 samples a trial (about 10 ms each). A lost fragment waits for the writer's next
    # heartbeat (0-3 s): with a 1 s command timeout most such waits abort the trial.
    # The plant stays up after its last trial: a lockstep run can end before this watcher has
    # discovered it, and the run's verdict (with its counts) is latched for late joiners.
    plant = ['-p', f'n_trials:={n_trials}', '-p', 'exit_when_done:=false', '-p', 't_f:=2.0',
             '-p', 'command_timeout:=1.0',
             '-p', 'publish_image:=true', '-p', 'publish_features:=false']
    procs = []
    try:
        for module, extra in (('controller', []), ('features', []), ('plant', plant)):
            procs.append(subprocess.Popen(
                [sys.executable, '-m', f'ilc_ros.systems.jiang2002.nodes.{module}',
                 '--ros-args', '--params-file', CONFIG, *extra],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        ros.spin_until(lambda: runs or any(p.poll() is not None for p in procs), timeout=60)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        errors = []
        for p in procs:
            try:
                errors.append(p.communicate(timeout=10)[1].decode(errors='replace'))
            except subprocess.TimeoutExpired:
                p.kill()
                errors.append(p.communicate()[1].decode(errors='replace'))
    assert runs, (verdicts, errors)
    message, values = runs[-1]
    assert message == 'done' and values['trials'] == n_trials, (runs, errors)
    assert values['complete'] == n_trials and values['aborted'] == 0, (runs, verdicts, errors)
    # The watcher may join late (latched: it then gets the latest verdict only).
    assert verdicts and verdicts[-1][0] == n_trials, (verdicts, errors)
    assert all(m == 'complete' for _, m in verdicts), (verdicts, errors)


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))
