"""The kuc1991 options of ``ilc_experiment`` (and ``ilc_sweep``), beyond the shared ones."""


def add_arguments(parser):
    """Add the system's own options."""
    parser.add_argument('--shift', type=int, help='update time shift in samples: 1 (default, '
                        'the sampled-data form) or 0 (the literal same-sample rule)')
    parser.add_argument('--payload-trial', type=int, metavar='N',
                        help='first trial with the 5 kg payload (0: never; default 51)')


def overrides(args):
    """``{role: {param: value}}`` from the system's options."""
    plant, ctrl = {}, {}
    if args.payload_trial is not None:
        plant['payload_first_trial'] = args.payload_trial
    if args.shift is not None:
        ctrl['shift'] = args.shift
    return {'plant': plant, 'controller': ctrl}


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    e = ' '.join(f'{x:.2e}' for x in values.get('rms_e', []))
    de = ' '.join(f'{x:.2e}' for x in values.get('rms_de', []))
    return f'it {values.get("iteration")}: rms e [{e}] rad, rms de [{de}] rad/s'
