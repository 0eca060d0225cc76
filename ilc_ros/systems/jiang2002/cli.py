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
                        help="the remedy beside the paper's law: Q-filter 5 Hz on u_l and "
                        'depth leak 0.3')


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
        ctrl.update(q_cutoff=5.0, depth_leak=0.3)
    return {'plant': plant, 'controller': ctrl}


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    err, det = values.get('rms_px_after'), values.get('min_det')
    err = f'{err:.3g}' if isinstance(err, (int, float)) else '?'
    det = f'{det:.2g}' if isinstance(det, (int, float)) else '?'
    return f'it {values.get("iteration")}: image error after 1 s {err} px, min |det J| {det}'
