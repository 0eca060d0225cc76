"""The toy pendulum's own experiment options."""


def add_arguments(parser):
    """Add --beta."""
    parser.add_argument('--beta', type=float, help='learning factor')


def overrides(args):
    """Return the controller override of --beta."""
    return {'controller': {'beta': args.beta}} if args.beta is not None else {}


def progress_text(values):
    """Return the progress text of one iteration."""
    return f'rms e {values.get("rms_e", float("nan")):.3e} rad'
