"""ilc_sweep: grid parsing, Ray runs equal to serial batch runs, failures as rows, resuming.

The Ray runtime (a few seconds to start) is started once for the module, with 2 CPUs, and shut
down at its end; the last test checks that no Ray process of it is left.
"""

import csv
import os
import subprocess
import time

import numpy as np
import pytest

from ilc_ros.cli import sweep
from ilc_ros.cli.common import UsageError
from ilc_ros.systems import get
from ilc_ros.systems.base import load

SYSTEM = get('kuc1991')


def _ray_children():
    """Return the PIDs of Ray processes started by this process (gcs_server, raylet)."""
    out = subprocess.run(['ps', '-eo', 'pid,ppid,args'], capture_output=True, text=True).stdout
    pids = []
    for line in out.splitlines()[1:]:
        pid, ppid, args = line.split(None, 2)
        if int(ppid) == os.getpid() and 'ray' in args:
            pids.append(int(pid))
    return pids


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f'/proc/{pid}/stat', encoding='utf-8') as f:      # a zombie is gone
        return f.read().split()[2] != 'Z'


@pytest.fixture(scope='module')
def ray_runtime():
    """Start a local Ray runtime for the module; yield the PIDs of its processes."""
    ray = pytest.importorskip('ray')
    assert sweep.start_ray(num_cpus=2)
    pids = _ray_children()
    try:
        yield pids
    finally:
        ray.shutdown()


def test_grid_names_values_and_errors():
    """Names resolve to a node's parameter; values are checked by the tables before any run."""
    grid = sweep.parse_grid(SYSTEM, ['beta=0.3,0.6', 'plant.payload_mass=0,5', 'law=kuc,pd_q',
                                     'controller.K=[100,200,100],[50,100,50]'])
    assert [(g[1], g[2]) for g in grid] == [('kuc1991_controller', 'beta'),
                                            ('kuc1991_plant', 'payload_mass'),
                                            ('kuc1991_controller', 'law'),
                                            ('kuc1991_controller', 'K')]
    assert grid[0][3] == [[0.3] * 3, [0.6] * 3] and grid[1][3] == [0.0, 5.0]
    assert grid[3][3] == [[100, 200, 100], [50, 100, 50]]
    for bad, why in (('beta=0.3,2.5', 'must lie in'), ('gain=1', 'no node of kuc1991'),
                     ('joint_names=[a]', 'several nodes'), ('robot.beta=1', 'has no node'),
                     ('law=foo', 'must be one of'), ('beta', 'expected NAME=')):
        with pytest.raises(UsageError, match=why):
            sweep.parse_grid(SYSTEM, [bad])
    assert sweep.split_values('[1,2],[3, 4],5') == ['[1,2]', '[3, 4]', '5']
    with pytest.raises(UsageError, match='no seed parameter'):
        sweep.configurations(SYSTEM, {}, grid[:1], 2, 2)
    configs = sweep.configurations(SYSTEM, {}, grid[:2], 1, 2)
    assert len(configs) == 4 and len({c['key'] for c in configs}) == 4


def test_grid_values_are_checked_with_the_base_settings_together():
    """A value valid only with the base settings passes the grid; the combination is checked."""
    tseng = get('tseng1991')
    grid = sweep.parse_grid(tseng, ['plant.line_width=0.01,0.02'])      # > the default pitch
    configs = sweep.configurations(tseng, {'tseng1991_scene': {'pitch': 0.03}}, grid, 1, 1)
    assert [c['settings']['tseng1991_scene']['line_width'] for c in configs] == [0.01, 0.02]
    with pytest.raises(UsageError, match='tseng1991_scene: line_width .* must be smaller than '
                                         'the pitch'):
        sweep.configurations(tseng, {}, grid, 1, 1)
    with pytest.raises(UsageError, match='tseng1991_scene: line_width must be <= 0.5'):
        sweep.parse_grid(tseng, ['plant.line_width=0.6'])


def test_a_bad_grid_ends_with_one_line_and_code_2(capsys):
    """The command refuses an unknown parameter before starting Ray."""
    assert sweep.main(['kuc1991', '--grid', 'nope=1', '--out', '/nonexistent/x']) == 2
    assert 'no node of kuc1991 has a parameter' in capsys.readouterr().err


def _csv_rows(path):
    with open(path, encoding='utf-8', newline='') as f:
        return list(csv.DictReader(f))


def test_rows_equal_the_serial_run_failures_are_rows_and_it_resumes(tmp_path, ray_runtime):
    """Two configurations, two iterations each: rows, failures, resumption.

    One runs (its rows equal the serial batch run to 1e-9), one fails at run time (dt does not
    divide t_f: a row with the error); run again, nothing is recomputed; with one result
    removed, only that one is.
    """
    grid = sweep.parse_grid(SYSTEM, ['plant.dt=0.005,0.007'])
    configs = sweep.configurations(SYSTEM, {'kuc1991_controller': {'beta': [0.9] * 3}}, grid,
                                   1, 2)
    lines = []
    result = sweep.run_sweep(SYSTEM, configs, str(tmp_path), progress=False, out=lines.append)
    assert (result['computed'], result['reused'], result['failed']) == (2, 0, 1)
    rows = _csv_rows(tmp_path / 'results.csv')
    ok = [r for r in rows if r['status'] == 'ok']
    bad = [r for r in rows if r['status'] == 'error']
    assert [r['iteration'] for r in ok] == ['1', '2'] and len(bad) == 1
    assert 'whole number of samples' in bad[0]['error'] and bad[0]['plant.dt'] == '0.007'
    serial = load(SYSTEM.batch)(configs[0]['settings'], iterations=2)
    for row, want in zip(ok, serial):
        for name in ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2', 'peak_torque',
                     'saturated_samples'):
            got = [float(row[f'{name}_{j}']) for j in (1, 2, 3)]
            np.testing.assert_allclose(got, want[name], rtol=1e-9, atol=0, err_msg=name)
    stamp = {p: os.stat(p).st_mtime_ns for p in (tmp_path / 'configs').iterdir()}

    again = sweep.run_sweep(SYSTEM, configs, str(tmp_path), progress=False, out=lines.append)
    assert (again['computed'], again['reused']) == (0, 2)
    assert {p: os.stat(p).st_mtime_ns for p in (tmp_path / 'configs').iterdir()} == stamp
    assert _csv_rows(tmp_path / 'results.csv') == rows

    os.remove(tmp_path / 'configs' / f'{configs[0]["key"]}.json')     # as if interrupted
    third = sweep.run_sweep(SYSTEM, configs, str(tmp_path), progress=False, out=lines.append)
    assert (third['computed'], third['reused']) == (1, 1)
    timeless = lambda rs: [{k: v for k, v in r.items() if k != 'seconds'} for r in rs]  # noqa
    assert timeless(_csv_rows(tmp_path / 'results.csv')) == timeless(rows)
    path = sweep.plot_summary(third['records'], grid, 'rms_e', 2, str(tmp_path / 's.png'))
    assert os.path.getsize(path) > 10_000
    assert any('1 of 2 configurations already' in line for line in lines)


def test_stacked_tasks_give_the_serial_rows_and_a_failure_stays_its_own_row(
        tmp_path, ray_runtime):
    """Three configurations per task (SystemSpec.batch_many): rows bit for bit the serial ones.

    A task whose stack holds a failing configuration falls back to one at a time, so the good
    configurations of it still give their rows and the bad one is one row with its error.
    """
    grid = sweep.parse_grid(SYSTEM, ['beta=0.3,0.9,1.2', 'plant.payload_mass=0,5'])
    configs = sweep.configurations(SYSTEM, {'kuc1991_plant': {'payload_first_trial': 2}},
                                   grid, 1, 2)
    result = sweep.run_sweep(SYSTEM, configs, str(tmp_path / 'a'), progress=False,
                             out=print, stack=3)
    assert (result['computed'], result['failed']) == (6, 0)
    assert [r['stacked'] for r in result['records']] == [3] * 6
    for config, record in zip(configs, result['records']):
        serial = sweep.plain(load(SYSTEM.batch)(config['settings'], iterations=2))
        assert record['rows'] == serial
    grid = sweep.parse_grid(SYSTEM, ['plant.dt=0.005,0.007,0.004'])
    configs = sweep.configurations(SYSTEM, {}, grid, 1, 2)
    result = sweep.run_sweep(SYSTEM, configs, str(tmp_path / 'b'), progress=False,
                             out=print, stack=3)
    assert [r['status'] for r in result['records']] == ['ok', 'error', 'ok']
    assert [r['stacked'] for r in result['records']] == [1] * 3
    assert 'whole number of samples' in result['records'][1]['error']
    for config, record in zip(configs[::2], result['records'][::2]):
        assert record['rows'] == sweep.plain(load(SYSTEM.batch)(config['settings'],
                                                                iterations=2))


def test_no_ray_process_is_left_behind(ray_runtime):
    """After ray.shutdown() every process the runtime started is gone (within 15 s)."""
    import ray
    assert ray_runtime, 'the fixture saw no Ray process'
    ray.shutdown()
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and any(_alive(p) for p in ray_runtime):
        time.sleep(0.2)
    assert not [p for p in ray_runtime if _alive(p)]
