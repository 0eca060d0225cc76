"""The ROS-free core of running on a robot that knows nothing of trials (ros2_control, JTC).

- :mod:`~ilc_ros.core.external.resample`: joint states onto the trial grid by their stamps
  (:class:`GridSampler`), joint names matched (:class:`JointOrder`);
- :mod:`~ilc_ros.core.external.homing`: the move to the trajectory's start and its settle test
  (:class:`Homing`);
- :mod:`~ilc_ros.core.external.hold`: the safe behaviours after the last trial or on a fault
  (:class:`HoldPosition`, :class:`ZeroEffort`) and the stale-input watchdog
  (:class:`StaleInput`);
- :mod:`~ilc_ros.core.external.reference_ilc`: learning the commanded reference of a
  position-controlled robot (:class:`ReferenceIlc`, :func:`subsample`);
- :mod:`~ilc_ros.core.external.jtc`: joint_trajectory_controller's interpolation and a PD +
  gravity position drive, for a plant that emulates it (:class:`JtcEmulator`).

An *arm* here is anything shaped like ``ilc_ros.core.models.robot.ArmModel`` (see
:mod:`~ilc_ros.core.external._arm`).
"""

from ilc_ros.core.external._arm import ArmDynamics, sized_pd
from ilc_ros.core.external.hold import (HOLD_BEHAVIOURS, HoldPosition, make_hold, StaleInput,
                                        ZeroEffort)
from ilc_ros.core.external.homing import Homing, HOMING_STATES, move_duration, quintic
from ilc_ros.core.external.jtc import interpolate_between_points, JtcEmulator
from ilc_ros.core.external.reference_ilc import ReferenceIlc, subsample
from ilc_ros.core.external.resample import GridPoint, GridSampler, JointOrder, Measurement

__all__ = [
    'ArmDynamics', 'GridPoint', 'GridSampler', 'HOLD_BEHAVIOURS', 'HOMING_STATES',
    'HoldPosition', 'Homing', 'JointOrder', 'JtcEmulator', 'Measurement', 'ReferenceIlc',
    'StaleInput', 'ZeroEffort', 'interpolate_between_points', 'make_hold', 'move_duration',
    'quintic', 'sized_pd', 'subsample',
]
