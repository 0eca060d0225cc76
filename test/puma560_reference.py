"""An independent PUMA 560 (joints 1-3) model in numpy: Craig-style Newton-Euler and Lagrange.

Written from the physical description (modified DH table, link inertias, armature, point payload
at the wrist centre), sharing no code with ilc_ros, to check the Pinocchio model against.
"""

import numpy as np

G0 = 9.81      # m/s^2, along -z0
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
