"""The arm system's robot, trajectory and gains from its parameter values (ROS-free).

The plant node, the controller node and the batch run build them the same way from the same
rows (:mod:`ilc_ros.systems.arm.params`), so a lockstep run over ROS equals the batch run.
"""

import os

import numpy as np

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.joint_space.gains import JointGains, size_gains


def robot_from(values):
    """Return the :class:`~ilc_ros.core.models.robot.ArmModel` the parameter values name.

    ``robot_description`` (URDF text) if given, else ``urdf_path``, else the bundled
    ``robot``; the joints, locked positions, armature and effort limits as given (unset:
    the robot's own).
    """
    from ilc_ros.core.models.robot import load_arm
    source = {}
    if values.get('robot_description'):
        source['urdf'] = values['robot_description']
    elif values.get('urdf_path'):
        source['path'] = values['urdf_path']
    else:
        source['robot'] = values.get('robot') or 'puma560'
    joints = list(values.get('joints') or []) or None
    return load_arm(**source, joints=joints,
                    locked_positions=list(values.get('locked_positions') or []) or None,
                    armature=list(values.get('armature') or []) or None,
                    effort_limits=list(values.get('effort_limits') or []) or None)


def trajectory_source(value):
    """Return ``(kind, what)``: ``('named', name)``, ``('yaml', path)`` or ``('bag', path)``."""
    if os.path.isdir(value):
        return 'bag', value
    if value.endswith(('.yaml', '.yml')) or os.sep in value or os.path.isfile(value):
        if not os.path.isfile(value):
            raise IlcConfigError(f'trajectory file {value} does not exist')
        return 'yaml', value
    return 'named', value


def reference_from(values, arm):
    """Return the sampled desired trajectory of the controlled joints, checked against limits.

    ``values``: the plant's (``trajectory``, ``dt``, ``t_f``). Refuses (IlcConfigError naming
    joint, time and value) a trajectory outside the position, velocity or effort limits.
    """
    from ilc_ros.core import trajectories as tr
    kind, what = trajectory_source(values['trajectory'])
    names = list(arm.joint_names)
    if kind == 'bag':
        waypoints = tr.read_trajectory_bag(what, names)
    elif kind == 'yaml':
        waypoints = tr.read_trajectory_yaml(what)
    else:
        waypoints = tr.named_trajectory(what, names, lower=arm.lower, upper=arm.upper,
                                        velocity_limits=arm.velocity_limits, home=arm.home)
    reference = tr.sample(waypoints, values['dt'], names)
    t_f = float(values.get('t_f') or 0.0)
    if t_f > 0.0:
        n = int(round(t_f / values['dt']))
        if n + 1 > reference.n_samples:
            raise IlcConfigError(f't_f {t_f} s is longer than the trajectory '
                                 f'({reference.t_f:g} s)')
        from ilc_ros.core.trajectory import Reference
        reference = Reference(dt=reference.dt, q=reference.q[:n + 1], dq=reference.dq[:n + 1],
                              ddq=reference.ddq[:n + 1])
    tr.check_limits(reference, arm, source=waypoints.source)
    return reference, waypoints


def gains_for(values, arm, reference):
    """Return ``(JointGains, sizing)``: the given gains, or unset ones sized from the model.

    ``sizing`` is None when K and L were given, else the figures of
    :func:`~ilc_ros.core.joint_space.gains.size_gains`.
    """
    n = len(arm.joint_names)
    beta = list(values.get('beta') or []) or [0.5]
    if values.get('K') and values.get('L'):
        return JointGains.create(values['K'], values['L'], beta, values['shift'], n=n), None
    if values.get('K') or values.get('L'):
        raise IlcConfigError('give both K and L, or neither (then both are sized from the '
                             'model)')
    sized, info = size_gains(arm.model, reference, values['bandwidth'], values['damping_ratio'],
                             shift=values['shift'])
    gains = JointGains.create(sized.K, sized.L, np.broadcast_to(beta, (n,)).tolist()
                              if len(beta) == 1 else beta, values['shift'], n=n)
    return gains, info


def substeps_for(values, arm):
    """Return the RK4 substeps: the given number, or (0) the fewest both engines need."""
    from ilc_ros.core.engines import min_substeps
    if values.get('substeps'):
        return int(values['substeps'])
    return max(min_substeps(arm, engine, values['dt']) for engine in ('pinocchio', 'mujoco'))


def validate(settings):
    """Check what the tables cannot: both nodes' robot loads, the trajectory fits it.

    ``settings``: ``{executable: {param: value}}``. Raises IlcConfigError naming the problem
    (the experiment refuses to start, no bag is created).
    """
    plant, ctrl = settings['arm_plant'], settings['arm_controller']
    arm = robot_from(ctrl)
    external = ctrl.get('interface', 'trial') != 'trial'
    if (not external or plant.get('interface', 'trial') != 'trial') \
            and robot_from(plant).digest != arm.digest:
        raise IlcConfigError('arm_plant and arm_controller name different robots (robot, '
                             'urdf_path, robot_description, joints, ... must agree)')
    if external and plant.get('interface', 'trial') not in ('trial', ctrl['interface']):
        raise IlcConfigError(f'the simulated robot speaks {plant["interface"]}, the controller '
                             f'{ctrl["interface"]}')
    reference, _ = reference_from(ctrl if external else plant, arm)
    gains_for(ctrl, arm, reference)
    from ilc_ros.core.joint_space.laws import LawSettings
    LawSettings.from_params(ctrl, n=len(arm.joint_names))


def initial_feedforward(values, arm, reference):
    """Return H of the first trial (n_samples, n): zero, gravity or inverse dynamics (N m).

    ``values``: the controller's (``initial_feedforward``). None for zero (the controller's own
    H^1 = 0, bit for bit as the kuc1991 system).
    """
    kind = values.get('initial_feedforward', 'zero')
    if kind == 'zero':
        return None
    import pinocchio as pin
    model, data = arm.model, arm.model.createData()
    if kind == 'gravity':
        return np.array([pin.computeGeneralizedGravity(model, data, q) for q in reference.q])
    if kind == 'inverse_dynamics':
        from ilc_ros.core.trajectories import inverse_dynamics
        return inverse_dynamics(model, reference.q, reference.dq, reference.ddq, arm.damping,
                                None)
    raise IlcConfigError(f'initial_feedforward must be zero, gravity or inverse_dynamics; got '
                         f'{kind!r}')


def memory_identity(arm):
    """Return the keys a memory of this robot must match (the model's digest)."""
    return {'robot': arm.digest}
