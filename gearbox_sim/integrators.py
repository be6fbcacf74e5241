"""Time integrators for the gearbox in flexible modal coordinates (no ROS import).

State z = (y, ẏ), y the coordinates of the N+1 flexible modes of the healthy
model (Θ_flex = Φ_e y). The rigid-body mode is left out exactly: every mesh
vector g is orthogonal to it (gᵀφ_0 = 0), so neither K (any mesh factors,
also time-varying), nor C, nor the backlash force Ψ of eq 21 couples to it.
Linear part  ż = A z + B q(t),  q = Φ_eᵀF the modal force,  A = [[0, I], [−K_m, −C_m]].

- :class:`LinearFOH`: exact discretisation of the linear model for an input
  that is piecewise linear between samples (first-order hold), evaluated per
  pole of A (one first-order complex recursion per pole, in a compiled loop).
- :func:`etd_run`: exponential integrator for the backlash model (eq 21, 24)
  and time-varying mesh stiffness (tooth crack): the linear part is again
  propagated exactly (same FOH matrices), the rest of the mesh force is a
  perturbation, treated with a predictor-corrector (trapezoidal FOH) per
  substep. With no backlash and constant stiffness the perturbation is exactly
  zero and the step equals the linear FOH step.
"""
from typing import Any

import numpy as np
import scipy.linalg

from cm_base.arrays import ComplexArray, FloatArray

try:  # compiled loop for the nonlinear integrator; pure Python (slow) without numba
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is missing
    def njit(*args: Any, **kwargs: Any) -> Any:  # type: ignore[no-redef]  # noqa: D103
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def state_matrices(Km: FloatArray, Cm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Build the continuous A and B of ż = A z + B q for modal K_m, C_m.

    Parameters
    ----------
    Km, Cm : ndarray, shape (n, n)
        Modal stiffness (1/s²) and damping (1/s) matrices (unit modal mass).

    Returns
    -------
    A : ndarray, shape (2n, 2n)
    B : ndarray, shape (2n, n)
    """
    n = Km.shape[0]
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Km
    A[n:, n:] = -Cm
    B = np.zeros((2 * n, n))
    B[n:, :] = np.eye(n)
    return A, B


def foh_matrices(A: FloatArray, B: FloatArray,
                 h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Discretise exactly with a first-order hold over a step h: z₁ = E z₀ + P0 q₀ + P1 q₁.

    Van Loan's block exponential: expm([[A h, B h, 0], [0, 0, I], [0, 0, 0]])
    = [[E, Γ0, Γ1], ...] with Γ0 = ∫₀ʰ e^{Aτ} dτ B and Γ1 = ∫₀ʰ e^{Aτ}(1 − τ/h) dτ B;
    then P1 = Γ1 (weight of the end value) and P0 = Γ0 − Γ1.

    Parameters
    ----------
    A : ndarray, shape (ns, ns)
    B : ndarray, shape (ns, ni)
    h : float
        The step (s).

    Returns
    -------
    E : ndarray, shape (ns, ns)
    P0, P1 : ndarray, shape (ns, ni)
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
    a constant modal force (the load torque), ``C_out`` (p, 2n) maps the state to
    the outputs. A is diagonalised, A = V Λ V⁻¹; each pole λ gives the recursion
    v[k+1] = e^{λh} v[k] + β(γ0−γ1) u[k] + βγ1 u[k+1] with γ0 = (e^{λh}−1)/λ,
    γ1 = (e^{λh}−1−λh)/(λ²h) (the scalar case of :func:`foh_matrices`), run as
    a compiled loop over the block. A is real, so only one pole of each complex
    pair is propagated and its contribution doubled.
    """

    def __init__(self, A: FloatArray, B: FloatArray, b_u: FloatArray, h: float,
                 C_out: FloatArray) -> None:
        lam, V = np.linalg.eig(A)
        lam, V = lam.astype(complex), V.astype(complex)   # real when every mode is overdamped
        if np.linalg.cond(V) > 1e10:
            raise ValueError('state matrix is (nearly) defective; cannot diagonalise it')
        Vinv = np.linalg.inv(V)
        tol = 1e-9 * np.abs(lam).max()
        keep = lam.imag > tol
        real = np.abs(lam.imag) <= tol
        self.weight = np.where(keep, 2.0, 1.0)[keep | real]
        sel = keep | real
        self.lam, self.V, self.Vinv, self.h, self.B = lam[sel], V[:, sel], Vinv[sel], h, B
        self.C = (C_out @ self.V) * self.weight       # outputs per filtered pole
        self.Cr, self.Ci = np.ascontiguousarray(self.C.real), np.ascontiguousarray(self.C.imag)
        self.Vw = self.V * self.weight                 # state per filtered pole
        lam = self.lam
        beta = self.Vinv @ (B @ b_u)
        a = np.exp(lam * h)
        g0 = np.expm1(lam * h) / lam
        g1 = (np.expm1(lam * h) - lam * h) / (lam ** 2 * h)
        self.a = a
        self.b_now = beta * g1           # weight of u[k+1]
        self.b_prev = beta * (g0 - g1)   # weight of u[k]

    def run(self, z0: FloatArray, u_prev: float, u: FloatArray,
            q_c: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Propagate from z0 (the state at the sample of input u_prev) through inputs u.

        Parameters
        ----------
        z0 : ndarray, shape (2n,)
            The state at the sample of ``u_prev``.
        u_prev : float
            The input at that sample (N·m).
        u : ndarray, shape (L,)
            The inputs of the next L samples (N·m).
        q_c : ndarray, shape (n,)
            The constant modal force.

        Returns
        -------
        Y : ndarray, shape (L, p)
            The outputs at the L samples after z0.
        z_before_last, z_end : ndarray, shape (2n,)
            The states at the last two of them.
        """
        # constant force: shift to its equilibrium, w = v + w_eq
        w_eq = -(self.Vinv @ (self.B @ q_c)) / self.lam
        v = self.Vinv @ z0 - w_eq
        v_prev = v.copy()
        Y = np.empty((u.size, self.C.shape[0]))
        _diagonal_run(v, v_prev, self.a, self.b_prev, self.b_now, self.Cr, self.Ci,
                      float(u_prev), np.ascontiguousarray(u, dtype=float), Y)
        Y += (self.C @ w_eq).real
        return Y, (self.Vw @ (v_prev + w_eq)).real, (self.Vw @ (v + w_eq)).real


@njit(cache=True)
def _diagonal_run(v: ComplexArray, v_prev: ComplexArray, a: ComplexArray,
                  b_prev: ComplexArray, b_now: ComplexArray, Cr: FloatArray, Ci: FloatArray,
                  u_prev: float, u: FloatArray, Y: FloatArray) -> None:
    """Run v[k+1] = a v[k] + b_prev u[k] + b_now u[k+1] per pole; Y[k] = Re(C v[k+1]).

    A compiled loop in real arithmetic (faster than one ``lfilter`` call per pole).
    v ends as the last state, v_prev the one before.
    """
    P = v.shape[0]
    p = Cr.shape[0]
    vr = np.empty(P)
    vi = np.empty(P)
    for i in range(P):
        vr[i] = v[i].real
        vi[i] = v[i].imag
    up = u_prev
    for k in range(u.shape[0]):
        if k == u.shape[0] - 1:
            for i in range(P):
                v_prev[i] = vr[i] + 1j * vi[i]
        uk = u[k]
        for i in range(P):
            re = a[i].real * vr[i] - a[i].imag * vi[i] + b_prev[i].real * up + b_now[i].real * uk
            im = a[i].real * vi[i] + a[i].imag * vr[i] + b_prev[i].imag * up + b_now[i].imag * uk
            vr[i] = re
            vi[i] = im
        for d in range(p):
            acc = 0.0
            for i in range(P):
                acc += Cr[d, i] * vr[i] - Ci[d, i] * vi[i]
            Y[k, d] = acc
        up = uk
    for i in range(P):
        v[i] = vr[i] + 1j * vi[i]


@njit(cache=True, fastmath=True)
def _perturbation(z: FloatArray, W: FloatArray, k_nom: FloatArray, kf: FloatArray,
                  b: FloatArray, sigma: FloatArray, out: FloatArray) -> None:
    """Write the modal force of eq 21 beyond the linear part into ``out``.

    −W [k·kf·f(δ, b) − k·δ], δ = Wᵀ y (y = z[:n]).
    """
    n, m = W.shape
    for i in range(n):
        out[i] = 0.0
    for j in range(m):
        d = 0.0
        for i in range(n):
            d += W[i, j] * z[i]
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


@njit(cache=True, fastmath=True)
def etd_run(z: FloatArray, ET: FloatArray, P0T: FloatArray, P1T: FloatArray, g0: FloatArray,
            g1: FloatArray, gc: FloatArray, W: FloatArray, k_nom: FloatArray, u: FloatArray,
            kf: FloatArray, b: FloatArray, sigma: FloatArray, n_sub: int,
            out_z: FloatArray) -> None:
    """Take exponential predictor-corrector steps (PEC); modifies ``z`` in place.

    z : (2n,) state at the first substep point.
    ET, P0T, P1T : transposes of the FOH matrices E, P0, P1 of the substep
        (:func:`foh_matrices`); transposed so the products run as column updates.
    g0, g1, gc : (2n,) FOH terms of the input: the modal input force is q = b_u·u + q_c,
        so P0 q_s + P1 q_{s+1} = g0 u_s + g1 u_{s+1} + gc (g0 = P0 b_u, g1 = P1 b_u,
        gc = (P0 + P1) q_c).
    W : (n, 2N) modal mesh vectors, column m = Φ_eᵀ g_m; k_nom : (2N,) stiffness in A.
    u : (S+1,) sun torque at the substep points (S = n_sub·L substeps).
    kf : (S+1, 2N) mesh stiffness factors relative to k_nom at those points.
    b : (2N,) backlash (mm, 0 = none); sigma : (2N,) tanh sharpness (1/mm).
    out_z : (L, 2n) receives the state after every n_sub substeps (the samples).

    Step, with p_s the perturbation carried over from the previous substep:
        zₗ = E z + g0 u_s + g1 u_{s+1} + gc + P0 p_s     (exact for the linear part)
        z⁻ = zₗ + P1 p_s                                  (perturbation held: predictor)
        p_{s+1} = p(z⁻)
        z⁺ = zₗ + P1 p_{s+1}                              (perturbation linear: corrector)
    One evaluation per substep (PEC), not a second one at z⁺: faster, for a slightly
    larger error in a rattling case.
    """
    n = W.shape[0]
    ns = 2 * n
    S = u.shape[0] - 1
    p0 = np.empty(n)
    p1 = np.empty(n)
    zn = np.empty(ns)
    zp = np.empty(ns)
    _perturbation(z, W, k_nom, kf[0], b, sigma, p0)
    for s in range(S):
        us = u[s]
        us1 = u[s + 1]
        for r in range(ns):
            zn[r] = g0[r] * us + g1[r] * us1 + gc[r]
        for c in range(ns):
            zc = z[c]
            for r in range(ns):
                zn[r] += ET[c, r] * zc
        for c in range(n):
            pc = p0[c]
            for r in range(ns):
                zn[r] += P0T[c, r] * pc
        for r in range(ns):
            zp[r] = zn[r]
        for c in range(n):
            pc = p0[c]
            for r in range(ns):
                zp[r] += P1T[c, r] * pc
        _perturbation(zp, W, k_nom, kf[s + 1], b, sigma, p1)
        for r in range(ns):
            z[r] = zn[r]
        for c in range(n):
            pc = p1[c]
            p0[c] = pc
            for r in range(ns):
                z[r] += P1T[c, r] * pc
        if (s + 1) % n_sub == 0:
            k = (s + 1) // n_sub - 1
            for r in range(ns):
                out_z[k, r] = z[r]


_WARM: list[bool] = []


def warm_up() -> None:
    """Compile (or load from numba's cache) both kernels once per process, on tiny inputs.

    Called by the simulator's constructor, so a node pays the compilation at start
    (much less from the cache) rather than in the middle of a stream when backlash is
    switched on.
    """
    if _WARM:
        return
    n, m = 1, 2
    z = np.zeros(2 * n)
    eye = np.eye(2 * n)
    zeros = np.zeros((n, 2 * n))
    v = np.zeros(1, dtype=complex)
    _diagonal_run(v, v.copy(), np.full(1, 0.5, dtype=complex), v, v, np.zeros((1, 1)),
                  np.zeros((1, 1)), 0.0,
                  np.zeros(2), np.empty((2, 1)))
    etd_run(z, eye, zeros, zeros, z, z, z, np.ones((n, m)), np.ones(m), np.zeros(3),
            np.ones((3, m)), np.array([0.1, 0.0]), np.ones(m), 1, np.empty((2, 2 * n)))
    _WARM.append(True)
