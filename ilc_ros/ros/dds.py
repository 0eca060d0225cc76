"""The shipped Fast DDS profiles, applied by the package's node executables themselves.

Two things in Fast DDS's defaults cost a trial on this package's graphs:

* **A lost message is repaired only at its writer's next heartbeat, 3 s by default.** A reliable
  reader asks for a gap only when a heartbeat tells it what it missed; in lockstep nothing else
  follows a lost sample, command, reference or verdict (the other side waits for it), so a
  message dropped once (a receiving port's queue full while its process was not scheduled,
  a UDP buffer overrun) stalled the loop for 3 s and the plant's 2 s ``command_timeout``
  aborted the trial (the flood test in CI: a trial's first sample unanswered for 2 s). Every
  profile shipped here sets the writers' heartbeat period to 100 ms: the repair overlaps the
  reader's catching up (``test/ros/test_dds_repair.py``: 1000 messages, 512 of them held by
  the stopped reader's queue and the rest lost, all there 0.17-0.34 s after it went on,
  against 2.6-5.8 s with Fast DDS's 3 s heartbeat). A heartbeat is sent
  only while a reader has not acknowledged a message, so an idle or acknowledged writer sends
  none (``config/fastdds.xml``).
* **A message larger than the default shared-memory segment (512 KB)** is not only lost in part
  itself: its fragments (at most 64 KB each), copied into the writer participant's segment,
  recover the oldest buffers the readers have not started on, so the small messages its node
  sent just before it are lost too. Who sends such messages (``LARGE_MESSAGES`` on the node
  class):

  * the camera route (jiang2002): a 640x480 bgr8 image is 921 KB, a lockstep plant timed out
    (its features and controller nodes keep the profile they were measured with, though they
    publish small messages);
  * kuc1991 at 1 kHz: the trial's reference (``ilc/reference``, 6001 points) is 672 KB; the
    plant publishes it right after the previous trial's verdict (``ilc/trial_status``), which
    the controller needs before it answers the new trial's first sample. Losing the verdict
    cost a realtime trial 3 s without commands (issue 17: about 1.07 s of stale ticks once the
    plant's ``command_timeout`` started the trial without them);
  * so every trial plant (a reference of many joints or samples; tseng1991's scene images).

  Their profile (``config/fastdds_large_messages.xml``) adds an 8 MB segment; each process
  touches its segment whole, so only the nodes that need it get it (a container's /dev/shm is
  often 64 MB).

:func:`ilc_ros.ros.node.run` calls :func:`use_shipped_profile` before rclpy creates the
participant: unless the user chose a profile (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
``FASTDDS_DEFAULT_PROFILES_FILE`` set, even empty, to a file that is not one of the shipped
ones) or another RMW, it points both variables at the shipped profile
(``ILC_ROS_DDS_PROFILE=none``: no profile, Fast DDS's defaults). It changes this process's
environment only; a camera driver of one's own that publishes the images needs the large
profile (or one like it) as well. Fast DDS 2 also merges a ``DEFAULT_FASTRTPS_PROFILES.xml``
in the working directory (unless ``SKIP_DEFAULT_XML_FILE=1``).
"""

import os
import sys

ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
ENV_FASTDDS = 'FASTDDS_DEFAULT_PROFILES_FILE'     # the name Fast DDS 3 reads
ENV_OFF = 'ILC_ROS_DDS_PROFILE'                   # "none" (or 0, off, false): apply none
PROFILE = 'fastdds_large_messages.xml'            # the segment and the writers' heartbeat
BASE_PROFILE = 'fastdds.xml'                      # the writers' heartbeat only


def profile_path(large_messages=True):
    """Return a shipped profile's path (source tree, then installed share), or None.

    Parameters
    ----------
    large_messages : bool
        The large-message profile (8 MB segment and heartbeat; the default) or the base one
        (heartbeat only).
    """
    name = PROFILE if large_messages else BASE_PROFILE
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.abspath(os.path.join(here, '..', '..'))
    candidates = [os.path.join(root, 'config', name),
                  os.path.join(sys.prefix, 'share', 'ilc_ros', 'config', name)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('ilc_ros'), 'config',
                                       name))
    except (ImportError, LookupError, ValueError):
        pass
    return next((p for p in candidates if os.path.isfile(p)), None)


def _shipped(path):
    """Whether ``path`` names one of the shipped profiles (a process of ours chose it)."""
    try:
        real = os.path.realpath(path)
    except (TypeError, ValueError):
        return False
    return any(p is not None and os.path.realpath(p) == real
               for p in (profile_path(True), profile_path(False)))


def use_shipped_profile(environ=None, large_messages=False):
    """Point Fast DDS at a shipped profile unless the user chose one; return the path or None.

    A variable that names a shipped profile is not the user's choice: it came from a process of
    ours (a benchmark, a shell that sourced an earlier node's environment), and this process
    chooses again (a plant started from a controller's environment still gets the large one).
    Both variables are set: Fast DDS 2 reads ``FASTRTPS_DEFAULT_PROFILES_FILE``, Fast DDS 3
    ``FASTDDS_DEFAULT_PROFILES_FILE``.

    Parameters
    ----------
    environ : dict, optional
        The environment to change (default ``os.environ``; set it before ``rclpy.init``).
    large_messages : bool
        Whether the process sends messages larger than 512 KB (the 8 MB segment's profile).
    """
    environ = os.environ if environ is None else environ
    chosen = [environ[name] for name in (ENV, ENV_FASTDDS) if name in environ]
    if any(not _shipped(value) for value in chosen):
        return None
    if environ.get(ENV_OFF, '').strip().lower() in ('none', '0', 'off', 'false'):
        return None                  # Fast DDS's own defaults (benchmarks compare with them)
    rmw = environ.get('RMW_IMPLEMENTATION', '')
    if rmw and not rmw.startswith('rmw_fastrtps'):
        return None
    path = profile_path(large_messages)
    if path is not None:
        environ[ENV] = path
        environ[ENV_FASTDDS] = path
    else:
        for name in (ENV, ENV_FASTDDS):
            environ.pop(name, None)  # not installed: Fast DDS's defaults, not another's choice
    return path
