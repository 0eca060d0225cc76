"""Accuracy batch, settings table and the ROS-free rule (tseng1991)."""

import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import ParamSpec, ParamTable
from ilc_ros.systems.tseng1991.core.accuracy import format_summary, run_batch, summarize
from ilc_ros.systems.tseng1991.core.settings import (check_across, default_settings,
                                                     merge_settings, SETTINGS)

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope='module')
def batches():
    conditions = {'clean': ({}, 0.0), 'grid_noise_1': ({}, 1.0)}
    return [run_batch(n_poses=2, seed=s, shape=shape, conditions=conditions)
            for s, shape in ((0, 'vs_cube'), (1, 'truncated_pyramid'))]


def test_batch_rows_are_numbers(batches):
    """Rows hold plain numbers, one per (pose, condition, route, eligible face)."""
    for b in batches:
        assert b['rows'] and b['n_poses'] == 2
        for r in b['rows']:
            for k, v in r.items():
                assert isinstance(v, (int, float, str, np.integer, np.floating)), (k, v)
        json.dumps(b['rows'], default=float)


def test_refined_estimator_meets_the_target_on_clean_images(batches):
    """Issue target: refined estimator, clean images, median <= 0.5 deg and <= 0.5 %."""
    for b in batches:
        s = summarize(b)
        e = s['clean']['refine']
        assert e['found_share'] >= 0.5
        assert e['normal_deg_median'] <= 0.5, e
        assert e['distance_pct_median'] <= 0.5, e
        # Grid-point noise of 1 px hurts, but stays within a few degrees.
        assert s['grid_noise_1']['refine']['normal_deg_median'] < 3.0
    text = format_summary(summarize(batches[0]), 'vs_cube')
    assert 'refine' in text and 'median' in text


def test_settings_table():
    """The settings are ParamSpec rows checked by the one check; bad values refused by name."""
    assert isinstance(SETTINGS, ParamTable) and SETTINGS.cross_check is check_across
    for spec in SETTINGS:
        assert isinstance(spec, ParamSpec) and spec.description.endswith('.'), spec.name
    d = default_settings()
    assert merge_settings(d) == merge_settings()
    assert d['projector_position'] == (0.22, -0.18, 0.0)          # vectors as tuples
    assert merge_settings({'projector_target': [0, 0, 1]})['projector_target'] == \
        (0.0, 0.0, 1.0)
    assert merge_settings({'gain': 200})['gain'] == 200.0 and \
        isinstance(merge_settings({'gain': 200})['gain'], float)
    with pytest.raises(IlcConfigError, match='unknown tseng1991 setting'):
        merge_settings({'pitchh': 0.01})
    with pytest.raises(IlcConfigError, match='pitch must be >='):
        merge_settings({'pitch': -1.0})
    with pytest.raises(IlcConfigError, match='line_width'):
        merge_settings({'line_width': 0.02})
    with pytest.raises(IlcConfigError, match='route must be one of'):
        merge_settings({'route': 'magic'})
    with pytest.raises(IlcConfigError, match='odd'):
        merge_settings({'line_kernel': 8})
    with pytest.raises(IlcConfigError, match='finite'):
        merge_settings({'ambient': float('nan')})
    with pytest.raises(IlcConfigError, match='projector_phase must have 2 values'):
        merge_settings({'projector_phase': (0.0, 0.0, 0.0)})
    with pytest.raises(IlcConfigError, match='supersample must be an integer'):
        merge_settings({'supersample': 'two'})
    with pytest.raises(IlcConfigError, match='distance_range must satisfy'):
        merge_settings({'distance_range': (1.3, 1.0)})


def test_core_imports_no_ros():
    """Importing every tseng1991 core module loads no ROS package (own probe, subprocess)."""
    mods = ['ilc_ros.systems.tseng1991.core'] + [
        'ilc_ros.systems.tseng1991.core.' + m for m in
        ('settings', 'scene', 'projector', 'render', 'grid', 'orientation', 'depth', 'refine',
         'calibration', 'pipeline', 'prior', 'accuracy')]
    probe = ('import importlib, json, sys\n'
             f'for m in {mods!r}:\n'
             '    importlib.import_module(m)\n'
             'ros = ("rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "geometry_msgs",\n'
             '       "visualization_msgs", "builtin_interfaces", "rosidl_runtime_py")\n'
             'print(json.dumps(sorted(k for k in sys.modules if k.split(".")[0] in ros)))\n')
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, '-c', probe], env=env, cwd=str(ROOT),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_limits_dense_grid_and_grazing_light():
    """Lines 9 px apart are found, 4 px apart are not; a face grazed by the light is lost."""
    from ilc_ros.systems.tseng1991.core.accuracy import limit_sweep
    dense = limit_sweep('spacing_px', (9, 4))
    assert dense[0]['found'] == 1 and dense[0]['normal_deg'] < 0.2
    assert dense[1]['found'] == 0
    tilt = limit_sweep('tilt_deg', (30, 80))
    assert tilt[0]['found'] == 1 and tilt[1]['found'] == 0
    assert tilt[1]['cos_light'] < 0.2
