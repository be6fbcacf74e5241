"""Time integrators for the gearbox in flexible modal coordinates (no ROS import).

State z = (y, ẏ), y the coordinates of the N+1 flexible modes of the healthy
model (Θ_flex = Φ_e y). The rigid-body mode is left out exactly: every mesh
vector g is orthogonal to it (gᵀφ_0 = 0), so neither K (any mesh factors,
also time-varying), nor C, nor the backlash force Ψ of eq 21 couples to it.
Linear part  ż = A z + B q(t),  q = Φ_eᵀF the modal force,  A = [[0, I], [−K_m, −C_m]].

- :class:`LinearFOH`: exact discretisation of the linear model for an input
  that is piecewise linear between samples (first-order hold), evaluated per
  pole of A with ``scipy.signal.lfilter`` (one first-order complex recursion
  per pole, vectorised over the block).
- :func:`etd_run`: exponential integrator for the backlash model (eq 21, 24)
  and time-varying mesh stiffness (tooth crack): the linear part is again
  propagated exactly (same FOH matrices), the rest of the mesh force is a
  perturbation, treated with a predictor-corrector (trapezoidal FOH) per
  substep. With no backlash and constant stiffness the perturbation is exactly
  zero and the step equals the linear FOH step.
"""
import numpy as np
import scipy.linalg
import scipy.signal

try:  # compiled loop for the nonlinear integrator; pure Python (slow) without numba
    from numba import njit
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def state_matrices(Km, Cm):
    """Continuous A (2n×2n) and B (2n×n) of ż = A z + B q for modal K_m, C_m."""
    n = Km.shape[0]
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Km
    A[n:, n:] = -Cm
    B = np.zeros((2 * n, n))
    B[n:, :] = np.eye(n)
    return A, B


def foh_matrices(A, B, h):
    """Exact FOH discretisation over a step h (s): z₁ = E z₀ + P0 q₀ + P1 q₁.

    Van Loan's block exponential: expm([[A h, B h, 0], [0, 0, I], [0, 0, 0]])
    = [[E, Γ0, Γ1], ...] with Γ0 = ∫₀ʰ e^{Aτ} dτ B and Γ1 = ∫₀ʰ e^{Aτ}(1 − τ/h) dτ B;
    then P1 = Γ1 (weight of the end value) and P0 = Γ0 − Γ1.
    """
    ns, ni = B.shape
    X = np.zeros((ns + 2 * ni, ns + 2 * ni))
    X[:ns, :ns] = A * h
    X[:ns, ns:ns + ni] = B * h
    X[ns:ns + ni, ns + ni:] = np.eye(ni)
    F = scipy.linalg.expm(X)
    E = F[:ns, :ns]
    g0 = F[:ns, ns:ns + ni]
    g1 = F[:ns, ns + ni:]
    return E, g0 - g1, g1


class LinearFOH:
    """Exact sampled response of ż = A z + B (b_u u(t) + q_c) with u piecewise linear (FOH).

    ``b_u`` (n,) is the modal force per unit input u (the sun torque), ``q_c`` (n,)
    a constant modal force (the load torque). A is diagonalised, A = V Λ V⁻¹;
    each pole λ gives the recursion v[k+1] = e^{λh} v[k] + β(γ0−γ1) u[k] + βγ1 u[k+1]
    with γ0 = (e^{λh}−1)/λ, γ1 = (e^{λh}−1−λh)/(λ²h) (the scalar case of
    :func:`foh_matrices`), run as one ``lfilter`` over the block.
    """

    def __init__(self, A, B, b_u, h):
        lam, V = np.linalg.eig(A)
        if np.linalg.cond(V) > 1e10:
            raise ValueError('state matrix is (nearly) defective; cannot diagonalise it')
        Vinv = np.linalg.inv(V)
        self.V, self.Vinv, self.lam, self.h, self.B = V, Vinv, lam, h, B
        beta = Vinv @ (B @ b_u)
        a = np.exp(lam * h)
        g0 = np.expm1(lam * h) / lam
        g1 = (np.expm1(lam * h) - lam * h) / (lam ** 2 * h)
        self.a = a
        self.b_now = beta * g1           # weight of u[k+1]
        self.b_prev = beta * (g0 - g1)   # weight of u[k]

    def run(self, z0, u_prev, u, q_c):
        """Propagate from z0 (at the sample of input u_prev) through inputs u (L,).

        q_c (n,) is the constant modal force. Returns states Z (L, 2n) at the L
        samples after z0; the last row is the new state.
        """
        # constant force: shift to its equilibrium, w = v + w_eq
        w_eq = -(self.Vinv @ (self.B @ q_c)) / self.lam
        v0 = self.Vinv @ z0 - w_eq
        out = np.empty((len(self.lam), u.size), dtype=complex)
        for i in range(len(self.lam)):
            zi = [self.a[i] * v0[i] + self.b_prev[i] * u_prev]
            out[i], _ = scipy.signal.lfilter([self.b_now[i], self.b_prev[i]], [1.0, -self.a[i]], u, zi=zi)
        out += w_eq[:, None]
        return (self.V @ out).real.T


@njit(cache=True)
def _perturbation(y, W, k_nom, kf, b, sigma, out):
    """Modal force of eq 21 beyond the linear part: −W [k·kf·f(δ, b) − k·δ], δ = Wᵀ y."""
    n, m = W.shape
    for i in range(n):
        out[i] = 0.0
    for j in range(m):
        d = 0.0
        for i in range(n):
            d += W[i, j] * y[i]
        bj = b[j]
        if bj > 0.0:
            sm = sigma[j] * (d - bj)
            sp = sigma[j] * (d + bj)
            # tanh(±20) is ±1 to double precision: skip it where eq 24 is in a limit
            tm = 1.0 if sm > 20.0 else (-1.0 if sm < -20.0 else np.tanh(sm))
            tp = 1.0 if sp > 20.0 else (-1.0 if sp < -20.0 else np.tanh(sp))
            f = d + 0.5 * (tm - tp) * d - 0.5 * bj * (tm + tp)   # eq 24
        else:
            f = d
        r = k_nom[j] * (kf[j] * f - d)
        for i in range(n):
            out[i] -= W[i, j] * r


@njit(cache=True)
def etd_run(z, E, P0, P1, W, k_nom, q, kf, b, sigma, n_sub, out_z):
    """Exponential predictor-corrector steps; modifies ``z`` in place.

    z : (2n,) state at the first substep point.
    E, P0, P1 : FOH matrices of the substep (see :func:`foh_matrices`).
    W : (n, 2N) modal mesh vectors Φ_eᵀG; k_nom : (2N,) stiffness in A.
    q : (S+1, n) modal input force at the S+1 substep points (S = n_sub·L).
    kf : (S+1, 2N) mesh stiffness factors relative to k_nom at those points.
    b : (2N,) backlash (mm, 0 = none); sigma : (2N,) tanh sharpness (1/mm).
    out_z : (L, 2n) receives the state after every n_sub substeps (the samples).
    """
    n = W.shape[0]
    ns = 2 * n
    S = q.shape[0] - 1
    p0 = np.empty(n)
    p1 = np.empty(n)
    f0 = np.empty(n)
    f1 = np.empty(n)
    zp = np.empty(ns)
    zn = np.empty(ns)
    _perturbation(z[:n], W, k_nom, kf[0], b, sigma, p0)
    for s in range(S):
        for i in range(n):
            f0[i] = q[s, i] + p0[i]
            f1[i] = q[s + 1, i] + p0[i]
        # predictor: perturbation held constant over the substep
        for r in range(ns):
            acc = 0.0
            for c in range(ns):
                acc += E[r, c] * z[c]
            base = acc
            for c in range(n):
                acc += P0[r, c] * f0[c] + P1[r, c] * f1[c]
            zp[r] = acc
            zn[r] = base
        _perturbation(zp[:n], W, k_nom, kf[s + 1], b, sigma, p1)
        # corrector: perturbation linear between its start and predicted end values
        for r in range(ns):
            acc = zn[r]
            for c in range(n):
                acc += P0[r, c] * f0[c] + P1[r, c] * (q[s + 1, c] + p1[c])
            z[r] = acc
        _perturbation(z[:n], W, k_nom, kf[s + 1], b, sigma, p0)
        if (s + 1) % n_sub == 0:
            k = (s + 1) // n_sub - 1
            for r in range(ns):
                out_z[k, r] = z[r]
