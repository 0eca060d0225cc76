"""The jiang2002 options of ``ilc_experiment`` (and ``ilc_sweep``), beyond the shared ones."""

import os


def add_arguments(parser):
    """Add the system's own options."""
    parser.add_argument('--demonstration', metavar='BAG',
                        help='the taught trajectory: a bag recorded by ilc_teach (default: the '
                        "built-in teacher's demonstration)")
    parser.add_argument('--prior', choices=('paper', 'laser'), default='paper',
                        help="the feature points' prior: paper (28), or laser: measured by the "
                        'laser grid and stored in the demonstration bag (ilc_teach --laser-prior)')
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
    if args.prior == 'laser':
        ctrl.update(laser_prior(args.demonstration))
    if args.box is not None:
        ctrl['box'] = args.box
    if args.robust:
        ctrl.update(feedforward='reference', learning_shift=1, delta_smooth=1e-5)
    if args.random_prior:
        ctrl.update(random_prior=True, prior_seed=args.seed if args.seed is not None else 0)
    return {'plant': plant, 'controller': ctrl}


def laser_prior(bag):
    """Return the ``prior`` and ``box`` that ``ilc_teach --laser-prior`` stored in a bag."""
    import json
    from ilc_ros.bag import open_bag
    from ilc_ros.cli.common import UsageError
    if not bag:
        raise UsageError('--prior laser needs --demonstration BAG (from ilc_teach --laser-prior)')
    text = open_bag(bag).custom_data.get('teach.laser_prior')
    if not text:
        raise UsageError(f'{bag} holds no laser prior; record it with ilc_teach --laser-prior')
    try:
        values = json.loads(text)
        return {'prior': [float(v) for v in values['prior']], 'box': float(values['box'])}
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f'{bag}: unreadable laser prior ({exc})') from None


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    err, det = values.get('rms_px_after'), values.get('min_det')
    err = f'{err:.3g}' if isinstance(err, (int, float)) else '?'
    det = f'{det:.2g}' if isinstance(det, (int, float)) else '?'
    return f'it {values.get("iteration")}: image error after 1 s {err} px, min |det J| {det}'
