"""Knife-edge audit of the simulation tests (issue 14); a tool to rerun, not a unit test.

    python test/knife_edge.py tests [PYTEST ARGS]      # pass/fail of tests under every variant
    python test/knife_edge.py figures [CASE ...]       # spread of the asserted figures
    python test/knife_edge.py variants                 # list the variants

Each variant runs in a subprocess of its own:

* ``base``: the environment as it is;
* ``+u1``, ``-u1``, ``+u2``: every plant's initial state moved by ``--eps`` (default 1e-12, in
  m or rad) along a fixed unit direction (``u1`` or ``u2``, seeded by the state's size): the
  tool origin of jiang2002 (ToolPlant / RobotToolCarrier ``reset``), the joints of kuc1991
  (ManipulatorPlant ``reset``), the arm joints of spacearm (SpaceArmPlant ``reset``) and the
  object position of tseng1991 (Polyhedron ``posed``). The patch is installed in the worker
  process (test side only); in-process ROS nodes get it too, subprocess nodes do not;
* ``blas1``, ``blas2``: ``OPENBLAS_NUM_THREADS`` = 1 and 2;
* ``sandybridge``, ``nehalem``: ``OPENBLAS_CORETYPE``, the BLAS kernels another CPU would pick
  (AVX without FMA, SSE only); ``npy_v2``: ``NPY_DISABLE_CPU_FEATURES=X86_V3`` (numpy's own
  SIMD loops at the x86-64-v2 baseline). These are a proxy for another CPU, not one: a CPU with
  AVX-512 runs kernels this machine cannot.

``tests`` prints one row per test (``.`` passed, ``F`` failed, ``s`` skipped, per variant);
``figures`` prints, per figure a test asserts on, its value in ``base``, the relative spread
over the variants, and the margin to the test's threshold in the worst variant (a ratio > 1
holds). A figure of a trial that did not complete is NaN here, whatever the product reports.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

VARIANTS = {
    'base': ({}, None),
    '+u1': ({}, (1.0, 1)),
    '-u1': ({}, (-1.0, 1)),
    '+u2': ({}, (1.0, 2)),
    'blas1': ({'OPENBLAS_NUM_THREADS': '1'}, None),
    'blas2': ({'OPENBLAS_NUM_THREADS': '2'}, None),
    'sandybridge': ({'OPENBLAS_CORETYPE': 'Sandybridge'}, None),
    'nehalem': ({'OPENBLAS_CORETYPE': 'Nehalem'}, None),
    'npy_v2': ({'NPY_DISABLE_CPU_FEATURES': 'X86_V3'}, None),
}

# Tests whose assertions are exact by construction of the initial state (the plant starts on
# the reference, so e(0) = 0 exactly on any machine), or equalities of two runs of which the
# perturbation reaches only one (workers in other processes): a perturbation fails them by
# design, so a failure there is shown as 'x', not as a knife edge.
EXEMPT_FROM_PERTURBATION = {
    'test/systems/kuc1991/test_kuc1991_paper_claims.py::test_same_sample_update_stalls':
        'H(0) stays exactly 0 because e(0) = 0 exactly',
    'test/systems/spacearm/test_spacearm_controllers.py::'
    'test_leakage_pulls_the_estimates_toward_nominal_by_dt_sigma': 's = 0 exactly at sample 0',
    'test/cli/test_sweep.py::'
    'test_stacked_tasks_give_the_serial_rows_and_a_failure_stays_its_own_row':
        'Ray workers (other processes) against the serial run in this one',
    'test/cli/test_sweep.py::test_rows_equal_the_serial_run_failures_are_rows_and_it_resumes':
        'Ray workers (other processes) against the serial run in this one',
}

# The tests that run multi-trial (or long) simulations and assert on their outcome (no ROS).
AUDITED = [
    'test/systems/jiang2002/test_jiang2002_core.py',
    'test/systems/jiang2002/test_jiang2002_floor.py',
    'test/systems/spacearm/test_spacearm_controllers.py',
    'test/systems/spacearm/test_spacearm_memory_batch.py',
    'test/systems/kuc1991/test_kuc1991_paper_claims.py::test_same_sample_update_stalls',
    'test/systems/kuc1991/test_kuc1991_paper_claims.py::'
    'test_learning_rejects_a_repetitive_disturbance',
    'test/systems/kuc1991/test_kuc1991_stacked.py',
    'test/systems/kuc1991/test_kuc1991_laws_core.py',
    'test/systems/tseng1991/test_tseng1991_accuracy.py',
    'test/systems/tseng1991/test_tseng1991_calibration.py',
    'test/systems/tseng1991/test_tseng1991_prior.py',
    'test/cli/test_sweep.py',
    # In-process ROS (the plant node's reset is perturbed too):
    'test/systems/jiang2002/test_jiang2002_nodes.py::test_learning_on_extracted_features',
]


# ------------------------------------------------------------------------------ perturbation

def direction(n, seed):
    """Return the fixed unit vector (n,) of direction ``u<seed>``."""
    import numpy as np
    u = np.random.default_rng([int(seed), int(n), 14]).standard_normal(int(n))
    return u / np.linalg.norm(u)


def install_perturbation(eps):
    """Move every plant's initial state by ``eps`` (signed size) along ``u<seed>``.

    ``eps`` is ``(size, seed)``; patches the classes in this process (see the module docstring).
    """
    import numpy as np
    size, seed = eps

    def moved(x):
        x = np.array(x, dtype=float)
        return x + size * direction(x.size, seed).reshape(x.shape)

    from ilc_ros.core.models.manipulator import ManipulatorPlant
    from ilc_ros.systems.jiang2002.core.carrier import RobotToolCarrier
    from ilc_ros.systems.jiang2002.core.tool_plant import ToolPlant
    from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant
    from ilc_ros.systems.tseng1991.core.scene import Polyhedron

    def wrap(cls, name, which):
        orig = getattr(cls, name)

        def patched(self, *args, **kw):
            args = list(args)
            args[which] = moved(args[which])
            return orig(self, *args, **kw)
        patched.__doc__ = orig.__doc__
        setattr(cls, name, patched)

    wrap(ToolPlant, 'reset', 1)            # reset(R, p): p
    wrap(RobotToolCarrier, 'reset', 1)
    wrap(ManipulatorPlant, 'reset', 0)     # reset(q0, dq0): q0
    wrap(SpaceArmPlant, 'reset', 0)        # reset(arm_q, ...): arm_q
    wrap(Polyhedron, 'posed', 1)           # posed(R, p): p


# ------------------------------------------------------------------------------ figure cases
# Each case returns {figure: (value, op, threshold)} with op '<' or '>' (value op threshold is
# what the test asserts; None: reported only). Figures of incomplete trials are NaN.

def _jiang_errors(recs):
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import image_error_metrics
    return np.array([image_error_metrics(r, 0.02)['rms_px_after'] if r.completed else np.nan
                     for r in recs])


def _first_stop(recs):
    return next((r.iteration for r in recs if not r.completed), 0)


def case_jiang2002_paper60():
    """Run the paper's law, 60 trials, seed 0 (test_paper_law_drifts_and_robust_variant...)."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    recs = run_visual_batch(VisualExperiment(n_iterations=60, seed=0))
    e = _jiang_errors(recs)
    done = e[~np.isnan(e)]
    return {'first stopped trial (0: none)': (_first_stop(recs), None, None),
            'trials stopped: feature left the image': (
                sum('left the image' in r.stop_reason for r in recs), None, None),
            'trials stopped: singularity monitor': (
                sum('det J-hat' in r.stop_reason or 'depth' in r.stop_reason for r in recs),
                None, None),
            'e[10]': (e[9], None, None),
            'e[last completed] / e[10]': (done[-1] / e[9], None, None),
            'max e / e[10] over completed': (np.nanmax(e) / e[9], '>', 10.0)}


def case_jiang2002_robust60():
    """Q-filter + depth leak, 60 trials, seed 1."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    recs = run_visual_batch(VisualExperiment(
        config=VisualIlcConfig(q_cutoff=5.0, depth_leak=0.3), n_iterations=60, seed=1))
    e = _jiang_errors(recs)
    return {'completed trials': (sum(r.completed for r in recs), '>', 59.5),
            'max e[21:60] (px)': (np.nanmax(e[20:]), '<', 0.1),
            'e[60] / e[21]': (e[59] / e[20], '<', 1.05)}


def case_jiang2002_legacy5():
    """depth_pairing legacy, 5 trials (the numbers of the code before issue 9)."""
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    e = _jiang_errors(run_visual_batch(VisualExperiment(
        config=VisualIlcConfig(depth_pairing='legacy', det_rel_min=0.0), n_iterations=5)))
    return {f'e[{i + 1}] (px)': (e[i], None, None) for i in range(5)}


def case_jiang2002_learning6():
    """Paper settings, 6 trials, seeds 0 and 1 (test_learning_reduces_image_error...)."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    out = {}
    for seed in (0, 1):
        e = _jiang_errors(run_visual_batch(VisualExperiment(n_iterations=6, seed=seed)))
        out[f'seed {seed}: max e[i+1]/e[i], i<5'] = (np.max(e[1:5] / e[:4]), '<', 0.7)
        out[f'seed {seed}: e[6] / e[1]'] = (e[5] / e[0], '<', 0.05)
    return out


def case_jiang2002_pixel4():
    """Pixel vs normalized coordinates, 4 trials (test_pixel_coordinates_equal_normalized...)."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig

    def run(n=4, **kw):
        return _jiang_errors(run_visual_batch(VisualExperiment(config=VisualIlcConfig(**kw),
                                                               n_iterations=n)))
    px = {'coordinates': 'pixel', 'eps0': 0.12 * 1600, 'G': 50.0 / 1600 ** 2}
    e0, e1 = run(), run(**px)
    s0, s1 = run(delta_smooth=1e-5), run(**px, delta_smooth=1e-5 * 1600)
    e2 = run(coordinates='pixel', eps0=0.12 * 1600, n=3)
    return {'sgn: max |e_px / e_norm - 1|': (np.max(np.abs(e1 / e0 - 1)), '<', 1e-2),
            'smooth: max |e_px / e_norm - 1|': (np.max(np.abs(s1 / s0 - 1)), '<', 1e-9),
            'literal G: e[2] / e[1]': (e2[1] / e2[0], '>', 1.2),
            'literal G: e[3] / e_norm[3]': (e2[2] / e0[2], '>', 5.0)}


def case_jiang2002_floor10():
    """Floor by trial 10 (test_floor_by_trial_10_and_no_relapse), the variant and ff only."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import (image_error_metrics, run_visual_batch,
                                                      VisualExperiment)
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    out = {}
    variant = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}
    for name, kw in (('ff', {'feedforward': 'reference'}), ('variant', variant)):
        recs = run_visual_batch(VisualExperiment(config=VisualIlcConfig(**kw), n_iterations=10))
        e = _jiang_errors(recs)
        d = np.array([image_error_metrics(r, 0.02)['min_det'] for r in recs])
        out[f'{name}: e[10] (px)'] = (e[9], '<', 0.01)
        out[f'{name}: max e[i+1]/e[i]'] = (np.max(e[1:] / e[:-1]), '<', 1.5)
        out[f'{name}: min det / det[1]'] = (d.min() / d[0], '>', 0.5)
    recs = run_visual_batch(VisualExperiment(n_iterations=10))
    e = _jiang_errors(recs)
    d = np.array([image_error_metrics(r, 0.02)['min_det'] for r in recs])
    out['paper: e[10] (px)'] = (e[9], '>', 0.02)
    out['paper: min det / det[1]'] = (d.min() / d[0], '<', 0.1)
    return out


def case_jiang2002_variant60():
    """Run the variant for 60 trials and the feedforward-only law for 40, seed 2."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    variant = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}
    e = _jiang_errors(run_visual_batch(VisualExperiment(config=VisualIlcConfig(**variant),
                                                        n_iterations=60, seed=2)))
    ffr = run_visual_batch(VisualExperiment(config=VisualIlcConfig(feedforward='reference'),
                                            n_iterations=40, seed=2))
    ff = _jiang_errors(ffr)
    return {'variant: max e[10:60] (px)': (np.nanmax(e[9:]), '<', 0.01),
            'variant: max e[56:60] / min e[5:15]': (np.nanmax(e[55:]) / np.nanmin(e[4:15]),
                                                    '<', 3.0),
            'ff: first stopped trial (0: none)': (_first_stop(ffr), None, None),
            'ff: max e / e[10] over completed': (np.nanmax(ff) / ff[9], '>', 5.0)}


def case_jiang2002_fig5():
    """Fig. 5: box 0.2, det_min 5e-8, seeds 0, 5, 9 (which trials stop at the monitor)."""
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    out = {}
    for seed in (0, 5, 9):
        recs = run_visual_batch(VisualExperiment(
            config=VisualIlcConfig(box=0.2, det_min=5e-8), n_iterations=20, seed=seed))
        stops = [r.iteration for r in recs if not r.completed and 'det J-hat' in r.stop_reason]
        out[f'seed {seed}: trials stopped by det J-hat'] = (len(stops), None, None)
        out[f'seed {seed}: first such trial'] = (stops[0] if stops else 0, None, None)
    return out


def case_jiang2002_float32():
    """float32 features vs float64, the variant, 60 trials, seed 1."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    variant = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}
    runs = [_jiang_errors(run_visual_batch(VisualExperiment(
        config=VisualIlcConfig(**variant), n_iterations=60, seed=1, float32_features=f32)))
        for f32 in (False, True)]
    return {'max |e32 / e64 - 1|': (np.nanmax(np.abs(runs[1] / runs[0] - 1)), '<', 0.05)}


def case_kuc1991_claims80():
    """Run the 80-trial experiment in batch (what the bag test analyses), payload from 51."""
    import numpy as np
    from ilc_ros.core.models.manipulator import PayloadSchedule
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
    res = run_batch(KucExperiment(n_iterations=80, payload=PayloadSchedule(5.0, 51)))
    e = np.array([r['rms_e'] for r in res])
    de = np.array([r['rms_de'] for r in res])
    out = {f'rms_de[30] / rms_de[1], joint {j + 1}': (de[29, j] / de[0, j], None, None)
           for j in range(3)}
    below = np.nonzero(np.all(e[:50] / e[0] < 0.01, axis=1)
                       & np.all(de[:50] / de[0] < 0.01, axis=1))[0]
    out['first iteration all below 1 %'] = (int(below[0]) + 1 if below.size else 0, None, None)
    worst = np.maximum((e / e[0]).max(axis=1), (de / de[0]).max(axis=1))
    out['worst ratio at iteration 33'] = (worst[32], '>', 0.01)
    out['worst ratio at iteration 34'] = (worst[33], '<', 0.01)
    out['max rms_e[30] / rms_e[1]'] = (np.max(e[29] / e[0]), '<', 0.01)
    return out


def case_jiang2002_nodes60():
    """Run the variant, 60 trials, seed 0, float32 vs exact features (the 60-trial ROS test)."""
    import numpy as np
    from ilc_ros.systems.jiang2002.core.batch import run_visual_batch, VisualExperiment
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig
    variant = {'feedforward': 'reference', 'learning_shift': 1, 'delta_smooth': 1e-5}
    e32, e64 = (_jiang_errors(run_visual_batch(VisualExperiment(
        config=VisualIlcConfig(**variant), n_iterations=60, float32_features=f32)))
        for f32 in (True, False))
    return {'max |e32 / e64 - 1|': (np.nanmax(np.abs(e32 / e64 - 1)), '<', 0.05),
            'max e32[10:60] (px)': (np.nanmax(e32[9:]), '<', 0.01)}


def case_kuc1991_shift0():
    """Run shift = 0 for 50 trials (test_same_sample_update_stalls)."""
    import numpy as np
    from ilc_ros.core.models.manipulator import PayloadSchedule
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
    from ilc_ros.systems.kuc1991.core.law import KucGains
    gains0 = KucGains.create((100.0, 200.0, 100.0), (30.0, 70.0, 30.0), 0.6, shift=0)
    de = np.array([r['rms_de'] for r in run_batch(KucExperiment(
        gains=gains0, n_iterations=50, payload=PayloadSchedule(0.0, 0)))])
    ratio = de / de[0]
    return {'joint 3: ratio[50] / ratio[18]': (ratio[49, 2] / ratio[17, 2], '>', 1.5),
            'min over trials of max ratio': (ratio.max(axis=1).min(), '>', 0.01)}


def case_kuc1991_disturbance():
    """Run 30 trials with and without a repeating disturbance (test_learning_rejects_...)."""
    import numpy as np
    from ilc_ros.core.models.manipulator import PayloadSchedule, SinusoidalDisturbance
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
    dist = SinusoidalDisturbance(amplitude=(20.0, 30.0, 10.0), frequency=(0.5, 1.0, 2.0),
                                 phase=(0.0, 0.0, 0.0), offset=(5.0, -10.0, 3.0))
    none = PayloadSchedule(0.0, 0)
    clean = run_batch(KucExperiment(n_iterations=30, payload=none))
    dist_run = run_batch(KucExperiment(n_iterations=30, payload=none, disturbance=dist))
    return {'max |e_dist[30] / e_clean[30] - 1|': (
                np.max(np.abs(dist_run[29]['rms_e'] / clean[29]['rms_e'] - 1)), '<', 0.05),
            'max e_dist[30] / e_dist[1]': (
                np.max(dist_run[29]['rms_e'] / dist_run[0]['rms_e']), '<', 0.01)}


def case_spacearm_adaptive():
    """Adaptive vs computed torque, 3 trials (test_adaptive_beats_the_fixed_wrong_model...)."""
    import numpy as np
    from ilc_ros.systems.spacearm.core.batch import make_setup, run_trial, SpaceArmExperiment
    short = {'t_f': 2.0, 'arm_delta': (0.02, -0.15, 0.2)}

    def rms(log, ref):
        return float(np.sqrt(np.mean((log.arm_q - ref.q[:, 3:]) ** 2)))
    ct = make_setup(SpaceArmExperiment(controller='computed_torque', **short))
    _, log = run_trial(ct.plant, ct.controller, ct.reference)
    e_ct = rms(log, ct.reference)
    setup = make_setup(SpaceArmExperiment(controller='adaptive', **short))
    errors = []
    for _ in range(3):
        _, log = run_trial(setup.plant, setup.controller, setup.reference)
        errors.append(rms(log, setup.reference))
    return {'e[1] / e_ct': (errors[0] / e_ct, '<', 0.5),
            'e[2] / e[1]': (errors[1] / errors[0], '<', 1.0),
            'e[3] / e[2]': (errors[2] / errors[1], '<', 1.0)}


CASES = {name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith('case_')}


# ------------------------------------------------------------------------------ workers

def worker(args):
    """Run in the variant's process: install the perturbation, run, write JSON."""
    eps = json.loads(args.eps_json)
    sys.path.insert(0, ROOT)
    os.chdir(ROOT)
    if eps is not None:
        install_perturbation(eps)
    if args.mode == 'tests':
        import pytest
        outcomes = {}

        class Collect:
            def pytest_runtest_logreport(self, report):
                if report.when == 'call' or report.outcome != 'passed':
                    prev = outcomes.get(report.nodeid)
                    if prev in (None, 'passed'):
                        outcomes[report.nodeid] = report.outcome
        pytest.main(['-q', '-p', 'no:cacheprovider', *args.rest], plugins=[Collect()])
        result = outcomes
    else:
        import math
        result = {}
        for name in args.rest:
            figs = CASES[name]()
            result[name] = {k: [None if (isinstance(v, float) and math.isnan(v)) else float(v),
                                op, thr] for k, (v, op, thr) in figs.items()}
    with open(args.out, 'w') as f:
        json.dump(result, f)


def run_variants(mode, rest, names, eps, jobs):
    """Start one worker per variant (``jobs`` at a time); returns {variant: result}."""
    out = {}
    tmp = tempfile.mkdtemp(prefix='knife_edge_')
    pending = list(names)
    running = []
    while pending or running:
        while pending and len(running) < jobs:
            name = pending.pop(0)
            env_extra, pert = VARIANTS[name]
            if pert is not None:
                pert = (pert[0] * eps, pert[1])
            path = os.path.join(tmp, f'{name}.json')
            env = dict(os.environ, **env_extra, PYTHONPATH=ROOT)
            cmd = [sys.executable, os.path.abspath(__file__), '--worker', '--out', path,
                   '--eps-json', json.dumps(pert), mode, *rest]
            log = open(os.path.join(tmp, f'{name}.log'), 'w')
            running.append((name, path, subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=log,
                                                         stderr=subprocess.STDOUT), log))
            print(f'[{name}] started', file=sys.stderr, flush=True)
        name, path, proc, log = running.pop(0)
        proc.wait()
        log.close()
        try:
            with open(path) as f:
                out[name] = json.load(f)
        except OSError:
            out[name] = None
            print(f'[{name}] failed (rc {proc.returncode}); log in {tmp}', file=sys.stderr)
        print(f'[{name}] done', file=sys.stderr, flush=True)
    return out


def report_tests(results, names):
    """Print one row per test: a letter per variant ('x': an exempt test failed a perturbation)."""
    letter = {'passed': '.', 'failed': 'F', 'skipped': 's', None: '?'}
    ids = sorted({i for r in results.values() if r for i in r})
    print(' '.join(f'{n[:5]:>5}' for n in names), ' test')
    for i in ids:
        row = [letter.get((results[n] or {}).get(i), '?') for n in names]
        why = EXEMPT_FROM_PERTURBATION.get(i)
        if why:
            row = ['x' if c == 'F' and VARIANTS[n][1] is not None else c
                   for c, n in zip(row, names)]
        flag = '  <-- knife edge' if len(set(row) - {'x'}) > 1 else ''
        note = f'  (x: {why})' if why and 'x' in row else ''
        print(' '.join(f'{c:>5}' for c in row), '', i + flag + note)


def report_figures(results, names):
    """Print per figure the base value, the relative spread and the worst margin."""
    import math
    cases = sorted({c for r in results.values() if r for c in r})
    for case in cases:
        print(f'\n{case}: {CASES[case].__doc__.splitlines()[0]}')
        print(f'  {"figure":45s} {"base":>12s} {"rel. spread":>11s} {"margin":>8s}  holds')
        figs = next(r[case] for r in results.values() if r and case in r)
        for fig, (_, op, thr) in figs.items():
            vals = {n: (results[n] or {}).get(case, {}).get(fig, [None])[0] for n in names}
            base = vals.get('base')
            good = [v for v in vals.values() if v is not None]
            if base not in (None, 0) and good:
                spread = max(abs(v - base) for v in good) / abs(base)
            else:
                spread = float('nan')
            margin, holds = float('nan'), ''
            if op is not None:
                ok = [v is not None and (v < thr if op == '<' else v > thr)
                      for v in vals.values()]
                holds = 'all' if all(ok) else 'NOT ' + ','.join(
                    n for n, o in zip(vals, ok) if not o)
                m = [(thr / v if op == '<' else v / thr) for v in good if v]
                margin = min(m) if m else float('nan')
            shown = 'NaN' if base is None else f'{base:.6g}'
            nvals = sorted({round(v, 12) for v in good})
            extra = '' if len(nvals) <= 1 else f'  values {nvals[:6]}'
            print(f'  {fig:45s} {shown:>12s} {spread:11.2e} '
                  f'{"" if math.isnan(margin) else f"{margin:8.3g}":>8s}  {holds}{extra}')


def main(argv=None):
    """Parse the command line and run the audit."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--eps', type=float, default=1e-12, help='size of the perturbation')
    parser.add_argument('--variants', default=','.join(VARIANTS),
                        help='comma-separated variants (default: all)')
    parser.add_argument('--jobs', type=int, default=1, help='variants run at once')
    parser.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--eps-json', default='null', help=argparse.SUPPRESS)
    parser.add_argument('mode', choices=('tests', 'figures', 'variants'))
    parser.add_argument('rest', nargs=argparse.REMAINDER,
                        help='tests: pytest arguments (default: the audited list); '
                             'figures: case names (default: all)')
    args = parser.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    if args.worker:
        worker(args)
        return 0
    if args.mode == 'variants':
        for name, (env, pert) in VARIANTS.items():
            print(f'{name:12s} env {env or "-"}, perturbation '
                  f'{"-" if pert is None else f"{pert[0]:+g} x eps along u{pert[1]}"}')
        print('cases:', ' '.join(CASES))
        return 0
    names = [n for n in args.variants.split(',') if n]
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        print(f'knife_edge: unknown variants {unknown}; known: {list(VARIANTS)}',
              file=sys.stderr)
        return 2
    if args.mode == 'tests':
        rest = args.rest or AUDITED
        report_tests(run_variants('tests', rest, names, args.eps, args.jobs), names)
    else:
        rest = args.rest or list(CASES)
        bad = [c for c in rest if c not in CASES]
        if bad:
            print(f'knife_edge: unknown cases {bad}; known: {list(CASES)}', file=sys.stderr)
            return 2
        report_figures(run_variants('figures', rest, names, args.eps, args.jobs), names)
    return 0


if __name__ == '__main__':
    sys.exit(main())
