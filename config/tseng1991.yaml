# Tseng, Chen (1991): laser-grid vision system, plane of every lit face.
# Generated from the parameter tables of system tseng1991 by
# scripts/make_config.py; a test checks that the values equal the defaults.
# Sections are keyed /**/<node>: they apply in any namespace.
# Use with:  tseng1991_scene --ros-args --params-file config/tseng1991.yaml  (and the other nodes)
#            ilc_experiment tseng1991 --params config/tseng1991.yaml
#            ros2 launch ilc_ros system.launch.py system:=tseng1991 params_file:=...
/**/tseng1991_scene:
  ros__parameters:
    t_f: 0.5                      # Trial duration t_f (s); a whole number of samples dt.
    dt: 0.5                       # Sample (servo) period (s): the command is held over each
                                  # sample.
    mode: lockstep                # lockstep: step when the command for the current sample arrives;
                                  # realtime: step on a wall timer at dt, holding the latest
                                  # command. One of ['lockstep', 'realtime'].
    command_timeout: 10.0         # Lockstep: seconds (wall) to wait for the faces of a frame
                                  # before aborting the trial (measuring one 640x480 image takes
                                  # 0.2-1.5 s on two busy cores); the frame is sent once more after
                                  # half of it.
    n_trials: 20                  # Trials to run, then stop (0: run until stopped).
    exit_when_done: false         # Shut the node down after the last trial.
    min_subscribers: 1            # Wait until laser/image_raw has this many subscribers and
                                  # laser/faces a publisher before the first trial.
    startup_timeout: 60.0         # Seconds (wall) to wait for subscribers before starting anyway
                                  # (0: forever).
    max_consecutive_aborts: 10    # Stop the run (with an ERROR run status) after this many aborted
                                  # trials in a row (0: never stop).
    camera_frame: laser_camera    # Frame id of the camera (images, faces, truth).
    focal_mm: 16.0                # Lens focal length (mm).
    pixel_um: 10.0                # Pixel pitch (um).
    image_width: 640              # Image width (px).
    image_height: 480             # Image height (px).
    shape: vs_cube                # The object posed at random in each trial (one pose per trial).
                                  # One of ['vs_cube', 'truncated_pyramid'].
    seed: 0                       # Seed of the poses and the image noise (trial i draws from
                                  # (seed, i), frame k of it from (seed, i, k)).
    frame_noise: [0.0, 4.0]       # Gaussian image noise of the frames of a pose (grey levels),
                                  # cycled: frame k gets frame_noise[k % len]; t_f / dt + 1 frames
                                  # per pose.
    pitch: 0.008                  # Grid pitch d on the plate (spacing of parallel light sheets)
                                  # (m).
    line_width: 0.002             # Width of the opaque lines on the plate (dark sheets) (m).
    projector_position: [0.22, -0.18, 0.0]  # Plate centre in the camera frame; the baseline is
                                            # diagonal to both sheet families so that neither
                                            # family contains it (a family containing the baseline
                                            # carries no depth or direct-route information) (m).
    projector_target: [0.0, 0.0, 1.1]  # Point the beam axis z_r passes through (converging set-up)
                                       # (m).
    projector_roll: 0.0           # Rotation of the plate about z_r from the orientation whose x_r
                                  # is closest to the camera x axis (rad).
    projector_phase: [0.0013, 0.0041]  # Offsets of the line pattern on the plate along x_r, y_r
                                       # (unknown to the estimators) (m).
    aperture: 0.16                # Half width of the square collimated beam (m).
    ambient: 0.22                 # Room light irradiance (Lambertian, from the camera side).
    projector_power: 0.78         # Projector irradiance on a surface facing the beam.
    albedo: 0.9                   # Albedo of the objects.
    background_albedo: 0.6        # Albedo of the background plane.
    background_distance: 1.5      # Depth of the background plane z = const facing the camera,
                                  # which receives the grid and the cast shadows (0: no background,
                                  # black) (m).
    gain: 240.0                   # Grey level of a white surface under unit irradiance (grey/1).
    blur_sigma: 0.6               # Gaussian optical blur of the camera (px).
    supersample: 1                # Rays per pixel side (area-averaged).
    distance_range: [0.95, 1.25]  # Range of the object centre depth (m).
    lateral_range: 0.05           # +- range of the object centre x and y (m).
    eligible_min_points: 12       # A true face is eligible with at least this many lit, visible
                                  # grid points.
    eligible_min_cos: 0.25        # A true face is eligible when the cosines of its viewing and
                                  # lighting angles both exceed this.
/**/tseng1991_laser_grid:
  ros__parameters:
    projector_x_axis: [0.9810728176678735, 0.03127051157408868, 0.19109757073054193]  # Calibrated projector axis x_r
                                                                                      # (normal of the family-1
                                                                                      # sheets), a unit vector in the
                                                                                      # camera frame (default: the
                                                                                      # scene's projector exactly).
    projector_y_axis: [0.0, 0.9868745828977495, -0.16148856811054083]  # Calibrated projector axis y_r
                                                                       # (normal of the family-2
                                                                       # sheets), a unit vector in the
                                                                       # camera frame, orthogonal to
                                                                       # x_r within 1 degree.
    shape: vs_cube                # Known polyhedron for the object route (none: no object route).
                                  # One of ['none', 'vs_cube', 'truncated_pyramid'].
    all_routes: true              # Also measure every other route on each image and report it in
                                  # the figures (laser/faces carries only route).
    marker_lifetime: 0.0          # Lifetime of the laser/markers (s of the image clock; 0: until
                                  # replaced by the next image).
    pitch: 0.008                  # Grid pitch d on the plate (spacing of parallel light sheets)
                                  # (m).
    smooth_sigma: 0.7             # Gaussian pre-smoothing before line extraction (px).
    line_kernel: 11               # Black-hat kernel (wider than the widest dark line) (px).
    reference_kernel: 21          # Window of the local line-contrast reference (about two grid
                                  # cells) (px).
    threshold_ratio: 0.3          # A pixel is a line pixel where its darkness exceeds this share
                                  # of the local maximum darkness.
    min_contrast: 12.0            # Least line darkness (absolute floor of the local threshold;
                                  # rejects unlit regions) (grey).
    prune: 2                      # Skeleton spurs shorter than this are removed (px).
    face_tolerance_px: 0.8        # Largest distance of a grid point from its face homography
                                  # (segmentation: a crease bends the lattice) (px).
    min_points: 12                # Fewest grid points of a face.
    min_lines: 3                  # Fewest rectified lines per family of a face.
    samples_per_edge: 3           # Sub-pixel line-centre samples between adjacent grid points (0:
                                  # grid points only).
    family_ratio: 3.0             # Least ratio of the residuals of the two family assignments of a
                                  # face (below: ambiguous, the face is rejected).
    route: refine                 # Orientation/depth estimator: vanishing points, direct line
                                  # directions, full grid-model least squares, or that with a
                                  # shared rotation of a known polyhedron. One of ['vp', 'direct',
                                  # 'refine', 'object'].
    object_tolerance: 0.1         # Largest angle between a refined face normal and the polyhedron
                                  # model for the object constraint (rad).
/**/trial_recorder:
  ros__parameters:
    system: tseng1991             # System whose topics and node settings are recorded (a name of
                                  # the registry, ilc_ros.systems).
    bag_path: ''                  # Bag folder to create (empty: bags/<time>_<system>).
    chunk_size: 262144            # MCAP chunk size (bytes).
