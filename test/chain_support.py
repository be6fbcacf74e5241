"""Spring-mass chains built with scipy for the diagnostics tests: systems independent of
the gearbox model, with known modes (scipy.linalg.eigh) and exact discretisation."""
import numpy as np
from scipy import linalg, signal


def chain(n_masses, k_top_n_m=1e4, mass_kg=1.0, zeta=0.02, stiffness_factor=1.0):
    """Fixed-free spring-mass chain: (M, K, C) with modal damping ``zeta``; the first
    spring is scaled by ``stiffness_factor`` (a weakened joint)."""
    k = np.full(n_masses, k_top_n_m)
    k[0] *= stiffness_factor
    K = np.zeros((n_masses, n_masses))
    for i in range(n_masses):
        K[i, i] += k[i]
        if i + 1 < n_masses:
            K[i, i] += k[i + 1]
            K[i, i + 1] = K[i + 1, i] = -k[i + 1]
    M = np.eye(n_masses) * mass_kg
    w2, phi = linalg.eigh(K, M)
    w = np.sqrt(w2)
    C = M @ phi @ np.diag(2 * zeta * w) @ phi.T @ M
    return M, K, C, w / (2 * np.pi)


def simulate_chain(M, K, C, fs, duration_s, seed, noise_rel=0.05, force_at=None):
    """Displacements (n, dof) of the chain under white forces (all masses, or the masses
    ``force_at``: one index or a list), exact zero-order-hold discretisation
    (scipy.signal.cont2discrete); returns (u, y)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B_all = np.vstack([np.zeros((n, n)), Minv])
    B = B_all if force_at is None else B_all[:, list(np.atleast_1d(force_at))]
    Cd = np.hstack([np.eye(n), np.zeros((n, n))])
    Ad, Bd, *_ = signal.cont2discrete((A, B, Cd, np.zeros((n, B.shape[1]))), 1 / fs)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(int(duration_s * fs), B.shape[1]))
    y = signal.dlsim((Ad, Bd, Cd, np.zeros((n, B.shape[1])), 1 / fs), u)[1]
    y = y + noise_rel * y.std(axis=0) * rng.normal(size=y.shape)
    return u, y


def discrete_frf(M, K, C, fs, freqs_hz, force_at):
    """Exact FRF (n_freq, dof, n_inputs) of the zero-order-hold chain simulate_chain runs:
    C_d (zI − A_d)⁻¹ B_d at z = exp(iωΔt) (no spectral estimate involved)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((n, n)), Minv])[:, list(np.atleast_1d(force_at))]
    Cd = np.hstack([np.eye(n), np.zeros((n, n))])
    Ad, Bd, *_ = signal.cont2discrete((A, B, Cd, np.zeros((n, B.shape[1]))), 1 / fs)
    z = np.exp(1j * 2 * np.pi * np.asarray(freqs_hz) / fs)
    eye = np.eye(2 * n)
    return np.array([Cd @ np.linalg.solve(zk * eye - Ad, Bd) for zk in z])


def shear_frame(storey_k_n_m, zeta=0.02):
    """(A, B, C) of a shear frame (unit floor masses, storey stiffnesses in N/m, modal
    damping ``zeta``) under white forces on every floor, floor displacements out; and its
    natural frequencies (Hz)."""
    k = np.asarray(storey_k_n_m, float)
    n = len(k)
    K = np.diag(k + np.append(k[1:], 0.0)) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    w2, phi = linalg.eigh(K)
    w = np.sqrt(w2)
    C = phi @ np.diag(2 * zeta * w) @ phi.T
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-K, -C]])
    B = np.vstack([np.zeros((n, n)), np.eye(n)])
    return (A, B, np.hstack([np.eye(n), np.zeros((n, n))])), w / (2 * np.pi)


def simulate_frame(fs, pieces, seed, noise_rel=0.03):
    """Displacements (n, floors) of a frame whose storeys change between ``pieces``
    [(duration s, storey stiffnesses)], the state carried over (exact zero-order hold)."""
    rng = np.random.default_rng(seed)
    x, out = None, []
    for duration_s, k in pieces:
        (A, B, C), _ = shear_frame(k)
        n = B.shape[1]
        sys_d = signal.cont2discrete((A, B, C, np.zeros((n, n))), 1 / fs)[:3]
        u = rng.normal(size=(int(duration_s * fs), n))
        _, y, xs = signal.dlsim((*sys_d, np.zeros((n, n)), 1 / fs), u, x0=x)
        x = xs[-1]
        out.append(y)
    y = np.vstack(out)
    return y + noise_rel * y.std(axis=0) * rng.normal(size=y.shape)
