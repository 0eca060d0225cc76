# Kuc, Nam, Lee (1991): iterative learning control of a PUMA 560 (joints 1-3).
# Generated from the parameter tables of system kuc1991 by
# scripts/make_config.py; a test checks that the values equal the defaults.
# Sections are keyed /**/<node>: they apply in any namespace.
# Use with:  kuc1991_plant --ros-args --params-file config/kuc1991.yaml  (and the other nodes)
#            ilc_experiment kuc1991 --params config/kuc1991.yaml
#            ros2 launch ilc_ros system.launch.py system:=kuc1991 params_file:=...
/**/kuc1991_plant:
  ros__parameters:
    joint_names: [joint1, joint2, joint3]  # Names of the simulated joints, in model order.
    trajectory: kuc1991           # Desired trajectory (section IV of Kuc, Nam, Lee). One of
                                  # ['kuc1991'].
    t_f: 6.0                      # Trial duration t_f (s); a whole number of samples dt.
    dt: 0.005                     # Sample (servo) period (s): the command is held over each
                                  # sample.
    mode: lockstep                # lockstep: step when the command for the current sample arrives;
                                  # realtime: step on a wall timer at dt, holding the latest
                                  # command. One of ['lockstep', 'realtime'].
    command_timeout: 2.0          # Lockstep: seconds (wall) to wait for a command before aborting
                                  # the trial.
    n_trials: 80                  # Trials to run, then stop (0: run until stopped).
    exit_when_done: false         # Shut the node down after the last trial.
    min_subscribers: 1            # Wait until joint_states has this many subscribers and
                                  # joint_commands a publisher before the first trial.
    startup_timeout: 60.0         # Seconds (wall) to wait for subscribers before starting anyway
                                  # (0: forever).
    max_consecutive_aborts: 10    # Stop the run (with an ERROR run status) after this many aborted
                                  # trials in a row (0: never stop).
    substeps: 1                   # RK4 steps per sample period (1 as in the paper).
    payload_mass: 5.0             # Payload (kg), a point mass at the wrist centre.
    payload_first_trial: 51       # First trial with the payload (0: never).
    disturbance_amplitude: [0.0, 0.0, 0.0]  # Repetitive disturbance T_a = offset + amplitude sin(2
                                            # pi f t + phase): amplitude per joint (N m).
    disturbance_frequency: [0.0, 0.0, 0.0]  # Disturbance frequency per joint (Hz).
    disturbance_phase: [0.0, 0.0, 0.0]  # Disturbance phase per joint (rad).
    disturbance_offset: [0.0, 0.0, 0.0]  # Disturbance offset per joint (N m).
    torque_limits: [97.6, 186.4, 89.4]  # Actuator torque limits (N m), enforced on every command.
/**/kuc1991_controller:
  ros__parameters:
    joint_names: [joint1, joint2, joint3]  # Names of the simulated joints, in model order.
    K: [100.0, 200.0, 100.0]      # Position gains K (N m/rad), diagonal, > 0.
    L: [30.0, 70.0, 30.0]         # Velocity gains L (N m s/rad), diagonal, > 0.
    beta: [0.6, 0.6, 0.6]         # Training factor beta per joint, in (0, 2).
    shift: 1                      # Update time shift (samples): H(k) += beta T_e(k + shift); 1 is
                                  # the sampled-data form, 0 the literal same-sample rule (its
                                  # first sample never learns and its velocity error stalls; it can
                                  # diverge on stiff plants).
    learning_enabled: true        # Learn after each trial (false: PD feedback only).
    memory_keep_trials: 0         # Keep per-sample arrays of only the last N trials in the memory
                                  # (0: all).
    publish_effort_controller: false  # Also publish std_msgs/Float64MultiArray on
                                      # effort_controller/commands.
    check_convergence: true       # Evaluate the law's sufficient convergence conditions at start
                                  # and on gain changes (kuc: the Theorem; pd_q: the Q-filter's
                                  # monotone-convergence condition; norm_optimal: the predicted
                                  # cost of each update is reported instead).
    law: kuc                      # Learning law: kuc (Kuc-Nam-Lee: H += beta T_e(k + shift)),
                                  # norm_optimal (Amann-Owens-Rogers norm-optimal ILC on the lifted
                                  # closed loop linearised along the reference) or pd_q (Q-filtered
                                  # PD-type ILC). The feedback T_e = K e + L de is the same for all
                                  # three. One of ['kuc', 'norm_optimal', 'pd_q'].
    model_error: 0.0              # Relative error of the model of the PUMA 560 the law uses
                                  # (norm_optimal"s lifted model, pd_q's convergence check; the kuc
                                  # law uses none): every link mass and rotational inertia (about
                                  # the centre of mass, which stays where it is) and every armature
                                  # are scaled by (1 + model_error); kinematics, gravity and limits
                                  # stay exact. 0.2: the law assumes a 20 % heavier arm. The
                                  # payload is never in the model.
    noilc_q_e: [10000.0, 40000.0, 10000.0]  # norm_optimal: weight Q of the position error per
                                            # joint (1/rad^2) at every sample 1..N in ||e||_Q^2 +
                                            # ||dH||_R^2, >= 0. K^2: an error costs what the
                                            # squared feedback torque K e would. Unset: derived
                                            # from the gains (K^2).
    noilc_q_de: [900.0, 4900.0, 900.0]  # norm_optimal: weight Q of the velocity error per joint
                                        # (s^2/rad^2), >= 0. Unset: derived from the gains (L^2).
    noilc_r: [0.01, 0.01, 0.01]   # norm_optimal: weight R of the change of the feedforward between
                                  # trials per joint (1/(N m)^2), > 0: the trade-off; smaller
                                  # learns faster and trusts the model more. Unset: derived from
                                  # the gains (0.01).
    pdq_kp: [60.0, 120.0, 60.0]   # pd_q: learning gain on the position error e(k + shift) per
                                  # joint (N m/rad), >= 0. Unset: derived from the gains (beta K).
    pdq_kd: [18.0, 42.0, 18.0]    # pd_q: learning gain on the velocity error de(k + shift) per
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
/**/trial_recorder:
  ros__parameters:
    system: kuc1991               # System whose topics and node settings are recorded (a name of
                                  # the registry, ilc_ros.systems).
    bag_path: ''                  # Bag folder to create (empty: bags/<time>_<system>).
    chunk_size: 262144            # MCAP chunk size (bytes).
