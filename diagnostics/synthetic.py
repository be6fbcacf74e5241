"""Known modal systems for testing the identification without the gearbox model.

A proportionally damped system written in modal form, one input force
distribution ``b`` and displacement outputs:

    q̈_r + 2γ_r q̇_r + ω_r² q_r = (φ_rᵀ b) u(t),    y = Σ_r φ_r q_r

Each mode is discretised exactly for a zero-order-hold input
(scipy.signal.cont2discrete) and run with scipy.signal.lfilter.
"""
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import cont2discrete, lfilter

from cm_base.arrays import FloatArray


def modal_response(u: FloatArray, sample_rate_hz: float, freqs_hz: Sequence[float],
                   gammas_per_s: Sequence[float] | FloatArray, shapes: FloatArray,
                   participation: FloatArray) -> FloatArray:
    """Compute the responses of the modes to the input ``u``.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Input force samples.
    sample_rate_hz : float
        fs (Hz).
    freqs_hz, gammas_per_s : sequence of float, n_modes each
        Natural frequencies f_r (Hz) and decay rates γ_r (1/s).
    shapes : ndarray, shape (n_out, n_modes)
        Mode shapes at the outputs.
    participation : ndarray, shape (n_modes,)
        φ_rᵀ b of each mode.

    Returns
    -------
    ndarray, shape (n, n_out)
    """
    dt = 1.0 / sample_rate_hz
    y = np.zeros((len(u), shapes.shape[0]))
    for r, (f, g) in enumerate(zip(freqs_hz, gammas_per_s)):
        w = 2 * np.pi * f
        num, den, _ = cont2discrete(([1.0], [1.0, 2 * g, w * w]), dt, method='zoh')
        q = lfilter(np.ravel(num), den, participation[r] * u)
        y += np.outer(q, shapes[:, r])
    return y


def random_modal_system(freqs_hz: Sequence[float], gamma_per_s: float = 10.0, n_out: int = 5,
                        seed: int = 0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Draw a system: (decays (n_modes,) 1/s, shapes (n_out, n_modes), participations).

    The shapes have fixed random entries, the participations are one.
    """
    rng = np.random.default_rng(seed)
    shapes = rng.normal(size=(n_out, len(freqs_hz)))
    return np.full(len(freqs_hz), gamma_per_s), shapes, np.ones(len(freqs_hz))


def simulate(freqs_hz: Sequence[float], duration_s: float, sample_rate_hz: float = 5000.0,
             gamma_per_s: float = 10.0, n_out: int = 5, noise_rel: float = 0.0, seed: int = 0,
             shapes: ArrayLike | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Simulate a white unit-variance input and the noisy responses of the modes.

    ``noise_rel`` adds white sensor noise with RMS = noise_rel × each channel's RMS.

    Returns
    -------
    u : ndarray, shape (n,)
    y : ndarray, shape (n, n_out)
    shapes : ndarray, shape (n_out, n_modes)
    """
    rng = np.random.default_rng(seed + 1)
    gam, shp, part = random_modal_system(freqs_hz, gamma_per_s, n_out, seed)
    if shapes is not None:
        shp = np.asarray(shapes, float)
    u = rng.normal(size=int(round(duration_s * sample_rate_hz)))
    y = modal_response(u, sample_rate_hz, freqs_hz, gam, shp, part)
    if noise_rel:
        y = y + rng.normal(size=y.shape) * noise_rel * y.std(axis=0)
    return u, y, shp


SENSOR_FAULTS = ('dropout', 'constant', 'gain x0.1', 'gain x10', 'clipping', 'spikes',
                 'hum', 'nan')


def inject_sensor_fault(t: FloatArray, y: ArrayLike, channel: int, kind: str,
                        span_s: Sequence[float], seed: int = 3) -> FloatArray:
    """Return a copy of samples ``y`` (n, channels) at times ``t`` (s) with a sensor fault.

    Fault ``kind`` (one of SENSOR_FAULTS) on column ``channel`` over ``span_s`` =
    (start, stop) s: 'dropout' (noise at 1e-4 of the channel's std), 'constant'
    (0.0123), 'gain xG', 'clipping' (at 50 % of the channel's peak |y| over the span:
    a range the signal exceeds while the fault lasts), 'spikes' (1 % of the samples,
    +-15 std), 'hum' (a 15.3 Hz line of the channel's std) or 'nan' (0.5 % of the
    samples NaN).
    """
    y = np.array(y, dtype=float)
    rng = np.random.default_rng(seed)
    sel = (t >= span_s[0]) & (t < span_s[1])
    x, sd = y[sel, channel], y[:, channel].std()
    if kind == 'dropout':          # the output falls to its electronics' noise
        x[:] = 1e-4 * sd * rng.normal(size=len(x))
    elif kind == 'constant':
        x[:] = 0.0123
    elif kind.startswith('gain x'):
        x *= float(kind[len('gain x'):])
    elif kind == 'clipping':
        lim = 0.5 * np.max(np.abs(x))
        np.clip(x, -lim, lim, out=x)
    elif kind == 'spikes':
        k = rng.random(len(x)) < 0.01
        x[k] += 15.0 * sd * rng.choice([-1.0, 1.0], k.sum())
    elif kind == 'hum':
        x += np.sqrt(2.0) * sd * np.sin(2 * np.pi * 15.3 * t[sel])
    elif kind == 'nan':
        x[rng.random(len(x)) < 0.005] = np.nan
    else:
        raise ValueError(f'unknown sensor fault {kind!r} (one of {", ".join(SENSOR_FAULTS)})')
    y[sel, channel] = x
    return y
