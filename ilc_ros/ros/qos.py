"""Named QoS decisions, one place for all of them.

A system's topics name their profile (:class:`~ilc_ros.systems.base.TopicSpec` ``qos``); the
publisher uses :func:`publisher`, every subscriber (nodes, the recorder) :func:`subscriber`.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)


def _profile(depth, durability=DurabilityPolicy.VOLATILE):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


# joint_states, joint_commands, /clock, features, twists: every sample matters (the bag must
# hold all of them), so reliable with a deep keep-last history that a briefly slow subscriber
# cannot overrun.
STREAM = _profile(10000)

# ilc/reference: one message per trial; late joiners get the current trial's reference. The
# subscribers keep a deep queue: with depth 1, a burst from another publisher on the topic would
# overwrite the plant's reference before the callback takes it.
REFERENCE = _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)
REFERENCE_READER = _profile(100, DurabilityPolicy.TRANSIENT_LOCAL)

# ilc/trial_status, ilc/metrics, ilc/metrics_values: one message per trial. The publisher keeps
# only the latest for late joiners (``ros2 topic echo --once`` prints the newest); subscribers
# keep a deep queue so a burst of statuses is never dropped.
PER_TRIAL = _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)
PER_TRIAL_READER = _profile(100, DurabilityPolicy.TRANSIENT_LOCAL)

# camera_info and other set-once topics (subscribers: a deeper queue, as for the reference).
LATCHED = _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_READER = _profile(10, DurabilityPolicy.TRANSIENT_LOCAL)

# camera/image_raw: large frames; reliable so the extractor sees every sample of a lockstep run.
IMAGES = _profile(10)

PROFILES = {'stream': STREAM, 'reference': REFERENCE, 'per_trial': PER_TRIAL,
            'latched': LATCHED, 'images': IMAGES}
_READERS = {'per_trial': PER_TRIAL_READER, 'reference': REFERENCE_READER,
            'latched': LATCHED_READER}


def publisher(name):
    """Return the publisher profile named ``name`` (a key of :data:`PROFILES`)."""
    return PROFILES[name]


def subscriber(name):
    """Return the subscriber profile matching the publisher profile named ``name``."""
    return _READERS.get(name, PROFILES[name])


def as_dict(profile):
    """Return the fields of a QoS profile as rosbag2 writes them in ``offered_qos_profiles``."""
    return {
        'history': profile.history.name.lower(),
        'depth': profile.depth,
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
    }
