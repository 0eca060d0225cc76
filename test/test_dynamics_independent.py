"""Check the Pinocchio PUMA 560 model (joints 1-3) against a hand-written numpy model.

Nothing here calls Pinocchio to build the reference: the kinematics, the recursive Newton-Euler
equations (Craig's modified-DH form) and the Jacobian/energy form of the Lagrangian are written
from the physical description (modified DH table, link inertias, armature, point payload at the
wrist centre), and Pinocchio's rnea/crba/aba/gravity/frames are compared with them.
"""

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.puma560 import build_model

G0 = 9.81
Z = np.array([0.0, 0.0, 1.0])
# Craig modified DH rows (alpha_{i-1} rad, a_{i-1} m, d_i m); the last row is frame 4 (theta=0).
MDH = ((0.0, 0.0, 0.0), (-np.pi / 2, 0.0, 0.2435), (0.0, 0.4318, -0.0934))
MDH4 = (np.pi / 2, -0.0203, 0.4331)
ARMATURE = np.array([1.14, 4.71, 0.827])
# Link inertias (mass, COM in link frame, inertia about the COM in link axes).
LINKS = (
    (0.0, np.zeros(3), np.diag([0.0, 0.0, 0.35])),
    (17.40, np.array([0.068, 0.006, -0.016]), np.diag([0.130, 0.524, 0.539])),
    (4.80, np.array([0.0, -0.070, 0.014]), np.diag([0.066, 0.0125, 0.086])),
)
TOL = {'rtol': 1e-9, 'atol': 1e-9}
N_STATES = 25


def rot_x(a):
    """Rotation matrix about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a):
    """Rotation matrix about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mdh(alpha, a, theta, d):
    """Homogeneous RotX(alpha) TransX(a) RotZ(theta) TransZ(d) (frame i-1 -> frame i)."""
    rx, tx, rz, tz = np.eye(4), np.eye(4), np.eye(4), np.eye(4)
    rx[:3, :3] = rot_x(alpha)
    tx[0, 3] = a
    rz[:3, :3] = rot_z(theta)
    tz[2, 3] = d
    return rx @ tx @ rz @ tz


def bodies(payload):
    """Rigid pieces per link: list of (mass, COM in link frame, inertia about COM) per link."""
    pieces = [[link] for link in LINKS]
    if payload > 0.0:
        wrist = mdh(*MDH4[:2], 0.0, MDH4[2])[:3, 3]   # frame-4 origin in frame 3
        pieces[2].append((payload, wrist, np.zeros((3, 3))))
    return pieces


def forward_kinematics(q):
    """Base-frame transforms of frames 1, 2, 3 and 4 (wrist centre)."""
    frames, t = [], np.eye(4)
    for (alpha, a, d), qi in zip(MDH, q):
        t = t @ mdh(alpha, a, qi, d)
        frames.append(t)
    frames.append(t @ mdh(MDH4[0], MDH4[1], 0.0, MDH4[2]))
    return frames


def newton_euler(q, dq, ddq, payload=0.0, armature=True):
    """Joint torques by Craig's recursive Newton-Euler (modified DH), gravity as base accel."""
    n, pieces = 3, bodies(payload)
    rots, pos = [], []   # R_{i}^{i-1} (frame i in i-1) and origin of frame i in frame i-1
    for (alpha, a, d), qi in zip(MDH, q):
        t = mdh(alpha, a, qi, d)
        rots.append(t[:3, :3])
        pos.append(t[:3, 3])
    w, wd, vd = np.zeros(3), np.zeros(3), G0 * Z
    forces, moments = [], []
    for i in range(n):
        r, p = rots[i].T, pos[i]   # r maps frame i-1 coordinates to frame i
        vd = r @ (np.cross(wd, p) + np.cross(w, np.cross(w, p)) + vd)   # old w, wd of i-1
        wd = r @ wd + np.cross(r @ w, dq[i] * Z) + ddq[i] * Z
        w = r @ w + dq[i] * Z
        f_i, n_i = np.zeros(3), np.zeros(3)
        for m, c, inertia in pieces[i]:
            f_c = m * (np.cross(wd, c) + np.cross(w, np.cross(w, c)) + vd)
            f_i += f_c
            n_i += inertia @ wd + np.cross(w, inertia @ w) + np.cross(c, f_c)
        forces.append(f_i)
        moments.append(n_i)
    tau, f, nm = np.zeros(n), np.zeros(3), np.zeros(3)
    for i in reversed(range(n)):
        if i + 1 < n:
            f_child, n_child = rots[i + 1] @ f, rots[i + 1] @ nm
            nm = moments[i] + n_child + np.cross(pos[i + 1], f_child)
            f = forces[i] + f_child
        else:
            f, nm = forces[i], moments[i]
        tau[i] = nm @ Z
    if armature:
        tau = tau + ARMATURE * ddq
    return tau


def jacobian_model(q, payload=0.0):
    """Mass matrix (links only, no armature) and potential energy from geometric Jacobians."""
    frames = forward_kinematics(q)
    mass, pe = np.zeros((3, 3)), 0.0
    for i, link_pieces in enumerate(bodies(payload)):
        rot = frames[i][:3, :3]
        for m, c, inertia in link_pieces:
            p_c = frames[i][:3, 3] + rot @ c
            j_v, j_w = np.zeros((3, 3)), np.zeros((3, 3))
            for j in range(i + 1):
                z_j, o_j = frames[j][:3, 2], frames[j][:3, 3]
                j_v[:, j] = np.cross(z_j, p_c - o_j)
                j_w[:, j] = z_j
            mass += m * j_v.T @ j_v + j_w.T @ rot @ inertia @ rot.T @ j_w
            pe += m * G0 * p_c[2]
    return mass, pe


def potential(q, payload=0.0):
    """Potential energy (J), zero at z0 = 0."""
    return jacobian_model(q, payload)[1]


def gravity_fd(q, payload=0.0, h=1e-6):
    """G(q) as the central-difference gradient of the potential energy."""
    grad = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        grad[k] = (potential(q + e, payload) - potential(q - e, payload)) / (2 * h)
    return grad


def link_kinetic_energy(q, dq, payload=0.0):
    """Sum of 0.5 m v_c^2 + 0.5 w^T I_c w over the pieces, plus the rotor energy."""
    frames = forward_kinematics(q)
    energy, w, v = 0.0, np.zeros(3), np.zeros(3)   # w, v of each frame origin, base axes
    for i, link_pieces in enumerate(bodies(payload)):
        o_i, rot = frames[i][:3, 3], frames[i][:3, :3]
        o_prev = frames[i - 1][:3, 3] if i else np.zeros(3)
        v = v + np.cross(w, o_i - o_prev)
        w = w + dq[i] * rot[:, 2]
        for m, c, inertia in link_pieces:
            v_c = v + np.cross(w, rot @ c)
            energy += 0.5 * m * v_c @ v_c + 0.5 * w @ rot @ inertia @ rot.T @ w
    return energy + 0.5 * ARMATURE @ dq ** 2


def random_states(seed, count=N_STATES, vel=2.0, acc=5.0):
    """Yield (q, dq, ddq) drawn from a seeded generator."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(-np.pi, np.pi, 3), rng.uniform(-vel, vel, 3),
               rng.uniform(-acc, acc, 3))


def pin_mass(model, data, q):
    """Symmetrised CRBA mass matrix."""
    m = pin.crba(model, data, q)
    return np.triu(m) + np.triu(m, 1).T


@pytest.fixture(params=[0.0, 5.0], ids=['no_payload', 'payload_5kg'])
def payload(request):
    """Payload mass (kg) at the wrist centre."""
    return request.param


@pytest.fixture
def model_data(payload):
    """Pinocchio model and a fresh data object for the payload."""
    model = build_model(payload)
    return model, model.createData()


def test_independent_methods_agree(payload):
    """Newton-Euler and Jacobian M/G of the reference agree with each other (self-check)."""
    for q, dq, ddq in random_states(1):
        mass, _ = jacobian_model(q, payload)
        g = gravity_fd(q, payload)
        np.testing.assert_allclose(newton_euler(q, 0 * dq, 0 * ddq, payload), g,
                                   rtol=1e-7, atol=1e-7)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            col = newton_euler(q, 0 * dq, e, payload) - newton_euler(q, 0 * dq, 0 * e, payload)
            np.testing.assert_allclose(col, mass[:, k] + ARMATURE * e, **TOL)
        np.testing.assert_allclose(link_kinetic_energy(q, dq, payload),
                                   0.5 * dq @ (mass + np.diag(ARMATURE)) @ dq, **TOL)
        # Power balance: dq . (C dq) = 0.5 dq^T Mdot dq, with Mdot by central differences.
        h = 1e-6
        m_dot = (jacobian_model(q + h * dq, payload)[0]
                 - jacobian_model(q - h * dq, payload)[0]) / (2 * h)
        c_dq = newton_euler(q, dq, 0 * ddq, payload) - newton_euler(q, 0 * dq, 0 * ddq, payload)
        np.testing.assert_allclose(dq @ c_dq, 0.5 * dq @ m_dot @ dq, rtol=1e-6, atol=1e-6)


def test_rnea_matches_newton_euler(model_data, payload):
    """pin.rnea (armature*ddq included) equals the hand-written Newton-Euler torques."""
    model, data = model_data
    for q, dq, ddq in random_states(2):
        np.testing.assert_allclose(pin.rnea(model, data, q, dq, ddq),
                                   newton_euler(q, dq, ddq, payload), **TOL)


def test_crba_matches_jacobian_mass(model_data, payload):
    """pin.crba equals sum(m Jv^T Jv + Jw^T R I R^T Jw) + diag(armature)."""
    model, data = model_data
    for q, _, _ in random_states(3):
        np.testing.assert_allclose(pin_mass(model, data, q),
                                   jacobian_model(q, payload)[0] + np.diag(ARMATURE), **TOL)


def test_gravity_and_nonlinear_effects(model_data, payload):
    """Compare gravity and nonlinear effects with the hand-written model.

    computeGeneralizedGravity equals grad(PE) and nonLinearEffects equals NE at ddq = 0.
    """
    model, data = model_data
    for q, dq, ddq in random_states(4):
        np.testing.assert_allclose(pin.computeGeneralizedGravity(model, data, q),
                                   gravity_fd(q, payload), rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(pin.nonLinearEffects(model, data, q, dq),
                                   newton_euler(q, dq, 0 * ddq, payload), **TOL)


def test_aba_matches_forward_dynamics(model_data, payload):
    """pin.aba equals solve(M, tau - h) with the reference M and h."""
    model, data = model_data
    rng = np.random.default_rng(5)
    for q, dq, _ in random_states(6):
        tau = rng.uniform(-80.0, 80.0, 3)
        mass = jacobian_model(q, payload)[0] + np.diag(ARMATURE)
        bias = newton_euler(q, dq, np.zeros(3), payload)
        np.testing.assert_allclose(pin.aba(model, data, q, dq, tau),
                                   np.linalg.solve(mass, tau - bias), **TOL)


def test_wrist_centre_frame(model_data):
    """The 'wrist_centre' frame placement equals the reference frame-4 transform."""
    model, data = model_data
    if not model.existFrame('wrist_centre'):
        pytest.skip('model has no wrist_centre frame')
    fid = model.getFrameId('wrist_centre')
    for q, _, _ in random_states(7):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, forward_kinematics(q)[3], **TOL)


def test_gravity_at_zero_configuration(model_data, payload):
    """At q = 0: G = (0, -g (m2 x2 + m3 a2 + mp (a2 + a3)), -g mp a3); joint 1 carries none."""
    model, data = model_data
    q = np.zeros(3)
    # COM x-coordinates in the base at q = 0: link 2 at 0.068, link 3 at 0.4318 (its COM lies
    # on the joint-3 axis in x), payload at 0.4318 - 0.0203; joint 3 sits at x = 0.4318.
    expected = np.array([
        0.0,
        -G0 * (17.40 * 0.068 + 4.80 * 0.4318 + payload * (0.4318 - 0.0203)),
        G0 * payload * 0.0203,
    ])
    g_pin = pin.computeGeneralizedGravity(model, data, q)
    np.testing.assert_allclose(gravity_fd(q, payload), expected, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(g_pin, expected, rtol=1e-9, atol=1e-9)
    assert abs(g_pin[0]) < 1e-12


def test_free_motion_conserves_energy(model_data, payload):
    """RK4 on pin.aba (tau = 0, dt = 1e-4, 0.5 s) keeps KE + PE constant to 1e-6 relative."""
    model, data = model_data
    q, dq, _ = next(random_states(8, count=1, vel=1.5))
    x, dt, zero = np.concatenate([q, dq]), 1e-4, np.zeros(3)

    def rhs(state):
        return np.concatenate([state[3:], pin.aba(model, data, state[:3], state[3:], zero)])

    def energy(state):
        return (link_kinetic_energy(state[:3], state[3:], payload)
                + potential(state[:3], payload))

    e0 = energy(x)
    scale = link_kinetic_energy(q, dq, payload) + abs(potential(q, payload))
    for _ in range(5000):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * dt * k1)
        k3 = rhs(x + 0.5 * dt * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(energy(x) - e0) <= 1e-6 * scale, (energy(x), e0, scale)
