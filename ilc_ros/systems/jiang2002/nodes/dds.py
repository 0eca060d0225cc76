"""The camera route's Fast DDS profile: :mod:`ilc_ros.ros.dds` (shared with kuc1991 at 1 kHz)."""

from ilc_ros.ros.dds import ENV, ENV_FASTDDS, PROFILE, profile_path, use_large_message_profile

__all__ = ['ENV', 'ENV_FASTDDS', 'PROFILE', 'profile_path', 'use_large_message_profile']
