"""The example space manipulator: a satellite, three reaction wheels and an n-link arm.

Only the closing section of Walker and Wee (IEEE T-RA 7(6), 1991) survives, so the example system
is chosen here (SI units throughout; every number is a field of :class:`SpaceArmParams`):

* **Base** (a satellite bus, box 1.5 x 1.3 x 1.2 m): 400 kg, centre of mass (0.03, -0.02, 0.05) m
  from the base frame origin, inertia about the centre of mass diag(105, 123, 131) kg m^2 with
  products Ixy = 2.0, Ixz = -1.5, Iyz = 1.0 kg m^2. It floats freely: no force or torque acts on
  it from outside, and gravity is zero.
* **Reaction wheels** ``wheel_x``, ``wheel_y``, ``wheel_z``, spinning about the base x, y, z axes,
  centred at (-0.35, 0.25, 0), (0.25, -0.35, 0), (0, 0.25, -0.35) m in the base frame: 6 kg each,
  spin inertia 0.25 kg m^2, transverse inertia 0.13 kg m^2, torque limit 10 N m (a strong,
  CMG-class wheel: real reaction wheels give 0.1-1 N m and would force a slower arm), speed limit
  600 rad/s (5730 rpm, 150 N m s of momentum each).
* **Arm**: ``n_links`` (default 3) revolute joints mounted at (0.75, 0, 0.30) m on the base's +x
  face; link i is a thin tube of length 3.0/n m and mass 30/n kg (radius 0.05 m) along its own x
  axis; joint axes z, then y, y, x, y, y, x, ... (for n = 3: yaw, pitch, pitch); joint torque
  limits 60 N m.
* **Payload** the controller does not know: a 20 kg sphere (radius 0.15 m) centred 0.15 m beyond
  the tip of the last link, rigidly held.

The **nominal** parameters the model-based controllers start from (:meth:`SpaceArmParams.nominal`)
are wrong on purpose: no payload, arm masses and inertias 10 % low, base inertia 10 % high and
the base centre of mass at the frame origin. The wheels (hardware data sheet) are known.

Three Pinocchio models are built from one parameter set:

* :func:`build_plant_model`: the simulated plant, a free-flyer base (``root_joint``, configuration
  ``[x, y, z, qx, qy, qz, qw]``, velocity = body-frame twist ``[v, omega]``), then the arm joints
  ``arm_joint1..n``, then the wheels as revolute joints (so ``v = [base (6), arm (n), wheels
  (3)]``).
* :func:`build_pinned_model`: the controller's structure, with the base translation eliminated:
  the base origin pinned, the attitude as three revolute joints ``base_yaw``, ``base_pitch``,
  ``base_roll`` (Z-Y-X Euler angles, holonomic coordinates), the *modified base* (base plus the
  wheels' mass and transverse inertia, their spin inertia removed) and the arm.
  ``base_translation=True`` adds three prismatic joints in front of the attitude (the
  measured-base option).
"""

from dataclasses import dataclass, field, replace
import functools

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcConfigError, IlcValueError

MAX_LINKS = 64
WHEEL_NAMES = ('wheel_x', 'wheel_y', 'wheel_z')
ATTITUDE_NAMES = ('base_yaw', 'base_pitch', 'base_roll')
_AXES = {'x': np.array([1.0, 0.0, 0.0]), 'y': np.array([0.0, 1.0, 0.0]),
         'z': np.array([0.0, 0.0, 1.0])}
_JOINT_TYPES = {'x': pin.JointModelRX, 'y': pin.JointModelRY, 'z': pin.JointModelRZ}


def arm_joint_names(n_links):
    """Return ``('arm_joint1', ..., 'arm_joint<n>')``."""
    return tuple(f'arm_joint{i + 1}' for i in range(n_links))


def default_axis_pattern(n_links):
    """Joint axes of the default arm: 'z', then 'y', 'y', 'x' repeated."""
    return ('z',) + tuple(('y', 'y', 'x')[i % 3] for i in range(n_links - 1))


@dataclass(frozen=True)
class RigidBody:
    """Mass (kg), centre of mass (m, body frame) and inertia about it (kg m^2, body axes).

    ``inertia`` is ``(Ixx, Iyy, Izz, Ixy, Ixz, Iyz)``.
    """

    mass: float
    com: tuple
    inertia: tuple

    def matrix(self):
        """Return the inertia about the centre of mass as a 3 x 3 array (kg m^2)."""
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)

    def pin_inertia(self):
        """Return the body as a :class:`pinocchio.Inertia` in its own frame."""
        return pin.Inertia(float(self.mass), np.array(self.com, dtype=float), self.matrix())


@dataclass(frozen=True)
class Wheel:
    """A reaction wheel: axisymmetric rotor spinning about ``axis`` (base frame).

    Attributes
    ----------
    name : str
    axis : tuple
        Unit spin axis in the base frame.
    position : tuple
        Rotor centre in the base frame (m).
    mass : float
        Rotor mass (kg).
    spin_inertia : float
        Inertia about the spin axis J_a (kg m^2).
    transverse_inertia : float
        Inertia about any axis through the centre normal to the spin axis (kg m^2).
    torque_limit : float
        Motor torque limit (N m).
    speed_limit : float
        Largest wheel speed relative to the base (rad/s); beyond it the motor cannot speed up.
    """

    name: str
    axis: tuple
    position: tuple
    mass: float = 6.0
    spin_inertia: float = 0.25
    transverse_inertia: float = 0.13
    torque_limit: float = 10.0
    speed_limit: float = 600.0

    def pin_inertia(self):
        """Return the rotor as a :class:`pinocchio.Inertia` in a frame at its centre, base axes."""
        a = np.array(self.axis, dtype=float)
        inertia = (self.transverse_inertia * np.eye(3)
                   + (self.spin_inertia - self.transverse_inertia) * np.outer(a, a))
        return pin.Inertia(float(self.mass), np.zeros(3), inertia)


def _default_wheels():
    return (Wheel('wheel_x', (1.0, 0.0, 0.0), (-0.35, 0.25, 0.0)),
            Wheel('wheel_y', (0.0, 1.0, 0.0), (0.25, -0.35, 0.0)),
            Wheel('wheel_z', (0.0, 0.0, 1.0), (0.0, 0.25, -0.35)))


@dataclass(frozen=True)
class SpaceArmParams:
    """Every number that defines the simulated space manipulator (SI units).

    Attributes
    ----------
    base : RigidBody
        The satellite bus, in the base frame.
    wheels : tuple of Wheel
        Exactly three wheels with independent axes.
    mount : tuple
        Position of the first arm joint in the base frame (m); its axes are the base axes.
    link_lengths, link_masses : tuple
        Per link (m, kg); link i runs along its own x axis from joint i to joint i + 1.
    link_radius : float
        Radius of the thin-tube links (m), for their inertia.
    joint_axes : tuple of str
        'x', 'y' or 'z' per arm joint (in the joint's own frame).
    arm_torque_limits : tuple
        Per arm joint (N m).
    link_scale : float
        Factor on every arm link's mass and inertia (1 for the true arm).
    payload_mass, payload_radius, payload_offset : float
        The payload sphere (kg, m) and how far beyond the last link's tip its centre is (m).
    """

    base: RigidBody = RigidBody(400.0, (0.03, -0.02, 0.05), (105.0, 123.0, 131.0, 2.0, -1.5, 1.0))
    wheels: tuple = field(default_factory=_default_wheels)
    mount: tuple = (0.75, 0.0, 0.30)
    link_lengths: tuple = (1.0, 1.0, 1.0)
    link_masses: tuple = (10.0, 10.0, 10.0)
    link_radius: float = 0.05
    joint_axes: tuple = ('z', 'y', 'y')
    arm_torque_limits: tuple = (60.0, 60.0, 60.0)
    link_scale: float = 1.0
    payload_mass: float = 20.0
    payload_radius: float = 0.15
    payload_offset: float = 0.15

    def __post_init__(self):
        n = len(self.link_lengths)
        if not 1 <= n <= MAX_LINKS:
            raise IlcConfigError(f'the arm must have 1..{MAX_LINKS} links; got {n}')
        for name in ('link_masses', 'joint_axes', 'arm_torque_limits'):
            if len(getattr(self, name)) != n:
                raise IlcConfigError(f'{name} must have {n} values (one per link); '
                                     f'got {len(getattr(self, name))}')
        if any(a not in _AXES for a in self.joint_axes):
            raise IlcConfigError(f"joint_axes must be 'x', 'y' or 'z'; got {self.joint_axes}")
        if len(self.wheels) != 3:
            raise IlcConfigError(f'exactly three reaction wheels are modelled; '
                                 f'got {len(self.wheels)}')
        axes = np.array([w.axis for w in self.wheels], dtype=float)
        if not np.allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12) or \
                abs(np.linalg.det(axes)) < 1e-6:
            raise IlcConfigError(f'wheel axes must be unit vectors spanning 3-D; got '
                                 f'{axes.tolist()}')
        positive = [('link_lengths', self.link_lengths), ('link_masses', self.link_masses),
                    ('arm_torque_limits', self.arm_torque_limits),
                    ('wheel torque limits', [w.torque_limit for w in self.wheels]),
                    ('wheel speed limits', [w.speed_limit for w in self.wheels]),
                    ('wheel spin inertias', [w.spin_inertia for w in self.wheels]),
                    ('base mass', [self.base.mass])]
        for name, values in positive:
            values = np.asarray(values, dtype=float)
            if not (np.all(np.isfinite(values)) and np.all(values > 0)):
                raise IlcConfigError(f'{name} must be finite and > 0; got {values.tolist()}')
        if not (np.isfinite(self.payload_mass) and self.payload_mass >= 0):
            raise IlcConfigError(f'payload_mass must be finite and >= 0 kg; '
                                 f'got {self.payload_mass}')
        if not (np.isfinite(self.link_scale) and self.link_scale > 0):
            raise IlcConfigError(f'link_scale must be finite and > 0; got {self.link_scale}')

    @classmethod
    def default(cls, n_links=3, reach=3.0, arm_mass=30.0, payload_mass=20.0,
                arm_torque_limit=60.0, wheel_torque_limit=10.0, wheel_speed_limit=600.0):
        """Build the example system: an ``n_links`` arm of ``reach`` (m) and ``arm_mass`` (kg).

        The links are equal; the joint axes follow :func:`default_axis_pattern`.
        """
        if isinstance(n_links, bool) or int(n_links) != n_links or not 1 <= n_links <= MAX_LINKS:
            raise IlcConfigError(f'n_links must be an integer in 1..{MAX_LINKS}; got {n_links!r}')
        n = int(n_links)
        for name, value in (('reach', reach), ('arm_mass', arm_mass),
                            ('arm_torque_limit', arm_torque_limit),
                            ('wheel_torque_limit', wheel_torque_limit),
                            ('wheel_speed_limit', wheel_speed_limit)):
            if not (np.isfinite(value) and value > 0):
                raise IlcConfigError(f'{name} must be finite and > 0; got {value}')
        wheels = tuple(replace(w, torque_limit=float(wheel_torque_limit),
                               speed_limit=float(wheel_speed_limit)) for w in _default_wheels())
        return cls(wheels=wheels, link_lengths=(reach / n,) * n, link_masses=(arm_mass / n,) * n,
                   joint_axes=default_axis_pattern(n), arm_torque_limits=(arm_torque_limit,) * n,
                   payload_mass=float(payload_mass))

    @property
    def n_links(self):
        """Return the number of arm joints n."""
        return len(self.link_lengths)

    @property
    def joint_names(self):
        """Effort/joint-state order: ``arm_joint1..n``, then ``wheel_x, wheel_y, wheel_z``."""
        return arm_joint_names(self.n_links) + tuple(w.name for w in self.wheels)

    @property
    def torque_limits(self):
        """Limits in :attr:`joint_names` order (N m), shape (n + 3,)."""
        return np.array(tuple(self.arm_torque_limits)
                        + tuple(w.torque_limit for w in self.wheels), dtype=float)

    @property
    def wheel_axes(self):
        """Matrix A whose columns are the wheel spin axes in the base frame, shape (3, 3)."""
        return np.array([w.axis for w in self.wheels], dtype=float).T

    @property
    def wheel_spin_inertias(self):
        """Spin inertias J_a (kg m^2), shape (3,)."""
        return np.array([w.spin_inertia for w in self.wheels], dtype=float)

    @property
    def wheel_speed_limits(self):
        """Speed limits (rad/s), shape (3,)."""
        return np.array([w.speed_limit for w in self.wheels], dtype=float)

    def link_body(self, i):
        """Arm link i (0-based) as a :class:`RigidBody` in its joint frame (thin tube along x)."""
        m = self.link_masses[i] * self.link_scale
        length, r = self.link_lengths[i], self.link_radius
        i_axial = 0.5 * m * r * r
        i_trans = m * (3.0 * r * r + length * length) / 12.0
        return RigidBody(m, (0.5 * length, 0.0, 0.0), (i_axial, i_trans, i_trans, 0.0, 0.0, 0.0))

    def payload_inertia(self):
        """Return the payload as a :class:`pinocchio.Inertia` in the last link's frame."""
        m = float(self.payload_mass)
        centre = np.array([self.link_lengths[-1] + self.payload_offset, 0.0, 0.0])
        return pin.Inertia(m, centre, 0.4 * m * self.payload_radius ** 2 * np.eye(3))

    def link_inertias(self):
        """Pinocchio inertias of the arm links, the payload included in the last one."""
        out = [self.link_body(i).pin_inertia() for i in range(self.n_links)]
        if self.payload_mass > 0.0:
            out[-1] = out[-1] + self.payload_inertia()
        return out

    def modified_base_inertia(self):
        """Return the base plus the wheels' mass and transverse inertia, spin inertia removed.

        Walker and Wee split each wheel's effect into its generalized momentum and a change of
        the base's inertial properties; this is that modified base, in the base frame.
        """
        total = self.base.pin_inertia()
        for w in self.wheels:
            a = np.array(w.axis, dtype=float)
            rotor = pin.Inertia(float(w.mass), np.zeros(3),
                                w.transverse_inertia * (np.eye(3) - np.outer(a, a)))
            total = total + pin.SE3(np.eye(3), np.array(w.position, dtype=float)).act(rotor)
        return total

    def total_mass(self):
        """Mass of everything (kg): base, wheels, links, payload."""
        return float(self.base.mass + sum(w.mass for w in self.wheels)
                     + sum(self.link_masses) * self.link_scale + self.payload_mass)

    def nominal(self):
        """Return the controller's prior: no payload, arm 10 % light, base inertia 10 % high."""
        b = self.base
        base = RigidBody(b.mass, (0.0, 0.0, 0.0), tuple(1.1 * x for x in b.inertia))
        return replace(self, base=base, payload_mass=0.0,
                       link_scale=0.9 * self.link_scale)


def _link_placement(params, i):
    if i == 0:
        return pin.SE3(np.eye(3), np.array(params.mount, dtype=float))
    return pin.SE3(np.eye(3), np.array([params.link_lengths[i - 1], 0.0, 0.0]))


def _add_arm(model, params, parent, inertias):
    for i in range(params.n_links):
        parent = model.addJoint(parent, _JOINT_TYPES[params.joint_axes[i]](),
                                _link_placement(params, i), f'arm_joint{i + 1}')
        model.appendBodyToJoint(parent, inertias[i], pin.SE3.Identity())
    return parent


def _wheel_joint(axis):
    for key, vec in _AXES.items():
        if np.allclose(axis, vec, atol=1e-15):
            return _JOINT_TYPES[key]()
    return pin.JointModelRevoluteUnaligned(np.asarray(axis, dtype=float))


@functools.lru_cache(maxsize=64)
def build_plant_model(params):
    """Build the plant: free-flyer base, arm, three wheels; zero gravity.

    Parameters
    ----------
    params : SpaceArmParams
        The system (true, payload included, or nominal).

    Returns
    -------
    pinocchio.Model
        Joints ``root_joint`` (free flyer), ``arm_joint1..n``, ``wheel_x/y/z``; nq = n + 10,
        nv = n + 9. Cached per parameter set: treat as read-only.
    """
    model = pin.Model()
    model.name = f'spacearm_{params.n_links}'
    base = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), 'root_joint')
    model.appendBodyToJoint(base, params.base.pin_inertia(), pin.SE3.Identity())
    _add_arm(model, params, base, params.link_inertias())
    for w in params.wheels:
        jid = model.addJoint(base, _wheel_joint(np.array(w.axis, dtype=float)),
                             pin.SE3(np.eye(3), np.array(w.position, dtype=float)), w.name)
        model.appendBodyToJoint(jid, w.pin_inertia(), pin.SE3.Identity())
    model.gravity = pin.Motion.Zero()
    return model


@functools.lru_cache(maxsize=64)
def build_pinned_model(params, base_translation=False):
    """Build the controllers' structure (base translation eliminated or prismatic).

    Parameters
    ----------
    params : SpaceArmParams
        Geometry, and the inertias put on the bodies (the modified base, the links with the
        payload if ``params.payload_mass > 0``); the controllers use parameter vectors, these
        inertias serve the checks.
    base_translation : bool
        Add prismatic joints ``base_x, base_y, base_z`` (world axes) before the attitude.

    Returns
    -------
    pinocchio.Model
        Joints ``[base_x, base_y, base_z,] base_yaw (RZ), base_pitch (RY), base_roll (RX)``,
        then ``arm_joint1..n``; the modified base is the body of ``base_roll``; zero gravity.
    """
    model = pin.Model()
    model.name = f'spacearm_pinned_{params.n_links}'
    parent = 0
    if base_translation:
        for name, joint in (('base_x', pin.JointModelPX), ('base_y', pin.JointModelPY),
                            ('base_z', pin.JointModelPZ)):
            parent = model.addJoint(parent, joint(), pin.SE3.Identity(), name)
    for name, joint in zip(ATTITUDE_NAMES, (pin.JointModelRZ, pin.JointModelRY,
                                            pin.JointModelRX)):
        parent = model.addJoint(parent, joint(), pin.SE3.Identity(), name)
    model.appendBodyToJoint(parent, params.modified_base_inertia(), pin.SE3.Identity())
    _add_arm(model, params, parent, params.link_inertias())
    model.gravity = pin.Motion.Zero()
    return model


# --- attitude coordinates ---------------------------------------------------------------------

def rotation_from_euler(euler):
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` for ``euler = (yaw, pitch, roll)`` (rad)."""
    yaw, pitch, roll = euler
    cz, sz, cy, sy, cx, sx = (np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch),
                              np.cos(roll), np.sin(roll))
    return np.array([[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
                     [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
                     [-sy, cy * sx, cy * cx]])


def euler_from_rotation(rot):
    """Z-Y-X Euler angles ``(yaw, pitch, roll)`` (rad) of a rotation matrix."""
    rot = np.asarray(rot, dtype=float)
    pitch = -np.arcsin(np.clip(rot[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(rot[1, 0], rot[0, 0]), pitch, np.arctan2(rot[2, 1], rot[2, 2])])


def euler_rate_matrix(euler):
    """E(yaw, pitch, roll) with body angular velocity ``omega = E d(euler)/dt``, shape (3, 3)."""
    _, pitch, roll = euler
    cy, sy, cx, sx = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    return np.array([[-sy, 0.0, 1.0], [sx * cy, cx, 0.0], [cx * cy, -sx, 0.0]])


def quaternion_xyzw(rot):
    """Return the unit quaternion ``(x, y, z, w)`` of a rotation matrix, with w >= 0."""
    coeffs = pin.Quaternion(np.asarray(rot, dtype=float)).coeffs().copy()
    return coeffs if coeffs[3] >= 0 else -coeffs


def rotation_from_quaternion(quat):
    """Rotation matrix of a quaternion ``(x, y, z, w)``; raises if it is not unit length."""
    quat = np.asarray(quat, dtype=float).reshape(-1)
    if quat.shape != (4,) or not np.all(np.isfinite(quat)):
        raise IlcValueError(f'a quaternion needs 4 finite values (x, y, z, w); got '
                            f'{quat.tolist()}')
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-6:
        raise IlcValueError(f'the base quaternion must have unit length; |q| = {norm}')
    x, y, z, w = quat / norm
    return pin.Quaternion(w, x, y, z).toRotationMatrix()
