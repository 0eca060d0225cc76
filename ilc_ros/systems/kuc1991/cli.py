"""The kuc1991 options of ``ilc_experiment`` (and ``ilc_sweep``), beyond the shared ones."""


def add_arguments(parser):
    """Add the system's own options."""
    parser.add_argument('--shift', type=int, help='update time shift in samples: 1 (default, '
                        'the sampled-data form) or 0 (the literal same-sample rule)')
    parser.add_argument('--payload-trial', type=int, metavar='N',
                        help='first trial with the 5 kg payload (0: never; default 51)')
    parser.add_argument('--law', choices=('kuc', 'norm_optimal', 'pd_q'),
                        help="learning law: kuc (default, the paper's), norm_optimal "
                        '(norm-optimal ILC on the linearised lifted closed loop) or pd_q '
                        '(Q-filtered PD-type ILC)')
    parser.add_argument('--model-error', type=float, metavar='X',
                        help="relative error of the law's model: every link mass, inertia and "
                        'armature scaled by 1 + X (default 0; 0.2: 20 %% heavier)')


def overrides(args):
    """``{role: {param: value}}`` from the system's options."""
    plant, ctrl = {}, {}
    if args.payload_trial is not None:
        plant['payload_first_trial'] = args.payload_trial
    if args.shift is not None:
        ctrl['shift'] = args.shift
    if getattr(args, 'law', None) is not None:
        ctrl['law'] = args.law
    if getattr(args, 'model_error', None) is not None:
        ctrl['model_error'] = args.model_error
    return {'plant': plant, 'controller': ctrl}


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    e = ' '.join(f'{x:.2e}' for x in values.get('rms_e', []))
    de = ' '.join(f'{x:.2e}' for x in values.get('rms_de', []))
    return f'it {values.get("iteration")}: rms e [{e}] rad, rms de [{de}] rad/s'
