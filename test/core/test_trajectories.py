"""Tests of ilc_ros.core.trajectories: JointTrajectory YAML, bags, the spline, named, limits."""

from pathlib import Path
import re
import sysconfig
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from scipy.interpolate import make_interp_spline
import yaml

from ilc_ros.bag.writer import BagWriter
from ilc_ros.core import trajectories as tr
from ilc_ros.core.errors import IlcConfigError, TrajectoryError, TrajectoryLimitError
from ilc_ros.core.models.puma560 import build_model, JOINT_NAMES
from ilc_ros.core.trajectories import (
    check_limits, interpolate, inverse_dynamics, named_trajectory, read_trajectory_bag,
    read_trajectory_yaml, sample, Waypoints)
from ilc_ros.core.trajectory import Reference

NS = 1_000_000_000
ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config' / 'trajectories'

# As `ros2 topic pub /joint_trajectory trajectory_msgs/msg/JointTrajectory "$(cat f.yaml)"`
# takes it: every field of the message, empty arrays where a point gives nothing.
PUB_YAML = """\
header:
  stamp: {sec: 0, nanosec: 0}
  frame_id: ''
joint_names: [shoulder, elbow]
points:
- positions: [0.0, 0.5]
  velocities: []
  accelerations: []
  effort: []
  time_from_start: {sec: 0, nanosec: 0}
- positions: [0.4, -0.25]
  velocities: [0.3, 0.0]
  accelerations: []
  effort: [1.0, 2.0]
  time_from_start: {sec: 1, nanosec: 500000000}
- positions: [1.0, 0.1]
  time_from_start: {sec: 3}
"""


def raises(match):
    """Expect a one-line TrajectoryError whose message matches ``match``."""
    return pytest.raises(TrajectoryError, match=match)


def one_line(exc_info):
    """Assert the error is a single line (no traceback-like text) and a config error."""
    assert isinstance(exc_info.value, IlcConfigError)
    assert '\n' not in str(exc_info.value)
    return str(exc_info.value)


# ----------------------------------------------------------------------------- YAML


def test_yaml_as_ros2_topic_pub_takes_it(tmp_path):
    """Every field read; empty arrays are 'not given'; effort ignored with a note; sec alone."""
    path = tmp_path / 'wave.yaml'
    path.write_text(PUB_YAML)
    for source, w in (('wave.yaml', read_trajectory_yaml(path)),
                      ('wave.yaml', read_trajectory_yaml(str(path))),
                      ('text', read_trajectory_yaml(PUB_YAML))):
        assert w.source == source
        assert w.joint_names == ('shoulder', 'elbow')
        np.testing.assert_array_equal(w.times, [0.0, 1.5, 3.0])
        np.testing.assert_array_equal(w.positions, [[0.0, 0.5], [0.4, -0.25], [1.0, 0.1]])
        assert np.isnan(w.velocities[0]).all() and np.isnan(w.velocities[2]).all()
        np.testing.assert_array_equal(w.velocities[1], [0.3, 0.0])
        assert w.accelerations is None
        assert len(w.notes) == 1 and 'effort' in w.notes[0] and 'ignored' in w.notes[0]
        assert w.t_f == 3.0 and w.n_joints == 2


def test_yaml_flow_form_of_the_command_line():
    """The one-line form given to ros2 topic pub on the command line."""
    w = read_trajectory_yaml('{joint_names: [a, b], points: [{positions: [0, 1], '
                             'time_from_start: {sec: 0}}, {positions: [1, 0], '
                             'time_from_start: {nanosec: 250000000}}]}')
    np.testing.assert_array_equal(w.times, [0.0, 0.25])
    np.testing.assert_array_equal(w.positions, [[0.0, 1.0], [1.0, 0.0]])
    assert w.velocities is None and w.notes == ()


def _message_fields(msg):
    """Return a ROS message as plain data, as ros2 topic echo prints it (no rosidl_runtime_py)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: _message_fields(getattr(msg, name))
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or hasattr(msg, 'tolist'):
        return [_message_fields(v) for v in (msg.tolist() if hasattr(msg, 'tolist') else msg)]
    return msg


def test_yaml_written_from_a_real_message():
    """A trajectory_msgs message dumped as ros2 topic echo does (block style, '---') reads back."""
    msgs = pytest.importorskip('trajectory_msgs.msg')
    from builtin_interfaces.msg import Duration
    rng = np.random.default_rng(3)
    names = ['shoulder_pan_joint', 'elbow_joint', 'wrist_1_joint']
    msg = msgs.JointTrajectory(joint_names=names)
    times = [(0, 0), (0, 750_000_000), (2, 5), (4, 0)]
    for i, (sec, nsec) in enumerate(times):
        point = msgs.JointTrajectoryPoint(
            positions=rng.normal(size=3).tolist(),
            velocities=[] if i in (0, 3) else rng.normal(size=3).tolist(),
            time_from_start=Duration(sec=sec, nanosec=nsec))
        msg.points.append(point)
    text = yaml.safe_dump(_message_fields(msg), default_flow_style=False) + '---\n'
    assert 'nanosec: 750000000' in text and '- shoulder_pan_joint' in text
    w = read_trajectory_yaml(text)
    assert w.joint_names == tuple(names)
    np.testing.assert_array_equal(w.times, [s + n / NS for s, n in times])
    np.testing.assert_array_equal(w.positions, [list(p.positions) for p in msg.points])
    np.testing.assert_array_equal(w.velocities[1:3], [list(p.velocities) for p in msg.points[1:3]])
    assert np.isnan(w.velocities[[0, 3]]).all()
    assert w.accelerations is None


def _edit(old, new, text=PUB_YAML):
    assert old in text, old
    return text.replace(old, new, 1)


BAD_YAML = [
    ('[1, 2]', 'is a mapping with joint_names and points; got list'),
    ('joint_names: [a]\n', "missing field 'points'"),
    ('points: []\n', "missing field 'joint_names'"),
    (_edit('joint_names', 'jointnames'), "unknown field 'jointnames' \\(did you mean "
                                         "'joint_names'\\?\\)"),
    (_edit('  velocities: [0.3, 0.0]', '  velocity: [0.3, 0.0]'),
     "point 1: unknown field 'velocity' \\(did you mean 'velocities'\\?\\)"),
    (_edit('{sec: 3}', '{sec: 3, nsec: 0}'), "point 2: time_from_start: unknown field 'nsec'"),
    (_edit('  frame_id', '  frameid'), "header: unknown field 'frameid' \\(did you mean"),
    (_edit("header:\n  stamp: {sec: 0, nanosec: 0}\n  frame_id: ''\n", 'header: 3\n'),
     'header must be a mapping'),
    (_edit('- positions: [1.0, 0.1]\n', '- velocities: [1.0, 0.1]\n'),
     "point 2: missing field 'positions'"),
    (_edit('  time_from_start: {sec: 3}\n', ''), "point 2: missing field 'time_from_start'"),
    (_edit('[0.4, -0.25]', '[0.4]'), 'point 1: positions has 1 values but joint_names has 2'),
    (_edit('[0.3, 0.0]', '[0.3, 0.0, 1.0]'), 'point 1: velocities has 3 values'),
    (_edit('  accelerations: []\n  effort: [1.0', '  accelerations: [1]\n  effort: [1.0'),
     'point 1: accelerations has 1 values'),
    (_edit('[0.4, -0.25]', '[0.4, .nan]'), r'point 1: positions\[1\] \(elbow\) is nan'),
    (_edit('[0.4, -0.25]', '[.inf, 0]'), r'point 1: positions\[0\] \(shoulder\) is inf'),
    (_edit('[0.3, 0.0]', '[0.3, -.inf]'), r'point 1: velocities\[1\] \(elbow\) is -inf'),
    (_edit('[0.4, -0.25]', '[0.4, 1.0e+999]'), r'positions\[1\] \(elbow\) is inf'),
    (_edit('[0.4, -0.25]', '[0.4, 1' + '0' * 400 + ']'), r'positions\[1\] \(elbow\) is inf'),
    (_edit('[0.4, -0.25]', '[0.4, true]'), r'positions\[1\] \(elbow\) must be a number'),
    (_edit('[0.4, -0.25]', '[0.4, abc]'), r'positions\[1\] \(elbow\) must be a number'),
    (_edit('[0.4, -0.25]', '0.4'), 'point 1: positions must be a list of numbers'),
    (_edit('{sec: 3}', '{sec: 1, nanosec: 500000000}'),
     'point 2: time_from_start 1.5 s is not after that of point 1, 1.5 s'),
    (_edit('{sec: 3}', '{sec: 1}'), 'point 2: time_from_start 1 s is not after that of point 1'),
    (_edit('{sec: 0, nanosec: 0}\n- positions: [0.4',
           '{sec: -1, nanosec: 0}\n- positions: [0.4'),
     'point 0: time_from_start is negative'),
    (_edit('{sec: 1, nanosec: 500000000}', '{sec: 1, nanosec: 1000000000}'),
     r'point 1: time_from_start.nanosec = 1000000000 is outside \[0, 1000000000\)'),
    (_edit('{sec: 1, nanosec: 500000000}', '{sec: 1, nanosec: -1}'),
     'point 1: time_from_start.nanosec = -1 is outside'),
    (_edit('{sec: 3}', '3.5'), r'point 2: time_from_start must be a mapping .*for 3.5 s '
                               r'write \{sec: 3, nanosec: 500000000\}'),
    (_edit('{sec: 3}', '{sec: 3.5}'), 'point 2: time_from_start.sec must be an integer'),
    (_edit('{sec: 3}', '{sec: 3000000000}'), 'sec = 3000000000 is outside int32'),
    (_edit('[shoulder, elbow]', '[shoulder, shoulder]'), "joint 'shoulder' appears twice"),
    (_edit('[shoulder, elbow]', '[shoulder, 1]'), r'joint_names\[1\] = 1 is not a name'),
    (_edit('[shoulder, elbow]', '[]'), 'joint_names must be a non-empty list'),
    ('joint_names: [a]\npoints: {positions: [1]}\n', 'points must be a list'),
    ('joint_names: [a]\npoints:\n- positions: [1]\n  time_from_start: {sec: 1}\n',
     'at least two points; got 1'),
    ('joint_names: [a]\npoints:\n- 3\n- 4\n', 'point 0: a point is a mapping'),
    ('joint_names: [a, b\npoints: []\n', 'not valid YAML at line 2'),
    (PUB_YAML + '---\n' + PUB_YAML, 'expected one JointTrajectory message, found 2'),
    ('[' * 20000 + ']' * 20000, 'YAML'),
    ('no_such_trajectory.yaml', 'no_such_trajectory.yaml: no such file'),
]


@pytest.mark.parametrize('text, match', BAD_YAML, ids=[m[:40] for _, m in BAD_YAML])
def test_yaml_bad_input_one_line(text, match):
    """Each mistake is refused in one line naming the point and the field."""
    with raises(match) as info:
        read_trajectory_yaml(text)
    one_line(info)


def test_yaml_echo_trailing_separator_is_fine():
    """ros2 topic echo --once ends the message with '---': one document, accepted."""
    assert read_trajectory_yaml(PUB_YAML + '---\n').t_f == 3.0


def test_yaml_file_errors(tmp_path, monkeypatch):
    """Missing, a folder, binary, too large, too many points: one line each."""
    with raises('nothing.yaml: no such file'):
        read_trajectory_yaml(tmp_path / 'nothing.yaml')
    with raises('is a folder'):
        read_trajectory_yaml(tmp_path)
    (tmp_path / 'b.yaml').write_bytes(b'\xff\xfe\x00joint')
    with raises('not a text file'):
        read_trajectory_yaml(tmp_path / 'b.yaml')
    big = tmp_path / 'big.yaml'
    big.write_text(PUB_YAML + '#' * tr.MAX_YAML_BYTES)
    with raises(f'bytes is larger than the {tr.MAX_YAML_BYTES} bytes') as info:
        read_trajectory_yaml(big)
    one_line(info)
    with raises('larger than'):
        read_trajectory_yaml(PUB_YAML + '#' * tr.MAX_YAML_BYTES)
    monkeypatch.setattr(tr, 'MAX_POINTS', 2)
    with raises('3 points; at most 2'):
        read_trajectory_yaml(PUB_YAML)
    monkeypatch.setattr(tr, 'MAX_JOINTS', 1)
    with raises('2 joint names; at most 1'):
        read_trajectory_yaml(PUB_YAML)


def test_waypoints_validate_themselves():
    """Waypoints built in code are held to the same rules (times, shapes, finiteness, names)."""
    ok = {'joint_names': ('a', 'b'), 'times': [0.0, 1.0], 'positions': [[0, 0], [1, 1]]}
    Waypoints(**ok)
    for change, match in (({'times': [0.0, 0.0]}, 'strictly increase'),
                          ({'times': [-0.5, 1.0]}, 'start at >= 0'),
                          ({'times': [0.0]}, 'at least two points'),
                          ({'positions': [[0, 0], [1, np.nan]]}, 'positions contains NaN'),
                          ({'positions': [[0, 0, 0], [1, 1, 1]]}, 'shape'),
                          ({'velocities': [[0, np.nan], [1, 1]]}, 'velocities contains NaN'),
                          ({'joint_names': ('a', 'a')}, "'a' is named twice"),
                          ({'joint_names': ('a', '')}, 'non-empty strings')):
        with raises(match):
            Waypoints(**dict(ok, **change))
    # A whole NaN row is a point that gives no velocity: allowed.
    w = Waypoints(**ok, velocities=[[np.nan, np.nan], [0.0, 1.0]])
    with pytest.raises(ValueError):
        w.positions[0, 0] = 1.0          # read-only


# ----------------------------------------------------------------------------- spline


def _random_waypoints(m, n=3, seed=0, t0=0.0):
    rng = np.random.default_rng(seed)
    times = t0 + np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 1.0, m - 1))])
    return Waypoints(tuple(f'j{i}' for i in range(n)), times, rng.normal(size=(m, n)))


@pytest.mark.parametrize('m', [2, 3, 7, 200])
def test_spline_passes_through_every_waypoint_at_rest_at_both_ends(m):
    """Through every waypoint at its (off-grid) time; q', q'' zero at both ends."""
    w = _random_waypoints(m, seed=m)
    q, dq, ddq = interpolate(w)(w.times)
    np.testing.assert_allclose(q, w.positions, rtol=0, atol=1e-9)
    for arr in (dq, ddq):
        np.testing.assert_allclose(arr[[0, -1]], 0.0, atol=1e-9)


@pytest.mark.parametrize('m', [2, 3, 10, 500])
def test_spline_equals_the_clamped_quintic_interpolating_spline(m):
    """Positions only: our minimum-jerk C2 quintic is scipy's clamped quintic spline (C4)."""
    w = _random_waypoints(m, seed=10 + m)
    zero = np.zeros(w.n_joints)
    ref = make_interp_spline(w.times, w.positions, k=5,
                             bc_type=([(1, zero), (2, zero)], [(1, zero), (2, zero)]))
    t = np.linspace(0.0, w.t_f, 3001)
    q, dq, ddq = interpolate(w)(t)
    scale = np.abs(ref(t, 2)).max()
    np.testing.assert_allclose(q, ref(t), atol=1e-9 * max(1.0, np.abs(ref(t)).max()))
    np.testing.assert_allclose(dq, ref(t, 1), atol=1e-8 * max(1.0, np.abs(ref(t, 1)).max()))
    np.testing.assert_allclose(ddq, ref(t, 2), atol=1e-7 * max(1.0, scale))


def test_two_waypoints_are_the_minimum_jerk_move():
    """q0 + D (10 s^3 - 15 s^4 + 6 s^5), s = t / T, and its derivatives, sampled exactly."""
    q0, q1, t_f = np.array([0.2, -1.0]), np.array([1.4, 0.5]), 2.5
    w = Waypoints(('a', 'b'), [0.0, t_f], [q0, q1])
    ref = sample(w, 0.005)
    s = (ref.times / t_f)[:, None]
    d = q1 - q0
    np.testing.assert_allclose(ref.q, q0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-12)
    np.testing.assert_allclose(ref.dq, d / t_f * (30 * s**2 - 60 * s**3 + 30 * s**4),
                               atol=1e-11)
    np.testing.assert_allclose(ref.ddq, d / t_f**2 * (60 * s - 180 * s**2 + 120 * s**3),
                               atol=1e-10)
    assert ref.n_samples == 501 and ref.dt == 0.005


def _continuity(f, knots, eps=1e-7):
    """Largest jump of q, dq, ddq across the interior knots (f evaluated at t -/+ eps)."""
    left, right = f(knots[1:-1] - eps), f(knots[1:-1] + eps)
    return [np.abs(a - b).max() for a, b in zip(left, right)]


def test_given_velocities_and_accelerations_are_honoured_and_the_spline_is_c2():
    """Velocities on every point, then accelerations too: both met at the knots; C2."""
    rng = np.random.default_rng(5)
    times = np.array([0.0, 0.7, 1.5, 2.0, 3.2])
    pos = rng.normal(size=(5, 2))
    vel = rng.normal(size=(5, 2))
    acc = rng.normal(size=(5, 2))
    for given_acc in (None, acc):
        w = Waypoints(('a', 'b'), times, pos, velocities=vel, accelerations=given_acc)
        f = interpolate(w)
        q, dq, ddq = f(times)
        np.testing.assert_allclose(q, pos, atol=1e-12)
        np.testing.assert_allclose(dq, vel, atol=1e-12)
        if given_acc is not None:
            np.testing.assert_allclose(ddq, acc, atol=1e-10)
        else:
            np.testing.assert_allclose(ddq[[0, -1]], 0.0, atol=1e-10)   # rest-like ends
        jumps = _continuity(f, times)
        assert jumps[0] < 1e-6 and jumps[1] < 1e-5 and jumps[2] < 1e-4   # C2: O(eps) only


def test_quintic_hermite_is_scipys_from_derivatives():
    """The vectorised pieces equal BPoly.from_derivatives on [q, dq, ddq] at every knot."""
    from scipy.interpolate import BPoly
    rng = np.random.default_rng(6)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 2.0, 40))])
    p, v, a = rng.normal(size=(3, 41, 2))
    ours = tr.quintic_hermite(times, p, v, a)
    ref = BPoly.from_derivatives(times, np.stack([p, v, a], axis=1))
    t = np.linspace(0.0, times[-1], 4001)
    for k in range(3):
        scale = np.abs(ref.derivative(k)(t)).max()
        np.testing.assert_allclose(ours.derivative(k)(t), ref.derivative(k)(t),
                                   atol=1e-12 * scale)


def test_velocities_on_some_points_only():
    """Per point, as the message allows: given ones met, the others chosen; still C2."""
    w = read_trajectory_yaml(PUB_YAML)        # velocities on point 1 only
    f = interpolate(w)
    q, dq, _ = f(w.times)
    np.testing.assert_allclose(q, w.positions, atol=1e-12)
    np.testing.assert_allclose(dq[1], [0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(dq[[0, 2]], 0.0, atol=1e-12)          # rest at the ends
    jumps = _continuity(f, w.times)
    assert jumps[1] < 1e-5 and jumps[2] < 1e-4
    # And free ones are minimum-jerk: fixing a free knot's velocity at the chosen value
    # changes nothing (the solver's optimum is consistent with the Hermite path).
    free = _random_waypoints(6, seed=4)
    f_free = interpolate(free)
    chosen = f_free(free.times)[1]
    vel = np.full_like(chosen, np.nan)
    vel[2] = chosen[2]
    fixed = Waypoints(free.joint_names, free.times, free.positions, velocities=vel)
    t = np.linspace(0, free.t_f, 777)
    for a, b in zip(f_free(t), interpolate(fixed)(t)):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_first_point_after_zero_holds_its_position():
    """A first point at 0.5 s: q = p0 at rest until then, then the spline (continuous)."""
    text = 'joint_names: [a]\npoints:\n- positions: [0.3]\n  time_from_start: {nanosec: ' \
           '500000000}\n- positions: [1.3]\n  time_from_start: {sec: 2}\n'
    w = read_trajectory_yaml(text)
    assert any('holds its position' in n for n in w.notes)
    ref = sample(w, 0.01)
    assert ref.n_samples == 201
    np.testing.assert_array_equal(ref.q[:51, 0], 0.3)
    np.testing.assert_array_equal(ref.dq[:51], 0.0)
    np.testing.assert_array_equal(ref.ddq[:51], 0.0)
    s = (ref.times[50:] - 0.5) / 1.5
    np.testing.assert_allclose(ref.q[50:, 0], 0.3 + 10 * s**3 - 15 * s**4 + 6 * s**5, atol=1e-12)
    moving = _edit('[0.3]', '[0.3]\n  velocities: [1.0]', text)
    assert any('nonzero velocity' in n for n in read_trajectory_yaml(moving).notes)
    with raises('first point is at t = 0.5 s .* velocities and accelerations must then be zero'):
        sample(read_trajectory_yaml(moving), 0.01)


def test_sample_grid_and_column_order():
    """N dt = last time; columns follow joint_names; values are the spline's."""
    w = read_trajectory_yaml(PUB_YAML)
    ref = sample(w, 0.005, joint_names=['elbow', 'shoulder'])
    assert isinstance(ref, Reference) and ref.n_samples == 601 and ref.n_joints == 2
    q, dq, ddq = interpolate(w)(ref.times)
    np.testing.assert_array_equal(ref.q, q[:, ::-1])
    np.testing.assert_array_equal(ref.dq, dq[:, ::-1])
    np.testing.assert_array_equal(ref.ddq, ddq[:, ::-1])
    np.testing.assert_allclose(ref.q[300], [-0.25, 0.4], atol=1e-12)   # waypoint at 1.5 s


@pytest.mark.parametrize('dt, match', [
    (0.007, 'last time 3 s is not a whole number of samples dt = 0.007 s; make it 2.996 s or '
            '3.003 s'),
    (0.0, 'dt must be a finite number > 0'), (-0.005, 'dt must be'), (float('nan'), 'dt must'),
    (float('inf'), 'dt must'), (True, 'dt must'), (4.0, 'make it 4 s')])
def test_sample_refuses_a_bad_dt(dt, match):
    """A last time that is not k dt is refused with the nearest valid ones."""
    with raises(match) as info:
        sample(read_trajectory_yaml(PUB_YAML), dt)
    one_line(info)


def test_sample_refuses_unknown_missing_and_locked_joints():
    """Named: joints the robot does not control (with a suggestion), lacks, or locks."""
    w = read_trajectory_yaml(PUB_YAML)
    with raises(r"names joint\(s\) \['elbow'\] that the robot does not control \(did you mean "
                r"'elbow_joint'\?\); controlled: \['shoulder', 'elbow_joint'\]"):
        sample(w, 0.005, ['shoulder', 'elbow_joint'])
    with raises(r"gives no positions for controlled joint\(s\) \['wrist'\]"):
        sample(w, 0.005, ['shoulder', 'elbow', 'wrist'])
    with raises("moves joint 'elbow', which is locked"):
        sample(w, 0.005, ['shoulder'], locked=['elbow'])
    with raises("'shoulder' is listed twice"):
        sample(w, 0.005, ['shoulder', 'shoulder', 'elbow'])


def test_many_waypoints_sample_quickly_and_exactly():
    """A 2000-point file (a dense recording written out) samples without ringing at the knots."""
    w = _random_waypoints(2000, n=2, seed=9)
    f = interpolate(w)
    np.testing.assert_allclose(f(w.times)[0], w.positions, atol=1e-8)


# ----------------------------------------------------------------------------- named


@pytest.mark.parametrize('t_f, dt', [(6.0, 0.005), (6.0, 0.001), (3.0, 0.01), (0.5, 0.005)])
def test_kuc1991_named_equals_the_kuc1991_system_bit_for_bit(t_f, dt):
    """Sampled, named kuc1991 is sample_reference('kuc1991') exactly (no spline involved)."""
    from ilc_ros.systems.kuc1991.core import trajectory as kuc
    assert kuc.kuc_trajectory is tr.kuc_trajectory          # moved to core, re-exported
    w = named_trajectory('kuc1991', duration=t_f)
    assert w.source.startswith('named:kuc1991') and w.joint_names == JOINT_NAMES
    ours, theirs = sample(w, dt, JOINT_NAMES), kuc.sample_reference('kuc1991', t_f, dt)
    for name in ('q', 'dq', 'ddq'):
        assert np.array_equal(getattr(ours, name), getattr(theirs, name)), name
    assert ours.dt == theirs.dt and ours.fingerprint() == theirs.fingerprint()
    # The dense description is the function's values.
    np.testing.assert_array_equal(w.positions, tr.kuc_trajectory(w.times)[0])


def test_kuc1991_named_joints():
    """Three joints, relabelled at will (columns then reorder), else refused."""
    w = named_trajectory('kuc1991', ['a', 'b', 'c'])
    ref = sample(w, 0.005, ['c', 'a', 'b'])
    np.testing.assert_array_equal(ref.q[:, 1], tr.kuc_trajectory(ref.times)[0][:, 0])
    with raises('kuc1991 moves three joints'):
        named_trajectory('kuc1991', ['a', 'b'])
    with raises(r"unknown trajectory 'kuc1919' \(did you mean 'kuc1991'\?\)"):
        named_trajectory('kuc1919')
    with raises('duration must be'):
        named_trajectory('kuc1991', duration=-1.0)


LIMITS = {'lower': [-2.0, -1.0, 0.1, -np.inf, -np.inf],
          'upper': [2.0, 3.0, 0.5, np.inf, 1.0],
          'velocity_limits': [0.5, np.inf, 0.05, 2.0, np.inf]}


def test_default_named_rests_at_both_ends_within_fractions_of_the_limits():
    """Home mid-range (or 0), amplitude within the range and speed fractions, rest at the ends."""
    names = tuple(f'j{i}' for i in range(5))
    w = named_trajectory('default', names, **LIMITS)
    ref = sample(w, 0.005)
    assert ref.t_f == pytest.approx(tr.DEFAULT_DURATION)
    home = np.array([0.0, 1.0, 0.3, 0.0, 0.0])
    for k in (0, -1):
        np.testing.assert_allclose(ref.q[k], home, atol=1e-12)
        np.testing.assert_allclose(ref.dq[k], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.ddq[k], 0.0, atol=1e-9)
    lo, hi = np.array(LIMITS['lower']), np.array(LIMITS['upper'])
    vmax = np.array(LIMITS['velocity_limits'])
    swing = np.abs(ref.q - home).max(axis=0)
    half = np.where(np.isfinite(lo) & np.isfinite(hi), (hi - lo) / 2, np.inf)
    assert np.all(swing <= tr.DEFAULT_RANGE_FRACTION * half + 1e-12)
    assert np.all(swing <= tr.DEFAULT_UNBOUNDED_AMPLITUDE + 1e-12)
    assert np.all(np.abs(ref.dq).max(axis=0) <= tr.DEFAULT_VELOCITY_FRACTION * vmax * 1.001)
    assert np.all(ref.q >= lo) and np.all(ref.q <= hi)
    assert np.all(swing > 1e-3)                               # every joint moves
    # The velocity-limited joint 0 reaches its speed cap (the cap binds, it is not 'small').
    assert np.abs(ref.dq[:, 0]).max() == pytest.approx(tr.DEFAULT_VELOCITY_FRACTION * 0.5,
                                                       rel=1e-3)
    # Analytic: the derivatives are consistent with the positions (central differences).
    np.testing.assert_allclose(np.gradient(ref.q, 0.005, axis=0)[1:-1], ref.dq[1:-1],
                               atol=2e-4 * np.abs(ref.dq).max())


def test_default_named_refusals():
    """Joint names are needed; limits must fit them and leave room to move."""
    with raises('needs the joint names'):
        named_trajectory('default')
    with raises('lower must be 2 numbers'):
        named_trajectory('default', ['a', 'b'], lower=[0.0])
    with raises("joint 'b' has no room to move"):
        named_trajectory('default', ['a', 'b'], lower=[0, 1], upper=[1, 1])
    with raises("joint 'a' has no room"):
        named_trajectory('default', ['a'], velocity_limits=[0.0])


# ----------------------------------------------------------------------------- limits


def puma_arm(**over):
    """Return a stand-in for the arm object: kuc1991's PUMA joints 1-3, its torque limits."""
    model = build_model(0.0)
    fields = {'joint_names': JOINT_NAMES, 'lower': np.full(3, -np.inf),
              'upper': np.full(3, np.inf), 'velocity_limits': np.full(3, np.inf),
              'effort_limits': np.array(model.effortLimit), 'damping': np.zeros(3),
              'friction': np.zeros(3), 'armature': np.array(model.armature), 'model': model}
    fields.update(over)
    return SimpleNamespace(**fields)


def independent_torques(model, ref):
    """M(q) ddq + h(q, dq) by CRBA and nonLinearEffects (another path than RNEA)."""
    data = model.createData()
    out = []
    for q, v, a in zip(ref.q, ref.dq, ref.ddq):
        m = pin.crba(model, data, q).copy()
        m = np.triu(m) + np.triu(m, 1).T
        out.append(m @ a + pin.nonLinearEffects(model, data, q, v))
    return np.array(out)


def test_rnea_includes_armature_in_this_pinocchio():
    """Pinocchio 4.1's RNEA adds armature ddq (so it is not added twice)."""
    assert tr.rnea_includes_armature()
    arm = puma_arm()
    ref = sample(named_trajectory('kuc1991'), 0.05)
    bare = pin.Model(arm.model)
    bare.armature = np.zeros(3)
    np.testing.assert_allclose(inverse_dynamics(arm.model, ref.q, ref.dq, ref.ddq),
                               inverse_dynamics(bare, ref.q, ref.dq, ref.ddq)
                               + arm.model.armature * ref.ddq, atol=1e-10)
    np.testing.assert_allclose(inverse_dynamics(arm.model, ref.q, ref.dq, ref.ddq),
                               independent_torques(arm.model, ref), atol=1e-9)


def _numbers(message):
    return [float(x) for x in re.findall(r'-?\d+\.?\d*(?:e[-+]?\d+)?', message)]


def test_effort_limit_refused_with_joint_time_value_limit():
    """kuc1991 on the PUMA with joint 2 limited to 100 N m: the first crossing is named."""
    arm = puma_arm()
    ref = sample(named_trajectory('kuc1991'), 0.005)
    check_limits(ref, arm)                                  # within the paper's limits
    tau = independent_torques(arm.model, ref)
    assert np.abs(tau[:, 1]).max() > 100.0 > np.abs(tau[:, [0, 2]]).max()
    k = int(np.argmax(np.abs(tau[:, 1]) > 100.0))
    worst = int(np.argmax(np.abs(tau[:, 1])))
    arm.effort_limits = np.array([97.6, 100.0, 89.4])
    with pytest.raises(TrajectoryLimitError) as info:
        check_limits(ref, arm, source='kuc1991')
    message = one_line(info)
    assert message.startswith(f'trajectory kuc1991: joint2 exceeds its effort limit at '
                              f't = {ref.times[k]:.3f} s: ')
    assert f'N m > 100 N m (peak {abs(tau[worst, 1]):.4g} N m at t = {ref.times[worst]:.3f} s)' \
        in message
    err = info.value
    assert (err.joint, err.kind, err.limit) == ('joint2', 'effort', 100.0)
    assert err.time == pytest.approx(ref.times[k], abs=1e-12)
    assert err.value == pytest.approx(tau[k, 1], rel=1e-9)


def test_damping_and_friction_count_in_the_effort():
    """A limit just above the rigid-body peak holds, until damping or friction is added."""
    arm = puma_arm()
    ref = sample(named_trajectory('kuc1991'), 0.005)
    peak = np.abs(independent_torques(arm.model, ref)).max(axis=0)
    arm.effort_limits = peak + 0.5
    check_limits(ref, arm)
    rigid = independent_torques(arm.model, ref)
    damping, friction = np.array([0, 10.0, 0]), np.array([3.0, 0, 0])
    assert np.abs(rigid + damping * ref.dq).max(axis=0)[1] > peak[1] + 0.5     # would exceed
    with pytest.raises(TrajectoryLimitError, match='effort limit') as info:
        check_limits(ref, puma_arm(effort_limits=peak + 0.5, damping=damping))
    assert info.value.joint == 'joint2'
    assert np.abs(rigid + friction * np.sign(ref.dq)).max(axis=0)[0] > peak[0] + 0.5
    with pytest.raises(TrajectoryLimitError, match='effort limit') as info:
        check_limits(ref, puma_arm(effort_limits=peak + 0.5, friction=friction))
    assert info.value.joint == 'joint1'
    # At rest sign(0) = 0: a held pose needs only gravity, whatever the friction level.
    still = Reference(0.01, np.tile(ref.q[0], (11, 1)), np.zeros((11, 3)), np.zeros((11, 3)))
    gravity = np.abs(independent_torques(arm.model, still)[0])
    check_limits(still, puma_arm(effort_limits=gravity + 1e-6, friction=np.full(3, 50.0)))
    damped = inverse_dynamics(arm.model, ref.q, ref.dq, ref.ddq, damping=[1.0, 2.0, 3.0],
                              friction=[0.5, 0.0, 0.25])
    np.testing.assert_allclose(damped, independent_torques(arm.model, ref)
                               + np.array([1.0, 2.0, 3.0]) * ref.dq
                               + np.array([0.5, 0.0, 0.25]) * np.sign(ref.dq), atol=1e-9)


def test_position_and_velocity_limits_refused_with_the_numbers():
    """Joint 1 at q = sin t: it crosses 0.5 rad at 0.53 s; its speed cos t starts at 1 rad/s."""
    t = np.arange(201) * 0.01
    q = np.zeros((201, 3))
    q[:, 0] = np.sin(t)
    dq = np.zeros_like(q)
    dq[:, 0] = np.cos(t)
    ddq = np.zeros_like(q)
    ddq[:, 0] = -np.sin(t)
    ref = Reference(0.01, q, dq, ddq)
    with pytest.raises(TrajectoryLimitError) as info:
        check_limits(ref, puma_arm(upper=np.array([0.5, np.inf, np.inf])))
    assert one_line(info) == ('joint1 exceeds its upper position limit at t = 0.530 s: '
                              f'{np.sin(0.53):.4g} rad > 0.5 rad (peak 1 rad at t = 1.570 s)')
    # joint1 starts at 0 = its lower limit (allowed) and joint2 sits at its upper one: fine.
    check_limits(ref, puma_arm(lower=np.array([0.0, -1.0, -1.0]),
                               upper=np.array([1.0, 0.0, 0.0])))
    with pytest.raises(TrajectoryLimitError) as info:
        check_limits(ref, puma_arm(lower=np.array([0.1, -1.0, -1.0])))
    assert 'joint1 goes below its lower position limit at t = 0.000 s: 0 rad < 0.1 rad' \
        in str(info.value)
    # A speed sin t (the check does not ask dq to be q's derivative) crosses 0.8 at 0.93 s.
    speed = Reference(0.01, np.zeros_like(q), ddq * -1.0, dq)
    with pytest.raises(TrajectoryLimitError) as info:
        check_limits(speed, puma_arm(velocity_limits=np.array([0.8, 1.0, 1.0])))
    assert str(info.value) == ('joint1 exceeds its velocity limit at t = 0.930 s: '
                               f'{np.sin(0.93):.4g} rad/s > 0.8 rad/s (peak 1 rad/s at '
                               't = 1.570 s)')
    assert info.value.time == pytest.approx(0.93) and info.value.kind == 'velocity'
    assert info.value.value == pytest.approx(np.sin(0.93), rel=1e-12)
    # The earliest violation wins across kinds: a velocity limit exceeded at t = 0 is reported
    # before the position limit crossed at 0.53 s (though positions are checked first).
    with pytest.raises(TrajectoryLimitError, match='velocity limit at t = 0.000 s'):
        check_limits(ref, puma_arm(upper=np.array([0.5, np.inf, np.inf]),
                                   velocity_limits=np.array([0.99, 1.0, 1.0])))


def test_limits_need_matching_joints():
    """A reference of another width than the arm is refused (not silently truncated)."""
    ref = Reference(0.01, np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)))
    with raises('the trajectory has 2 joints, the robot 3'):
        check_limits(ref, puma_arm())


def _slider_model(kind):
    model = pin.Model()
    joint = model.addJoint(0, kind, pin.SE3.Identity(), 'slider')
    model.appendBodyToJoint(joint, pin.Inertia(2.0, np.array([0.1, 0.0, 0.0]),
                                               np.diag([0.01, 0.02, 0.03])), pin.SE3.Identity())
    model.armature = np.array([0.1])
    return model


def test_prismatic_units_and_continuous_joints():
    """A prismatic joint is reported in m, m/s and N; a continuous one (cos, sin) works."""
    model = _slider_model(pin.JointModelPZ())
    ref = Reference(0.1, np.zeros((3, 1)), np.zeros((3, 1)), np.ones((3, 1)))
    arm = SimpleNamespace(joint_names=('slider',), lower=[-1.0], upper=[1.0],
                          velocity_limits=[1.0], effort_limits=[1.0], damping=[0.0],
                          friction=[0.0], model=model)
    with pytest.raises(TrajectoryLimitError) as info:
        check_limits(ref, arm)
    # (2 kg + 0.1 armature) * 1 m/s^2 + 2 kg * 9.81 m/s^2 (gravity along z)
    assert str(info.value) == ('slider exceeds its effort limit at t = 0.000 s: '
                               f'{2.1 + 2.0 * 9.81:.4g} N > 1 N')
    rng = np.random.default_rng(8)
    q, dq, ddq = rng.normal(size=(3, 5, 1))
    np.testing.assert_allclose(inverse_dynamics(_slider_model(pin.JointModelRUBZ()), q, dq, ddq),
                               inverse_dynamics(_slider_model(pin.JointModelRZ()), q, dq, ddq),
                               atol=1e-12)


# ----------------------------------------------------------------------------- bag

T0 = 1_700_000_000 * NS


def demo(t):
    """Return a smooth two-joint demonstration, at rest for 1 s at each end (10 s)."""
    u = np.clip((np.asarray(t) - 1.0) / 8.0, 0.0, 1.0)
    w = 0.5 * (1.0 - np.cos(2 * np.pi * u))
    return np.stack([0.5 * np.sin(2 * np.pi * 1.0 * (t - 1.0)) * w + 0.3 * w, -0.4 * w], axis=1)


def demo_derivatives(t, h=1e-5):
    return ((demo(t + h) - demo(t - h)) / (2 * h),
            (demo(t + h) - 2 * demo(t) + demo(t - h)) / h**2)


def state(stamp, names, positions, velocities=()):
    return {'header': {'stamp': {'sec': stamp // NS, 'nanosec': stamp % NS}, 'frame_id': ''},
            'name': list(names), 'position': [float(p) for p in positions],
            'velocity': [float(v) for v in velocities], 'effort': []}


def write_bag(path, messages, topic='/joint_states'):
    """messages: (log time ns, JointState fields) in order."""
    with BagWriter(path) as writer:
        writer.add_topic(topic, 'sensor_msgs/msg/JointState')
        for log_ns, fields in messages:
            writer.write_message(topic, fields, log_ns)
    return path


@pytest.fixture(scope='module')
def demo_bag(tmp_path_factory):
    """Write a 100 Hz demonstration with 1e-4 rad of noise, and junk around it.

    Names shuffled per message, a gripper joint, a gripper-only publisher, a repeated stamp.
    """
    rng = np.random.default_rng(11)
    messages = []
    for k in range(1001):
        stamp = T0 + k * 10_000_000
        q = demo(np.array([k * 0.01]))[0] + rng.normal(0.0, 1e-4, 2)
        names, values = ['b', 'gripper', 'a'], [q[1], 0.02, q[0]]
        if k % 2:
            names, values = names[::-1], values[::-1]
        messages.append((stamp, state(stamp, names, values)))
        if k % 50 == 0:
            messages.append((stamp + 1, state(stamp + 1, ['gripper'], [0.02])))
        if k == 500:
            messages.append((stamp + 2, state(stamp, names, values)))      # repeated stamp
    return write_bag(tmp_path_factory.mktemp('bags') / 'demo', messages)


def test_bag_demonstration_to_waypoints(demo_bag):
    """Joints picked by name, times from the first stamp, waypoints every 0.1 s, notes said."""
    w = read_trajectory_bag(demo_bag, ['a', 'b'])
    assert w.source == 'bag:demo' and w.joint_names == ('a', 'b')
    np.testing.assert_allclose(w.times, np.arange(101) * 0.1, atol=1e-12)
    assert w.velocities is None
    assert any('21 message(s) name none of the joints' in n for n in w.notes)
    assert any('1 message(s) repeat the stamp' in n for n in w.notes)
    ref = sample(w, 0.005)
    truth = demo(ref.times)
    dq_true, ddq_true = demo_derivatives(ref.times)
    assert np.abs(ref.q - truth).max() < 5e-4                       # noise is 1e-4 rad
    assert np.abs(ref.dq - dq_true).max() < 0.02 * np.abs(dq_true).max()
    assert np.abs(ref.ddq - ddq_true).max() < 0.05 * np.abs(ddq_true).max()
    # Default names: the first message's (the gripper included), so the gripper-only
    # publisher's messages now name some of the joints but not all: refused, not skipped.
    with raises(r"message 1 .* lacks joint\(s\) \['b', 'a'\]"):
        read_trajectory_bag(demo_bag)


def test_bag_smoothing_beats_a_quintic_through_every_sample(demo_bag):
    """The measurement behind the design: the raw quintic rings, the filtered one does not."""
    from ilc_ros.bag.reader import open_bag
    rows = {}
    for _, _, _, msg in open_bag(demo_bag).messages(['/joint_states']):
        if 'a' in msg.name:
            stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            rows.setdefault(stamp, [msg.position[list(msg.name).index(n)] for n in 'ab'])
    stamps = np.array(sorted(rows))
    raw = Waypoints(('a', 'b'), (stamps - stamps[0]) / NS, np.array([rows[s] for s in stamps]))
    t = np.arange(2001) * 0.005
    _, ddq_true = demo_derivatives(t)
    err_raw = np.abs(interpolate(raw)(t)[2] - ddq_true).max()
    err_ours = np.abs(sample(read_trajectory_bag(demo_bag, ['a', 'b']), 0.005).ddq
                      - ddq_true).max()
    assert err_raw > 20 * err_ours
    assert err_raw > 0.5 * np.abs(ddq_true).max()     # the raw one is useless as a reference


def test_bag_velocities_used_when_asked_and_consistent(tmp_path):
    """use_velocities honours recorded velocities if they agree with the positions."""
    t = np.arange(601) * 0.01
    q, dq = demo(t + 2.0), demo_derivatives(t + 2.0)[0]
    good = [(T0 + k * 10_000_000, state(T0 + k * 10_000_000, 'ab', q[k], dq[k]))
            for k in range(601)]
    path = write_bag(tmp_path / 'v', good)
    w = read_trajectory_bag(path, use_velocities=True)
    np.testing.assert_allclose(w.velocities[1:-1], demo_derivatives(w.times + 2.0)[0][1:-1],
                               atol=0.02 * np.abs(dq).max())
    assert any('moving at its start' in n for n in w.notes)
    assert any('not used' in n for n in read_trajectory_bag(path).notes)
    bad = [(s, dict(f, velocity=[0.0, 0.0])) for s, f in good]
    with raises('recorded velocity of a disagrees with its positions'):
        read_trajectory_bag(write_bag(tmp_path / 'v0', bad), use_velocities=True)
    none = [(s, dict(f, velocity=[])) for s, f in good]
    with raises('use_velocities needs a finite velocity'):
        read_trajectory_bag(write_bag(tmp_path / 'vn', none), use_velocities=True)


def _line(k, names='ab', values=(0.0, 0.0), stamp=None):
    stamp = T0 + k * 10_000_000 if stamp is None else stamp
    return (T0 + k * 10_000_000, state(stamp, names, values))


def test_bag_refusals(tmp_path):
    """Backwards stamps, NaN, partial joints, missing topic, short, not a bag: one line each."""
    ok = [_line(k) for k in range(30)]
    cases = [
        (ok[:10] + [_line(10, stamp=T0 + 5 * 10_000_000)] + ok[11:],
         r'/joint_states message 10 \(stamp 1700000000.050000000 s\) goes back in time from '
         r'1700000000.090000000 s'),
        (ok[:3] + [_line(3, values=(0.0, float('nan')))] + ok[4:],
         'message 3 .* has a NaN or Inf position'),
        (ok[:3] + [_line(3, names='a', values=(0.0,))] + ok[4:],
         r"message 3 .* lacks joint\(s\) \['b'\]"),
        (ok[:3] + [(ok[3][0], dict(ok[3][1], position=[0.0]))] + ok[4:],
         'message 3 .* has 1 positions for 2 names'),
        (ok[:5], r'lasts 0.040 s, less than one waypoint spacing \(0.1 s\)'),
        ([_line(0), _line(1, names='c', values=(1.0,))], 'has 1 usable message'),
    ]
    for i, (messages, match) in enumerate(cases):
        with raises(match) as info:
            read_trajectory_bag(write_bag(tmp_path / f'b{i}', messages))
        one_line(info)
    path = write_bag(tmp_path / 'ok', ok)
    with raises(r"has no topic 'states'; its JointState topics: \['/joint_states'\]"):
        read_trajectory_bag(path, topic='states')
    with raises('does not exist'):
        read_trajectory_bag(tmp_path / 'nothing')
    (tmp_path / 'junk.mcap').write_bytes(b'not an mcap file at all')
    with raises('not an MCAP file'):
        read_trajectory_bag(tmp_path / 'junk.mcap')
    with raises('spacing must be a finite number > 0'):
        read_trajectory_bag(path, spacing=0.0)
    with BagWriter(tmp_path / 'other') as writer:
        writer.add_topic('/joint_states', 'std_msgs/msg/String')
    with raises('topic /joint_states is std_msgs/msg/String, not sensor_msgs/msg/JointState'):
        read_trajectory_bag(tmp_path / 'other')


def test_bag_unstamped_and_namespaced(tmp_path):
    """Zero header stamps fall back to receive times; 'joint_states' finds /robot/joint_states."""
    q = demo(np.arange(301) * 0.01 + 1.0)
    messages = [(T0 + k * 10_000_000, state(0, 'ab', q[k])) for k in range(301)]
    w = read_trajectory_bag(write_bag(tmp_path / 'u', messages, topic='/robot/joint_states'))
    assert w.times[-1] == pytest.approx(3.0) and any('not stamped' in n for n in w.notes)
    assert w.joint_names == ('a', 'b')                  # the first message's, in its order
    np.testing.assert_allclose(w.positions[1:-1], demo(w.times + 1.0)[1:-1], atol=1e-3)


# ----------------------------------------------------------------------------- examples


def test_example_files_read_sample_and_fit_their_robot():
    """The files under config/trajectories: valid, on the 5 ms grid, within the limits."""
    files = sorted(CONFIG.glob('*.yaml'))
    assert {f.name for f in files} >= {'puma560_pick.yaml', 'ur5_wave.yaml'}
    for path in files:
        w = read_trajectory_yaml(path)
        ref = sample(w, 0.005)
        np.testing.assert_allclose(ref.dq[[0, -1]], 0.0, atol=1e-12)
    pick = read_trajectory_yaml(CONFIG / 'puma560_pick.yaml')
    check_limits(sample(pick, 0.005, JOINT_NAMES), puma_arm(), source=pick.source)


def test_ur5_wave_fits_the_ur5():
    """ur5_wave.yaml against example-robot-data's UR5 limits (the [robots] extra)."""
    urdf = Path(sysconfig.get_paths()['purelib']) / (
        'cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf')
    if not urdf.is_file():
        pytest.skip('example-robot-data (pip install ".[robots]") is not installed')
    model = pin.buildModelFromUrdf(str(urdf))
    names = tuple(model.names[1:])
    arm = SimpleNamespace(joint_names=names, lower=model.lowerPositionLimit,
                          upper=model.upperPositionLimit, velocity_limits=model.velocityLimit,
                          effort_limits=model.effortLimit, damping=np.zeros(6),
                          friction=np.zeros(6), model=model)
    w = read_trajectory_yaml(CONFIG / 'ur5_wave.yaml')
    check_limits(sample(w, 0.005, names), arm, source=w.source)
    check_limits(sample(named_trajectory('default', names, model.lowerPositionLimit,
                                         model.upperPositionLimit, model.velocityLimit),
                        0.005), arm)
