# Jiang and Unbehauen (2002), section IV: teaching by showing with a static camera.
# Use with:  visual_plant_sim --ros-args --params-file config/visual_servo_jiang.yaml
#            visual_ilc_controller --ros-args --params-file config/visual_servo_jiang.yaml
plant_sim:
  ros__parameters:
    t_f: 5.0                     # s, the teacher's demonstration
    dt: 0.02                     # s, servo period
    mode: lockstep               # lockstep | realtime
    command_timeout: 2.0         # s (wall)
    n_trials: 10
    exit_when_done: false
    min_subscribers: 1
    startup_timeout: 60.0
    camera_frame: camera
    focal_mm: 16.0               # "16 mm lens"
    pixel_um: 10.0               # -> f = 1600 px
    image_width: 640
    image_height: 480
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    # True P1, P2, P3 in the tool frame (m): the prior (28) plus an offset inside +-0.05 m.
    points_t: [0.12, 0.07, 0.01, 0.075, 0.02, 0.13, 0.03, 0.11, 0.08]
    initial_error: 0.05          # +- m per axis of the tool origin, random per trial
    seed: 0
    substeps: 10
    max_speed: [2.0, 6.0]        # m/s, rad/s
    publish_features: true       # false: run feature_extractor on /camera/image_raw
    publish_image: false
    image_noise: 0.0
    demonstration_bag: ''        # '' = the built-in teacher; else a bag from ilc_teach

ilc_controller:
  ros__parameters:
    use_sim_time: true
    camera_frame: camera
    coordinates: normalized      # normalized | pixel (see the README)
    Kd: 10.0                     # K_d = 10 I
    gain: 10.0                   # "F = diag[10]", the gain of (13)
    kernel: lowpass              # (13); p = P-type
    a: 0.2                       # 0 < a < 1/3 (F(z) positive real)
    learning_error: current      # (13); previous = (12) (not positive real: rejected)
    deadzone: exponential        # (19)-(21); quadratic = (16)-(17)
    eps0: 0.12                   # initial deadzone width, normalized units (~190 px)
    T_quadratic: 1.0
    delta_max: 0.001             # |delta|_max
    G: 50.0                      # G_jm
    prior: [0.1, 0.1, 0.0, 0.1, 0.0, 0.1, 0.0, 0.1, 0.1]   # (28), m
    box: 0.05                    # Delta (m)
    learn_depth: true
    learning_enabled: true
    det_min: 1.0e-9
    q_cutoff: 0.0                # remedy (robust variant: 5.0)
    depth_leak: 0.0              # remedy (robust variant: 0.3)
    depth_update: previous
    memory_path: ''
    memory_mode: auto
    pending_timeout: 5.0
