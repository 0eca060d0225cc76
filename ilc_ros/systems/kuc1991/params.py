"""Parameter tables of the Kuc-Nam-Lee system: the one source of every setting.

The defaults are the paper's section IV settings. ``config/kuc1991.yaml`` equals these defaults
(a test checks it), the nodes declare them, and the batch run starts from them.
"""

from ilc_ros.core.models.puma560 import JOINT_NAMES, PUMA560_KUC
from ilc_ros.core.params import controller_params, ParamSpec, trial_params

_N = len(JOINT_NAMES)
_JOINTS = ParamSpec('joint_names', list(JOINT_NAMES),
                    'Names of the simulated joints, in model order.', read_only=True)

PLANT_PARAMS = (
    _JOINTS,
    ParamSpec('trajectory', 'kuc1991', 'Desired trajectory (section IV of Kuc, Nam, Lee).',
              choices=('kuc1991',)),
    *trial_params(6.0, 0.005, 80, 'joint_states', 'joint_commands'),
    ParamSpec('substeps', 1, 'RK4 steps per sample period (1 as in the paper).',
              low=1, high=10000),
    ParamSpec('payload_mass', 5.0, 'Payload (kg), a point mass at the wrist centre.',
              low=0.0, high=100.0),
    ParamSpec('payload_first_trial', 51, 'First trial with the payload (0: never).',
              low=0, high=1000000),
    ParamSpec('disturbance_amplitude', [0.0] * _N,
              'Repetitive disturbance T_a = offset + amplitude sin(2 pi f t + phase): '
              'amplitude per joint (N m).', length=_N),
    ParamSpec('disturbance_frequency', [0.0] * _N, 'Disturbance frequency per joint (Hz).',
              length=_N, low=0.0),
    ParamSpec('disturbance_phase', [0.0] * _N, 'Disturbance phase per joint (rad).', length=_N),
    ParamSpec('disturbance_offset', [0.0] * _N, 'Disturbance offset per joint (N m).',
              length=_N),
    ParamSpec('torque_limits', list(PUMA560_KUC.torque_limits),
              'Actuator torque limits (N m), enforced on every command.', read_only=True,
              length=_N, positive_elements=True),
)

CONTROLLER_PARAMS = (
    _JOINTS,
    ParamSpec('K', [100.0, 200.0, 100.0], 'Position gains K (N m/rad), diagonal, > 0.',
              length=_N, positive_elements=True),
    ParamSpec('L', [30.0, 70.0, 30.0], 'Velocity gains L (N m s/rad), diagonal, > 0.',
              length=_N, positive_elements=True),
    ParamSpec('beta', [0.6, 0.6, 0.6], 'Training factor beta per joint, in (0, 2).',
              length=_N, element_open_range=(0.0, 2.0)),
    ParamSpec('shift', 1,
              'Update time shift (samples): H(k) += beta T_e(k + shift); 1 is the sampled-data '
              'form, 0 the literal same-sample rule (its first sample never learns and its '
              'velocity error stalls; it can diverge on stiff plants).', low=0, high=100),
    ParamSpec('learning_enabled', True, 'Learn after each trial (false: PD feedback only).'),
    ParamSpec('memory_keep_trials', 0,
              'Keep per-sample arrays of only the last N trials in the memory (0: all).',
              low=0, high=1000000),
    ParamSpec('publish_effort_controller', False,
              'Also publish std_msgs/Float64MultiArray on effort_controller/commands.'),
    ParamSpec('check_convergence', True,
              "Evaluate the law's sufficient convergence conditions at start and on gain "
              "changes (kuc: the Theorem; pd_q: the Q-filter's monotone-convergence condition; "
              'norm_optimal: the predicted cost of each update is reported instead).'),
    ParamSpec('law', 'kuc',
              'Learning law: kuc (the paper: H += beta T_e(k + shift)), norm_optimal '
              '(Amann-Owens-Rogers norm-optimal ILC on the lifted closed loop linearised along '
              'the reference) or pd_q (Q-filtered PD-type ILC). The feedback T_e = K e + L de '
              'is the same for all three.', choices=('kuc', 'norm_optimal', 'pd_q'),
              read_only=True),
    ParamSpec('model_error', 0.0,
              "Relative error of the PUMA 560 model the law uses (norm_optimal's lifted model, "
              "pd_q's convergence check; the kuc law uses none): every link mass and "
              'rotational inertia (about the centre of mass, which stays where it is) and every '
              'armature are scaled by (1 + model_error); kinematics, gravity and torque limits '
              'stay exact, and the payload is never in the model. 0.2: the law assumes a 20 % '
              'heavier arm.', low=-0.5, high=1.0, read_only=True),
    ParamSpec('noilc_q_e', [1.0e4, 4.0e4, 1.0e4],
              'norm_optimal: weight Q of the position error per joint (1/rad^2) at every sample '
              '1..N in ||e||_Q^2 + ||dH||_R^2, >= 0. Default K^2: an error costs what the '
              'squared feedback torque K e would.', length=_N, low=0.0),
    ParamSpec('noilc_q_de', [900.0, 4900.0, 900.0],
              'norm_optimal: weight Q of the velocity error per joint (s^2/rad^2), >= 0. '
              'Default L^2.', length=_N, low=0.0),
    ParamSpec('noilc_r', [0.01, 0.01, 0.01],
              'norm_optimal: weight R of the change of the feedforward between trials per joint '
              '(1/(N m)^2), > 0: the trade-off; smaller learns faster and trusts the model '
              'more.', length=_N, positive_elements=True),
    ParamSpec('pdq_kp', [60.0, 120.0, 60.0],
              'pd_q: learning gain on the position error e(k + shift) per joint (N m/rad), '
              '>= 0. Default beta K of the paper.', length=_N, low=0.0),
    ParamSpec('pdq_kd', [18.0, 42.0, 18.0],
              'pd_q: learning gain on the velocity error de(k + shift) per joint (N m s/rad), '
              '>= 0. Default beta L of the paper.', length=_N, low=0.0),
    ParamSpec('pdq_cutoff', 10.0,
              'pd_q: cutoff of the Q-filter (Hz), a Butterworth low-pass run forward and '
              'backward (zero phase, -6 dB here); below the Nyquist frequency 1/(2 dt).',
              low=0.0, open_low=True, high=1.0e6),
    ParamSpec('pdq_order', 2, 'pd_q: order of the one-way Butterworth Q-filter.', low=1,
              high=8),
    *controller_params(),
)
