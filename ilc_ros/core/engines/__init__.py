"""Physics engines for an :class:`~ilc_ros.core.models.robot.ArmModel`: Pinocchio or MuJoCo.

``make_plant(arm, engine, dt, substeps)`` returns a :class:`Plant`: the arm plant node and the
batch runs drive either engine through the same five members. Both clip a command to the effort
limits with the same operations (``applied`` is bit for bit the same), hold it over the sample
``dt`` and integrate with ``substeps`` classical RK4 steps, damping inside every stage; with
friction off they agree to about 1e-12 rad over a trial (test/core/test_engines.py). They differ
in the Coulomb friction model (``ilc_ros.core.engines.pinocchio``: a smooth ``tanh`` torque;
MuJoCo: its constraint ``frictionloss``).

Importing this package imports neither engine: each loads on first use.
"""

from typing import Protocol, runtime_checkable

from ilc_ros.core.engines._common import (LimitViolation, TorqueCommandError,
                                          TorqueShapeError)
from ilc_ros.core.errors import IlcConfigError

ENGINES = ('pinocchio', 'mujoco')

__all__ = ['ENGINES', 'LimitViolation', 'Plant', 'TorqueCommandError', 'TorqueShapeError',
           'make_plant', 'min_substeps', 'mujoco_model']


@runtime_checkable
class Plant(Protocol):
    """What an engine's plant offers (the Pinocchio and the MuJoCo plant both do).

    Attributes: ``dt`` (s), ``substeps``, ``joint_names``, ``torque_limits`` (n,), and the state
    ``q``, ``dq`` (n,) after the last step (rad, rad/s), ``t`` (s since the reset).
    """

    dt: float
    substeps: int

    def reset(self, q0, dq0):
        """Put the arm at ``(q0, dq0)`` and the clock at 0."""

    def step(self, tau_cmd):
        """Hold the clipped command over one sample; returns ``(applied, saturated)``."""

    def limit_violation(self):
        """Return the first joint outside its position or velocity limit (LimitViolation)."""

    def set_payload(self, mass, frame=None):
        """Attach a point mass (kg) at ``frame`` (None: the last link's origin); 0 removes it."""


def make_plant(arm, engine='pinocchio', dt=None, substeps=1, **options):
    """Build the plant of ``arm`` on ``engine``.

    Parameters
    ----------
    arm : ilc_ros.core.models.robot.ArmModel
        The arm.
    engine : str
        ``'pinocchio'`` or ``'mujoco'``.
    dt : float
        Sample period (s); required.
    substeps : int
        RK4 steps per sample.
    **options
        Engine options: ``friction_velocity`` (rad/s) for ``'pinocchio'``.

    Returns
    -------
    Plant
    """
    if engine == 'pinocchio':
        from ilc_ros.core.engines.pinocchio import PinocchioPlant
        return PinocchioPlant(arm, dt, substeps, **options)
    if engine == 'mujoco':
        if options:
            raise IlcConfigError(f'the mujoco engine takes no options; got {sorted(options)}')
        from ilc_ros.core.engines.mujoco import MujocoPlant
        return MujocoPlant(arm, dt, substeps)
    raise IlcConfigError(f'unknown engine {engine!r}; choose one of {list(ENGINES)}')


def mujoco_model(arm, dt=None, substeps=1):
    """Build the MuJoCo model of ``arm`` (:func:`ilc_ros.core.engines.mujoco.mujoco_model`)."""
    from ilc_ros.core.engines.mujoco import mujoco_model as build
    return build(arm, dt, substeps)


def min_substeps(arm, engine='pinocchio', dt=None):
    """Return the fewest RK4 substeps per sample ``dt`` that ``make_plant`` accepts for ``arm``.

    Light links with URDF damping make the explicit RK4 step stiff (``h * lambda`` of
    ``M(q)^-1 D``, plus the friction slope's share in the Pinocchio engine with its default
    friction scale); a plant node can size its ``substeps`` with this instead of failing.
    """
    from ilc_ros.core.engines._common import (check_dt, limit_arrays, min_substeps as need,
                                              per_joint)
    from ilc_ros.core.engines.pinocchio import FRICTION_STIFFNESS
    if engine not in ENGINES:
        raise IlcConfigError(f'unknown engine {engine!r}; choose one of {list(ENGINES)}')
    dt, _ = check_dt(dt, 1)
    lower, upper, _ = limit_arrays(arm)
    friction = per_joint(arm, 'friction')
    share = FRICTION_STIFFNESS if engine == 'pinocchio' and friction.any() else 0.0
    return need(arm, per_joint(arm, 'armature'), per_joint(arm, 'damping'), lower, upper, dt,
                share)
