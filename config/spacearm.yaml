# Walker, Wee (1991): space manipulator with reaction wheels, passivity-based adaptive control vs computed torque vs ILC.
# Generated from the parameter tables of system spacearm by
# scripts/make_config.py; a test checks that the values equal the defaults.
# Sections are keyed /**/<node>: they apply in any namespace.
# Use with:  spacearm_plant --ros-args --params-file config/spacearm.yaml  (and the other nodes)
#            ilc_experiment spacearm --params config/spacearm.yaml
#            ros2 launch ilc_ros system.launch.py system:=spacearm params_file:=...
/**/spacearm_plant:
  ros__parameters:
    n_links: 3                    # Arm joints n (1..64); joint names arm_joint1..n, then wheel_x,
                                  # wheel_y, wheel_z.
    trajectory: quadratic         # Desired arm trajectory: quadratic q_0 + delta (t/t_f)^2 (the
                                  # paper's "quadratic polynomial") or quadratic_rest (two
                                  # quadratic pieces, rest to rest). The base attitude is held at
                                  # its initial value. One of ['quadratic', 'quadratic_rest'].
    arm_start: [0.0, 0.5, -1.0]   # Arm start q_0 (rad), cycled over the joints.
    arm_delta: [0.5, -0.6, 0.9]   # Arm motion delta over the trial (rad), cycled over the joints.
    t_f: 8.0                      # Trial duration t_f (s); a whole number of samples dt.
    dt: 0.005                     # Sample (servo) period (s): the command is held over each
                                  # sample.
    mode: lockstep                # lockstep: step when the command for the current sample arrives;
                                  # realtime: step on a wall timer at dt, holding the latest
                                  # command. One of ['lockstep', 'realtime'].
    command_timeout: 2.0          # Lockstep: seconds (wall) to wait for a command before aborting
                                  # the trial.
    n_trials: 20                  # Trials to run, then stop (0: run until stopped).
    exit_when_done: false         # Shut the node down after the last trial.
    min_subscribers: 1            # Wait until joint_states has this many subscribers and
                                  # joint_commands a publisher before the first trial.
    startup_timeout: 60.0         # Seconds (wall) to wait for subscribers before starting anyway
                                  # (0: forever).
    max_consecutive_aborts: 10    # Stop the run (with an ERROR run status) after this many aborted
                                  # trials in a row (0: never stop).
    substeps: 1                   # RK4 (Munthe-Kaas) steps per sample period.
    payload_mass: 20.0            # Payload (kg) held at the arm tip; the controllers do not know
                                  # it.
    reach: 3.0                    # Arm reach (m), split equally over the links.
    arm_mass: 30.0                # Arm mass (kg), split equally.
    arm_torque_limit: 60.0        # Arm joint torque limit (N m), enforced on every command.
    wheel_torque_limit: 10.0      # Reaction wheel torque limit (N m), enforced on every command.
    wheel_speed_limit: 600.0      # Reaction wheel speed limit (rad/s): no torque that would spin a
                                  # wheel faster.
/**/spacearm_controller:
  ros__parameters:
    n_links: 3                    # Arm joints n (1..64); joint names arm_joint1..n, then wheel_x,
                                  # wheel_y, wheel_z.
    controller: adaptive          # adaptive (passivity-based, Walker-Wee), computed_torque (the
                                  # same law, adaptation off: nominal parameters) or ilc (Kuc-Nam-
                                  # Lee). One of ['adaptive', 'computed_torque', 'ilc'].
    formulation: reduced          # Model of the model-based laws: reduced (the paper's: base
                                  # translation eliminated, O(n^2) pairwise parameters) or
                                  # measured_base (base linear velocity from base/odom,
                                  # acceleration by backward difference; O(n)). One of ['reduced',
                                  # 'measured_base'].
    Lambda: 2.0                   # s = de + Lambda e (1/s), every channel.
    KD_attitude: 400.0            # Feedback K_D on the base attitude channels (N m s/rad).
    KD_arm: [300.0, 200.00000000000003, 100.00000000000001]  # Feedback K_D per arm joint (N m
                                                             # s/rad); default 300.0 (1 - i/n),
                                                             # lowered for long arms until
                                                             # lambda_max(M^-1 K_D) dt <= 1
                                                             # (ilc_experiment --links N sets it).
    gamma: [50000.0, 10000.0, 10000.0, 1000.0]  # Adaptation gain per parameter group mass,
                                                # first_moment, inertia, pair.
    estimate_limit: 1000.0        # Runaway bound: an estimate this many group scales from nominal
                                  # stops the trial.
    leakage: 0.0                  # sigma-modification (1/s): the estimates leak toward nominal at
                                  # this rate; 0 is the paper's law (a leak bounds the drift of
                                  # long arms).
    K: [100.0, 200.0, 100.0, 100.0, 200.0, 100.0]  # ILC position gains K per channel (yaw, pitch,
                                                   # roll, arm...) (N m/rad).
    L: [30.0, 70.0, 30.0, 30.0, 70.0, 30.0]  # ILC velocity gains L per channel (N m s/rad).
    beta: [0.6, 0.6, 0.6, 0.6, 0.6, 0.6]  # ILC training factor per channel, (0, 2).
    shift: 1                      # ILC update time shift (samples).
    learning_enabled: true        # Carry what a trial learned (estimates or H) into the next.
    monitor: true                 # Report the Lyapunov function V per sample, the parameter error
                                  # and the model torque error (simulation diagnostics: they need
                                  # the true parameters, which the node reads from the
                                  # spacearm_plant parameters; never used by the law).
    reach: 3.0                    # Arm reach (m) of the controller's model: the geometry is known,
                                  # so the plant's.
    arm_mass: 30.0                # Arm mass (kg) the controller's prior derives from: 10 %
                                  # lighter, no payload, base inertia 10 % high, base centre of
                                  # mass at the frame origin (SpaceArmParams.nominal).
    memory_keep_trials: 0         # Keep per-trial arrays of only the last N trials in the memory
                                  # (0: all).
    memory_path: ''               # Memory file (.npz): the parameter estimates (adaptive,
                                  # computed_torque) or H (ilc); empty: keep the memory in RAM
                                  # only.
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
/**/trial_recorder:
  ros__parameters:
    system: spacearm              # System whose topics and node settings are recorded (a name of
                                  # the registry, ilc_ros.systems).
    bag_path: ''                  # Bag folder to create (empty: bags/<time>_<system>).
    chunk_size: 262144            # MCAP chunk size (bytes).
