"""ilc_visual_experiment: the Jiang-Unbehauen learning run over ROS 2, recorded, with a figure.

    ilc_visual_experiment [--params config/visual_servo_jiang.yaml] [--iterations 10]
                          [--demonstration BAG] [--box 0.2] [--robust] [--no-learning] ...

visual_plant_sim and visual_ilc_controller run as separate processes; an in-process recorder
writes the bag (bags/<time>_visual_jiang); the figure and table are written beside it.
"""

import argparse
import os
import sys


def main(argv=None):
    """Console script ``ilc_visual_experiment``."""
    parser = argparse.ArgumentParser(prog='ilc_visual_experiment',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--params', help='parameter YAML (default config/visual_servo_jiang.yaml)')
    parser.add_argument('--bag')
    parser.add_argument('--iterations', type=int, default=10)
    parser.add_argument('--demonstration', help='taught trajectory: a bag from ilc_teach')
    parser.add_argument('--box', type=float, help='prior box Delta (m); 0.2 for Fig. 5')
    parser.add_argument('--seed', type=int, help='seed of the initial errors')
    parser.add_argument('--robust', action='store_true',
                        help='the remedy: Q-filter 5 Hz on u_l and depth leak 0.3')
    parser.add_argument('--no-learning', action='store_true')
    parser.add_argument('--domain-id', type=int)
    parser.add_argument('--no-progress', action='store_true')
    args = parser.parse_args(argv)

    from ilc_ros.core.errors import BagError
    from ilc_ros.experiment import choose_domain_id, find_params_file, run_experiment
    from ilc_ros.nodes.trial_recorder import default_bag_path
    from ilc_ros.visual_analysis import format_visual_table, load_visual_bag, plot_visual

    params = args.params or find_params_file('visual_servo_jiang.yaml')
    plant = {'n_trials': args.iterations}
    ctrl = {}
    if args.demonstration:
        plant['demonstration_bag'] = os.path.abspath(args.demonstration)
    if args.seed is not None:
        plant['seed'] = args.seed
    if args.box is not None:
        ctrl['box'] = args.box
    if args.robust:
        ctrl.update(q_cutoff=5.0, depth_leak=0.3)
    if args.no_learning:
        ctrl['learning_enabled'] = False
    bag = args.bag or default_bag_path('visual_jiang')
    ctrl['memory_path'] = os.path.join(bag, 'memory.npz')
    domain = choose_domain_id(args.domain_id)
    print(f'ilc_visual_experiment: {args.iterations} trials, parameters {params}, '
          f'ROS_DOMAIN_ID={domain}, bag {bag}', flush=True)
    try:
        bag, status = run_experiment(params, bag, plant, ctrl, domain,
                                     progress=not args.no_progress, scenario='visual')
        data = load_visual_bag(bag)
    except (RuntimeError, OSError, BagError) as exc:
        print(f'ilc_visual_experiment: error: {exc}', file=sys.stderr)
        return 1
    table = format_visual_table(data)
    with open(os.path.join(bag, 'table.txt'), 'w', encoding='utf-8') as f:
        f.write(table + '\n')
    print(table)
    print(f'figure: {plot_visual(data, os.path.join(bag, "figure.png"))}')
    print(f'run: {status}')
    print(f'bag: {bag}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
