# Kuc, Nam and Lee (1991), section IV: PUMA 560 joints 1-3, the paper's settings.
# Use with:  plant_sim --ros-args --params-file config/puma560_kuc.yaml
#            ilc_controller --ros-args --params-file config/puma560_kuc.yaml
plant_sim:
  ros__parameters:
    joint_names: [joint1, joint2, joint3]
    trajectory: kuc1991          # q_d(t) of section IV, 0 <= t <= t_f
    t_f: 6.0                     # s
    dt: 0.005                    # s, sample time (torque held over each sample)
    substeps: 1                  # RK4 steps per sample (1 as in the paper)
    mode: lockstep               # lockstep | realtime
    command_timeout: 2.0         # s (wall), lockstep: abort the trial without a command
    n_trials: 80
    exit_when_done: false
    min_subscribers: 1           # subscribers on /joint_states before the first trial
    startup_timeout: 60.0        # s (wall); 0 waits forever
    payload_mass: 5.0            # kg, point mass at the wrist centre
    payload_first_trial: 51      # "after the fiftieth iteration"; 0: never
    disturbance_amplitude: [0.0, 0.0, 0.0]   # N m; T_a = offset + amp sin(2 pi f t + phase)
    disturbance_frequency: [0.0, 0.0, 0.0]   # Hz
    disturbance_phase: [0.0, 0.0, 0.0]       # rad
    disturbance_offset: [0.0, 0.0, 0.0]      # N m
    torque_limits: [97.6, 186.4, 89.4]       # N m (read-only)

ilc_controller:
  ros__parameters:
    use_sim_time: true
    joint_names: [joint1, joint2, joint3]
    K: [100.0, 200.0, 100.0]     # N m/rad
    L: [30.0, 70.0, 30.0]        # N m s/rad
    beta: [0.6, 0.6, 0.6]        # training factor, (0, 2)
    shift: 1                     # H(k) += beta T_e(k + shift); 0 = same-sample rule
    learning_enabled: true
    memory_path: ''              # e.g. bags/kuc_memory.npz; '' keeps it in RAM
    memory_mode: auto            # auto | resume | new
    memory_keep_trials: 0        # 0 keeps every trial's per-sample arrays
    publish_effort_controller: false
    check_convergence: true
    pending_timeout: 5.0         # s (wall)

trial_recorder:
  ros__parameters:
    use_sim_time: true
    bag_path: ''                 # '' -> bags/<date>_ilc
    chunk_size: 262144
