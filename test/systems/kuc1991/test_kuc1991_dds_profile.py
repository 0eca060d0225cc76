"""The large-message Fast DDS profile holds kuc1991's 1 kHz reference (issue 17).

At 1 kHz a trial's reference (``ilc/reference``, 6001 points) is larger than Fast DDS's
default shared-memory segment (512 KB). The plant publishes it right after the previous trial's
verdict (``ilc/trial_status``); its fragments recovered the verdict's buffer before the
controller had taken it, the verdict came again only at the writer's next heartbeat (3 s), and
the controller, which needs it before it answers the next trial's first sample, left about
1.07 s of a realtime trial without commands (``bench/bench_realtime.py``). Every trial plant's
executable applies the profile (``test/ros/test_dds_repair.py`` checks which profile each node
executable applies, before rclpy starts).
"""

import xml.etree.ElementTree as ET

from rclpy.serialization import serialize_message

from ilc_ros.ros import conversions as conv
from ilc_ros.ros import dds
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference

DEFAULT_SEGMENT = 512 * 1024       # Fast DDS's default shared-memory segment (bytes)


def reference_bytes(dt, t_f=6.0):
    """Return the CDR size of the plant's reference message at sample time ``dt``."""
    names = ['joint1', 'joint2', 'joint3']
    msg = conv.reference_msg(0, names, sample_reference('kuc1991', t_f, dt))
    return len(serialize_message(msg))


def segment_size(path):
    """Return the SHM transport's segment size in the profile at ``path`` (bytes)."""
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    shm = [t for t in ET.parse(path).getroot().iterfind('.//p:transport_descriptor', ns)
           if t.findtext('p:type', namespaces=ns) == 'SHM']
    assert len(shm) == 1
    return int(shm[0].findtext('p:segment_size', namespaces=ns))


def test_the_profile_holds_a_1khz_reference_and_the_default_segment_does_not():
    size = reference_bytes(0.001)
    assert size > DEFAULT_SEGMENT                  # why the verdict before it was lost
    assert segment_size(dds.profile_path()) >= 4 * size
    assert reference_bytes(0.005) < DEFAULT_SEGMENT / 2    # the shipped kuc1991.yaml's dt
