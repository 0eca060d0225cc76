"""A trial that did not complete has NaN figures in the batch runs and in the sweep's outputs.

Every system's batch run gives one row per trial with ``completed`` and ``reason``; a trial that
did not complete (stopped by the monitor, aborted) has NaN figures, never 0 (jiang2002's
``rms_px_after`` once read 0.0 for a trial stopped early). The sweep keeps such rows in
results.csv with their reason, and its summaries skip them and say so. In-process, no Ray.
"""

import csv
import dataclasses
import math
import os

import numpy as np

from ilc_ros.bag.trials import skipped_line
from ilc_ros.cli import sweep
from ilc_ros.core.errors import IlcValueError
from ilc_ros.systems import get
from ilc_ros.systems.base import load
from ilc_ros.systems.jiang2002.core.batch import (image_error_metrics, run_visual_batch,
                                                  VisualExperiment)


class LeavesTheImage:
    """A camera whose points leave the image at sample ``at`` of every trial."""

    def __init__(self, camera, at):
        self._camera, self._at, self._calls = camera, at, 0

    def __getattr__(self, name):
        return getattr(self._camera, name)

    def in_image(self, px, **kwargs):
        self._calls += 1
        inside = self._camera.in_image(px, **kwargs)
        return inside & False if self._calls == self._at + 1 else inside


def test_jiang2002_trial_stopped_at_sample_100_has_nan_figures():
    """Stopped at sample 100 of 251: every figure NaN (was 0-diluted), the reason beside it."""
    exp = VisualExperiment(n_iterations=1)
    exp = dataclasses.replace(exp, camera=LeavesTheImage(exp.camera, 100))
    rec, = run_visual_batch(exp)
    assert not rec.completed
    assert rec.stop_reason == 'aborted: a feature point left the image at sample 100'
    fig = image_error_metrics(rec, 0.02)
    assert fig['completed'] is False and fig['reason'] == rec.stop_reason
    assert all(math.isnan(fig[k]) for k in ('rms_px_after', 'rms_px', 'min_det'))
    done = image_error_metrics(run_visual_batch(VisualExperiment(n_iterations=1))[0], 0.02)
    assert done['completed'] is True and done['reason'] == '' and done['rms_px_after'] > 0


def test_every_batch_run_gives_incomplete_trials_nan_figures_and_the_reason():
    """jiang2002 (monitor), spacearm (runaway), tseng1991 (pose not drawable), kuc1991 (NaN)."""
    jiang = get('jiang2002')
    rows = load(jiang.batch)(jiang.settings({'controller': {'det_min': 1.0}}), iterations=2)
    assert [(r['trial'], r['iteration'], r['completed']) for r in rows] == [
        (1, None, False), (2, None, False)]
    assert all(r['reason'].startswith('stopped by the controller: |det J-hat|') for r in rows)
    assert all(math.isnan(r['rms_px_after']) and math.isnan(r['rms_px']) for r in rows)

    space = get('spacearm')
    rows = load(space.batch)(space.settings({
        'plant': {'t_f': 0.5, 'arm_delta': [0.005, -0.04, 0.05]},
        'controller': {'gamma': [1e13] * 4}}), iterations=2)
    assert [(r['iteration'], r['completed']) for r in rows] == [(None, False)] * 2
    assert all('group scales from its nominal' in r['reason'] for r in rows)
    assert all(set(r) == {'iteration', 'completed', 'reason'} for r in rows)  # no figure

    import ilc_ros.systems.tseng1991.core.batch as tseng_batch
    tseng = get('tseng1991')
    draw = tseng_batch.draw_scene

    def no_first_pose(seed, trial, *args):
        if trial == 1:
            raise IlcValueError('no eligible face in this pose')
        return draw(seed, trial, *args)
    tseng_batch.draw_scene = no_first_pose
    try:
        rows = load(tseng.batch)(tseng.settings({'plant': {'n_trials': 2}}))
    finally:
        tseng_batch.draw_scene = draw
    assert [(r['trial'], r['iteration'], r['completed']) for r in rows] == [
        (1, None, False), (2, 1, True)]
    assert rows[0]['reason'] == 'aborted: cannot start: no eligible face in this pose'
    assert 'refine_normal' not in rows[0] and 'refine_normal' in rows[1]

    from ilc_ros.core.joint_space import JointLearningController, record_metrics, run_trial
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment, make_plant, trial_verdict
    exp = KucExperiment(t_f=0.5)
    record = run_trial(make_plant(exp), JointLearningController(exp.reference(), exp.gains))
    good = trial_verdict(record, dict(record_metrics(record, (97.6, 186.4, 89.4)), iteration=1))
    assert good['completed'] is True and good['reason'] == ''
    assert np.all(good['rms_e'] > 0)
    record.T[40, 1] = np.inf
    bad = trial_verdict(record, dict(record_metrics(record, (97.6, 186.4, 89.4)), iteration=1))
    assert bad['completed'] is False and bad['iteration'] == 1
    assert bad['reason'] == 'aborted: non-finite command at sample 40 (the plant aborts the trial)'
    assert all(np.isnan(bad[k]).all() and np.shape(bad[k]) == (3,)
               for k in ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2', 'peak_torque'))
    kuc = get('kuc1991')
    rows = load(kuc.batch)(kuc.settings({'plant': {'t_f': 0.5}}), iterations=2)
    assert [(r['iteration'], r['completed'], r['reason']) for r in rows] == [
        (1, True, ''), (2, True, '')]


def test_sweep_keeps_incomplete_trials_as_nan_rows_and_its_summary_skips_them(tmp_path):
    """results.csv: completed false, the reason, nan figures; the summary says not completed."""
    jiang = get('jiang2002')
    grid = sweep.parse_grid(jiang, ['det_min=1.0e-9,1.0'])
    configs = sweep.configurations(jiang, {}, grid, 1, 2)
    records = []
    for c in configs:
        record = {'key': c['key'], 'index': c['index'], 'grid': c['grid'], 'seed': c['seed'],
                  'iterations': 2}
        record.update(sweep.run_configuration(jiang.batch, c['settings'], 2))
        records.append(record)
    path = sweep.write_csv(records, str(tmp_path / 'results.csv'))
    with open(path, encoding='utf-8', newline='') as f:
        rows = list(csv.DictReader(f))
    assert [(r['det_min'], r['trial'], r['completed']) for r in rows] == [
        ('1e-09', '1', 'true'), ('1e-09', '2', 'true'), ('1.0', '1', 'false'),
        ('1.0', '2', 'false')]
    for r in rows[2:]:
        assert r['reason'].startswith('stopped by the controller: |det J-hat|')
        assert r['iteration'] == '' and r['rms_px_after'] == 'nan' and r['rms_px'] == 'nan'
    assert all(float(r['rms_px_after']) > 0 and r['reason'] == '' for r in rows[:2])
    assert sweep.summary_status(records[0], 2) == '' and \
        sweep.summary_value(records[0], 'rms_px_after', 2) > 0
    assert sweep.summary_status(records[1], 2) == 'not completed'
    assert math.isnan(sweep.summary_value(records[1], 'rms_px_after', 2))
    missed = sweep.incomplete_trials(records[1])
    assert [i for i, _ in missed] == [1, 2] and sweep.incomplete_trials(records[0]) == []
    assert skipped_line(missed).startswith('2 trials not completed, skipped in the summaries: '
                                           'trials 1-2 (stopped by the controller: |det J-hat|')
    png = sweep.plot_summary(records, grid, 'rms_px_after', 2, str(tmp_path / 's.png'))
    assert os.path.getsize(png) > 10_000
