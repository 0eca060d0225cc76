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
