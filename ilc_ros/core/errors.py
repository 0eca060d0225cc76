"""Exceptions raised by the ROS-free core.

Every error subclasses :class:`IlcError`, and the ones about bad values also subclass the matching
builtin, so callers may catch either.
"""


class IlcError(Exception):
    """Root of every error raised by ilc_ros."""


class IlcDimensionError(IlcError, ValueError):
    """An array has the wrong shape or length."""


class IlcValueError(IlcError, ValueError):
    """A value is out of range, non-finite, or otherwise invalid."""


class IlcConfigError(IlcError, ValueError):
    """A parameter (or a combination of parameters) is invalid."""


class RobotModelError(IlcConfigError):
    """A URDF or a robot-model request is invalid (one line naming the file, link or joint)."""


class MemoryFileError(IlcError):
    """A learning-memory file is missing, corrupt, or belongs to another experiment."""


class BagError(IlcError):
    """A bag is missing, truncated, or not a ROS 2 MCAP bag."""


class TrajectoryError(IlcConfigError):
    """A desired trajectory (a file, a bag, a name or its sampling) is unusable."""


class TrajectoryLimitError(TrajectoryError):
    """A sampled trajectory leaves a joint's position, velocity or effort limit.

    Attributes
    ----------
    joint : str
        The joint's name.
    kind : str
        ``'position'``, ``'velocity'`` or ``'effort'``.
    time : float
        The first sample time (s) at which the limit is exceeded.
    value, limit : float
        The value there and the limit it exceeds (SI units of the joint).
    """

    def __init__(self, message, joint=None, kind=None, time=None, value=None, limit=None):
        super().__init__(message)
        self.joint, self.kind, self.time = joint, kind, time
        self.value, self.limit = value, limit
