"""Parameter tables: every node parameter with its default, description, range and check.

A :class:`ParamSpec` row becomes a declared ROS parameter with a descriptor (description, range,
read-only flag). Checks return a reason naming the parameter, used both at start-up (the node
refuses to start) and for every later set (rclpy returns the reason, the old value stays).
This module imports rclpy lazily so its tables can be read without ROS.
"""

from dataclasses import dataclass
import math

from ilc_ros.core.puma560 import JOINT_NAMES, PUMA560_KUC


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default (typed literal), description, constraints."""

    name: str
    default: object
    description: str
    read_only: bool = False
    low: float = None          # inclusive bounds for scalars (also put in the descriptor)
    high: float = None
    open_low: bool = False     # exclude ``low`` itself
    choices: tuple = None
    length: int = None         # exact length of an array parameter
    positive_elements: bool = False
    element_open_range: tuple = None


def check_value(spec, value):
    """Return None if ``value`` is valid for ``spec``, else a reason naming the parameter."""
    name = spec.name
    if isinstance(spec.default, (list, tuple)):
        values = list(value) if isinstance(value, (list, tuple)) or hasattr(value, '__len__') \
            else None
        if values is None:
            return f'{name} must be a list; got {value!r}'
        if spec.length is not None and len(values) != spec.length:
            return (f'{name} must have {spec.length} values (one per joint); '
                    f'got {len(values)}')
        if values and isinstance(spec.default[0], float):
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                return f'{name} must be finite numbers; got {list(values)}'
            if spec.positive_elements and any(v <= 0 for v in values):
                return f'{name} must be positive (every element > 0); got {list(values)}'
            if spec.element_open_range is not None:
                lo, hi = spec.element_open_range
                if any(not lo < v < hi for v in values):
                    return f'{name} must lie in ({lo}, {hi}); got {list(values)}'
            if spec.low is not None and any(v < spec.low for v in values):
                return f'{name} must be >= {spec.low}; got {list(values)}'
        return None
    if isinstance(spec.default, bool):
        if not isinstance(value, bool):
            return f'{name} must be true or false; got {value!r}'
        return None
    if isinstance(spec.default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return f'{name} must be an integer; got {value!r}'
    elif isinstance(spec.default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f'{name} must be a number; got {value!r}'
        if not math.isfinite(value):
            return f'{name} must be finite; got {value}'
    elif isinstance(spec.default, str) and not isinstance(value, str):
        return f'{name} must be a string; got {value!r}'
    if spec.low is not None:
        if spec.open_low and value <= spec.low:
            return f'{name} must be > {spec.low}; got {value}'
        if value < spec.low:
            return f'{name} must be >= {spec.low}; got {value}'
    if spec.high is not None and value > spec.high:
        return f'{name} must be <= {spec.high}; got {value}'
    if spec.choices is not None and value not in spec.choices:
        return f'{name} must be one of {list(spec.choices)}; got {value!r}'
    return None


_N = len(JOINT_NAMES)
_JOINTS = ParamSpec('joint_names', list(JOINT_NAMES),
                    'Names of the simulated joints, in model order.', read_only=True)


def trial_params(t_f, dt, n_trials, state_topic, command_topic):
    """Return the timing and trial-flow parameters every plant simulator has."""
    return (
        ParamSpec('t_f', t_f, 'Trial duration t_f (s); a whole number of samples dt.',
                  low=0.0, open_low=True, high=3600.0),
        ParamSpec('dt', dt, 'Sample (servo) period (s): the command is held over each sample.',
                  low=0.0, open_low=True, high=1.0),
        ParamSpec('mode', 'lockstep',
                  'lockstep: step when the command for the current sample arrives; realtime: '
                  'step on a wall timer at dt, holding the latest command.',
                  choices=('lockstep', 'realtime')),
        ParamSpec('command_timeout', 2.0,
                  'Lockstep: seconds (wall) to wait for a command before aborting the trial.',
                  low=0.0, open_low=True, high=3600.0),
        ParamSpec('n_trials', n_trials, 'Trials to run, then stop (0: run until stopped).',
                  low=0, high=1000000),
        ParamSpec('exit_when_done', False, 'Shut the node down after the last trial.'),
        ParamSpec('min_subscribers', 1,
                  f'Wait until {state_topic} has this many subscribers and {command_topic} a '
                  'publisher before the first trial.', low=0, high=100),
        ParamSpec('startup_timeout', 60.0,
                  'Seconds (wall) to wait for subscribers before starting anyway (0: forever).',
                  low=0.0, high=3600.0),
    )


PLANT_PARAMS = (
    _JOINTS,
    ParamSpec('trajectory', 'kuc1991', 'Desired trajectory (section IV of Kuc, Nam, Lee).',
              choices=('kuc1991',)),
    *trial_params(6.0, 0.005, 80, '/joint_states', '/joint_commands'),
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

VISUAL_NAMES = ('p1_u', 'p1_v', 'p2_u', 'p2_v', 'p3_u', 'p3_v')
_TRUE_POINTS = [0.12, 0.07, 0.01, 0.075, 0.02, 0.13, 0.03, 0.11, 0.08]
_PRIOR = [0.1, 0.1, 0.0, 0.1, 0.0, 0.1, 0.0, 0.1, 0.1]

VISUAL_PLANT_PARAMS = trial_params(5.0, 0.02, 10, '/camera/features',
                                   '/servo_node/delta_twist_cmds') + (
    ParamSpec('camera_frame', 'camera', 'Frame id of the static camera (twists must use it).',
              read_only=True),
    ParamSpec('focal_mm', 16.0, 'Lens focal length (mm).', low=0.0, open_low=True, high=1000.0),
    ParamSpec('pixel_um', 10.0, 'Pixel pitch (um).', low=0.0, open_low=True, high=1000.0),
    ParamSpec('image_width', 640, 'Image width (px).', low=16, high=10000),
    ParamSpec('image_height', 480, 'Image height (px).', low=16, high=10000),
    ParamSpec('distortion', [0.0] * 5, 'Lens distortion k1, k2, p1, p2, k3 (OpenCV).',
              length=5),
    ParamSpec('points_t', list(_TRUE_POINTS),
              'True P1, P2, P3 in the tool frame (m), 9 values (unknown to the controller).',
              length=9),
    ParamSpec('initial_error', 0.05,
              'Random initial error of the tool origin, +- m per axis, per trial.', low=0.0,
              high=1.0),
    ParamSpec('seed', 0, 'Seed of the initial errors (each trial draws from (seed, trial)).',
              low=0, high=2 ** 31 - 1),
    ParamSpec('carrier', 'free',
              'What moves the tool: free (the twist integrated on SE(3)) or puma560 (the 6-DOF '
              'arm, damped least-squares resolved rate with joint limits; also publishes '
              '/joint_states).', choices=('free', 'puma560')),
    ParamSpec('substeps', 10, 'Integration steps per servo period.', low=1, high=10000),
    ParamSpec('max_speed', [2.0, 6.0], 'Limits on |V| (m/s) and |omega| (rad/s).', length=2,
              positive_elements=True),
    ParamSpec('publish_features', True,
              'Publish the exact projections on /camera/features (false: let the extractor).'),
    ParamSpec('publish_image', False, 'Publish the rendered camera image on /camera/image_raw.'),
    ParamSpec('image_noise', 0.0, 'Gaussian pixel noise of the rendered image (grey levels).',
              low=0.0, high=100.0),
    ParamSpec('demonstration_bag', '',
              'Bag recorded by ilc_teach whose /camera/features is the taught trajectory '
              "('': the built-in teacher's demonstration)."),
)

# The learning settings are read-only: they shape the per-sample memory (deadzone widths,
# kernels, estimates), so they are set at start-up (YAML or -p), not changed mid-run.
VISUAL_CONTROLLER_PARAMS = (
    ParamSpec('camera_frame', 'camera', 'Frame id of the static camera.', read_only=True),
    ParamSpec('coordinates', 'normalized',
              'Image coordinates in the control equations: normalized (unit focal length, as '
              '(24) is written) or pixel (then eps0 is in pixels and the depth learning is '
              'f^2 times stronger).', choices=('normalized', 'pixel'), read_only=True),
    ParamSpec('Kd', 10.0, 'Feedback gain K_d (1/s).', low=0.0, open_low=True, high=1000.0,
              read_only=True),
    ParamSpec('gain', 10.0, 'Learning gain F of (13) ("F = diag[10]").', low=0.0,
              open_low=True, high=1000.0, read_only=True),
    ParamSpec('kernel', 'lowpass', 'Learning kernel: lowpass (13) or p (P-type).',
              choices=('lowpass', 'p'), read_only=True),
    ParamSpec('a', 0.2, 'Low-pass coefficient a; F(z) must be positive real: 0 < a < 1/3.',
              low=0.0, open_low=True, high=1.0, read_only=True),
    ParamSpec('learning_error', 'current',
              'Error learned from: current trial (13) or previous trial (12).',
              choices=('current', 'previous'), read_only=True),
    ParamSpec('deadzone', 'exponential', 'Deadzone width: exponential (19-21) or quadratic '
              '(16-17).', choices=('exponential', 'quadratic'), read_only=True),
    ParamSpec('eps0', 0.12, 'Initial deadzone width (normalized image units).', low=0.0,
              open_low=True, high=10.0, read_only=True),
    ParamSpec('T_quadratic', 1.0, 'Run-up time T of the quadratic deadzone (s).', low=0.0,
              open_low=True, high=100.0, read_only=True),
    ParamSpec('delta_max', 0.001, '|delta|_max of Theorem 2.', low=0.0, high=1.0, read_only=True),
    ParamSpec('G', 50.0, 'Depth-learning gain G_jm.', low=0.0, open_low=True, high=1e6,
              read_only=True),
    ParamSpec('prior', list(_PRIOR), 'Prior (28) of P1, P2, P3 in the tool frame (m).',
              length=9, read_only=True),
    ParamSpec('box', 0.05, 'Bound Delta of the prior box (m).', low=0.0, open_low=True,
              high=10.0, read_only=True),
    ParamSpec('learn_depth', True, 'Learn the feature points (false: the prior depths).',
              read_only=True),
    ParamSpec('learning_enabled', True, 'Learn after each trial (false: feedback only).',
              read_only=True),
    ParamSpec('det_min', 1e-9, 'Stop commanding when |det J-hat| falls below this.', low=0.0,
              high=1e6, read_only=True),
    ParamSpec('q_cutoff', 0.0, 'Remedy: zero-phase low-pass of u_l after each trial, Hz '
              "(0: the paper's law).", low=0.0, high=1000.0, read_only=True),
    ParamSpec('depth_leak', 0.0, 'Remedy: pull the estimates back to the prior by this '
              "fraction per trial (0: the paper's law).", low=0.0, high=0.999, read_only=True),
    ParamSpec('depth_update', 'previous',
              'Depths used in trial i: learned up to trial i-1 (previous) or including the '
              'current sample (current).', choices=('previous', 'current'), read_only=True),
    ParamSpec('memory_path', '', 'Memory file (.npz); empty: keep the memory in RAM only.'),
    ParamSpec('memory_mode', 'auto',
              'auto: resume from memory_path if it exists; resume: it must exist; new: it '
              'must not exist.', choices=('auto', 'resume', 'new'), read_only=True),
    ParamSpec('pending_timeout', 5.0,
              "Seconds (wall) a sample waits for its trial's reference or status.",
              low=0.0, open_low=True, high=3600.0),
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
    ParamSpec('memory_path', '', 'Memory file (.npz); empty: keep the memory in RAM only.'),
    ParamSpec('memory_mode', 'auto',
              'auto: resume from memory_path if it exists, else start fresh; resume: the file '
              'must exist; new: the file must not exist.', choices=('auto', 'resume', 'new'),
              read_only=True),
    ParamSpec('memory_keep_trials', 0,
              'Keep per-sample arrays of only the last N trials in the memory (0: all).',
              low=0, high=1000000),
    ParamSpec('publish_effort_controller', False,
              'Also publish std_msgs/Float64MultiArray on /effort_controller/commands.'),
    ParamSpec('check_convergence', True,
              "Evaluate the Theorem's sufficient conditions at start and on gain changes."),
    ParamSpec('pending_timeout', 5.0,
              "Seconds (wall) a sample waits for its trial's reference or status before it is "
              'dropped with an error.', low=0.0, open_low=True, high=3600.0),
)

EXTRACTOR_PARAMS = (
    ParamSpec('marker_radius_px', 6.0, 'Radius of the markers in the image (px).', low=0.5,
              high=200.0),
    ParamSpec('threshold', 100, 'Colour-difference threshold (grey levels).', low=1, high=254),
    ParamSpec('min_area_ratio', 0.6,
              'A blob smaller than this fraction of a whole marker counts as not found.',
              low=0.0, open_low=True, high=1.0),
)

RECORDER_PARAMS = (
    ParamSpec('bag_path', '', 'Bag folder to create (empty: bags/<time>_ilc).'),
    ParamSpec('chunk_size', 262144, 'MCAP chunk size (bytes).', low=1024, high=1 << 30),
)


def descriptor(spec):
    """Build the rclpy ``ParameterDescriptor`` for a spec (imports rclpy)."""
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor)
    text = spec.description
    if spec.choices:
        text += f' One of {list(spec.choices)}.'
    d = ParameterDescriptor(description=text, read_only=spec.read_only)
    if spec.low is not None and spec.high is not None and not spec.open_low:
        if isinstance(spec.default, bool):
            pass
        elif isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                            step=0)]
        elif isinstance(spec.default, float):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    if spec.open_low or (spec.low is not None and spec.high is None):
        d.additional_constraints = check_bounds_text(spec)
    return d


def check_bounds_text(spec):
    """Human-readable constraint text for the descriptor."""
    lo = '(' if spec.open_low else '['
    hi = 'inf)' if spec.high is None else f'{spec.high}]'
    return f'in {lo}{spec.low}, {hi}'


def spec_table(specs):
    """``{name: spec}``."""
    return {s.name: s for s in specs}
