"""Parameter tables of the Jiang-Unbehauen system: the one source of every setting.

The defaults are the paper's section IV settings (with the decisions the README lists where the
paper is open). ``config/jiang2002.yaml`` equals these defaults (a test checks it), the nodes
declare them, and the batch run starts from them.
"""

from ilc_ros.core.params import controller_params, ParamSpec, trial_params

FEATURE_NAMES = ('p1_u', 'p1_v', 'p2_u', 'p2_v', 'p3_u', 'p3_v')
_TRUE_POINTS = [0.12, 0.07, 0.01, 0.075, 0.02, 0.13, 0.03, 0.11, 0.08]
_PRIOR = [0.1, 0.1, 0.0, 0.1, 0.0, 0.1, 0.0, 0.1, 0.1]
_TAUGHT = ('the taught image trajectory (the reference the controller learns) is made from '
           'it')
_FRAME = 'the twists are published in it'
_UNITS = 'the memory (learned terms, deadzone) is in these units'
_PRIOR_WHY = 'the depth estimates start from it and are kept in the memory'
_FIRST = "it is the first trial's learned term u_l(t, 0)"

PLANT_PARAMS = trial_params(5.0, 0.02, 10, 'camera/features',
                            'servo_node/delta_twist_cmds') + (
    ParamSpec('camera_frame', 'camera', 'Frame id of the static camera (twists must use it).',
              applies='start_only', why=_FRAME),
    ParamSpec('focal_mm', 16.0, 'Lens focal length (mm).', low=0.0, open_low=True, high=1000.0,
              applies='start_only', why=_TAUGHT),
    ParamSpec('pixel_um', 10.0, 'Pixel pitch (um).', low=0.0, open_low=True, high=1000.0,
              applies='start_only', why=_TAUGHT),
    ParamSpec('image_width', 640, 'Image width (px).', low=16, high=10000,
              applies='start_only', why=_TAUGHT),
    ParamSpec('image_height', 480, 'Image height (px).', low=16, high=10000,
              applies='start_only', why=_TAUGHT),
    ParamSpec('distortion', [0.0] * 5, 'Lens distortion k1, k2, p1, p2, k3 (OpenCV).',
              length=5,
              applies='start_only', why=_TAUGHT),
    ParamSpec('points_t', list(_TRUE_POINTS),
              'True P1, P2, P3 in the tool frame (m), 9 values (unknown to the controller).',
              length=9,
              applies='start_only', why=_TAUGHT),
    ParamSpec('initial_error', 0.05,
              'Random initial error of the tool origin, +- m per axis, per trial.', low=0.0,
              high=1.0),
    ParamSpec('seed', 0, 'Seed of the initial errors (each trial draws from (seed, trial)).',
              low=0, high=2 ** 31 - 1),
    ParamSpec('carrier', 'free',
              'What moves the tool: free (the twist integrated on SE(3)) or puma560 (the 6-DOF '
              'arm, damped least-squares resolved rate with joint limits; also publishes '
              'joint_states).', choices=('free', 'puma560'),
              applies='start_only', why=_TAUGHT),
    ParamSpec('substeps', 10, 'Integration steps per servo period.', low=1, high=10000),
    ParamSpec('max_speed', [2.0, 6.0], 'Limits on |V| (m/s) and |omega| (rad/s).', length=2,
              positive_elements=True),
    ParamSpec('publish_features', True,
              'Publish the exact projections on camera/features (false: let the extractor).'),
    ParamSpec('publish_image', False, 'Publish the rendered camera image on camera/image_raw.'),
    ParamSpec('image_noise', 0.0, 'Gaussian pixel noise of the rendered image (grey levels).',
              low=0.0, high=100.0),
    ParamSpec('demonstration_bag', '',
              'Bag recorded by ilc_teach whose camera/features is the taught trajectory '
              "('': the built-in teacher's demonstration).", applies='start_only', why=_TAUGHT),
)

# The gains and learning settings take effect at the next trial (the controller is rebuilt
# from its memory then); what anchors the memory (units, prior, initial estimates) is start-only.
CONTROLLER_PARAMS = (
    ParamSpec('camera_frame', 'camera', 'Frame id of the static camera.', applies='start_only',
              why=_FRAME),
    ParamSpec('coordinates', 'normalized',
              'Image coordinates in the control equations: normalized (unit focal length, as '
              '(24) is written) or pixel (then eps0 is in pixels and the depth learning is '
              'f^2 times stronger).', choices=('normalized', 'pixel'), applies='start_only',
              why=_UNITS),
    ParamSpec('Kd', 10.0, 'Feedback gain K_d (1/s).', low=0.0, open_low=True, high=1000.0),
    ParamSpec('gain', 10.0, 'Learning gain F of (13) ("F = diag[10]").', low=0.0,
              open_low=True, high=1000.0),
    ParamSpec('kernel', 'lowpass', 'Learning kernel: lowpass (13) or p (P-type).',
              choices=('lowpass', 'p')),
    ParamSpec('a', 0.2, 'Low-pass coefficient a; F(z) must be positive real: 0 < a < 1/3.',
              low=0.0, open_low=True, high=1.0),
    ParamSpec('learning_error', 'current',
              'Error learned from: current trial (13) or previous trial (12).',
              choices=('current', 'previous')),
    ParamSpec('deadzone', 'exponential', 'Deadzone width: exponential (19-21) or quadratic '
              '(16-17).', choices=('exponential', 'quadratic')),
    ParamSpec('eps0', 0.12, 'Initial deadzone width (normalized image units; pixels with '
              'coordinates pixel).', low=0.0, open_low=True, high=10000.0),
    ParamSpec('T_quadratic', 1.0, 'Run-up time T of the quadratic deadzone (s).', low=0.0,
              open_low=True, high=100.0),
    ParamSpec('delta_max', 0.001, '|delta|_max of Theorem 2 (normalized image units; pixels with '
              'coordinates pixel).', low=0.0, high=1000.0),
    ParamSpec('G', 50.0, 'Depth-learning gain G_jm.', low=0.0, open_low=True, high=1e6),
    ParamSpec('prior', list(_PRIOR), 'Prior (28) of P1, P2, P3 in the tool frame (m).',
              length=9, applies='start_only',
              why=_PRIOR_WHY),
    ParamSpec('box', 0.05, 'Bound Delta of the prior box (m).', low=0.0, open_low=True,
              high=10.0),
    ParamSpec('learn_depth', True, 'Learn the feature points (false: the prior depths).'),
    ParamSpec('learning_enabled', True, 'Learn after each trial (false: feedback only).'),
    ParamSpec('det_min', 1e-9, 'Stop commanding when |det J-hat| falls below this.', low=0.0,
              high=1e6),
    ParamSpec('q_cutoff', 0.0, 'Remedy: zero-phase low-pass of u_l after each trial, Hz '
              "(0: the paper's law).", low=0.0, high=1000.0),
    ParamSpec('depth_leak', 0.0, 'Remedy: pull the estimates back to the prior by this '
              "fraction per trial (0: the paper's law).", low=0.0, high=0.999),
    ParamSpec('depth_update', 'previous',
              'Depths used in trial i: learned up to trial i-1 (previous) or including the '
              'current sample (current).', choices=('previous', 'current')),
    ParamSpec('depth_pairing', 'aligned',
              "Where the depth step from s_D(k) and the twist T'(k-1) goes: to P-hat(k-1), the "
              'estimate that twist was computed with (aligned), or to P-hat(k) (legacy).',
              choices=('aligned', 'legacy')),
    ParamSpec('learning_shift', 0, 'Variant: store W from s_D(k + shift) after the trial (the '
              "one-sample lead; 0: the paper's (13) stored as is).", low=0, high=10),
    ParamSpec('feedforward', 'none', 'Variant: u_l(t, 0) = dp_d/dt of the taught trajectory '
              "(reference) instead of 0 (none, the paper's (6)).",
              choices=('none', 'reference'), applies='start_only',
              why=_FIRST),
    ParamSpec('delta_smooth', 0.0, 'Variant: boundary layer of sgn(g_j) in the robust term of '
              "Theorem 2, in image units (0: sgn, the paper's).", low=0.0, high=1.0),
    ParamSpec('det_rel_min', 1e-3, 'Stop commanding when |det J-hat| falls below this times '
              '|det J| with the prior depths at the same points (0: off).', low=0.0,
              high=0.999),
    ParamSpec('jacobian', 'estimated',
              'Depths in J-hat: estimated (the paper: learned or prior) or true (a baseline: the '
              'true points true_points carried by the measured tool pose, which a real '
              'controller does not know).', choices=('estimated', 'true'), applies='immediately'),
    ParamSpec('true_points', list(_TRUE_POINTS),
              'True P1, P2, P3 in the tool frame (m), used only by jacobian = true.', length=9,
              applies='immediately'),
    ParamSpec('random_prior', False, 'Initial estimates drawn uniformly inside the box '
              '(seeded by prior_seed) instead of the prior (28).', applies='start_only',
              why=_PRIOR_WHY),
    ParamSpec('prior_seed', 0, 'Seed of random_prior.', low=0, high=2 ** 31 - 1,
              applies='start_only',
              why=_PRIOR_WHY),
    *controller_params(),
)

EXTRACTOR_PARAMS = (          # read at every image: a set takes effect at the next one
    ParamSpec('marker_radius_px', 6.0, 'Radius of the markers in the image (px).', low=0.5,
              high=200.0, applies='immediately'),
    ParamSpec('threshold', 100, 'Colour-difference threshold (grey levels).', low=1, high=254,
              applies='immediately'),
    ParamSpec('min_area_ratio', 0.6,
              'A blob smaller than this fraction of a whole marker counts as not found.',
              low=0.0, open_low=True, high=1.0, applies='immediately'),
)
