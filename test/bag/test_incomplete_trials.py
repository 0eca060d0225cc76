"""A trial that did not complete is never a number: every analysis says why and skips it.

Each test records a short in-process run of one system in which one trial does not complete
(kuc1991: the plant aborts it on a NaN command; jiang2002 and spacearm: the controller stops
it; tseng1991: the scene aborts a pose whose frame got no answer), then checks the bag's
analysis: the table says ``no figures`` with the reason, table.csv has ``completed`` false, the
reason and empty figures, the claims skip the trial and say so, the figure draws. For kuc1991
the same bag goes through ``ilc_experiment``'s ending: exit code 1, the count and the reasons
in its last lines; a bag in which nothing completed: the reasons, then one line, exit code 2.
"""

import csv
import math
import os
import shutil

import numpy as np
from rclpy.parameter import Parameter

from ilc_ros import systems
from ilc_ros.bag.trials import load_trials, skipped_line
from ilc_ros.ros.recorder import TrialRecorderNode
from ilc_ros.ros.trial_controller import StopTrial

NS = 1_000_000_000


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def recorder(ros, bag, system):
    return ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=bag, system=system)))


def read_csv(path):
    with open(path, encoding='utf-8', newline='') as f:
        return list(csv.DictReader(f))


def not_completed(name, bag):
    """Return what ilc_experiment's ending reports of a bag: ``(trials, [(trial, reason)])``."""
    from ilc_ros.cli.experiment import not_completed
    return not_completed(systems.get(name), bag)


def stop_in_trial(ctrl, trial_index, at_sample, why):
    """Make ``ctrl.compute`` raise StopTrial at one sample of its ``trial_index``-th trial."""
    compute = ctrl.compute
    seen = []

    def patched(k, sample):
        if k == 0:                   # each trial's sample 0 is answered once
            seen.append(k)
        if len(seen) == trial_index and k == at_sample:
            raise StopTrial(why)
        return compute(k, sample)
    ctrl.compute = patched


def kuc1991_bag(ros, bag, abort_trial=2):
    """Record 3 short kuc1991 trials; the controller sends NaN at sample 20 of one of them."""
    from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    rec = recorder(ros, bag, 'kuc1991')
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=3, payload_first_trial=0, min_subscribers=2, exit_when_done=True)))
    publish = ctrl.publish_command

    def nan_at_20(stamp, tau):
        if plant.trial == abort_trial and stamp == plant.start_ns + 20 * 5_000_000:
            tau = np.array([0.0, math.nan, 0.0])
        publish(stamp, tau)
    ctrl.publish_command = nan_at_20
    assert ros.spin_until(lambda: plant.done and rec.run_status is not None
                          and rec.n_iterations == 2 and rec.settings_recorded, timeout=60)
    assert plant.n_aborted == 1 and plant.n_complete == 2
    ros.spin_for(0.2)
    rec.close()
    return dict(rec.run_status, level=rec.run_level)


def test_kuc1991_aborted_trial_has_no_figures_and_the_experiment_exits_1(
        ros, tmp_path, monkeypatch, capsys):
    """Trial 2 aborted: NaN/empty everywhere with the reason; ilc_experiment exits 1."""
    from ilc_ros.cli import experiment
    from ilc_ros.systems.kuc1991 import analysis
    bag = str(tmp_path / 'bag')
    status = kuc1991_bag(ros, bag)
    bt = load_trials(bag, sample_topic='joint_states')
    assert [t.completed for t in bt.trials] == [True, False, True]
    assert 'NaN' in bt.trials[1].reason and bt.trials[1].reason.startswith('aborted')

    data = analysis.load(bag)
    tr = data.trials[1]
    assert not tr.complete and tr.iteration is None and 'NaN' in tr.reason
    assert [t.iteration for t in data.completed()] == [1, 2]
    trials, e = data.trial_series('rms_e')
    assert list(trials) == [1, 2, 3]
    assert np.isnan(e[1]).all() and np.isfinite(e[[0, 2]]).all() and (e[[0, 2]] > 0).all()
    text = analysis.table(data)
    row = next(ln for ln in text.splitlines() if ln.split()[:1] == ['2'])
    assert 'no figures: aborted' in row and 'NaN' in row
    assert not any(c in row for c in ('0.000e+00', 'e-0', 'e+0'))     # no number at all
    claims = analysis.claims(data)
    assert [i for i, _ in claims['skipped']] == [2]
    said = analysis.format_claims(claims)
    assert '1 trial not completed, skipped in the summaries: trial 2 (aborted' in said
    analysis.write_csv(data, str(tmp_path / 'table.csv'))
    rows = read_csv(tmp_path / 'table.csv')
    assert [r['completed'] for r in rows] == ['true', 'false', 'true']
    assert 'NaN' in rows[1]['reason'] and rows[0]['reason'] == rows[2]['reason'] == ''
    figures = [c for c in rows[0] if c.startswith(('rms_', 'sum_', 'peak_'))]
    assert len(figures) == 15 and all(rows[1][c] == '' for c in figures)
    assert all(float(rows[0][c]) > 0 for c in figures)
    assert os.path.getsize(analysis.figure(data, str(tmp_path / 'f.png'))) > 20_000

    # ilc_experiment's ending on this run: exit code 1, the count and the reason last.
    assert not_completed('kuc1991', bag) == (3, [(2, tr.reason)])
    code, lines = experiment.outcome_lines(systems.get('kuc1991'), bag, status)
    assert code == 1
    assert lines[0] == 'ilc_experiment: 1 of 3 trials did not complete:'
    assert lines[1].startswith('  trial 2: aborted:') and 'NaN' in lines[1]

    def fake_run(system, params_file, bag_path, *args, **kwargs):
        os.rmdir(bag_path) if os.path.isdir(bag_path) else None
        shutil.copytree(bag, bag_path)
        return bag_path, status
    monkeypatch.setattr(experiment, 'run_experiment', fake_run)
    out_bag = str(tmp_path / 'again')
    assert experiment.main(['kuc1991', '--iterations', '3', '--bag', out_bag,
                            '--no-figure', '--no-progress', '--domain-id', '1']) == 1
    last = capsys.readouterr().out.strip().splitlines()[-2:]
    assert last[0] == 'ilc_experiment: 1 of 3 trials did not complete:'
    assert last[1].startswith('  trial 2: aborted: ') and 'NaN' in last[1]
    assert 'false' in (tmp_path / 'again' / 'table.csv').read_text()


def test_experiment_with_no_completed_trial_gives_the_reasons_then_exits_2(
        ros, tmp_path, monkeypatch, capsys):
    """Every trial aborted (no controller): the reasons, then one error line, exit code 2."""
    from ilc_ros.cli import experiment
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    bag = str(tmp_path / 'bag')
    rec = recorder(ros, bag, 'kuc1991')
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=2, command_timeout=0.2, exit_when_done=True, min_subscribers=0)))
    assert ros.spin_until(lambda: plant.done and rec.run_status is not None, timeout=30)
    rec.close()
    status = dict(rec.run_status, level=rec.run_level)

    def fake_run(system, params_file, bag_path, *args, **kwargs):
        shutil.copytree(bag, bag_path)
        return bag_path, status
    monkeypatch.setattr(experiment, 'run_experiment', fake_run)
    assert experiment.main(['kuc1991', '--iterations', '2', '--bag', str(tmp_path / 'x'),
                            '--no-figure', '--no-progress', '--domain-id', '1']) == 2
    out = capsys.readouterr()
    lines = out.out.strip().splitlines()
    assert lines[-2].startswith('  trial 1: aborted: no command for sample 0')
    assert lines[-1].startswith('  trial 2: aborted: no command for sample 0')
    assert out.err.strip().splitlines() == [
        f'ilc_experiment: error: {tmp_path / "x"}: no trial was completed and learned from, '
        'nothing to analyse (see the status column above)']


def test_jiang2002_stopped_trial_has_no_figures(ros, tmp_path):
    """The controller stops trial 1 (as its singularity monitor does): no figures, the reason."""
    from ilc_ros.systems.jiang2002 import analysis
    from ilc_ros.systems.jiang2002.nodes.controller import Jiang2002ControllerNode
    from ilc_ros.systems.jiang2002.nodes.plant import Jiang2002PlantNode
    bag = str(tmp_path / 'bag')
    rec = recorder(ros, bag, 'jiang2002')
    ctrl = ros.add(Jiang2002ControllerNode(context=ros.context))
    stop_in_trial(ctrl, 1, 30, 'test monitor: |det J-hat| 1e-12 < det_min at t = 0.60 s')
    plant = ros.add(Jiang2002PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=3, min_subscribers=2, exit_when_done=True)))
    assert ros.spin_until(lambda: plant.done and rec.run_status is not None
                          and rec.n_iterations == 2 and rec.settings_recorded, timeout=90)
    ros.spin_for(0.2)
    rec.close()
    data = analysis.load(bag)
    first = data['trials'][0]
    assert first['metrics'] is None and first['iteration'] is None
    assert first['reason'] == ('stopped by the controller: test monitor: |det J-hat| 1e-12 < '
                               'det_min at t = 0.60 s')
    assert [t['iteration'] for t in data['trials']] == [None, 1, 2]
    text = analysis.table(data)
    row = next(ln for ln in text.splitlines() if ln.split()[:1] == ['1'])
    assert 'stopped' in row and 'no figures: stopped by the controller: test monitor' in row
    c = analysis.claims(data)
    assert c['stops'] == [(1, first['reason'])] and c['iterations'] == [1, 2]
    assert np.all(np.isfinite(c['rms_px_after'])) and min(c['rms_px_after']) > 0
    said = analysis.format_claims(c)
    assert '1 trial not completed, skipped in the summaries: trial 1 (stopped by the ' \
        'controller: test monitor' in said
    analysis.write_csv(data, str(tmp_path / 'table.csv'))
    rows = read_csv(tmp_path / 'table.csv')
    assert [r['completed'] for r in rows] == ['false', 'true', 'true']
    assert rows[0]['reason'] == first['reason']
    assert rows[0]['rms_px_after_1s'] == rows[0]['rms_px'] == rows[0]['min_det'] == ''
    assert float(rows[1]['rms_px_after_1s']) > 0
    assert os.path.getsize(analysis.figure(data, str(tmp_path / 'f.png'))) > 20_000
    assert not_completed('jiang2002', bag) == (3, [(1, first['reason'])])


def test_spacearm_stopped_trial_has_no_figures(ros, tmp_path):
    """The controller stops trial 2 (a runaway, as it would): no tracking figures, the reason."""
    from ilc_ros.systems.spacearm import analysis
    from ilc_ros.systems.spacearm.nodes.controller import SpaceArmControllerNode
    from ilc_ros.systems.spacearm.nodes.plant import SpaceArmPlantNode
    bag = str(tmp_path / 'bag')
    rec = recorder(ros, bag, 'spacearm')
    ctrl = ros.add(SpaceArmControllerNode(context=ros.context))
    stop_in_trial(ctrl, 2, 40, 'test: adaptation runaway')
    plant = ros.add(SpaceArmPlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, arm_delta=[0.005, -0.04, 0.05], n_trials=3, min_subscribers=2,
        exit_when_done=True)))
    assert ros.spin_until(lambda: plant.done and rec.run_status is not None
                          and rec.n_iterations == 2 and rec.settings_recorded, timeout=90)
    assert plant.n_complete == 3           # the plant ran it to the end (stopped safely)
    ros.spin_for(0.2)
    rec.close()
    data = analysis.load(bag)
    stopped = data.trials[1]
    assert stopped.reason == 'stopped by the controller: test: adaptation runaway'
    assert stopped.tracking == {} and stopped.verdict == 'stopped'
    assert data.skipped() == [(2, stopped.reason)]
    trials, e = data.trial_series('rms_arm_error_total')
    assert list(trials) == [1, 2, 3] and np.isnan(e[1]) and np.all(e[[0, 2]] > 0)
    row = analysis.table(data).splitlines()[3]
    assert row.split()[0] == '2' and 'no figures: stopped by the controller' in row
    c = analysis.claims(data)
    assert c['learned'] == 2 and c['skipped'] == [(2, stopped.reason)]
    assert '1 trial not completed, skipped in the summaries: trial 2 (stopped' in \
        analysis.format_claims(c)
    analysis.write_csv(data, str(tmp_path / 'table.csv'))
    rows = read_csv(tmp_path / 'table.csv')
    assert [r['completed'] for r in rows] == ['true', 'false', 'true']
    assert rows[1]['reason'] == stopped.reason
    for col in ('rms_arm_error_total', 'max_arm_error', 'rms_arm_error_1', 'peak_wheel_speed_1',
                'saturated_samples', 'angular_momentum_drift'):
        assert rows[1][col] == '' and rows[0][col] != '', col
    assert os.path.getsize(analysis.figure(data, str(tmp_path / 'f.png'))) > 20_000
    assert not_completed('spacearm', bag) == (3, [(2, stopped.reason)])


def test_tseng1991_aborted_pose_is_skipped_with_its_reason(ros, tmp_path):
    """A frame of pose 1 gets no answer: the scene aborts the pose; a row with the reason."""
    from ilc_ros.systems.tseng1991 import analysis
    from ilc_ros.systems.tseng1991.nodes.laser_grid import Tseng1991LaserGridNode
    from ilc_ros.systems.tseng1991.nodes.scene import Tseng1991SceneNode
    bag = str(tmp_path / 'bag')
    rec = recorder(ros, bag, 'tseng1991')
    grid = ros.add(Tseng1991LaserGridNode(context=ros.context))
    measure = grid._measure

    def drop_frame_1_of_pose_1(msg):
        if msg.header.stamp.sec * NS + msg.header.stamp.nanosec != NS // 2:
            measure(msg)                     # frame 1 of pose 1 (t = 0.5 s) is never answered
    grid._measure = drop_frame_1_of_pose_1
    scene = ros.add(Tseng1991SceneNode(context=ros.context, parameter_overrides=params(
        n_trials=2, min_subscribers=2, exit_when_done=True, command_timeout=6.0)))
    assert ros.spin_until(lambda: scene.done and rec.run_status is not None
                          and rec.n_iterations >= 1 and rec.settings_recorded, timeout=120)
    assert scene.n_aborted == 1 and scene.n_complete == 1
    ros.spin_for(0.2)
    rec.close()
    data = analysis.load(bag)
    assert [t['reason'].split(':')[0] for t in data['trials']] == ['aborted', '']
    assert 'no command for sample 1' in data['trials'][0]['reason']
    assert {f['pose'] for f in data['frames']} == {2}
    text = analysis.table(data)
    assert '1 pose not completed, skipped in the summaries: pose 1 (aborted: no command' in text
    c = analysis.claims(data)
    assert c['skipped'] == [(1, data['trials'][0]['reason'])]
    assert '1 of 2 poses not completed: skipped' in analysis.format_claims(c)
    analysis.write_csv(data, str(tmp_path / 'table.csv'))
    rows = read_csv(tmp_path / 'table.csv')
    assert rows[0]['pose'] == '1' and rows[0]['completed'] == 'false'
    assert rows[0]['reason'] == data['trials'][0]['reason']
    assert all(rows[0][k] == '' for k in ('frame', 'found', 'normal_deg'))
    assert len(rows) > 1 and all(r['pose'] == '2' and r['completed'] == 'true' for r in rows[1:])
    assert not_completed('tseng1991', bag) == (2, [(1, data['trials'][0]['reason'])])


def test_skipped_line_groups_consecutive_trials_by_kind():
    """Trials 50-60 stopped, 62 aborted: two groups, each with its first reason."""
    rows = [(k, f'stopped by the controller: det at t = {k / 10:.1f} s') for k in range(50, 61)]
    rows.append((62, 'aborted: no command for sample 0'))
    line = skipped_line(rows)
    assert line == ('12 trials not completed, skipped in the summaries: trials 50-60 (stopped '
                    'by the controller: det at t = 5.0 s, ...); trial 62 (aborted: no command '
                    'for sample 0)')
    assert skipped_line([]) == ''
