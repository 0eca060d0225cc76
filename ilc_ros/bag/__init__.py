"""ROS 2 bags in rosbag2's MCAP layout, written and read without rosbag2 or rclpy.

``definitions`` finds message definitions, ``codec`` encodes and decodes CDR (public APIs of
mcap-ros2-support and rosbags), ``qos`` writes QoS profiles as rosbag2 does, ``writer`` and
``reader`` handle the bag folder (crash-safe writing, truncated-file reading).
"""

from ilc_ros.bag.codec import decode_message, encode_message
from ilc_ros.bag.definitions import message_definition, normalize_msgtype
from ilc_ros.bag.qos import qos_profile
from ilc_ros.bag.reader import BagReader, open_bag
from ilc_ros.bag.writer import BagWriter

__all__ = ['BagReader', 'BagWriter', 'decode_message', 'encode_message', 'message_definition',
           'normalize_msgtype', 'open_bag', 'qos_profile']
