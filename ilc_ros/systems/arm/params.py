"""Parameter tables of the arm system: any fixed-base serial arm from a URDF.

Both nodes load the same robot from the same rows (:data:`ROBOT_ROWS`): ``robot_description``
(the URDF text, as robot_state_publisher takes it) if given, else ``urdf_path`` if given, else
the bundled ``robot``. Lists left unset are filled in by the node: every actuated joint,
zero locked positions, the robot's own armature and effort limits, gains sized from the model
along the trajectory, the law's weights from the gains.
"""

import dataclasses

from ilc_ros.core.joint_space.gains import gain_rows, SIZED_BANDWIDTH, SIZED_DAMPING
from ilc_ros.core.joint_space.laws import law_rows
from ilc_ros.core.params import controller_params, ParamSpec, ParamTable, trial_params

ENGINES = ('pinocchio', 'mujoco')
INTERFACES = ('trial', 'ros2_control', 'jtc')
HOLDS = ('hold_position', 'zero_effort')
FEEDFORWARDS = ('zero', 'gravity', 'inverse_dynamics')


def _unset(name, text, kind=float, **checks):
    return ParamSpec(name, [], text, read_only=True, element_kind=kind, **checks)


ROBOT_ROWS = (
    ParamSpec('robot', 'puma560',
              'Bundled robot (puma560, puma560_6dof, planar3; with pip install ".[robots]" '
              'also ur5, panda, kinova, z1, so101, ...), used when urdf_path and '
              'robot_description are empty.', read_only=True),
    ParamSpec('urdf_path', '', 'URDF file of the robot (overrides robot).', read_only=True),
    ParamSpec('robot_description', '',
              'URDF text of the robot, as robot_state_publisher takes it (overrides urdf_path '
              'and robot).', read_only=True),
    _unset('joints', 'Controlled joints, in URDF order. Unset: every actuated joint.', str),
    _unset('locked_positions',
           'Positions (rad or m) of the actuated joints that are not controlled, in URDF order '
           '(they are locked there: the reduced model). Unset: 0, or the middle of the range '
           'when 0 is outside it.'),
    _unset('armature', 'Rotor inertia per controlled joint (kg m^2; URDF has none), applied '
           "by both engines. Unset: the bundled robot's (puma560: Kuc-Nam-Lee's), else 0.",
           low=0.0),
    _unset('effort_limits', 'Effort limit per controlled joint (N m or N). Unset: the '
           'limits of the URDF.', positive_elements=True),
)


def _per_joint(values):
    """Lengths of the per-joint lists once the joints are known (checked by the nodes)."""
    joints = values.get('joints') or []
    if not joints:
        return None
    n = len(joints)
    for name in ('armature', 'effort_limits', 'K', 'L', 'beta', 'noilc_q_e', 'noilc_q_de',
                 'noilc_r', 'pdq_kp', 'pdq_kd'):
        value = values.get(name) or []
        allowed = (1, n) if name == 'beta' else (n,)
        if value and len(value) not in allowed:
            return (f'{name} must have one value per controlled joint ({n}: '
                    f'{", ".join(joints)}); got {len(value)}')
    return None


_TRIAL = {s.name: s for s in trial_params(6.0, 0.005, 30, 'joint_states', 'joint_commands')}

_INTERFACE = ParamSpec(
    'interface', 'trial',
    "trial: the package's trial protocol (the lockstep plant sends references and verdicts); "
    'ros2_control: a robot that knows nothing of trials, effort commands on '
    '<command_controller>/commands (std_msgs/Float64MultiArray, forward_command_controller); '
    'jtc: a position-controlled robot, one trajectory_msgs/JointTrajectory per trial on '
    '<jtc_controller>/joint_trajectory (joint_trajectory_controller).',
    choices=INTERFACES, read_only=True)
_CONTROLLER_NAMES = (
    ParamSpec('command_controller', 'effort_controller',
              'ros2_control: the forward_command_controller whose <name>/commands takes the '
              'efforts (one value per controlled joint, in the order of joints).',
              read_only=True),
    ParamSpec('jtc_controller', 'joint_trajectory_controller',
              'jtc: the joint_trajectory_controller whose <name>/joint_trajectory takes the '
              'trials.', read_only=True),
)

#: The controller's rows for a robot without the trial protocol (interface ros2_control, jtc):
#: it frames the trials itself, so it needs the trajectory and the run's settings.
EXTERNAL_ROWS = (
    _INTERFACE,
    *_CONTROLLER_NAMES,
    ParamSpec('trajectory', 'default',
              'ros2_control/jtc: the desired trajectory (as the plant parameter of that name).',
              read_only=True),
    ParamSpec('dt', 0.004, "ros2_control/jtc: the controller's period and the trial grid (s).",
              low=0.0, open_low=True, high=1.0, read_only=True),
    ParamSpec('t_f', 0.0, 'ros2_control/jtc: trial duration (s); 0: that of the trajectory.',
              low=0.0, high=3600.0, read_only=True),
    ParamSpec('n_trials', 10, 'ros2_control/jtc: trials to run, then hold and exit.', low=1,
              high=1000000),
    ParamSpec('home_bandwidth', 2.0,
              'ros2_control/jtc: bandwidth (Hz) of the PD + gravity loop that moves the robot to '
              'the start between trials and holds it.', low=0.0, open_low=True, high=100.0),
    ParamSpec('settle_position_tolerance', 0.002,
              'ros2_control/jtc: the robot is at the start when every joint is this close (rad '
              'or m) ...', low=0.0, open_low=True, high=1.0),
    ParamSpec('settle_velocity_tolerance', 0.01,
              '... and this slow (rad/s or m/s) ...', low=0.0, open_low=True, high=10.0),
    ParamSpec('settle_time', 0.5, '... continuously for this long (s).', low=0.0, high=60.0),
    ParamSpec('home_timeout', 10.0,
              'ros2_control/jtc: a robot not settled this long (s) after the move ends stops '
              'the run (held as on_stop says).', low=0.0, open_low=True, high=3600.0),
    ParamSpec('max_late_ticks', 0.02,
              'ros2_control: a trial is learned from only if at most this fraction of the '
              "controller's ticks came too late (the robot held the previous command over "
              'those grid points).', low=0.0, high=1.0),
    ParamSpec('state_timeout', 0.5,
              'ros2_control/jtc: joint_states silent this long (s) stops the run safely.',
              low=0.0, open_low=True, high=60.0),
    ParamSpec('on_stop', 'hold_position',
              'ros2_control: after the last trial, on a fault or on SIGINT: hold_position (PD + '
              'gravity compensation about where the robot is; the last command sent holds it) '
              'or zero_effort.', choices=HOLDS),
    ParamSpec('jtc_stride', 1, 'jtc: send every n-th grid point of a trial (and the last).',
              low=1, high=1000, read_only=True),
    ParamSpec('reference_gain', 0.8,
              'jtc: learning gain L of r_(i+1)(k) = r_i(k) + L e_i(k + shift), in (0, 1].',
              low=0.0, open_low=True, high=1.0, read_only=True),
    ParamSpec('reference_cutoff', 0.0,
              'jtc: cutoff (Hz) of a zero-phase Q-filter on the learned offset (0: none).',
              low=0.0, high=1.0e4, read_only=True),
    ParamSpec('exit_when_done', True, 'ros2_control/jtc: exit after the run (held).'),
)

#: The plant's rows when it plays a robot that knows nothing of trials.
ROBOT_ROWS_EXTRA = (
    _INTERFACE,
    *_CONTROLLER_NAMES,
    ParamSpec('rate', 250.0,
              'ros2_control/jtc: the robot free-runs on the wall clock at this rate (Hz): '
              'joint_states, the held command, the JTC emulation.', low=1.0, high=10000.0,
              read_only=True),
    ParamSpec('initial_positions', [], 'ros2_control/jtc: where the robot starts (rad or m, '
              'per controlled joint). Unset: its home pose, else the middle of the ranges.',
              read_only=True, element_kind=float),
    ParamSpec('jtc_bandwidth', 4.0,
              "jtc: bandwidth (Hz) of the emulated drive's PD + gravity position loop (its "
              'lag is what the learning removes).', low=0.0, open_low=True, high=100.0,
              read_only=True),
)

PLANT_PARAMS = ParamTable((
    *ROBOT_ROWS,
    *ROBOT_ROWS_EXTRA,
    ParamSpec('trajectory', 'default',
              'Desired trajectory: a named one (default: a smooth excitation within the '
              "robot's limits; kuc1991: the Kuc-Nam-Lee cosines, for joints 1-3), a "
              'trajectory_msgs/JointTrajectory YAML file (as ros2 topic pub takes it), or a bag '
              'folder whose joint_states are a demonstration.', read_only=True),
    ParamSpec('engine', 'pinocchio',
              'Physics: pinocchio (ABA, RK4) or mujoco (the same URDF, its RK4 integrator at '
              'the same substeps).', choices=ENGINES, read_only=True),
    dataclasses.replace(_TRIAL['t_f'], default=0.0, low=0.0, open_low=False,
                        description='Trial duration (s); 0: the duration of the trajectory; '
                        'else a whole number of samples dt, at most that duration.'),
    *(_TRIAL[name] for name in _TRIAL if name != 't_f'),
    ParamSpec('substeps', 0,
              'RK4 steps per sample period; 0: the fewest that keep both engines stable on '
              'this robot at this dt (light links with URDF damping need several).',
              low=0, high=10000),
), cross_check=_per_joint)

CONTROLLER_PARAMS = ParamTable((
    *ROBOT_ROWS,
    *gain_rows([], [], [], 1, auto=True),
    ParamSpec('bandwidth', SIZED_BANDWIDTH,
              'Closed-loop bandwidth (Hz) the unset gains are sized for (K = m w^2, L = 2 z m w '
              'on the largest inertia of each joint along the trajectory), lowered per joint '
              'where the sampled loop needs it.', low=0.0, open_low=True, high=1000.0,
              read_only=True),
    ParamSpec('damping_ratio', SIZED_DAMPING, 'Damping ratio z of the sized gains.', low=0.0,
              open_low=True, high=10.0, read_only=True),
    ParamSpec('initial_feedforward', 'zero',
              'Feedforward H of the first trial: zero (as Kuc, Nam and Lee start: H^1 = 0), '
              'gravity (the gravity torques of the model along the trajectory) or '
              'inverse_dynamics (the torques of the model along it, damping included); learning '
              'then removes what the model misses. A robot that sags out of its range in the '
              'first trial without it needs gravity.', choices=FEEDFORWARDS, read_only=True),
    ParamSpec('learning_enabled', True, 'Learn after each trial (false: PD feedback only).'),
    ParamSpec('memory_keep_trials', 0,
              'Keep per-sample arrays of only the last N trials in the memory (0: all).',
              low=0, high=1000000),
    ParamSpec('publish_effort_controller', False,
              'Also publish std_msgs/Float64MultiArray on effort_controller/commands.',
              applies='start_only', why='the publisher is created when the node is configured'),
    ParamSpec('check_convergence', True,
              "Evaluate the law's sufficient convergence conditions on the robot's model at "
              'start and on gain changes.'),
    *law_rows(model='the robot'),
    *controller_params(),
    *EXTERNAL_ROWS,
), cross_check=_per_joint)
