"""URDF in and out: a safe, strict parser and a small writer (the dynamics part of URDF only).

:func:`parse_urdf` reads URDF text with defusedxml and refuses any document type declaration, so
an XML entity-expansion bomb or an external entity is refused before anything expands. It keeps
what defines the dynamics of a fixed-base tree: links with their ``<inertial>``, joints with
their origin, axis, ``<limit>``, ``<dynamics>`` and ``<mimic>``. ``<visual>``, ``<collision>``
(``package://`` meshes), ``<transmission>``, ``<gazebo>`` and ``<ros2_control>`` are ignored.
Every problem is one :class:`~ilc_ros.core.errors.RobotModelError` line naming the source, the
element and the value: not XML, not a ``<robot>``, an unexpanded xacro, a missing or duplicate
name, a link with two parents, several roots, a loop, a floating or planar joint (only fixed-base
arms), a number that is not finite, a negative mass, damping or friction, an inertia tensor with
a negative eigenvalue, a zero joint axis.

Conventions (URDF's, as urdfdom and Pinocchio read them): ``rpy`` is roll-pitch-yaw about fixed
axes, ``R = Rz(yaw) Ry(pitch) Rx(roll)``; a missing ``<origin>`` is the identity; a missing
``<axis>`` is ``1 0 0``; the axis is normalised. Two readings of this package: a ``<limit>``
without ``lower`` and ``upper`` means no position limits (as MuJoCo reads it; urdfdom would read
``[0, 0]``), and ``velocity="0"`` (or no velocity) means no velocity limit.

:func:`write_urdf` writes a :class:`Urdf` back (numbers as ``repr``, so they read back bit for
bit); :func:`origin_from_placement` and :func:`inertial_from_pinocchio` turn Pinocchio objects
into URDF blocks, for the URDF exporters of the bundled arms.
"""

from dataclasses import dataclass, replace
import functools
import math
import os
import xml.etree.ElementTree as ET

import defusedxml
import defusedxml.ElementTree as SafeET
import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import RobotModelError

MAX_BYTES = 64 * 1024 * 1024          # a URDF of any real arm is a few hundred kB
JOINT_TYPES = ('revolute', 'continuous', 'prismatic', 'fixed', 'floating', 'planar')
MOVABLE = ('revolute', 'continuous', 'prismatic')
XACRO_NS = '{http://www.ros.org/wiki/xacro}'


@dataclass(frozen=True)
class Inertial:
    """A link's ``<inertial>``.

    The inertial frame ``(xyz, rpy)`` in the link frame (m, rad), the mass (kg) and the tensor
    ``(ixx, ixy, ixz, iyy, iyz, izz)`` (kg m^2) about the centre of mass, in the inertial frame's
    axes.
    """

    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    mass: float = 0.0
    tensor: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def matrix(self):
        """Return the 3x3 tensor about the centre of mass, in the inertial frame's axes."""
        ixx, ixy, ixz, iyy, iyz, izz = self.tensor
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])

    def pinocchio(self):
        """Return the spatial inertia about the link origin, in link axes (``pin.Inertia``)."""
        rot = rpy_matrix(self.rpy)
        return pin.Inertia(self.mass, np.array(self.xyz, float), rot @ self.matrix() @ rot.T)


@dataclass(frozen=True)
class Link:
    """A ``<link>``: its name and its ``<inertial>`` (None when it has none: massless)."""

    name: str
    inertial: Inertial = None


@dataclass(frozen=True)
class Mimic:
    """A ``<mimic>``: ``q = multiplier * q[joint] + offset``."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Joint:
    """A ``<joint>`` (SI units; ``None`` for an attribute the file does not give)."""

    name: str
    kind: str                  # URDF joint type
    parent: str
    child: str
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (1.0, 0.0, 0.0)
    lower: float = None
    upper: float = None
    effort: float = None
    velocity: float = None
    damping: float = 0.0
    friction: float = 0.0
    mimic: Mimic = None

    @property
    def placement(self):
        """Return the joint origin: child-at-zero frame in the parent link frame (``pin.SE3``)."""
        return pin.SE3(rpy_matrix(self.rpy), np.array(self.xyz, float))

    @property
    def limited(self):
        """Whether the joint has position limits (a revolute or prismatic with lower/upper)."""
        return self.kind in ('revolute', 'prismatic') and not (
            self.lower is None and self.upper is None)

    @property
    def bounds(self):
        """``(lower, upper)`` position limits; ``(-inf, inf)`` when there are none."""
        if not self.limited:
            return -math.inf, math.inf
        # urdfdom's default for a missing one of the pair is 0.
        return (0.0 if self.lower is None else self.lower,
                0.0 if self.upper is None else self.upper)


@dataclass(frozen=True)
class Urdf:
    """A parsed URDF: a fixed-base tree of links and joints, in file order."""

    name: str
    links: tuple
    joints: tuple
    source: str = 'URDF text'

    @functools.cached_property
    def link(self):
        """``{name: Link}``."""
        return {link.name: link for link in self.links}

    @functools.cached_property
    def joint(self):
        """``{name: Joint}``."""
        return {j.name: j for j in self.joints}

    @functools.cached_property
    def parent_joint(self):
        """``{child link: the joint whose child it is}`` (the root has none)."""
        return {j.child: j for j in self.joints}

    @functools.cached_property
    def root(self):
        """Return the root link name."""
        return next(link.name for link in self.links if link.name not in self.parent_joint)

    def ancestors(self, joint_name):
        """Names of the joints from the root down to ``joint_name`` (excluded), root first."""
        out = []
        link = self.joint[joint_name].parent
        while link in self.parent_joint:
            j = self.parent_joint[link]
            out.append(j.name)
            link = j.parent
        return out[::-1]

    def with_joints(self, joints):
        """Return a copy with the joints replaced (same links, name and source)."""
        return replace(self, joints=tuple(joints))


# ----------------------------------------------------------------------------- rotations

def rpy_matrix(rpy):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` of URDF's ``rpy = (roll, pitch, yaw)``."""
    return pin.rpy.rpyToMatrix(*(float(a) for a in rpy))


def matrix_rpy(rot):
    """Return ``(roll, pitch, yaw)``, ``rpy_matrix(rpy) == rot`` to rounding, gimbal lock too."""
    return tuple(float(a) for a in pin.rpy.matrixToRpy(np.asarray(rot, float)))


def origin_from_placement(placement):
    """``(xyz, rpy)`` tuples of floats for a ``pin.SE3`` (a URDF ``<origin>``)."""
    return (tuple(float(v) for v in placement.translation),
            tuple(float(v) for v in matrix_rpy(placement.rotation)))


def inertial_from_pinocchio(inertia):
    """Return the :class:`Inertial` of a ``pin.Inertia`` (about the link origin, link axes)."""
    m = inertia.inertia         # about the centre of mass, link axes
    return Inertial(tuple(float(v) for v in inertia.lever), (0.0, 0.0, 0.0), float(inertia.mass),
                    (float(m[0, 0]), float(m[0, 1]), float(m[0, 2]), float(m[1, 1]),
                     float(m[1, 2]), float(m[2, 2])))


# ----------------------------------------------------------------------------- parsing

def _short(text, width=40):
    text = ' '.join(str(text).split())
    return text if len(text) <= width else text[:width - 3] + '...'


def _numbers(text, count, where):
    """``count`` finite floats from a whitespace-separated attribute value."""
    parts = str(text).split()
    if len(parts) != count:
        raise RobotModelError(f'{where}: expected {count} number(s), got {_short(text)!r}')
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise RobotModelError(f'{where}: not a number: {_short(text)!r}') from None
    if not all(math.isfinite(v) for v in values):
        raise RobotModelError(f'{where}: {_short(text)!r} is not finite')
    return values


def _number(element, attribute, where, default=None):
    value = element.get(attribute)
    if value is None:
        return default
    return _numbers(value, 1, f'{where} {attribute}=')[0]


def _origin(element, where):
    origin = element.find('origin')
    if origin is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (_numbers(origin.get('xyz', '0 0 0'), 3, f'{where} <origin xyz>'),
            _numbers(origin.get('rpy', '0 0 0'), 3, f'{where} <origin rpy>'))


def _name(element, what, source):
    name = element.get('name')
    if not name or not name.strip():
        raise RobotModelError(f'{source}: a <{what}> has no name')
    return name


def _parse_inertial(element, where):
    xyz, rpy = _origin(element, where)
    mass_el = element.find('mass')
    if mass_el is None or mass_el.get('value') is None:
        raise RobotModelError(f'{where}: <inertial> has no <mass value>')
    mass = _numbers(mass_el.get('value'), 1, f'{where} <mass value>')[0]
    if mass < 0.0:
        raise RobotModelError(f'{where}: negative mass {mass!r}')
    inertia_el = element.find('inertia')
    if inertia_el is None:
        raise RobotModelError(f'{where}: <inertial> has no <inertia>')
    tensor = tuple(_number(inertia_el, k, f'{where} <inertia>', 0.0)
                   for k in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'))
    inertial = Inertial(xyz, rpy, mass, tensor)
    eig = np.linalg.eigvalsh(inertial.matrix())
    if eig[0] < -1e-12 * max(1.0, abs(eig[-1])):
        raise RobotModelError(f'{where}: the inertia tensor has a negative eigenvalue '
                              f'({eig[0]:.3g} kg m^2): not a physical body')
    return inertial


def _parse_link(element, source):
    name = _name(element, 'link', source)
    inertial = element.find('inertial')
    if inertial is None:
        return Link(name)
    return Link(name, _parse_inertial(inertial, f'{source}: link {name!r}'))


def _parse_joint(element, source, links):
    name = _name(element, 'joint', source)
    where = f'{source}: joint {name!r}'
    jtype = element.get('type')
    if jtype in ('floating', 'planar'):
        raise RobotModelError(f'{where} is {jtype}: only fixed-base arms (revolute, continuous, '
                              'prismatic and fixed joints) are supported')
    if jtype not in JOINT_TYPES:
        raise RobotModelError(f'{where}: unknown joint type {jtype!r}')
    ends = {}
    for end in ('parent', 'child'):
        el = element.find(end)
        link = None if el is None else el.get('link')
        if not link:
            raise RobotModelError(f'{where} has no <{end} link>')
        if link not in links:
            raise RobotModelError(f'{where}: {end} link {link!r} is not a <link> of the file')
        ends[end] = link
    if ends['parent'] == ends['child']:
        raise RobotModelError(f'{where}: parent and child are the same link {ends["child"]!r}')
    xyz, rpy = _origin(element, where)
    kwargs = {}
    if jtype in MOVABLE:
        axis_el = element.find('axis')
        axis = (1.0, 0.0, 0.0) if axis_el is None else _numbers(
            axis_el.get('xyz', '1 0 0'), 3, f'{where} <axis xyz>')
        norm = math.sqrt(sum(a * a for a in axis))
        if norm < 1e-9:
            raise RobotModelError(f'{where}: zero <axis xyz> {axis}')
        if abs(norm - 1.0) > 4e-16:
            axis = tuple(a / norm for a in axis)
        kwargs['axis'] = axis
        limit = element.find('limit')
        if limit is not None:
            for key in ('lower', 'upper', 'effort', 'velocity'):
                kwargs[key] = _number(limit, key, f'{where} <limit>')
            for key in ('effort', 'velocity'):
                if kwargs[key] is not None and kwargs[key] < 0.0:
                    raise RobotModelError(f'{where}: negative <limit {key}> {kwargs[key]!r}')
        dynamics = element.find('dynamics')
        if dynamics is not None:
            for key in ('damping', 'friction'):
                kwargs[key] = _number(dynamics, key, f'{where} <dynamics>', 0.0)
                if kwargs[key] < 0.0:
                    raise RobotModelError(f'{where}: negative <dynamics {key}> {kwargs[key]!r}')
        mimic = element.find('mimic')
        if mimic is not None:
            leader = mimic.get('joint')
            if not leader:
                raise RobotModelError(f'{where}: <mimic> names no joint')
            kwargs['mimic'] = Mimic(leader, _number(mimic, 'multiplier', f'{where} <mimic>', 1.0),
                                    _number(mimic, 'offset', f'{where} <mimic>', 0.0))
    return Joint(name, jtype, ends['parent'], ends['child'], xyz, rpy, **kwargs)


def _xml_root(text, source):
    if isinstance(text, bytes):
        size = len(text)
    else:
        text = str(text)
        size = len(text.encode('utf-8', 'surrogatepass'))
    if size > MAX_BYTES:
        raise RobotModelError(f'{source}: {size} bytes is too large for a URDF '
                              f'(limit {MAX_BYTES // 2**20} MiB)')
    if not text.strip():
        raise RobotModelError(f'{source}: empty: not a URDF')
    try:
        return SafeET.fromstring(text, forbid_dtd=True, forbid_entities=True,
                                 forbid_external=True)
    except defusedxml.DTDForbidden:
        raise RobotModelError(f'{source}: refused: it declares a DTD (<!DOCTYPE ...>), whose '
                              'entities could expand without bound; a URDF needs none') from None
    except defusedxml.DefusedXmlException as exc:
        raise RobotModelError(f'{source}: refused unsafe XML ({type(exc).__name__})') from None
    except ET.ParseError as exc:
        raise RobotModelError(f'{source}: not XML ({exc})') from None


def parse_urdf(text, source='URDF text'):
    """Parse URDF text into a :class:`Urdf` (a checked fixed-base tree); see the module doc.

    Parameters
    ----------
    text : str or bytes
        The URDF document.
    source : str
        What to call it in error messages (a file name, ``robot_description``, ...).

    Raises
    ------
    RobotModelError
        One line naming the problem; nothing is expanded or loaded before the checks.
    """
    root = _xml_root(text, source)
    if root.tag != 'robot':
        raise RobotModelError(f'{source}: not a URDF: the root element is <{root.tag}>, '
                              'not <robot>')
    if any(isinstance(el.tag, str) and el.tag.startswith(XACRO_NS) for el in root.iter()):
        raise RobotModelError(f'{source}: is a xacro file, not a URDF: expand it first '
                              '(xacro FILE.urdf.xacro > FILE.urdf)')
    links = {}
    for element in root.findall('link'):
        link = _parse_link(element, source)
        if link.name in links:
            raise RobotModelError(f'{source}: two links named {link.name!r}')
        links[link.name] = link
    if not links:
        raise RobotModelError(f'{source}: the <robot> has no <link>')
    joints = {}
    parent_of = {}
    for element in root.findall('joint'):
        joint = _parse_joint(element, source, links)
        if joint.name in joints:
            raise RobotModelError(f'{source}: two joints named {joint.name!r}')
        if joint.child in parent_of:
            raise RobotModelError(f'{source}: link {joint.child!r} is the child of two joints '
                                  f'({parent_of[joint.child]!r} and {joint.name!r}): a URDF is '
                                  'a tree')
        joints[joint.name] = joint
        parent_of[joint.child] = joint.name
    for joint in joints.values():
        if joint.mimic is not None and joint.mimic.joint not in joints:
            raise RobotModelError(f'{source}: joint {joint.name!r} mimics {joint.mimic.joint!r}, '
                                  'which is not a joint of the file')
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        if not roots:
            raise RobotModelError(f'{source}: every link has a parent: the joints form a loop')
        raise RobotModelError(f'{source}: {len(roots)} root links ({", ".join(roots[:4])}'
                              f'{", ..." if len(roots) > 4 else ""}): a URDF is one tree')
    children = {}
    for joint in joints.values():
        children.setdefault(joint.parent, []).append(joint.child)
    seen, stack = {roots[0]}, [roots[0]]
    while stack:
        for child in children.get(stack.pop(), ()):
            seen.add(child)
            stack.append(child)
    if len(seen) != len(links):
        lost = sorted(set(links) - seen)
        raise RobotModelError(f'{source}: links {", ".join(lost[:4])} are not connected to the '
                              f'root {roots[0]!r} (the joints form a loop)')
    return Urdf(root.get('name') or 'robot', tuple(links.values()), tuple(joints.values()),
                source)


def read_urdf_file(path):
    """Read and parse a URDF file; a missing, unreadable or oversized file is one line."""
    path = os.fspath(path)
    try:
        size = os.path.getsize(path)
        if size > MAX_BYTES:
            raise RobotModelError(f'{path}: {size} bytes is too large for a URDF '
                                  f'(limit {MAX_BYTES // 2**20} MiB)')
        with open(path, 'rb') as f:
            data = f.read()
    except FileNotFoundError:
        raise RobotModelError(f'{path}: no such file') from None
    except IsADirectoryError:
        raise RobotModelError(f'{path}: is a directory, not a URDF file') from None
    except OSError as exc:
        raise RobotModelError(f'{path}: cannot read ({exc.strerror})') from None
    return parse_urdf(data, path)


# ----------------------------------------------------------------------------- writing

def _fmt(values):
    return ' '.join(repr(float(v)) for v in values)


def _origin_element(parent, xyz, rpy):
    ET.SubElement(parent, 'origin', xyz=_fmt(xyz), rpy=_fmt(rpy))


def write_urdf(urdf, comment=None):
    """Write ``urdf`` as URDF text; numbers with ``repr``, so they read back bit for bit.

    Links carry their ``<inertial>`` only; joints their origin, axis, limit, dynamics, mimic.

    A joint without position limits is written without ``lower``/``upper``; no velocity limit
    as ``velocity="0"``; a movable joint always gets ``effort`` and ``velocity`` (urdfdom
    requires both), 0 when unknown.
    """
    root = ET.Element('robot', name=urdf.name)
    if comment:
        root.append(ET.Comment(' ' + ' '.join(str(comment).split()).replace('--', '- -') + ' '))
    for link in urdf.links:
        el = ET.SubElement(root, 'link', name=link.name)
        if link.inertial is not None:
            inertial = ET.SubElement(el, 'inertial')
            _origin_element(inertial, link.inertial.xyz, link.inertial.rpy)
            ET.SubElement(inertial, 'mass', value=repr(float(link.inertial.mass)))
            ET.SubElement(inertial, 'inertia', dict(zip(
                ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'),
                (repr(float(v)) for v in link.inertial.tensor))))
    for joint in urdf.joints:
        el = ET.SubElement(root, 'joint', name=joint.name, type=joint.kind)
        _origin_element(el, joint.xyz, joint.rpy)
        ET.SubElement(el, 'parent', link=joint.parent)
        ET.SubElement(el, 'child', link=joint.child)
        if joint.kind not in MOVABLE:
            continue
        ET.SubElement(el, 'axis', xyz=_fmt(joint.axis))
        limit = {'effort': repr(float(joint.effort or 0.0)),
                 'velocity': repr(float(joint.velocity or 0.0))}
        if joint.limited:
            lower, upper = joint.bounds
            limit.update(lower=repr(float(lower)), upper=repr(float(upper)))
        ET.SubElement(el, 'limit', limit)
        ET.SubElement(el, 'dynamics', damping=repr(float(joint.damping)),
                      friction=repr(float(joint.friction)))
        if joint.mimic is not None:
            ET.SubElement(el, 'mimic', joint=joint.mimic.joint,
                          multiplier=repr(float(joint.mimic.multiplier)),
                          offset=repr(float(joint.mimic.offset)))
    ET.indent(root, space='  ')
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding='unicode') + '\n'
