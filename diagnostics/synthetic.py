"""Known modal systems for testing the identification without the gearbox model.

A proportionally damped system written in modal form, one input force
distribution ``b`` and displacement outputs:

    q̈_r + 2γ_r q̇_r + ω_r² q_r = (φ_rᵀ b) u(t),    y = Σ_r φ_r q_r

Each mode is discretised exactly for a zero-order-hold input
(scipy.signal.cont2discrete) and run with scipy.signal.lfilter.
"""
import numpy as np
from scipy.signal import cont2discrete, lfilter


def modal_response(u, sample_rate_hz, freqs_hz, gammas_per_s, shapes, participation):
    """Responses (n, n_out) of modes f_r (Hz), decay γ_r (1/s), shapes (n_out, n_modes) to u."""
    dt = 1.0 / sample_rate_hz
    y = np.zeros((len(u), shapes.shape[0]))
    for r, (f, g) in enumerate(zip(freqs_hz, gammas_per_s)):
        w = 2 * np.pi * f
        num, den, _ = cont2discrete(([1.0], [1.0, 2 * g, w * w]), dt, method='zoh')
        q = lfilter(np.ravel(num), den, participation[r] * u)
        y += np.outer(q, shapes[:, r])
    return y


def random_modal_system(freqs_hz, gamma_per_s=10.0, n_out=5, seed=0):
    """Shapes (n_out, n_modes) with fixed random entries and unit participation."""
    rng = np.random.default_rng(seed)
    shapes = rng.normal(size=(n_out, len(freqs_hz)))
    return np.full(len(freqs_hz), gamma_per_s), shapes, np.ones(len(freqs_hz))


def simulate(freqs_hz, duration_s, sample_rate_hz=5000.0, gamma_per_s=10.0, n_out=5,
             noise_rel=0.0, seed=0, shapes=None):
    """Input (white, unit variance) and noisy responses: returns (u (n,), y (n, n_out), shapes).

    ``noise_rel`` adds white sensor noise with RMS = noise_rel × each channel's RMS.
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
