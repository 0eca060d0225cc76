"""The shipped Fast DDS profile for large messages, applied by node executables themselves.

A message larger than Fast DDS's default shared-memory segment (512 KB) is not only lost in
part itself: its fragments (at most 64 KB each), copied into the writer participant's segment,
recover the oldest buffers the readers have not started on, so the small messages its node
sent just before it are lost too, and a reliable writer repairs them only at its next
heartbeat (3 s). ``config/fastdds_large_messages.xml`` says why in full. Who needs it:

* the camera route (jiang2002): a 640x480 bgr8 image is 921 KB, a lockstep plant timed out;
* kuc1991 at 1 kHz: the trial's reference (``ilc/reference``, 6001 points) is 672 KB; the
  plant publishes it right after the previous trial's verdict (``ilc/trial_status``), which
  the controller needs before it answers the new trial's first sample. Losing the verdict
  cost a realtime trial 3 s without commands (issue 17: about 1.07 s of stale ticks once the
  plant's ``command_timeout`` started the trial without them).

Each of these executables calls :func:`use_large_message_profile` before rclpy creates its
participant: unless the user chose a profile (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
``FASTDDS_DEFAULT_PROFILES_FILE`` set, even empty) or another RMW, it points
``FASTRTPS_DEFAULT_PROFILES_FILE`` at the shipped profile (an 8 MB segment). It changes this
process's environment only; a camera driver of one's own that publishes the images needs the
profile (or one like it) as well.
"""

import os
import sys

ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
ENV_FASTDDS = 'FASTDDS_DEFAULT_PROFILES_FILE'     # the name Fast DDS 3 reads
PROFILE = 'fastdds_large_messages.xml'


def profile_path():
    """Return the shipped profile's path (source tree, then installed share), or None."""
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.abspath(os.path.join(here, '..', '..'))
    candidates = [os.path.join(root, 'config', PROFILE),
                  os.path.join(sys.prefix, 'share', 'ilc_ros', 'config', PROFILE)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('ilc_ros'), 'config',
                                       PROFILE))
    except (ImportError, LookupError, ValueError):
        pass
    return next((p for p in candidates if os.path.isfile(p)), None)


def use_large_message_profile(environ=None):
    """Point Fast DDS at the shipped profile unless the user chose one; return the path or None.

    Parameters
    ----------
    environ : dict, optional
        The environment to change (default ``os.environ``; set it before ``rclpy.init``).
    """
    environ = os.environ if environ is None else environ
    if ENV in environ or ENV_FASTDDS in environ:
        return None
    rmw = environ.get('RMW_IMPLEMENTATION', '')
    if rmw and not rmw.startswith('rmw_fastrtps'):
        return None
    path = profile_path()
    if path is not None:
        environ[ENV] = path
    return path
