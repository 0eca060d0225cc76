"""Signal operations shared by the learning laws: the zero-phase Q-filter and the row shift.

:class:`ZeroPhaseLowpass` is the one zero-phase low-pass of the package (``scipy.signal``
``sosfiltfilt``): the Butterworth Q of the PD-type law (:mod:`.q_filter`) and, as
``kind='exponential'``, the first-order smoother of jiang2002's ``q_cutoff`` remedy.
:func:`shift_rows` is the one-sided time shift of the learning updates
(``e(min(k + shift, N))``).
"""

import numpy as np

from ilc_ros.core.errors import IlcConfigError


class ZeroPhaseLowpass:
    """A low-pass applied forward and backward along axis 0 (zero phase).

    Parameters
    ----------
    cutoff : float
        Cut-off of the one-way filter (Hz), below the Nyquist frequency 1/(2 dt): its -3 dB
        frequency for the Butterworth filter (the forward-backward filter has -6 dB there).
    dt : float
        Sample period (s).
    order : int
        Butterworth order of the one-way filter (1..8); the zero-phase filter has twice it.
    padtype : str or None
        Edge handling of ``sosfiltfilt``: ``'even'`` (default: the signal mirrored about its
        ends), ``'odd'`` (scipy's default: mirrored and negated about the end value),
        ``'constant'``, or None (no padding: each pass starts in the steady state of its
        first sample). It decides the lifted filter's norm at the trial's edges (see
        :meth:`matrix`).
    kind : str
        ``'butterworth'`` (default), or ``'exponential'``: the first-order recursive smoother
        ``y(k) = y(k-1) + alpha (x(k) - y(k-1))``, ``alpha = 1 - exp(-2 pi cutoff dt)`` (its
        pole ``exp(-2 pi cutoff dt)``, so its -3 dB point lies near, not at, ``cutoff``);
        it needs ``order`` 1.
    """

    def __init__(self, cutoff, dt, order=2, padtype='even', kind='butterworth'):
        from scipy.signal import butter

        nyquist = 0.5 / dt
        if not 0.0 < cutoff < nyquist:
            raise IlcConfigError(f'Q-filter cutoff must lie in (0, {nyquist:g}) Hz (the Nyquist '
                                 f'frequency of dt = {dt} s); got {cutoff}')
        if int(order) != order or not 1 <= order <= 8:
            raise IlcConfigError(f'Q-filter order must be an integer in 1..8; got {order}')
        if padtype not in ('even', 'odd', 'constant', None):
            raise IlcConfigError(f"Q-filter padtype must be 'even', 'odd', 'constant' or None; "
                                 f'got {padtype!r}')
        if kind not in ('butterworth', 'exponential'):
            raise IlcConfigError(f"Q-filter kind must be 'butterworth' or 'exponential'; got "
                                 f'{kind!r}')
        if kind == 'exponential' and order != 1:
            raise IlcConfigError(f'the exponential Q-filter is of order 1; got order {order}')
        self.cutoff, self.dt, self.order = float(cutoff), float(dt), int(order)
        self.padtype, self.kind = padtype, kind
        if kind == 'exponential':
            alpha = 1.0 - np.exp(-2.0 * np.pi * self.cutoff * self.dt)
            self.sos = np.array([[alpha, 0.0, 0.0, 1.0, alpha - 1.0, 0.0]])
        else:
            self.sos = butter(self.order, self.cutoff, btype='low', fs=1.0 / self.dt,
                              output='sos')

    def __call__(self, x):
        """Filter ``x`` (shape (n_samples, ...)) along axis 0; returns a new array."""
        from scipy.signal import sosfiltfilt

        x = np.asarray(x, dtype=float)
        return sosfiltfilt(self.sos, x, axis=0, padtype=self.padtype)

    def gain(self, w):
        """Return ``|Q(e^{jw})| = |B(e^{jw})|^2`` at normalised frequencies ``w`` (rad/sample)."""
        from scipy.signal import sosfreqz

        _, h = sosfreqz(self.sos, worN=np.asarray(w, dtype=float))
        return np.abs(h) ** 2

    def matrix(self, n_samples):
        """Return the lifted matrix of the filter (n_samples, n_samples), edges included.

        Its 2-norm exceeds 1 a little at the edges whatever the padding (for 1200 samples, a
        2nd-order 10 Hz filter at 200 Hz: 1.0065 with 'even', 1.52 with 'odd'), where the
        frequency response never does.
        """
        return self(np.eye(n_samples))


def shift_rows(a, shift):
    """Rows ``a[min(k + shift, N)]`` for k = 0..N: ``a`` moved up by ``shift`` samples.

    Parameters
    ----------
    a : numpy.ndarray, shape (N + 1, ...)
        Samples along axis 0.
    shift : int
        Samples of lead (>= 0); past the end the last row is repeated.

    Returns
    -------
    numpy.ndarray, shape of ``a``
        ``a`` itself when ``shift`` is 0, else a new array.
    """
    if shift == 0:
        return a
    return np.concatenate((a[shift:], np.repeat(a[-1:], min(shift, len(a)), axis=0)))[:len(a)]
