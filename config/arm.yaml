# Any arm: joint-space ILC on a URDF robot (Pinocchio or MuJoCo).
# Generated from the parameter tables of system arm by
# scripts/make_config.py; a test checks that the values equal the defaults.
# Sections are keyed /**/<node>: they apply in any namespace.
# Use with:  arm_plant --ros-args --params-file config/arm.yaml  (and the other nodes)
#            ilc_experiment arm --params config/arm.yaml
#            ros2 launch ilc_ros system.launch.py system:=arm params_file:=...
/**/arm_plant:
  ros__parameters:
    robot: puma560                # Bundled robot (puma560, puma560_6dof, planar3; with pip install
                                  # ".[robots]" also ur5, panda, kinova, z1, so101, ...), used when
                                  # urdf_path and robot_description are empty.
    urdf_path: ''                 # URDF file of the robot (overrides robot).
    robot_description: ''         # URDF text of the robot, as robot_state_publisher takes it
                                  # (overrides urdf_path and robot).
    joints: []                    # Controlled joints, in URDF order. Unset: every actuated joint.
    locked_positions: []          # Positions (rad or m) of the actuated joints that are not
                                  # controlled, in URDF order (they are locked there: the reduced
                                  # model). Unset: 0, or the middle of the range when 0 is outside
                                  # it.
    armature: []                  # Rotor inertia per controlled joint (kg m^2; URDF has none),
                                  # applied by both engines. Unset: the bundled robot's (puma560:
                                  # Kuc-Nam-Lee's), else 0.
    effort_limits: []             # Effort limit per controlled joint (N m or N). Unset: the limits
                                  # of the URDF.
    interface: trial              # trial: the package's trial protocol (the lockstep plant sends
                                  # references and verdicts); ros2_control: a robot that knows
                                  # nothing of trials, effort commands on
                                  # <command_controller>/commands (std_msgs/Float64MultiArray,
                                  # forward_command_controller); jtc: a position-controlled robot,
                                  # one trajectory_msgs/JointTrajectory per trial on
                                  # <jtc_controller>/joint_trajectory
                                  # (joint_trajectory_controller). One of ['trial', 'ros2_control',
                                  # 'jtc'].
    command_controller: effort_controller  # ros2_control: the forward_command_controller whose
                                           # <name>/commands takes the efforts (one value per
                                           # controlled joint, in the order of joints).
    jtc_controller: joint_trajectory_controller  # jtc: the joint_trajectory_controller whose
                                                 # <name>/joint_trajectory takes the trials.
    rate: 250.0                   # ros2_control/jtc: the robot free-runs on the wall clock at this
                                  # rate (Hz): joint_states, the held command, the JTC emulation.
    initial_positions: []         # ros2_control/jtc: where the robot starts (rad or m, per
                                  # controlled joint). Unset: its home pose, else the middle of the
                                  # ranges.
    jtc_bandwidth: 4.0            # jtc: bandwidth (Hz) of the emulated drive's PD + gravity
                                  # position loop (its lag is what the learning removes).
    trajectory: default           # Desired trajectory: a named one (default: a smooth excitation
                                  # within the robot's limits; kuc1991: the Kuc-Nam-Lee cosines,
                                  # for joints 1-3), a trajectory_msgs/JointTrajectory YAML file
                                  # (as ros2 topic pub takes it), or a bag folder whose
                                  # joint_states are a demonstration.
    engine: pinocchio             # Physics: pinocchio (ABA, RK4) or mujoco (the same URDF, its RK4
                                  # integrator at the same substeps). One of ['pinocchio',
                                  # 'mujoco'].
    t_f: 0.0                      # Trial duration (s); 0: the duration of the trajectory; else a
                                  # whole number of samples dt, at most that duration.
    dt: 0.005                     # Sample (servo) period (s): the command is held over each
                                  # sample.
    mode: lockstep                # lockstep: step when the command for the current sample arrives;
                                  # realtime: step on a wall timer at dt, holding the latest
                                  # command. One of ['lockstep', 'realtime'].
    command_timeout: 2.0          # Lockstep: seconds (wall) to wait for a command before aborting
                                  # the trial.
    n_trials: 30                  # Trials to run, then stop (0: run until stopped).
    exit_when_done: false         # Shut the node down after the last trial.
    min_subscribers: 1            # Wait until joint_states has this many subscribers and
                                  # joint_commands a publisher before the first trial.
    startup_timeout: 60.0         # Seconds (wall) to wait for subscribers before starting anyway
                                  # (0: forever).
    max_consecutive_aborts: 10    # Stop the run (with an ERROR run status) after this many aborted
                                  # trials in a row (0: never stop).
    substeps: 0                   # RK4 steps per sample period; 0: the fewest that keep both
                                  # engines stable on this robot at this dt (light links with URDF
                                  # damping need several).
/**/arm_controller:
  ros__parameters:
    robot: puma560                # Bundled robot (puma560, puma560_6dof, planar3; with pip install
                                  # ".[robots]" also ur5, panda, kinova, z1, so101, ...), used when
                                  # urdf_path and robot_description are empty.
    urdf_path: ''                 # URDF file of the robot (overrides robot).
    robot_description: ''         # URDF text of the robot, as robot_state_publisher takes it
                                  # (overrides urdf_path and robot).
    joints: []                    # Controlled joints, in URDF order. Unset: every actuated joint.
    locked_positions: []          # Positions (rad or m) of the actuated joints that are not
                                  # controlled, in URDF order (they are locked there: the reduced
                                  # model). Unset: 0, or the middle of the range when 0 is outside
                                  # it.
    armature: []                  # Rotor inertia per controlled joint (kg m^2; URDF has none),
                                  # applied by both engines. Unset: the bundled robot's (puma560:
                                  # Kuc-Nam-Lee's), else 0.
    effort_limits: []             # Effort limit per controlled joint (N m or N). Unset: the limits
                                  # of the URDF.
    K: []                         # Position gains K (N m/rad), diagonal, > 0. Unset: sized from
                                  # the model along the trajectory.
    L: []                         # Velocity gains L (N m s/rad), diagonal, > 0. Unset: sized from
                                  # the model along the trajectory.
    beta: []                      # Training factor beta per joint, in (0, 2).
    shift: 1                      # Update time shift (samples): H(k) += beta T_e(k + shift); 1 is
                                  # the sampled-data form, 0 the literal same-sample rule (its
                                  # first sample never learns and its velocity error stalls; it can
                                  # diverge on stiff plants).
    bandwidth: 2.0                # Closed-loop bandwidth (Hz) the unset gains are sized for (K = m
                                  # w^2, L = 2 z m w on the largest inertia of each joint along the
                                  # trajectory), lowered per joint where the sampled loop needs it.
    damping_ratio: 1.0            # Damping ratio z of the sized gains.
    initial_feedforward: zero     # Feedforward H of the first trial: zero (as Kuc, Nam and Lee
                                  # start: H^1 = 0), gravity (the gravity torques of the model
                                  # along the trajectory) or inverse_dynamics (the torques of the
                                  # model along it, damping included); learning then removes what
                                  # the model misses. A robot that sags out of its range in the
                                  # first trial without it needs gravity. One of ['zero',
                                  # 'gravity', 'inverse_dynamics'].
    learning_enabled: true        # Learn after each trial (false: PD feedback only).
    memory_keep_trials: 0         # Keep per-sample arrays of only the last N trials in the memory
                                  # (0: all).
    publish_effort_controller: false  # Also publish std_msgs/Float64MultiArray on
                                      # effort_controller/commands.
    check_convergence: true       # Evaluate the law's sufficient convergence conditions on the
                                  # robot's model at start and on gain changes.
    law: kuc                      # Learning law: kuc (Kuc-Nam-Lee: H += beta T_e(k + shift)),
                                  # norm_optimal (Amann-Owens-Rogers norm-optimal ILC on the lifted
                                  # closed loop linearised along the reference) or pd_q (Q-filtered
                                  # PD-type ILC). The feedback T_e = K e + L de is the same for all
                                  # three. One of ['kuc', 'norm_optimal', 'pd_q'].
    model_error: 0.0              # Relative error of the model of the robot the law uses
                                  # (norm_optimal"s lifted model, pd_q's convergence check; the kuc
                                  # law uses none): every link mass and rotational inertia (about
                                  # the centre of mass, which stays where it is) and every armature
                                  # are scaled by (1 + model_error); kinematics, gravity and limits
                                  # stay exact. 0.2: the law assumes a 20 % heavier arm.
    noilc_q_e: []                 # norm_optimal: weight Q of the position error per joint
                                  # (1/rad^2) at every sample 1..N in ||e||_Q^2 + ||dH||_R^2, >= 0.
                                  # K^2: an error costs what the squared feedback torque K e would.
                                  # Unset: derived from the gains (K^2).
    noilc_q_de: []                # norm_optimal: weight Q of the velocity error per joint
                                  # (s^2/rad^2), >= 0. Unset: derived from the gains (L^2).
    noilc_r: []                   # norm_optimal: weight R of the change of the feedforward between
                                  # trials per joint (1/(N m)^2), > 0: the trade-off; smaller
                                  # learns faster and trusts the model more. Unset: derived from
                                  # the gains (0.01).
    pdq_kp: []                    # pd_q: learning gain on the position error e(k + shift) per
                                  # joint (N m/rad), >= 0. Unset: derived from the gains (beta K).
    pdq_kd: []                    # pd_q: learning gain on the velocity error de(k + shift) per
                                  # joint (N m s/rad), >= 0. Unset: derived from the gains (beta
                                  # L).
    pdq_cutoff: 10.0              # pd_q: cutoff of the Q-filter (Hz), a Butterworth low-pass run
                                  # forward and backward (zero phase, -6 dB here); below the
                                  # Nyquist frequency 1/(2 dt).
    pdq_order: 2                  # pd_q: order of the one-way Butterworth Q-filter.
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
    interface: trial              # trial: the package's trial protocol (the lockstep plant sends
                                  # references and verdicts); ros2_control: a robot that knows
                                  # nothing of trials, effort commands on
                                  # <command_controller>/commands (std_msgs/Float64MultiArray,
                                  # forward_command_controller); jtc: a position-controlled robot,
                                  # one trajectory_msgs/JointTrajectory per trial on
                                  # <jtc_controller>/joint_trajectory
                                  # (joint_trajectory_controller). One of ['trial', 'ros2_control',
                                  # 'jtc'].
    command_controller: effort_controller  # ros2_control: the forward_command_controller whose
                                           # <name>/commands takes the efforts (one value per
                                           # controlled joint, in the order of joints).
    jtc_controller: joint_trajectory_controller  # jtc: the joint_trajectory_controller whose
                                                 # <name>/joint_trajectory takes the trials.
    trajectory: default           # ros2_control/jtc: the desired trajectory (as the plant
                                  # parameter of that name).
    dt: 0.004                     # ros2_control/jtc: the controller's period and the trial grid
                                  # (s).
    t_f: 0.0                      # ros2_control/jtc: trial duration (s); 0: that of the
                                  # trajectory.
    n_trials: 10                  # ros2_control/jtc: trials to run, then hold and exit.
    home_bandwidth: 2.0           # ros2_control/jtc: bandwidth (Hz) of the PD + gravity loop that
                                  # moves the robot to the start between trials and holds it.
    settle_position_tolerance: 0.002  # ros2_control/jtc: the robot is at the start when every
                                      # joint is this close (rad or m) ...
    settle_velocity_tolerance: 0.01  # ... and this slow (rad/s or m/s) ...
    settle_time: 0.5              # ... continuously for this long (s).
    home_timeout: 10.0            # ros2_control/jtc: a robot not settled this long (s) after the
                                  # move ends stops the run (held as on_stop says).
    max_late_ticks: 0.02          # ros2_control: a trial is learned from only if at most this
                                  # fraction of the controller's ticks came too late (the robot
                                  # held the previous command over those grid points).
    state_timeout: 0.5            # ros2_control/jtc: joint_states silent this long (s) stops the
                                  # run safely.
    on_stop: hold_position        # ros2_control: after the last trial, on a fault or on SIGINT:
                                  # hold_position (PD + gravity compensation about where the robot
                                  # is; the last command sent holds it) or zero_effort. One of
                                  # ['hold_position', 'zero_effort'].
    jtc_stride: 1                 # jtc: send every n-th grid point of a trial (and the last).
    reference_gain: 0.8           # jtc: learning gain L of r_(i+1)(k) = r_i(k) + L e_i(k + shift),
                                  # in (0, 1].
    reference_cutoff: 0.0         # jtc: cutoff (Hz) of a zero-phase Q-filter on the learned offset
                                  # (0: none).
    exit_when_done: true          # ros2_control/jtc: exit after the run (held).
/**/trial_recorder:
  ros__parameters:
    system: arm                   # System whose topics and node settings are recorded (a name of
                                  # the registry, ilc_ros.systems).
    bag_path: ''                  # Bag folder to create (empty: bags/<time>_<system>).
    chunk_size: 262144            # MCAP chunk size (bytes).
