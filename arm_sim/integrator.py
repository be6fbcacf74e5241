"""Fixed-step RK4 of the arm's nonlinear equations (model eqs 1-6), compiled by numba (no ROS).

State x = (q, θ, q', θ'), 4n values (rad, rad/s). Within one output sample the
reference (q_r, q_r') and the feed-forward plus noise torque are held (zero-order
hold); the sample is split into ``substeps`` classical Runge-Kutta steps. The
arm's own integrator: the simulators share none (layer contract), and this one
needs the pose-dependent mass matrix, which a linear modal integrator has not.
"""
import math
from typing import Any

import numpy as np

from cm_base.arrays import FloatArray

try:  # compiled loops; pure Python (slow) without numba
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is missing
    def njit(*args: Any, **kwargs: Any) -> Any:  # type: ignore[no-redef]  # noqa: D103
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


@njit(cache=True)
def _chain(a: FloatArray, q: FloatArray, qd: FloatArray,
           m_abs: FloatArray, centripetal: FloatArray) -> None:
    """M_abs(φ) (eq 2) and N(φ) φ'² (eq 3) of joint angles q and rates qd, into the outputs."""
    n = q.size
    phi = np.cumsum(q)
    phid = np.cumsum(qd)
    for j in range(n):
        centripetal[j] = 0.0
        for k in range(n):
            m_abs[j, k] = a[j, k] * math.cos(phi[j] - phi[k])
            centripetal[j] += a[j, k] * math.sin(phi[j] - phi[k]) * phid[k] * phid[k]


@njit(cache=True)
def _solve_spd(m: FloatArray, rhs: FloatArray) -> FloatArray:
    """x of m x = rhs for a small symmetric positive-definite m (Gauss, no pivoting needed)."""
    n = rhs.size
    a = m.copy()
    x = rhs.copy()
    for c in range(n):
        for r in range(c + 1, n):
            f = a[r, c] / a[c, c]
            for k in range(c, n):
                a[r, k] -= f * a[c, k]
            x[r] -= f * x[c]
    for r in range(n - 1, -1, -1):
        s = x[r]
        for k in range(r + 1, n):
            s -= a[r, k] * x[k]
        x[r] = s / a[r, r]
    return x


@njit(cache=True)
def _deriv(x: FloatArray, a: FloatArray, k: FloatArray, d: FloatArray, b: FloatArray,
           kp: FloatArray, kd: FloatArray, qr: FloatArray, qrd: FloatArray,
           tau: FloatArray, out: FloatArray, m_abs: FloatArray,
           centripetal: FloatArray) -> None:
    """x' of eqs 3-6 into ``out``."""
    n = b.size
    q, th, qd, thd = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    spring = k * (th - q) + d * (thd - qd)                       # eq 4
    _chain(a, q, qd, m_abs, centripetal)
    rhs = np.empty(n)
    for j in range(n):          # generalised force on φ_j: S⁻ᵀ τ_s (eq 3)
        rhs[j] = spring[j] - (spring[j + 1] if j + 1 < n else 0.0) - centripetal[j]
    phidd = _solve_spd(m_abs, rhs)
    out[:2 * n] = x[2 * n:]
    out[2 * n] = phidd[0]
    for j in range(1, n):
        out[2 * n + j] = phidd[j] - phidd[j - 1]
    motor = kp * (qr - th) + kd * (qrd - thd) + tau              # eq 6
    out[3 * n:] = (motor - spring) / b                           # eq 5


@njit(cache=True)
def feed_forward(a: FloatArray, b: FloatArray, qr: FloatArray, qrd: FloatArray,
                 qrdd: FloatArray) -> FloatArray:
    """τ_ff of eq 6 for each reference sample (rows), N·m: (B + M(q_r)) q_r'' + Sᵀ N φ_r'²."""
    rows, n = qr.shape
    out = np.empty((rows, n))
    m_abs = np.empty((n, n))
    centripetal = np.empty(n)
    for i in range(rows):
        if not (np.any(qrd[i] != 0.0) or np.any(qrdd[i] != 0.0)):
            out[i] = 0.0        # at rest: nothing to feed forward
            continue
        _chain(a, qr[i], qrd[i], m_abs, centripetal)
        force = m_abs @ np.cumsum(qrdd[i]) + centripetal     # in φ: M_abs φ'' + N φ'²
        out[i] = np.cumsum(force[::-1])[::-1] + b * qrdd[i]   # Sᵀ: sum over the links beyond
    return out


@njit(cache=True)
def rk4_block(x: FloatArray, a: FloatArray, k: FloatArray, d: FloatArray, b: FloatArray,
              kp: FloatArray, kd: FloatArray, qr: FloatArray, qrd: FloatArray,
              tau: FloatArray, h: float, substeps: int) -> tuple[FloatArray, FloatArray,
                                                                  FloatArray]:
    """Advance ``x`` (in place) over len(qr) samples of ``substeps`` RK4 steps of h (s).

    Returns the link angle (rad), rate (rad/s) and motor torque (N·m) at the start of
    each sample, each of shape (samples, n).
    """
    rows, n = qr.shape
    q_out, qd_out, effort = np.empty((rows, n)), np.empty((rows, n)), np.empty((rows, n))
    k1, k2, k3, k4 = (np.empty(4 * n), np.empty(4 * n), np.empty(4 * n), np.empty(4 * n))
    m_abs = np.empty((n, n))
    centripetal = np.empty(n)
    for i in range(rows):
        q_out[i] = x[:n]
        qd_out[i] = x[2 * n:3 * n]
        effort[i] = kp * (qr[i] - x[n:2 * n]) + kd * (qrd[i] - x[3 * n:]) + tau[i]
        for _ in range(substeps):
            _deriv(x, a, k, d, b, kp, kd, qr[i], qrd[i], tau[i], k1, m_abs, centripetal)
            _deriv(x + 0.5 * h * k1, a, k, d, b, kp, kd, qr[i], qrd[i], tau[i], k2, m_abs,
                   centripetal)
            _deriv(x + 0.5 * h * k2, a, k, d, b, kp, kd, qr[i], qrd[i], tau[i], k3, m_abs,
                   centripetal)
            _deriv(x + h * k3, a, k, d, b, kp, kd, qr[i], qrd[i], tau[i], k4, m_abs,
                   centripetal)
            x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return q_out, qd_out, effort
