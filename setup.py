"""ament_python package ilc_ros (also installs with plain pip into a virtual environment)."""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'ilc_ros'
# Every executable: console scripts for pip/venv users, and ``lib/ilc_ros/<exe>`` for ros2 run.
EXECUTABLES = {
    'plant_sim': 'ilc_ros.nodes.plant_sim:main',
    'ilc_controller': 'ilc_ros.nodes.ilc_controller:main',
    'trial_recorder': 'ilc_ros.nodes.trial_recorder:main',
    'ilc_experiment': 'ilc_ros.experiment:main',
    'ilc_analyze': 'ilc_ros.analysis:main',
    'ilc_replay': 'ilc_ros.replay:main',
    'visual_plant_sim': 'ilc_ros.nodes.visual_plant_sim:main',
    'visual_ilc_controller': 'ilc_ros.nodes.visual_ilc_controller:main',
    'ilc_visual_experiment': 'ilc_ros.visual_experiment:main',
    'ilc_visual_analyze': 'ilc_ros.visual_analysis:main',
    'ilc_teach': 'ilc_ros.teach:main',
    'feature_extractor': 'ilc_ros.nodes.feature_extractor:main',
}


def _launchers():
    """Small same-named launchers for ``lib/ilc_ros/`` (pip ignores setup.cfg's scripts dir).

    colcon overwrites them with its own console-script wrappers.
    """
    out_dir = os.path.join('build', 'ilc_ros_launchers')
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for exe in EXECUTABLES:
        path = os.path.join(out_dir, exe)
        with open(path, 'w') as f:
            # <prefix>/lib/ilc_ros/<exe> -> the console script pip wrote to <prefix>/bin/<exe>,
            # which carries the right interpreter (a venv's python).
            f.write('#!/bin/sh\n'
                    f'# ros2 run launcher for {exe} (pip installs; colcon writes its own).\n'
                    f'exec "$(dirname "$0")/../../bin/{exe}" "$@"\n')
        os.chmod(path, 0o755)
        paths.append(path)
    return paths


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('lib/' + PACKAGE, _launchers()),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ilc_ros developers',
    maintainer_email='dev@ilc-ros.local',
    description='Iterative learning control of robot manipulators as ROS 2 nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{exe} = {target}' for exe, target in EXECUTABLES.items()],
    },
)
