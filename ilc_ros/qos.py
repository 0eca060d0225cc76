"""Named QoS decisions, one place for all of them."""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

# /joint_states, /joint_commands, /clock: every sample matters (the bag must hold all of them),
# so reliable with a deep keep-last history that a briefly slow subscriber cannot overrun.
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

# /ilc/reference: one message per trial; late joiners get the current trial's reference.
REFERENCE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

# /ilc/trial_status, /ilc/metrics: one message per trial, kept for late joiners.
PER_TRIAL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def as_dict(qos):
    """Return the fields of a QoS profile as rosbag2 writes them in ``offered_qos_profiles``."""
    return {
        'history': qos.history.name.lower(),
        'depth': qos.depth,
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
    }


# /camera/image_raw: large frames; reliable so the extractor sees every sample of a lockstep run.
IMAGES = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
