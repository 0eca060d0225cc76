"""Per-trial figures of the space manipulator experiment (SI units, angles in rad).

The plant side (:class:`TrialLog`) is the same for every controller: arm joint errors, the base
attitude error as the rotation angle ``|log(R_d^T R)|`` (coordinate-free; the reference attitude
is the identity), wheel speeds, applied torques, saturation, momentum drift. The adaptive law
adds its parameter figures (:func:`adaptive_metrics`).
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class TrialLog:
    """What the plant did in one trial (rows: samples 0..N, or 0..N-1 for applied torques).

    Attributes
    ----------
    arm_q : ndarray, shape (N + 1, n)
        Arm joint positions (rad).
    quaternion : ndarray, shape (N + 1, 4)
        Base attitude (x, y, z, w).
    wheel_rate : ndarray, shape (N + 1, 3)
        Wheel rates relative to the base (rad/s).
    applied : ndarray, shape (N, n + 3)
        Torques applied after the limits (N m).
    saturated : ndarray of bool, shape (N, n + 3)
    speed_limited : ndarray of bool, shape (N, 3)
    momentum_start, momentum_end : ndarray, shape (6,)
        Centroidal momentum (linear N s, angular N m s) at the start and the end.
    """

    arm_q: np.ndarray
    quaternion: np.ndarray
    wheel_rate: np.ndarray
    applied: np.ndarray
    saturated: np.ndarray
    speed_limited: np.ndarray
    momentum_start: np.ndarray
    momentum_end: np.ndarray


def attitude_angles(quaternion):
    """Rotation angle of each base attitude from the identity (rad), shape (N + 1,)."""
    q = np.asarray(quaternion, dtype=float)
    w = np.clip(np.abs(q[:, 3]) / np.linalg.norm(q, axis=1), 0.0, 1.0)
    return 2.0 * np.arccos(w)


def plant_metrics(log, reference, torque_limits):
    """Figures of one trial from the plant's log.

    Parameters
    ----------
    log : TrialLog
        The plant's record of the trial.
    reference : Reference
        Desired ``y`` (attitude channels first, then the arm).
    torque_limits : ndarray, shape (n + 3,)
        Torque limits (N m), arm then wheels.

    Returns
    -------
    dict
        ``rms_arm_error`` (rad, per joint), ``rms_arm_error_total`` (rad, over joints and
        samples), ``max_arm_error`` (rad), ``rms_attitude_error``, ``max_attitude_error``
        (rad, rotation angle), ``peak_wheel_speed`` (rad/s, per wheel), ``peak_arm_torque``,
        ``peak_wheel_torque`` (N m, applied), ``saturated_samples`` (samples with any torque
        clipped), ``speed_limited_samples``, ``linear_momentum_drift`` (N s),
        ``angular_momentum_drift`` (N m s).
    """
    n = log.arm_q.shape[1]
    err = log.arm_q - reference.q[:, 3:]
    angle = attitude_angles(log.quaternion)
    drift = log.momentum_end - log.momentum_start
    return {
        'rms_arm_error': np.sqrt(np.mean(err ** 2, axis=0)),
        'rms_arm_error_total': float(np.sqrt(np.mean(err ** 2))),
        'max_arm_error': float(np.abs(err).max()),
        'rms_attitude_error': float(np.sqrt(np.mean(angle ** 2))),
        'max_attitude_error': float(angle.max()),
        'peak_wheel_speed': np.abs(log.wheel_rate).max(axis=0),
        'peak_arm_torque': np.abs(log.applied[:, :n]).max(axis=0),
        'peak_wheel_torque': np.abs(log.applied[:, n:]).max(axis=0),
        'saturated_samples': int(np.any(log.saturated, axis=1).sum()),
        'speed_limited_samples': int(np.any(log.speed_limited, axis=1).sum()),
        'linear_momentum_drift': float(np.linalg.norm(drift[:3])),
        'angular_momentum_drift': float(np.linalg.norm(drift[3:])),
    }


def model_torque_error(model, reference, theta_hat, theta_true, stride=10, base_velocity=None,
                       base_acceleration=None):
    """``||Y_d (theta_hat - theta)|| / ||Y_d theta||`` along the desired trajectory.

    ``Y_d = Y(y_d, dy_d, dy_d, ddy_d)`` on the controlled rows, every ``stride``-th sample, norms
    over all those samples and channels. For ``'measured_base'`` the base velocity and
    acceleration (world, per sample) of a trial must be given: the base is not prescribed.
    """
    idx = np.arange(0, reference.n_samples, max(1, int(stride)))
    tilde = np.asarray(theta_hat, dtype=float) - theta_true
    num = den = 0.0
    zero_h = np.zeros(3)
    measured = model.formulation == 'measured_base'
    for k in idx:
        x, dx, ddx = reference.q[k], reference.dq[k], reference.ddq[k]
        if measured:
            x = np.concatenate((np.zeros(3), x))
            dx = np.concatenate((base_velocity[k], dx))
            ddx = np.concatenate((base_acceleration[k], ddx))
        rows = model.controlled
        err = model.torque(x, dx, dx, ddx, zero_h, tilde)[rows]
        true = model.torque(x, dx, dx, ddx, zero_h, theta_true)[rows]
        num += float(err @ err)
        den += float(true @ true)
    return float(np.sqrt(num / den)) if den > 0 else float('nan')


def adaptive_metrics(record, theta_true=None, estimate_limit=None, theta_nominal=None,
                     group_scale=None):
    """Parameter and Lyapunov figures of an adaptive trial.

    Returns
    -------
    dict
        ``rms_s`` (rad/s), ``theta_change`` (||theta_end - theta_start||),
        ``theta_max_abs``; with ``theta_true``: ``theta_error`` (||theta_end - theta|| /
        ||theta||); with the bound data: ``theta_excess`` (largest distance from nominal in group
        scales) and ``bounded`` (excess <= limit); with V: ``V_start``, ``V_end``, ``V_max`` (J),
        ``V_max_rise`` (largest one-sample increase, J) and ``V_rise_ratio`` (that over V_max).
    """
    out = {
        'rms_s': float(np.sqrt(np.mean(record.s ** 2))),
        'theta_change': float(np.linalg.norm(record.theta_end - record.theta_start)),
        'theta_max_abs': float(np.abs(record.theta_end).max()),
    }
    if theta_true is not None:
        out['theta_error'] = float(np.linalg.norm(record.theta_end - theta_true)
                                   / np.linalg.norm(theta_true))
    if theta_nominal is not None and group_scale is not None:
        excess = float((np.abs(record.theta_end - theta_nominal) / group_scale).max())
        out['theta_excess'] = excess
        if estimate_limit is not None:
            out['bounded'] = bool(np.isfinite(excess) and excess <= estimate_limit)
    if record.V is not None:
        V = record.V
        rise = np.diff(V)
        out.update(V_start=float(V[0]), V_end=float(V[-1]), V_max=float(V.max()),
                   V_max_rise=float(max(rise.max(initial=0.0), 0.0)))
        out['V_rise_ratio'] = out['V_max_rise'] / out['V_max'] if out['V_max'] > 0 else 0.0
    return out
