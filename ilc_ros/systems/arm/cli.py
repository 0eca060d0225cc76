"""The arm options of ``ilc_experiment`` (and ``ilc_sweep``), beyond the shared ones."""

import os

ROBOT_KEYS = ('robot', 'urdf_path', 'joints')


def add_arguments(parser):
    """Add the system's own options."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument('--robot', metavar='NAME',
                   help='bundled robot: puma560 (default), puma560_6dof, planar3; with pip '
                   'install ".[robots]" also ur5, panda, kinova, z1, so101, ...')
    g.add_argument('--urdf', metavar='FILE', help='URDF file of your robot')
    parser.add_argument('--joints', metavar='J1,J2,...',
                        help='controlled joints (default: every actuated joint; the others are '
                        'locked at plant.locked_positions)')
    parser.add_argument('--trajectory', metavar='NAME|FILE|BAG',
                        help='default (an excitation within the limits), kuc1991, a '
                        'JointTrajectory YAML file, or a bag of a demonstration')
    parser.add_argument('--engine', choices=('pinocchio', 'mujoco'), help='physics engine')
    parser.add_argument('--law', choices=('kuc', 'norm_optimal', 'pd_q'),
                        help='learning law (default kuc)')
    parser.add_argument('--model-error', type=float, metavar='X',
                        help="relative error of the law's model (every inertia x (1 + X))")
    parser.add_argument('--bandwidth', type=float, metavar='HZ',
                        help='closed-loop bandwidth the gains are sized for (default 2 Hz)')
    parser.add_argument('--external', nargs='?', const='ros2_control',
                        choices=('ros2_control', 'jtc'),
                        help='learn on a robot that knows nothing of trials, already on the '
                        'domain (a ros2_control driver or simulator): only the controller and '
                        'the recorder start; it homes the robot and frames each trial itself. '
                        'ros2_control (default): efforts on effort_controller/commands; jtc: a '
                        'trajectory per trial on joint_trajectory_controller/joint_trajectory')
    parser.add_argument('--simulate-robot', action='store_true',
                        help='with --external: also start arm_plant as that robot (free-running '
                        'on the wall clock, no trial protocol)')
    parser.add_argument('--rate', type=float, metavar='HZ',
                        help='with --simulate-robot: the rate of the robot (default 250 Hz)')
    parser.add_argument('--dt', type=float, metavar='S',
                        help="with --external: the controller's period and grid (default "
                        '0.004 s)')
    parser.add_argument('--feedforward', choices=('zero', 'gravity', 'inverse_dynamics'),
                        help='feedforward of the first trial (default zero, as the paper; '
                        'gravity or inverse_dynamics from the model)')


def overrides(args):
    """``{role: {param: value}}`` from the system's options (the robot goes to both nodes)."""
    both, plant, ctrl = {}, {}, {}
    if getattr(args, 'robot', None):
        both['robot'] = args.robot
    if getattr(args, 'urdf', None):
        both['urdf_path'] = os.path.abspath(args.urdf)
    if getattr(args, 'joints', None):
        both['joints'] = [j.strip() for j in args.joints.split(',') if j.strip()]
    external = getattr(args, 'external', None)
    if getattr(args, 'trajectory', None):
        t = args.trajectory
        (ctrl if external else plant)['trajectory'] = os.path.abspath(t) if os.path.exists(
            t) else t
    if external:
        ctrl['interface'] = external
        if getattr(args, 'iterations', None) is not None:
            ctrl['n_trials'] = args.iterations
        if getattr(args, 'dt', None) is not None:
            ctrl['dt'] = args.dt
        if getattr(args, 'simulate_robot', False):
            plant['interface'] = external
            if getattr(args, 'rate', None) is not None:
                plant['rate'] = args.rate
    if getattr(args, 'engine', None):
        plant['engine'] = args.engine
    for name, key in (('law', 'law'), ('model_error', 'model_error'),
                      ('bandwidth', 'bandwidth'), ('feedforward', 'initial_feedforward')):
        if getattr(args, name, None) is not None:
            ctrl[key] = getattr(args, name)
    return {'plant': {**both, **plant}, 'controller': {**both, **ctrl}}


def roles(args):
    """Return the roles ilc_experiment starts: with --external the controller (and robot)."""
    if not getattr(args, 'external', None):
        return None
    return ('controller', 'plant') if getattr(args, 'simulate_robot', False) else (
        'controller',)


def progress_text(values):
    """Short text of an iteration's figures for the progress bar."""
    e = values.get('rms_e') or []
    worst = max(e) if e else float('nan')
    return f'it {values.get("iteration")}: rms e max {worst:.2e} rad ({len(e)} joints)'
