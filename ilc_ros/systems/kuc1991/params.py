"""Parameter tables of the Kuc-Nam-Lee system: the one source of every setting.

The defaults are the paper's section IV settings. ``config/kuc1991.yaml`` equals these defaults
(a test checks it), the nodes declare them, and the batch run starts from them.
"""

from ilc_ros.core.joint_space.gains import gain_rows
from ilc_ros.core.joint_space.laws import law_rows
from ilc_ros.core.models.puma560 import JOINT_NAMES, PUMA560_KUC
from ilc_ros.core.params import controller_params, ParamSpec, trial_params

_N = len(JOINT_NAMES)
_JOINTS = ParamSpec('joint_names', list(JOINT_NAMES),
                    'Names of the simulated joints, in model order.', read_only=True)

PLANT_PARAMS = (
    _JOINTS,
    ParamSpec('trajectory', 'kuc1991', 'Desired trajectory (section IV of Kuc, Nam, Lee).',
              choices=('kuc1991',), applies='start_only',
              why='the controller learns on this trajectory'),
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
    *gain_rows([100.0, 200.0, 100.0], [30.0, 70.0, 30.0], [0.6, 0.6, 0.6], 1, length=_N),
    ParamSpec('learning_enabled', True, 'Learn after each trial (false: PD feedback only).'),
    ParamSpec('memory_keep_trials', 0,
              'Keep per-sample arrays of only the last N trials in the memory (0: all).',
              low=0, high=1000000),
    ParamSpec('publish_effort_controller', False,
              'Also publish std_msgs/Float64MultiArray on effort_controller/commands.',
              applies='start_only', why='the publisher is created when the node is configured'),
    ParamSpec('check_convergence', True,
              "Evaluate the law's sufficient convergence conditions at start and on gain "
              "changes (kuc: the Theorem; pd_q: the Q-filter's monotone-convergence condition; "
              'norm_optimal: the predicted cost of each update is reported instead).'),
    *law_rows({'noilc_q_e': [1.0e4, 4.0e4, 1.0e4], 'noilc_q_de': [900.0, 4900.0, 900.0],
               'noilc_r': [0.01, 0.01, 0.01], 'pdq_kp': [60.0, 120.0, 60.0],
               'pdq_kd': [18.0, 42.0, 18.0]}, length=_N, model='the PUMA 560',
              model_note=' The payload is never in the model.'),
    *controller_params(),
)
