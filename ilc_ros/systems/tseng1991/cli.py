"""The tseng1991 options of ``ilc_experiment``, beyond the shared ones."""


def add_arguments(parser):
    """Add the system's own options."""
    parser.add_argument('--poses', type=int, metavar='N',
                        help="number of random poses (the scene's n_trials; overrides "
                        '--iterations); each pose gives t_f/dt + 1 frames')
    parser.add_argument('--seed', type=int, help='seed of the poses and the image noise')
    parser.add_argument('--shape', choices=('vs_cube', 'truncated_pyramid'),
                        help="the object (scene) and the object route's polyhedron")
    parser.add_argument('--route', choices=('vp', 'direct', 'refine', 'object'),
                        help='the estimator whose faces laser/faces carries (default refine)')
    parser.add_argument('--noise', type=float, nargs='+', metavar='GREY',
                        help='image noise of the frames of each pose, cycled (grey levels; '
                        'default 0 4)')


def overrides(args):
    """``{role: {param: value}}`` from the system's options."""
    plant, grid = {}, {}
    if args.poses is not None:
        if args.poses < 1:
            from ilc_ros.cli.common import UsageError
            raise UsageError(f'--poses must be >= 1; got {args.poses}')
        plant['n_trials'] = args.poses
    if args.seed is not None:
        plant['seed'] = args.seed
    if args.shape is not None:
        plant['shape'] = grid['shape'] = args.shape
    if args.route is not None:
        grid['route'] = args.route
    if args.noise:
        plant['frame_noise'] = [float(v) for v in args.noise]
    return {'plant': plant, 'controller': grid}


def progress_text(values):
    """Short text of a pose's figures for the progress bar."""
    n = values.get('n_faces') or []
    t = values.get('time_ms') or []
    t = f'{max(t):.0f}' if t and all(isinstance(v, (int, float)) for v in t) else '?'
    return f'pose {values.get("iteration")}: faces per frame {n}, up to {t} ms per image'
