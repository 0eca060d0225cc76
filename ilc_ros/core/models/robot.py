"""A fixed-base serial arm from URDF, reduced to its controlled joints: what both engines load.

:func:`load_arm` takes a URDF (text, a file, or a bundled robot's name), checks it
(:mod:`ilc_ros.core.models.urdf`: safe XML, one tree, fixed base, finite numbers) and reduces it
to the joints the user controls (per-joint lists, ``armature`` and ``effort_limits``, follow the
order of ``joints`` as given; the arm's arrays follow ``joint_names``):

- ``joints`` (default: every movable joint that is not a ``<mimic>``) must lie on one serial
  chain: each controlled joint below the previous one. They are kept in chain order, root
  first, which is Pinocchio's joint order (so ``joint_names`` may reorder the given list).
- Every other movable joint is locked: turned into a fixed joint whose origin is composed with
  the joint's motion at its locked position (``locked_positions``: by name, or a list for
  :func:`lockable_joints` in URDF file order; a joint not given is locked at 0, or at the middle
  of its range when 0 is outside it; a given position outside the limits is refused). A
  ``<mimic>`` joint is locked at
  ``multiplier * leader + offset`` when its leader is locked; a controlled mimic joint, or a mimic
  joint whose leader is controlled, is refused (neither engine here couples the two).
- Continuous joints become revolute joints without position limits (one angle, not Pinocchio's
  ``(cos, sin)`` pair); ``<mimic>``, ``<visual>`` and ``<collision>`` are dropped (MuJoCo cannot
  open ``package://`` meshes and the dynamics need only ``<inertial>``). Links hanging off the
  chain (a locked second arm, fingers, sensors) stay, rigidly attached: their mass acts.

The reduced URDF text (:attr:`ArmModel.urdf`) is what both engines load; its Pinocchio model
equals ``pin.buildReducedModel`` of the full one at the same locked positions. Limits, damping and
friction come from the URDF; a controlled joint needs an effort limit (from the URDF or
``effort_limits``); rotor inertia (armature), absent from URDF, comes from the caller (default 0,
the bundled arms carry their own). Refused, one line each: a controlled joint that moves no mass
(its link and everything welded to it have no ``<inertial>`` mass: MuJoCo refuses a massless
moving body) and a mass matrix that is singular at some configuration.

Bundled arms (:func:`bundled_robots`): ``puma560``, ``puma560_6dof`` and ``planar3`` always;
with the ``robots`` extra (the ``example-robot-data`` wheel) also ``ur3``, ``ur5``, ``ur10``,
``panda`` (fingers locked), ``kinova`` (three continuous joints), ``z1``, ``so100``, ``so101``
and ``xarm7`` when their files are there.
"""

from dataclasses import dataclass, field
import hashlib
from importlib import metadata, resources
import json
import math
import os
from pathlib import Path

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import RobotModelError
from ilc_ros.core.models.bundled import puma
from ilc_ros.core.models.urdf import (Joint, MOVABLE, origin_from_placement, parse_urdf,
                                      read_urdf_file, write_urdf)

EXTRA_HINT = 'pip install ".[robots]" (the example-robot-data 6.0.0 wheel)'
ERD_SUBDIR = ('share', 'example-robot-data', 'robots')


@dataclass(frozen=True, eq=False)
class ArmModel:
    """A reduced serial arm: the URDF text both engines load and its Pinocchio model.

    Arrays are ``(n,)`` in ``joint_names`` order (rad or m, rad/s or m/s, N m or N) and
    read-only. Compare two arms by :attr:`digest`.
    """

    name: str                   # bundled name, or the URDF's <robot name>
    urdf: str                   # the reduced URDF text (see the module doc)
    joint_names: tuple          # controlled joints, chain order (== model order)
    locked: dict                # {joint name: position} of the joints locked
    model: object               # pin.Model of ``urdf`` (fixed base), armature set
    lower: np.ndarray           # position limits, -inf where none
    upper: np.ndarray           # position limits, inf where none
    velocity_limits: np.ndarray  # inf where none
    effort_limits: np.ndarray   # > 0
    damping: np.ndarray         # viscous, N m s/rad (N s/m), URDF <dynamics damping>
    friction: np.ndarray        # Coulomb, N m (N), URDF <dynamics friction>
    armature: np.ndarray        # rotor inertia, kg m^2 (kg), also in model.armature
    digest: str                 # sha256 hex of the reduced URDF, joints, locked, armature
    source: str = ''            # 'bundled:NAME', the file path, or 'URDF text'
    payload_frame: str = ''     # a link (BODY frame) moving with the last joint, for a payload
    joint_types: tuple = ()     # 'revolute' | 'prismatic' per joint, after the reduction
    continuous: tuple = ()      # per joint: True when the URDF joint was continuous
    home: np.ndarray = None     # a comfortable pose (bundled robots), else None
    description: str = ''       # the URDF text as given (robot_description)

    @property
    def n(self):
        """Count the controlled joints."""
        return len(self.joint_names)


# ----------------------------------------------------------------------------- reduction

def _chain_order(urdf, names):
    """``names`` sorted root first; refused unless each is below the previous one."""
    depth = {name: len(urdf.ancestors(name)) for name in names}
    order = sorted(names, key=lambda name: depth[name])
    for above, below in zip(order, order[1:]):
        if above not in urdf.ancestors(below):
            raise RobotModelError(
                f'{urdf.source}: joints {above!r} and {below!r} are not on one serial chain '
                f'({below!r} is not below {above!r}): choose the joints of one chain with '
                '`joints` (the others are locked)')
    return order


def _controlled(urdf, joints):
    movable = [j.name for j in urdf.joints if j.kind in MOVABLE]
    if joints is None:
        names = [name for name in movable if urdf.joint[name].mimic is None]
        if not names:
            raise RobotModelError(f'{urdf.source}: no movable joint to control')
    else:
        if isinstance(joints, (str, bytes)) or not hasattr(joints, '__iter__'):
            raise RobotModelError(f'joints must be a list of joint names, got {joints!r}')
        names = list(joints)
        if not names:
            raise RobotModelError('joints is empty: name at least one joint to control')
        seen = set()
        for name in names:
            if not isinstance(name, str):
                raise RobotModelError(f'joints: {name!r} is not a joint name')
            if name in seen:
                raise RobotModelError(f'joints: {name!r} is given twice')
            seen.add(name)
            if name not in urdf.joint:
                raise RobotModelError(f'{urdf.source}: no joint {name!r}; its movable joints: '
                                      f'{", ".join(movable) or "none"}')
            if urdf.joint[name].kind not in MOVABLE:
                raise RobotModelError(f'{urdf.source}: joint {name!r} is fixed: it cannot be '
                                      'controlled')
            if urdf.joint[name].mimic is not None:
                raise RobotModelError(
                    f'{urdf.source}: joint {name!r} mimics {urdf.joint[name].mimic.joint!r} '
                    '(<mimic>): it cannot be controlled; leave it out of `joints` and it is '
                    'locked with its leader')
    chain = _chain_order(urdf, names)
    return chain, (chain if joints is None else names)


def lockable_joints(urdf, controlled):
    """Name the joints ``locked_positions`` gives as a list: movable, not controlled, no mimic.

    In URDF file order (a mimic joint follows its leader, so it takes no value of its own).
    """
    return [j.name for j in urdf.joints
            if j.kind in MOVABLE and j.name not in controlled and j.mimic is None]


def _locked(urdf, controlled, locked_positions):
    """``{joint: position}`` of every movable joint not controlled, refused when inconsistent."""
    given = {} if locked_positions is None else locked_positions
    if not isinstance(given, dict):
        if isinstance(given, (str, bytes)) or not hasattr(given, '__len__'):
            raise RobotModelError('locked_positions must be a mapping joint -> position or a '
                                  f'list of positions, got {given!r}')
        free = lockable_joints(urdf, controlled)
        if len(given) != len(free):
            raise RobotModelError(
                f'locked_positions: {len(given)} values for the {len(free)} joints not '
                f'controlled ({", ".join(free) or "none"}, in URDF order)')
        given = dict(zip(free, given))
    for name, value in given.items():
        if name not in urdf.joint:
            raise RobotModelError(f'{urdf.source}: locked_positions names no joint {name!r}')
        if urdf.joint[name].kind not in MOVABLE:
            raise RobotModelError(f'{urdf.source}: locked_positions: joint {name!r} is fixed '
                                  'already')
        if name in controlled:
            raise RobotModelError(f'joint {name!r} is both controlled (`joints`) and locked '
                                  '(locked_positions)')
        try:
            ok = math.isfinite(float(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise RobotModelError(f'locked_positions: {name!r} = {value!r} is not a finite '
                                  'number')
    out = {}

    def position(name, visiting=()):
        if name in out:
            return out[name]
        joint = urdf.joint[name]
        if joint.mimic is not None:
            leader = joint.mimic.joint
            if leader in visiting:
                raise RobotModelError(f'{urdf.source}: <mimic> joints form a loop through '
                                      f'{name!r}')
            if urdf.joint[leader].kind not in MOVABLE:
                raise RobotModelError(f'{urdf.source}: joint {name!r} mimics the fixed joint '
                                      f'{leader!r}')
            if leader in controlled:
                raise RobotModelError(
                    f'{urdf.source}: joint {name!r} mimics the controlled joint {leader!r} '
                    '(<mimic>): a mimic coupling is not simulated here; lock '
                    f'{leader!r} too (locked_positions) or remove the <mimic>')
            value = (joint.mimic.multiplier * position(leader, visiting + (name,))
                     + joint.mimic.offset)
            if name in given and abs(float(given[name]) - value) > 1e-12 * max(1.0, abs(value)):
                raise RobotModelError(
                    f'locked_positions: {name!r} = {given[name]!r}, but it mimics {leader!r} '
                    f'and so sits at {value!r}')
        elif name in given:
            value = float(given[name])
        else:
            lower, upper = joint.bounds
            value = 0.0 if lower <= 0.0 <= upper else 0.5 * (lower + upper)
        lower, upper = joint.bounds
        if not lower <= value <= upper:
            raise RobotModelError(f'{urdf.source}: joint {name!r} locked at {value!r}, outside '
                                  f'its limits [{lower!r}, {upper!r}]')
        out[name] = value
        return value

    for joint in urdf.joints:
        if joint.kind in MOVABLE and joint.name not in controlled:
            position(joint.name)
    return out


def _lock(joint, value):
    """Return the fixed joint equal to ``joint`` held at ``value`` (rad or m)."""
    axis = np.array(joint.axis, float)
    if joint.kind == 'prismatic':
        motion = pin.SE3(np.eye(3), axis * value)
    else:
        motion = pin.SE3(pin.exp3(axis * value), np.zeros(3))
    xyz, rpy = origin_from_placement(joint.placement * motion)
    return Joint(joint.name, 'fixed', joint.parent, joint.child, xyz, rpy)


def _per_joint(value, names, default, what, positive=False, order=None):
    """Return an ``(n,)`` array from None (``default``), a sequence (n,) or a mapping by name.

    ``names``: the controlled joints (chain order, that of the result and ``default``);
    ``order``: the same joints in the order a sequence lists them (the caller's ``joints``).
    Only the values the caller gives are checked (finite, >= 0, or > 0 when ``positive``).
    """
    out = np.array(default, dtype=float)
    if value is None:
        return out
    if isinstance(value, dict):
        pairs = list(value.items())
        for name, _ in pairs:
            if name not in names:
                raise RobotModelError(f'{what}: {name!r} is not a controlled joint '
                                      f'({", ".join(names)})')
    else:
        if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
            raise RobotModelError(f'{what} must be {len(names)} numbers or a mapping by joint '
                                  f'name, got {value!r}')
        order = list(names if order is None else order)
        if len(value) != len(order):
            raise RobotModelError(f'{what}: {len(value)} values for {len(order)} joints '
                                  f'({", ".join(order)})')
        pairs = list(zip(order, value))
    for name, v in pairs:
        v = _finite(v, f'{what} {name!r}')
        if v < 0.0 or (positive and v == 0.0):
            raise RobotModelError(f'{what} {name!r} = {v!r}: must be '
                                  f'{"> 0" if positive else ">= 0"}')
        out[names.index(name)] = v
    return out


def _finite(v, what):
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise RobotModelError(f'{what}: {v!r} is not a number') from None
    if not math.isfinite(v):
        raise RobotModelError(f'{what}: {v!r} is not finite')
    return v


def _moving_masses(reduced, controlled):
    """Refuse a controlled joint whose moved body (its child and all welded to it) is massless."""
    children = {}
    for joint in reduced.joints:
        children.setdefault(joint.parent, []).append(joint)
    for name in controlled:
        body, stack = [], [reduced.joint[name].child]
        while stack:
            link = stack.pop()
            body.append(link)
            stack.extend(j.child for j in children.get(link, ()) if j.kind == 'fixed')
        mass = sum(reduced.link[link].inertial.mass for link in body
                   if reduced.link[link].inertial is not None)
        if not mass > 0.0:
            raise RobotModelError(
                f'{reduced.source}: joint {name!r} moves link(s) {", ".join(body[:4])} with no '
                'mass (no <inertial>, or mass 0): give the link an <inertial> (MuJoCo refuses a '
                'massless moving body, and the mass matrix may be singular)')


def reduce_urdf(urdf, joints=None, locked_positions=None, effort_limits=None):
    """Reduce a parsed :class:`~ilc_ros.core.models.urdf.Urdf` (see the module doc).

    Returns ``(reduced, joint_names, locked, continuous, order)``: the reduced tree
    (controlled joints revolute or prismatic with the effective effort limits, every other joint
    fixed, no mimic), the controlled joints in chain order, ``{locked joint: position}``, per
    controlled joint whether it was continuous, and the joints in the caller's order (that of
    per-joint lists).
    """
    names, order = _controlled(urdf, joints)
    locked = _locked(urdf, names, locked_positions)
    urdf_effort = [urdf.joint[n].effort or 0.0 for n in names]
    effort = _per_joint(effort_limits, names, urdf_effort, 'effort_limits', positive=True,
                        order=order)
    out = []
    for joint in urdf.joints:
        if joint.name in locked:
            out.append(_lock(joint, locked[joint.name]))
        elif joint.name in names:
            i = names.index(joint.name)
            if not effort[i] > 0.0:
                raise RobotModelError(
                    f'{urdf.source}: joint {joint.name!r} has no effort limit (<limit effort>): '
                    'give one with effort_limits')
            lower, upper = joint.bounds
            if joint.limited and not lower < upper:
                raise RobotModelError(
                    f'{urdf.source}: joint {joint.name!r} has an empty range [{lower!r}, '
                    f'{upper!r}]: give <limit lower upper>, or drop both for no limits')
            velocity = joint.velocity if joint.velocity and joint.velocity > 0.0 else None
            kind = 'prismatic' if joint.kind == 'prismatic' else 'revolute'
            limited = joint.limited
            out.append(Joint(joint.name, kind, joint.parent, joint.child, joint.xyz, joint.rpy,
                             joint.axis, lower if limited else None, upper if limited else None,
                             float(effort[i]), velocity, joint.damping, joint.friction))
        else:
            out.append(Joint(joint.name, 'fixed', joint.parent, joint.child, joint.xyz,
                             joint.rpy))
    reduced = urdf.with_joints(out)
    _moving_masses(reduced, names)
    continuous = tuple(urdf.joint[n].kind == 'continuous' for n in names)
    return reduced, tuple(names), locked, continuous, order


def _check_mass_matrix(model, names, lower, upper):
    """Refuse a mass matrix (armature included) that is not positive definite somewhere."""
    data = model.createData()
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.where(np.isfinite(upper), upper, np.pi)
    configurations = [np.clip(np.zeros(len(names)), lo, hi)]
    configurations += [rng.uniform(lo, hi) for _ in range(3)]
    for q in configurations:
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        eig, vec = np.linalg.eigh(mass)
        if not eig[0] > 1e-12 * max(1.0, eig[-1]):
            joint = names[int(np.argmax(np.abs(vec[:, 0])))]
            raise RobotModelError(
                f'the mass matrix is singular at q = {np.round(q, 3).tolist()} (smallest '
                f'eigenvalue {eig[0]:.3g}): joint {joint!r} moves no inertia about its axis; '
                'give its links inertia, or an armature')


def _digest(text, names, locked, armature):
    payload = json.dumps({'urdf': text, 'joints': list(names),
                          'locked': {k: repr(float(v)) for k, v in sorted(locked.items())},
                          'armature': [repr(float(a)) for a in armature]}, sort_keys=True)
    return hashlib.sha256(payload.encode('utf-8')).hexdigest()


def _readonly(array):
    array = np.array(array, dtype=float)
    array.flags.writeable = False
    return array


def arm_from_urdf(urdf, joints=None, locked_positions=None, armature=None, effort_limits=None,
                  name=None, source=None, default_armature=None, payload_frame=None,
                  home=None, description=''):
    """Build the :class:`ArmModel` of a parsed :class:`~ilc_ros.core.models.urdf.Urdf`."""
    reduced, names, locked, continuous, order = reduce_urdf(urdf, joints, locked_positions,
                                                            effort_limits)
    name = name or urdf.name
    reduced = type(reduced)(name, reduced.links, reduced.joints, reduced.source)
    comment = ('written by ilc_ros (core/models/robot.py): the dynamics of '
               f'{", ".join(names)}; ' + (
                   'locked: ' + ', '.join(f'{k} = {v!r}' for k, v in locked.items())
                   if locked else 'nothing locked')
               + '; visual, collision and mimic elements dropped; velocity="0" means no '
               'velocity limit')
    text = write_urdf(reduced, comment)
    model = pin.buildModelFromXML(text)
    if tuple(model.names[1:]) != names:        # the writer keeps one chain: a bug if not
        raise RuntimeError(f'reduced model joints {tuple(model.names[1:])} != {names}')
    joints_out = [reduced.joint[n] for n in names]
    lower = np.array([j.bounds[0] for j in joints_out])
    upper = np.array([j.bounds[1] for j in joints_out])
    velocity = np.array([j.velocity if j.velocity else math.inf for j in joints_out])
    effort = np.array([j.effort for j in joints_out])
    damping = np.array([j.damping for j in joints_out])
    friction = np.array([j.friction for j in joints_out])
    arm_default = np.zeros(len(names)) if default_armature is None else default_armature
    armature_arr = _per_joint(armature, list(names), arm_default, 'armature', order=order)
    big = np.finfo(float).max
    model.name = name
    model.armature = armature_arr.copy()
    model.effortLimit = effort.copy()
    model.velocityLimit = np.where(np.isfinite(velocity), velocity, big)
    model.lowerPositionLimit = np.where(np.isfinite(lower), lower, -big)
    model.upperPositionLimit = np.where(np.isfinite(upper), upper, big)
    model.damping = damping.copy()
    model.friction = friction.copy()
    _check_mass_matrix(model, names, lower, upper)
    last = model.njoints - 1
    if payload_frame is None or not (
            model.existFrame(payload_frame, pin.FrameType.BODY) and model.frames[
                model.getFrameId(payload_frame, pin.FrameType.BODY)].parentJoint == last):
        payload_frame = reduced.joint[names[-1]].child     # moves with the last joint
    return ArmModel(
        name=name, urdf=text, joint_names=names, locked=dict(locked), model=model,
        lower=_readonly(lower), upper=_readonly(upper), velocity_limits=_readonly(velocity),
        effort_limits=_readonly(effort), damping=_readonly(damping),
        friction=_readonly(friction), armature=_readonly(armature_arr),
        digest=_digest(text, names, locked, armature_arr), source=source or urdf.source,
        payload_frame=payload_frame,
        joint_types=tuple(j.kind for j in joints_out), continuous=continuous,
        home=None if home is None else _readonly(np.clip(
            [home.get(n, 0.0) for n in names], lower, upper)),
        description=description)


def load_arm(urdf=None, path=None, robot=None, joints=None, locked_positions=None,
             armature=None, effort_limits=None):
    """Load a serial arm from URDF text, a URDF file or a bundled robot; see the module doc.

    Parameters
    ----------
    urdf : str or bytes, optional
        URDF text (for instance the ``robot_description`` parameter).
    path : str or path-like, optional
        A URDF file.
    robot : str, optional
        A bundled robot (:func:`bundled_robots`); its default joints, locked positions and
        armature apply unless given here (``locked_positions`` updates its defaults).
    joints : sequence of str, optional
        The controlled joints (default: every movable non-mimic joint, or the bundled robot's).
    locked_positions : mapping, optional
        ``{joint: position}`` (rad or m) of joints to lock; others not controlled lock at 0.
    armature : sequence (n,) or mapping by joint, optional
        Rotor inertia per controlled joint, kg m^2 (kg for prismatic); default 0 (or the
        bundled robot's).
    effort_limits : sequence (n,) or mapping by joint, optional
        Effort limits, N m (N), overriding the URDF's.

    Exactly one of ``urdf``, ``path`` and ``robot``.

    Returns
    -------
    ArmModel

    Raises
    ------
    RobotModelError
        One line naming the problem.
    """
    given = [k for k, v in (('urdf', urdf), ('path', path), ('robot', robot)) if v is not None]
    if len(given) != 1:
        raise RobotModelError('give exactly one of urdf (text), path (a URDF file) and robot '
                              f'(a bundled name); got {", ".join(given) or "none"}')
    if robot is not None:
        return _load_bundled(robot, joints, locked_positions, armature, effort_limits)
    if path is not None:
        parsed = read_urdf_file(path)
        source = os.fspath(path)
        description = _text_of(path)
    else:
        parsed = parse_urdf(urdf, 'URDF text')
        source = 'URDF text'
        description = urdf.decode('utf-8', 'replace') if isinstance(urdf, bytes) else urdf
    return arm_from_urdf(parsed, joints, locked_positions, armature, effort_limits,
                         source=source, description=description)


def _text_of(path):
    """Return the file's text (already parsed, so readable), for ``robot_description``."""
    with open(path, 'rb') as f:
        return f.read().decode('utf-8', 'replace')


# ----------------------------------------------------------------------------- bundled arms

@dataclass(frozen=True)
class BundledRobot:
    """A bundled arm: where its URDF comes from and its defaults."""

    name: str
    description: str
    text: object = None             # () -> URDF text (built into the package)
    extra_file: str = None          # a file under example-robot-data's robots/ directory
    joints: tuple = None
    locked: dict = field(default_factory=dict)
    armature: tuple = None          # per movable joint, URDF order (default: 0)
    payload_frame: str = None
    home: dict = None               # {joint: position}: a comfortable pose, away from the
    #                                 singularities the middle of the ranges can be


def _package_file(name):
    return lambda: resources.files('ilc_ros.core.models.bundled').joinpath(name).read_text()


_UR_JOINTS = ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
              'wrist_2_joint', 'wrist_3_joint')
# Upper arm up, forearm forward, wrist down (not the stretched-out zero pose).
_UR_HOME = {'shoulder_lift_joint': -1.571, 'elbow_joint': 1.571, 'wrist_1_joint': -1.571,
            'wrist_2_joint': -1.571}
_SO_JOINTS = ('shoulder_pan', 'shoulder_lift', 'elbow_flex', 'wrist_flex', 'wrist_roll')
ROBOTS = {r.name: r for r in (
    BundledRobot('puma560', 'PUMA 560 joints 1-3 as Kuc, Nam and Lee (1991) simulate it (Table I, '
                 'Armstrong-Khatib-Burdick inertias, their rotor inertias)',
                 text=puma.puma560_urdf, armature=puma.ARMATURE_3, payload_frame='wrist_centre'),
    BundledRobot('puma560_6dof', 'PUMA 560, all six joints (Table I with the wrist, '
                 'Armstrong-Khatib-Burdick inertias and torque limits)',
                 text=puma.puma560_6dof_urdf, armature=puma.ARMATURE_6, payload_frame='tool',
                 # jiang2002's nominal pose of the carrier (elbow and wrist off singularity).
                 home={'joint2': -0.3, 'joint5': 1.2}),
    BundledRobot('planar3', 'a small 3-link arm in a vertical plane (hand-written, for fast '
                 'tests)', text=_package_file('planar3.urdf'), payload_frame='tip'),
    BundledRobot('ur3', 'Universal Robots UR3, 6 joints (example-robot-data)',
                 extra_file='ur_description/urdf/ur3_robot.urdf', joints=_UR_JOINTS,
                 payload_frame='tool0', home=_UR_HOME),
    BundledRobot('ur5', 'Universal Robots UR5, 6 joints (example-robot-data)',
                 extra_file='ur_description/urdf/ur5_robot.urdf', joints=_UR_JOINTS,
                 payload_frame='tool0', home=_UR_HOME),
    BundledRobot('ur10', 'Universal Robots UR10, 6 joints (example-robot-data)',
                 extra_file='ur_description/urdf/ur10_robot.urdf', joints=_UR_JOINTS,
                 payload_frame='tool0', home=_UR_HOME),
    BundledRobot('panda', 'Franka Emika Panda, 7 arm joints, fingers locked closed '
                 '(example-robot-data)', extra_file='panda_description/urdf/panda.urdf',
                 joints=tuple(f'panda_joint{i}' for i in range(1, 8)),
                 locked={'panda_finger_joint1': 0.0}, payload_frame='panda_hand_tcp',
                 # Franka's "ready" pose (joints 1 and 3 not aligned, elbow bent).
                 home={'panda_joint2': -0.785, 'panda_joint4': -2.356, 'panda_joint6': 1.571,
                       'panda_joint7': 0.785}),
    BundledRobot('kinova', 'Kinova Jaco2 j2s6s200, 6 joints, 3 of them continuous '
                 '(example-robot-data)', extra_file='kinova_description/robots/kinova.urdf',
                 payload_frame='j2s6s200_end_effector'),
    BundledRobot('z1', 'Unitree Z1, 6 joints with URDF damping and friction, gripper locked '
                 '(example-robot-data)', extra_file='z1_description/urdf/z1.urdf',
                 joints=tuple(f'joint{i}' for i in range(1, 7)),
                 locked={'jointGripper': 0.0}, payload_frame='gripperStator'),
    BundledRobot('so100', 'SO-100 arm, 5 joints, jaw locked (example-robot-data)',
                 extra_file='so_arm_description/urdf/so100.urdf', joints=_SO_JOINTS,
                 locked={'gripper': 0.0}, payload_frame='gripper'),
    BundledRobot('so101', 'SO-101 arm, 5 joints, jaw locked (example-robot-data)',
                 extra_file='so_arm_description/urdf/so101.urdf', joints=_SO_JOINTS,
                 locked={'gripper': 0.0}, payload_frame='gripper_frame_link'),
    BundledRobot('xarm7', 'UFACTORY xArm7, 7 joints with URDF damping and friction '
                 '(example-robot-data)', extra_file='xarm_description/urdf/xarm7.urdf',
                 payload_frame='link_eef'),
)}


def example_robot_data_dir():
    """Locate example-robot-data's ``robots/`` directory (the wheel, or a ROS install), or None."""
    try:
        dist = metadata.distribution('example-robot-data')
        path = Path(dist.locate_file(os.path.join('cmeel.prefix', *ERD_SUBDIR)))
        if path.is_dir():
            return path
    except metadata.PackageNotFoundError:
        pass
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and Path(prefix, *ERD_SUBDIR).is_dir():
            return Path(prefix, *ERD_SUBDIR)
    return None


def robot_available(name):
    """Tell whether ``name`` loads here: ``(True, '')``, else ``(False, a one-line reason)``."""
    if name not in ROBOTS:
        return False, f'unknown robot {name!r}; bundled: {", ".join(bundled_robots())}'
    entry = ROBOTS[name]
    if entry.extra_file is None:
        return True, ''
    base = example_robot_data_dir()
    if base is None:
        return False, f'robot {name!r} needs the optional extra: {EXTRA_HINT}'
    if not (base / entry.extra_file).is_file():
        return False, (f'robot {name!r}: {entry.extra_file} is not in this example-robot-data '
                       f'({base}); {EXTRA_HINT}')
    return True, ''


def bundled_robots():
    """``{name: one-line description}`` of the robots loadable here (extras when installed)."""
    out = {}
    for name, entry in ROBOTS.items():
        if entry.extra_file is None or robot_available(name)[0]:
            out[name] = entry.description
    return out


def _load_bundled(name, joints, locked_positions, armature, effort_limits):
    if not isinstance(name, str):
        raise RobotModelError(f'robot must be a bundled robot name, got {name!r}')
    ok, reason = robot_available(name)
    if not ok:
        raise RobotModelError(reason)
    entry = ROBOTS[name]
    if entry.extra_file is not None:
        path = example_robot_data_dir() / entry.extra_file
        parsed = read_urdf_file(path)
        source = f'bundled:{name} ({path})'
        description = _text_of(path)
    else:
        description = entry.text()
        parsed = parse_urdf(description, f'bundled:{name}')
        source = f'bundled:{name}'
    chosen = entry.joints if joints is None else joints
    if locked_positions is not None and not isinstance(locked_positions, dict):
        locked = locked_positions            # a list: every joint not controlled, in order
    else:
        locked = dict(entry.locked)
        if joints is not None:               # a joint now controlled is no longer locked
            locked = {k: v for k, v in locked.items()
                      if isinstance(joints, (str, bytes)) or k not in joints}
        locked.update(locked_positions or {})
    default_armature = None
    if entry.armature is not None:           # per movable joint, in URDF order
        movable = [j.name for j in parsed.joints if j.kind in MOVABLE]
        default_armature = [entry.armature[movable.index(n)]
                            for n in _controlled(parsed, chosen)[0]]
    return arm_from_urdf(parsed, chosen, locked, armature, effort_limits, name=name,
                         source=source, default_armature=default_armature,
                         payload_frame=entry.payload_frame, home=entry.home,
                         description=description)
