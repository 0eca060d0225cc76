"""Visual-servoing lockstep loop rate over DDS (issue 3), with exact and with extracted features.

    python bench/bench_visual.py [--trials 4]

visual_plant_sim and visual_ilc_controller run as separate processes (and feature_extractor,
for the second figure, with the plant rendering 640x480 images); samples per second are timed
between trial ends. The baseline, measured in the same run, is the bare rclpy ping-pong of
bench_lockstep.py.
"""

import argparse
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)


def visual_rate(context, executor, trials, env, extracted):
    """Measure the samples per second of the visual lockstep loop."""
    from bench_lockstep import timed_trials
    cfg = os.path.join(ROOT, 'config', 'jiang2002.yaml')
    plant_extra = ['-p', f'n_trials:={trials + 1}', '-p', 'exit_when_done:=true']
    nodes = [('jiang2002_controller', [])]
    if extracted:
        plant_extra += ['-p', 'publish_image:=true', '-p', 'publish_features:=false']
        nodes.append(('jiang2002_features', []))
    nodes.append(('jiang2002_plant', plant_extra))
    return 251 / timed_trials(context, executor, nodes, cfg, trials, env)


def main():
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--trials', type=int, default=4)
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one of $ILC_TEST_DOMAINS, '
                        'locked against test runs; test/domain_ids.py)')
    args = parser.parse_args()
    if args.domain_id is None:
        sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'test'))
        from domain_ids import process_domain_id
        args.domain_id = process_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # loopback only
    env = dict(os.environ, PYTHONPATH=ROOT)
    import rclpy
    from bench_lockstep import pingpong_rate
    from ilc_ros.ros.node import make_executor
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    executor = make_executor(context)
    pong = subprocess.Popen([sys.executable, os.path.join(HERE, 'pingpong.py')], env=env)
    try:
        base = pingpong_rate(context, executor)
    finally:
        pong.terminate()
        pong.wait(timeout=10)
    exact = visual_rate(context, executor, args.trials, env, extracted=False)
    extracted = visual_rate(context, executor, args.trials, env, extracted=True)
    executor.shutdown()
    rclpy.try_shutdown(context=context)
    print(f'bare rclpy ping-pong: {base:8.0f} round trips/s')
    print(f'visual lockstep, exact features:     {exact:8.0f} samples/s '
          f'({1e3 / exact:.2f} ms each; ratio to ping-pong {exact / base:.2f})')
    print(f'visual lockstep, extracted features: {extracted:8.0f} samples/s '
          f'({1e3 / extracted:.2f} ms each, rendering + 640x480 image over DDS + extraction)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
