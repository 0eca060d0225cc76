# Jiang, Unbehauen (2002): visual servoing with iterative learning control.
# Generated from the parameter tables of system jiang2002 by
# scripts/make_config.py; a test checks that the values equal the defaults.
# Sections are keyed /**/<node>: they apply in any namespace.
# Use with:  jiang2002_plant --ros-args --params-file config/jiang2002.yaml  (and the other nodes)
#            ilc_experiment jiang2002 --params config/jiang2002.yaml
#            ros2 launch ilc_ros system.launch.py system:=jiang2002 params_file:=...
/**/jiang2002_plant:
  ros__parameters:
    t_f: 5.0                      # Trial duration t_f (s); a whole number of samples dt.
    dt: 0.02                      # Sample (servo) period (s): the command is held over each
                                  # sample.
    mode: lockstep                # lockstep: step when the command for the current sample arrives;
                                  # realtime: step on a wall timer at dt, holding the latest
                                  # command. One of ['lockstep', 'realtime'].
    command_timeout: 2.0          # Lockstep: seconds (wall) to wait for a command before aborting
                                  # the trial.
    n_trials: 10                  # Trials to run, then stop (0: run until stopped).
    exit_when_done: false         # Shut the node down after the last trial.
    min_subscribers: 1            # Wait until camera/features has this many subscribers and
                                  # servo_node/delta_twist_cmds a publisher before the first trial.
    startup_timeout: 60.0         # Seconds (wall) to wait for subscribers before starting anyway
                                  # (0: forever).
    max_consecutive_aborts: 10    # Stop the run (with an ERROR run status) after this many aborted
                                  # trials in a row (0: never stop).
    camera_frame: camera          # Frame id of the static camera (twists must use it).
    focal_mm: 16.0                # Lens focal length (mm).
    pixel_um: 10.0                # Pixel pitch (um).
    image_width: 640              # Image width (px).
    image_height: 480             # Image height (px).
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]  # Lens distortion k1, k2, p1, p2, k3 (OpenCV).
    points_t: [0.12, 0.07, 0.01, 0.075, 0.02, 0.13, 0.03, 0.11, 0.08]  # True P1, P2, P3 in the tool
                                                                       # frame (m), 9 values (unknown
                                                                       # to the controller).
    initial_error: 0.05           # Random initial error of the tool origin, +- m per axis, per
                                  # trial.
    seed: 0                       # Seed of the initial errors (each trial draws from (seed,
                                  # trial)).
    carrier: free                 # What moves the tool: free (the twist integrated on SE(3)) or
                                  # puma560 (the 6-DOF arm, damped least-squares resolved rate with
                                  # joint limits; also publishes joint_states). One of ['free',
                                  # 'puma560'].
    substeps: 10                  # Integration steps per servo period.
    max_speed: [2.0, 6.0]         # Limits on |V| (m/s) and |omega| (rad/s).
    publish_features: true        # Publish the exact projections on camera/features (false: let
                                  # the extractor).
    publish_image: false          # Publish the rendered camera image on camera/image_raw.
    image_noise: 0.0              # Gaussian pixel noise of the rendered image (grey levels).
    demonstration_bag: ''         # Bag recorded by ilc_teach whose camera/features is the taught
                                  # trajectory ('': the built-in teacher's demonstration).
/**/jiang2002_controller:
  ros__parameters:
    camera_frame: camera          # Frame id of the static camera.
    coordinates: normalized       # Image coordinates in the control equations: normalized (unit
                                  # focal length, as (24) is written) or pixel (then eps0 is in
                                  # pixels and the depth learning is f^2 times stronger). One of
                                  # ['normalized', 'pixel'].
    Kd: 10.0                      # Feedback gain K_d (1/s).
    gain: 10.0                    # Learning gain F of (13) ("F = diag[10]").
    kernel: lowpass               # Learning kernel: lowpass (13) or p (P-type). One of ['lowpass',
                                  # 'p'].
    a: 0.2                        # Low-pass coefficient a; F(z) must be positive real: 0 < a <
                                  # 1/3.
    learning_error: current       # Error learned from: current trial (13) or previous trial (12).
                                  # One of ['current', 'previous'].
    deadzone: exponential         # Deadzone width: exponential (19-21) or quadratic (16-17). One
                                  # of ['exponential', 'quadratic'].
    eps0: 0.12                    # Initial deadzone width (normalized image units; pixels with
                                  # coordinates pixel).
    T_quadratic: 1.0              # Run-up time T of the quadratic deadzone (s).
    delta_max: 0.001              # |delta|_max of Theorem 2 (normalized image units; pixels with
                                  # coordinates pixel).
    G: 50.0                       # Depth-learning gain G_jm.
    prior: [0.1, 0.1, 0.0, 0.1, 0.0, 0.1, 0.0, 0.1, 0.1]  # Prior (28) of P1, P2, P3 in the tool
                                                          # frame (m).
    box: 0.05                     # Bound Delta of the prior box (m).
    learn_depth: true             # Learn the feature points (false: the prior depths).
    learning_enabled: true        # Learn after each trial (false: feedback only).
    det_min: 1.0e-09              # Stop commanding when |det J-hat| falls below this.
    q_cutoff: 0.0                 # Remedy: zero-phase low-pass of u_l after each trial, Hz (0: the
                                  # paper's law).
    depth_leak: 0.0               # Remedy: pull the estimates back to the prior by this fraction
                                  # per trial (0: the paper's law).
    depth_update: previous        # Depths used in trial i: learned up to trial i-1 (previous) or
                                  # including the current sample (current). One of ['previous',
                                  # 'current'].
    depth_pairing: aligned        # Where the depth step from s_D(k) and the twist T'(k-1) goes: to
                                  # P-hat(k-1), the estimate that twist was computed with
                                  # (aligned), or to P-hat(k) (legacy). One of ['aligned',
                                  # 'legacy'].
    learning_shift: 0             # Variant: store W from s_D(k + shift) after the trial (the one-
                                  # sample lead; 0: the paper's (13) stored as is).
    feedforward: none             # Variant: u_l(t, 0) = dp_d/dt of the taught trajectory
                                  # (reference) instead of 0 (none, the paper's (6)). One of
                                  # ['none', 'reference'].
    delta_smooth: 0.0             # Variant: boundary layer of sgn(g_j) in the robust term of
                                  # Theorem 2, in image units (0: sgn, the paper's).
    det_rel_min: 0.001            # Stop commanding when |det J-hat| falls below this times |det J|
                                  # with the prior depths at the same points (0: off).
    jacobian: estimated           # Depths in J-hat: estimated (the paper: learned or prior) or
                                  # true (a baseline: the true points true_points carried by the
                                  # measured tool pose, which a real controller does not know). One
                                  # of ['estimated', 'true'].
    true_points: [0.12, 0.07, 0.01, 0.075, 0.02, 0.13, 0.03, 0.11, 0.08]  # True P1, P2, P3 in the tool
                                                                          # frame (m), used only by
                                                                          # jacobian = true.
    random_prior: false           # Initial estimates drawn uniformly inside the box (seeded by
                                  # prior_seed) instead of the prior (28).
    prior_seed: 0                 # Seed of random_prior.
    memory_path: ''               # Memory file (.npz); empty: keep the memory in RAM only.
    memory_mode: auto             # auto: resume from memory_path if it exists, else start fresh;
                                  # resume: the file must exist; new: the file must not exist. One
                                  # of ['auto', 'resume', 'new'].
    pending_timeout: 5.0          # Seconds (wall) a sample waits for its trial's reference, and a
                                  # closed trial for the plant's verdict, before it is dropped with
                                  # an error.
    gap_timeout: 0.5              # Seconds (wall) a sample ahead of the awaited one waits for the
                                  # missing samples before it is answered anyway (the trial is then
                                  # not learned from); keep it below the plant's command_timeout.
    managed: false                # Start as a managed (lifecycle) node: wait unconfigured for ros2
                                  # lifecycle (or a lifecycle manager) to configure (load the model
                                  # and memory) and activate it. false: configure and activate at
                                  # start-up, as ros2 run expects (the lifecycle services work
                                  # either way).
/**/jiang2002_features:
  ros__parameters:
    marker_radius_px: 6.0         # Radius of the markers in the image (px).
    threshold: 100                # Colour-difference threshold (grey levels).
    min_area_ratio: 0.6           # A blob smaller than this fraction of a whole marker counts as
                                  # not found.
/**/trial_recorder:
  ros__parameters:
    system: jiang2002             # System whose topics and node settings are recorded (a name of
                                  # the registry, ilc_ros.systems).
    bag_path: ''                  # Bag folder to create (empty: bags/<time>_<system>).
    chunk_size: 262144            # MCAP chunk size (bytes).
