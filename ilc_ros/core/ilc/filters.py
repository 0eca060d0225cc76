"""Filters shared by the learning laws (Q-filters of ILC)."""

import numpy as np


def zero_phase_lowpass(x, cutoff, dt):
    """First-order low-pass run forward then backward along axis 0 (no phase lag)."""
    alpha = 1.0 - np.exp(-2.0 * np.pi * cutoff * dt)
    y = np.array(x, dtype=float)
    for rng in (range(1, len(y)), range(len(y) - 2, -1, -1)):
        step = 1 if rng.step == 1 else -1
        for k in rng:
            y[k] = y[k - step] + alpha * (y[k] - y[k - step])
    return y
