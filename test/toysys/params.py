"""Parameter tables of the toy pendulum."""

from ilc_ros.core.params import controller_params, ParamSpec, trial_params

PLANT_PARAMS = (
    *trial_params(2.0, 0.01, 5, 'joint_states', 'joint_commands'),
    ParamSpec('mass', 1.0, 'Bob mass (kg).', low=0.0, open_low=True, high=100.0),
    ParamSpec('length', 0.5, 'Rod length (m).', low=0.0, open_low=True, high=10.0),
    ParamSpec('damping', 0.05, 'Viscous damping (N m s/rad).', low=0.0, high=100.0),
)

CONTROLLER_PARAMS = (
    ParamSpec('kp', 30.0, 'Position feedback gain (N m/rad).', low=0.0, high=1000.0),
    ParamSpec('kd', 3.0, 'Velocity feedback gain (N m s/rad).', low=0.0, high=1000.0),
    ParamSpec('beta', 0.7, 'Learning factor on T_e(k + 1).', low=0.0, open_low=True, high=2.0),
    ParamSpec('learning_enabled', True, 'Learn after each trial.'),
    *controller_params(),
)
