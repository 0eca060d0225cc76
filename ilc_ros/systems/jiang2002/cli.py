"""The jiang2002 options of ``ilc_experiment`` (and ``ilc_sweep``), beyond the shared ones."""

import os


def add_arguments(parser):
    """Add the system's own options."""
    parser.add_argument('--demonstration', metavar='BAG',
                        help='the taught trajectory: a bag recorded by ilc_teach (default: the '
                        "built-in teacher's demonstration)")
    parser.add_argument('--box', type=float, metavar='DELTA',
                        help='prior box Delta (m); 0.05 by default, 0.2 for Fig. 5')
    parser.add_argument('--seed', type=int, help='seed of the initial errors')
    parser.add_argument('--robust', action='store_true',
                        help="the variant beside the paper's law: u_l(t, 0) = dp_d/dt, the "
                        'update with a one-sample lead, a smooth robust term')
    parser.add_argument('--random-prior', action='store_true',
                        help='initial estimates drawn uniformly inside the box (seeded by '
                        '--seed); with --box 0.2 this is Fig. 5')


def overrides(args):
    """``{role: {param: value}}`` from the system's options."""
    plant, ctrl = {}, {}
    if args.demonstration:
        plant['demonstration_bag'] = os.path.abspath(args.demonstration)
    if args.seed is not None:
        plant['seed'] = args.seed
    if args.box is not None:
        ctrl['box'] = args.box
    if args.robust:
        ctrl.update(feedforward='reference', learning_shift=1, delta_smooth=1e-5)
    if args.random_prior:
        ctrl.update(random_prior=True, prior_seed=args.seed if args.seed is not None else 0)
    return {'plant': plant, 'controller': ctrl}


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    err, det = values.get('rms_px_after'), values.get('min_det')
    err = f'{err:.3g}' if isinstance(err, (int, float)) else '?'
    det = f'{det:.2g}' if isinstance(det, (int, float)) else '?'
    return f'it {values.get("iteration")}: image error after 1 s {err} px, min |det J| {det}'
