"""Parameter tables of the space manipulator (rows in :class:`ilc_ros.core.params.ParamSpec`).

One source of truth: every default here is read from the core (the example system's dataclass
defaults, :class:`~.batch.SpaceArmExperiment`, the gain constants of :mod:`.controllers`), so
the ROS parameters and YAML generated from these tables, the nodes' defaults and the batch run
agree by construction. Both tables are :class:`~ilc_ros.core.params.ParamTable` objects; the
controller's check across rows (:func:`per_joint_lengths`) holds the per-joint list lengths to
``n_links``, for the node and for :meth:`ilc_ros.systems.base.SystemSpec.settings` alike.
:func:`experiment_from_values` turns accepted values into a :class:`~.batch.SpaceArmExperiment`.

Per-joint lists accept one value (used for every joint) or one per joint.

This module imports :mod:`.batch` (for its defaults); :mod:`.batch` never imports it (its
:func:`~.batch.run` takes settings already checked by the tables).
"""

import inspect

from ilc_ros.core.joint_space.controller import JointGains
from ilc_ros.core.params import controller_params, ParamSpec, ParamTable, trial_params
from ilc_ros.systems.spacearm.core import session
from ilc_ros.systems.spacearm.core.batch import CONTROLLERS, SpaceArmExperiment
from ilc_ros.systems.spacearm.core.controllers import (
    ARM_KD_FIRST, ATTITUDE_KD, default_arm_kd, ESTIMATE_LIMIT, GAMMA, LAMBDA,
    PUMA_K, PUMA_L)
from ilc_ros.systems.spacearm.core.model import MAX_LINKS, SpaceArmParams
from ilc_ros.systems.spacearm.core.reduced import FORMULATIONS, GROUPS
from ilc_ros.systems.spacearm.core.trajectory import TRAJECTORIES

_EXP = SpaceArmExperiment()
_DEFAULT = {name: p.default for name, p in
            inspect.signature(SpaceArmParams.default).parameters.items()
            if p.default is not inspect.Parameter.empty}
_N = _EXP.n_links
_NY = _N + 3
_KUC = JointGains.create(K=[PUMA_K[i % 3] for i in range(_NY)],
                         L=[PUMA_L[i % 3] for i in range(_NY)], beta=0.6, shift=1, n=_NY)

STATE_TOPIC = 'joint_states'
COMMAND_TOPIC = 'joint_commands'
IMU_TOPIC = 'base/imu'
ODOM_TOPIC = 'base/odom'
REFERENCE_TOPIC = 'ilc/reference'

_REFERENCE = 'the controller learns on this reference (its memory applies to it only)'
_TRUTH = ("the controller's monitor reads the true system from the plant once, before its "
          'first trial')
_LAW = 'the memory holds what this law learned (estimates or H)'
_MODEL = "the controller's model and prior, which its memory is keyed by, are built from it"
_N_LINKS = ParamSpec('n_links', _N, f'Arm joints n (1..{MAX_LINKS}); joint names arm_joint1..n, '
                     'then wheel_x, wheel_y, wheel_z.', low=1, high=MAX_LINKS,
                     applies='start_only', why='the joints and the memory are sized by it')

PLANT_PARAMS = ParamTable((
    _N_LINKS,
    ParamSpec('trajectory', _EXP.trajectory,
              'Desired arm trajectory: quadratic q_0 + delta (t/t_f)^2 (the paper\'s "quadratic '
              'polynomial") or quadratic_rest (two quadratic pieces, rest to rest). The base '
              'attitude is held at its initial value.', choices=TRAJECTORIES,
              applies='start_only', why=_REFERENCE),
    ParamSpec('arm_start', [float(v) for v in _EXP.arm_start],
              'Arm start q_0 (rad), cycled over the joints.',
              applies='start_only', why=_REFERENCE),
    ParamSpec('arm_delta', [float(v) for v in _EXP.arm_delta],
              'Arm motion delta over the trial (rad), cycled over the joints.',
              applies='start_only', why=_REFERENCE),
    *trial_params(_EXP.t_f, _EXP.dt, _EXP.n_iterations, STATE_TOPIC, COMMAND_TOPIC),
    ParamSpec('substeps', _EXP.substeps, 'RK4 (Munthe-Kaas) steps per sample period.',
              low=1, high=10000),
    ParamSpec('payload_mass', float(_EXP.payload_mass),
              'Payload (kg) held at the arm tip; the controllers do not know it.', low=0.0,
              high=1000.0, applies='start_only', why=_TRUTH),
    ParamSpec('reach', float(_DEFAULT['reach']), 'Arm reach (m), split equally over the links.',
              applies='start_only', why=_TRUTH, low=0.0, open_low=True, high=100.0),
    ParamSpec('arm_mass', float(_DEFAULT['arm_mass']), 'Arm mass (kg), split equally.',
              applies='start_only', why=_TRUTH, low=0.0, open_low=True, high=10000.0),
    ParamSpec('arm_torque_limit', float(_DEFAULT['arm_torque_limit']),
              'Arm joint torque limit (N m), enforced on every command.',
              applies='start_only', why=_TRUTH,
              low=0.0, open_low=True, high=1e6),
    ParamSpec('wheel_torque_limit', float(_DEFAULT['wheel_torque_limit']),
              'Reaction wheel torque limit (N m), enforced on every command.',
              applies='start_only', why=_TRUTH,
              low=0.0, open_low=True, high=1e4),
    ParamSpec('wheel_speed_limit', float(_DEFAULT['wheel_speed_limit']),
              'Reaction wheel speed limit (rad/s): no torque that would spin a wheel faster.',
              applies='start_only', why=_TRUTH, low=0.0, open_low=True, high=1e5),
))

#: Per-joint lists of the controller whose length depends on ``n_links``: (name, extra
#: channels beyond the arm joints, what one value is for).
PER_JOINT = (('KD_arm', 0, 'arm joint'), ('K', 3, 'channel'), ('L', 3, 'channel'),
             ('beta', 3, 'channel'))


def per_joint_lengths(values):
    """Return why the per-joint lists do not fit ``n_links`` (None if they do).

    ``KD_arm`` holds one value or one per arm joint (``n_links``), ``K``, ``L`` and ``beta``
    one value or one per channel (``n_links + 3``: yaw, pitch, roll, then the arm). The
    controller table's check across rows (``values``: every row, each valid on its own).
    """
    n = values['n_links']
    for name, extra, what in PER_JOINT:
        size = n + extra
        if len(values[name]) not in (1, size):
            return (f'{name} must have 1 or {size} values (one per {what} for n_links = {n}); '
                    f'got {len(values[name])}')
    return None


CONTROLLER_PARAMS = ParamTable((
    _N_LINKS,
    ParamSpec('controller', _EXP.controller,
              'adaptive (passivity-based, Walker-Wee), computed_torque (the same law, adaptation '
              'off: nominal parameters) or ilc (Kuc-Nam-Lee).', choices=CONTROLLERS,
              applies='start_only', why=_LAW),
    ParamSpec('formulation', _EXP.formulation,
              "Model of the model-based laws: reduced (the paper's: base translation eliminated, "
              'O(n^2) pairwise parameters) or measured_base (base linear velocity from '
              f'{ODOM_TOPIC}, acceleration by backward difference; O(n)).',
              choices=FORMULATIONS, applies='start_only', why=_LAW),
    ParamSpec('Lambda', float(LAMBDA), 's = de + Lambda e (1/s), every channel.', low=0.0,
              open_low=True, high=1e4),
    ParamSpec('KD_attitude', float(ATTITUDE_KD),
              'Feedback K_D on the base attitude channels (N m s/rad).', low=0.0,
              open_low=True, high=1e7),
    ParamSpec('KD_arm', list(default_arm_kd(_N)),
              f'Feedback K_D per arm joint (N m s/rad); default {ARM_KD_FIRST} (1 - i/n), '
              'lowered for long arms until lambda_max(M^-1 K_D) dt <= 1 (ilc_experiment '
              '--links N sets it).',
              positive_elements=True),
    ParamSpec('gamma', [float(g) for g in GAMMA],
              'Adaptation gain per parameter group ' + ', '.join(GROUPS) + '.',
              length=len(GROUPS), low=0.0),
    ParamSpec('estimate_limit', float(ESTIMATE_LIMIT),
              'Runaway bound: an estimate this many group scales from nominal stops the trial.',
              low=0.0, open_low=True, high=1e9),
    ParamSpec('leakage', 0.0,
              'sigma-modification (1/s): the estimates leak toward nominal at this rate; 0 is '
              "the paper's law (a leak bounds the drift of long arms).",
              low=0.0, high=1e3),
    ParamSpec('K', [float(v) for v in _KUC.K],
              'ILC position gains K per channel (yaw, pitch, roll, arm...) (N m/rad).',
              positive_elements=True),
    ParamSpec('L', [float(v) for v in _KUC.L], 'ILC velocity gains L per channel (N m s/rad).',
              positive_elements=True),
    ParamSpec('beta', [float(v) for v in _KUC.beta], 'ILC training factor per channel, (0, 2).',
              element_open_range=(0.0, 2.0)),
    ParamSpec('shift', int(_KUC.shift), 'ILC update time shift (samples).', low=0, high=100),
    ParamSpec('learning_enabled', bool(_EXP.learning),
              'Carry what a trial learned (estimates or H) into the next.'),
    ParamSpec('monitor', bool(_EXP.monitor),
              'Report the Lyapunov function V per sample, the parameter error and the model '
              'torque error (simulation diagnostics: they need the true parameters, which the '
              'node reads from the spacearm_plant parameters; never used by the law).',
              applies='start_only', why=_TRUTH),
    ParamSpec('reach', float(_DEFAULT['reach']),
              "Arm reach (m) of the controller's model: the geometry is known, so the plant's.",
              applies='start_only', why=_MODEL, low=0.0, open_low=True, high=100.0),
    ParamSpec('arm_mass', float(_DEFAULT['arm_mass']),
              "Arm mass (kg) the controller's prior derives from: 10 % lighter, no payload, "
              'base inertia 10 % high, base centre of mass at the frame origin '
              '(SpaceArmParams.nominal).',
              applies='start_only', why=_MODEL, low=0.0, open_low=True, high=10000.0),
    ParamSpec('memory_keep_trials', 0,
              'Keep per-trial arrays of only the last N trials in the memory (0: all).',
              low=0, high=1000000),
    *controller_params('Memory file (.npz): the parameter estimates (adaptive, computed_torque) '
                       'or H (ilc); empty: keep the memory in RAM only.'),
), cross_check=per_joint_lengths)


def experiment_from_values(plant_values=None, controller_values=None, n_iterations=None):
    """Build the :class:`SpaceArmExperiment` for (partial) plant and controller parameter values.

    Missing names take the tables' defaults. Raises ``IlcConfigError`` on values the core
    rejects (check them with the tables first, ``PLANT_PARAMS.check(values)``, for the reason
    naming the parameter).
    """
    p = PLANT_PARAMS.defaults()
    p.update(plant_values or {})
    c = CONTROLLER_PARAMS.defaults()
    c.update(controller_values or {})
    n = int(p['n_links'])
    c['n_links'] = n
    adaptive = session.adaptive_gains(c)
    ilc = session.ilc_gains(c)
    params = session.true_system(p)
    return SpaceArmExperiment(
        controller=c['controller'], formulation=c['formulation'], n_links=n,
        trajectory=p['trajectory'], t_f=float(p['t_f']), dt=float(p['dt']),
        substeps=int(p['substeps']), arm_start=tuple(p['arm_start']),
        arm_delta=tuple(p['arm_delta']), payload_mass=float(p['payload_mass']),
        n_iterations=int(n_iterations or p['n_trials'] or 1), adaptive_gains=adaptive,
        ilc_gains=ilc, learning=bool(c['learning_enabled']), monitor=bool(c['monitor']),
        params_override=params)
