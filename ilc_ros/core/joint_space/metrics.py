"""Per-trial figures of the joint-space controller, as plotted by Kuc, Nam and Lee (Figs. 4, 6)."""

import numpy as np

METRIC_NAMES = ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2', 'peak_torque', 'saturated_samples')


def trial_metrics(e, de, H, Te, T, torque_limits):
    """Figures of one trial, each an ndarray of shape (n_joints,).

    Parameters
    ----------
    e, de : ndarray, shape (n_samples, n)
        Position (rad) and velocity (rad/s) errors at samples k = 0..N.
    H, Te, T : ndarray, shape (n_samples, n)
        Feedforward, feedback and commanded torque (N m) at k = 0..N.
    torque_limits : array_like, shape (n,)
        Actuator limits (N m).

    Returns
    -------
    dict
        ``rms_e`` (rad) and ``rms_de`` (rad/s) over samples 0..N; ``sum_H2`` and ``sum_Te2``
        (N^2 m^2), sums over samples 0..N of H^2 and T_e^2 (Fig. 4); ``peak_torque`` (N m), the
        largest |T| commanded over the applied samples 0..N-1; ``saturated_samples``, how many
        of those exceeded the limit.
    """
    applied = np.abs(T[:-1])
    return {
        'rms_e': np.sqrt(np.mean(e ** 2, axis=0)),
        'rms_de': np.sqrt(np.mean(de ** 2, axis=0)),
        'sum_H2': np.sum(H ** 2, axis=0),
        'sum_Te2': np.sum(Te ** 2, axis=0),
        'peak_torque': applied.max(axis=0),
        'saturated_samples': np.sum(applied > np.asarray(torque_limits), axis=0).astype(float),
    }


def record_metrics(record, torque_limits):
    """:func:`trial_metrics` of a :class:`~ilc_ros.core.joint_space.controller.TrialRecord`."""
    return trial_metrics(record.e, record.de, record.H, record.Te, record.T, torque_limits)
