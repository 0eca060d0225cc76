"""The spacearm options of ``ilc_experiment``, beyond the shared ones."""

from ilc_ros.systems.spacearm.core.batch import CONTROLLERS
from ilc_ros.systems.spacearm.core.controllers import default_ilc_gains, sized_arm_kd
from ilc_ros.systems.spacearm.core.model import MAX_LINKS
from ilc_ros.systems.spacearm.core.reduced import FORMULATIONS


def add_arguments(parser):
    """Add the system's own options."""
    parser.add_argument('--controller', choices=CONTROLLERS,
                        help='adaptive (passivity-based, default), computed_torque (the same law '
                        'on the nominal, wrong parameters, no adaptation) or ilc (Kuc-Nam-Lee)')
    parser.add_argument('--formulation', choices=FORMULATIONS,
                        help="model of the model-based laws: reduced (the paper's, O(n^2) "
                        'parameters; default) or measured_base (base velocity measured, O(n))')
    parser.add_argument('--payload', type=float, metavar='KG',
                        help='payload at the arm tip, unknown to the controllers (default 20)')
    parser.add_argument('--links', type=int, metavar='N',
                        help=f'arm joints n (1..{MAX_LINKS}; default 3); the per-joint gains '
                        'take their defaults for n (K_D sized so that the sampled loop is stable)')


def overrides(args):
    """``{role: {param: value}}`` from the system's options."""
    plant, ctrl = {}, {}
    if args.controller is not None:
        ctrl['controller'] = args.controller
    if args.formulation is not None:
        ctrl['formulation'] = args.formulation
    if args.payload is not None:
        plant['payload_mass'] = float(args.payload)
    if args.links is not None:
        n = int(args.links)
        plant['n_links'] = ctrl['n_links'] = n
        if 1 <= n <= MAX_LINKS:
            gains = default_ilc_gains(n)
            ctrl.update(KD_arm=list(sized_arm_kd(n)), K=[float(v) for v in gains.K],
                        L=[float(v) for v in gains.L], beta=[float(v) for v in gains.beta])
    return {'plant': plant, 'controller': ctrl}


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    def num(key, fmt):
        v = values.get(key)
        return format(v, fmt) if isinstance(v, (int, float)) and not isinstance(v, bool) else '?'
    text = (f'it {values.get("iteration")}: rms arm error {num("rms_arm_error_total", ".2e")} '
            f'rad, attitude {num("rms_attitude_error", ".2e")} rad')
    if 'model_torque_error' in values:
        text += f', model torque error {num("model_torque_error", ".3f")}'
    return text
