"""Reference solution of the gearbox equations with ``scipy.integrate.solve_ivp`` (no ROS).

A deliberately independent, slow path for validation (tests) and as the
baseline of benchmarks/bench_gearbox.py: eq 10 / eq 21 in *physical*
coordinates Θ (all N+2 bodies, rigid mode included) with M, C, K, the mesh
vectors and eq 24 from :mod:`gearbox_sim.model` / :mod:`gearbox_sim.faults`,
the same first-order-hold input, and the rigid rotation projected out
afterwards (mass-weighted projection on φ0).
"""
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from cm_base.arrays import FloatArray
from gearbox_sim.faults import backlash_function
from gearbox_sim.model import damping_matrix, mass_matrix, mesh_vectors, modal_analysis

if TYPE_CHECKING:   # the simulator imports nothing of this module; the hint only
    from gearbox_sim.simulator import GearboxSimulator


def reference_run(sim: 'GearboxSimulator', input_torque_nm: ArrayLike, method: str = 'DOP853',
                  rtol: float = 1e-10, atol: float = 1e-14) -> tuple[FloatArray, int]:
    """Integrate what ``sim.step(len(input_torque_nm), input_torque_nm)`` would.

    From the simulator's current state, with its current model (static mesh factors,
    crack schedule at its input speed, backlash) but none of its integrators.
    ``max_step`` is one sample so the piecewise-linear input is resolved. Does not
    advance ``sim``.

    Parameters
    ----------
    sim : GearboxSimulator
        The simulator whose next samples are integrated.
    input_torque_nm : array_like, shape (L,)
        The sun torque of the L samples (N·m).
    method, rtol, atol
        ``solve_ivp``'s method and tolerances.

    Returns
    -------
    theta : ndarray, shape (L, N+2)
        Body angles (rad) at the L samples starting at ``sim.sim_time_s``, rigid
        rotation removed.
    nfev : int
        Right-hand-side evaluations.
    """
    p = sim.params
    u_next = np.asarray(input_torque_nm, dtype=float)
    n = u_next.size
    M, C = mass_matrix(p), damping_matrix(p, sim.mesh_factors)
    G = mesh_vectors(p)[0].T   # columns = meshes
    k = p.mesh_stiffness * sim.mesh_factors
    Minv = np.linalg.inv(M)
    ts = sim.sim_time_s + np.arange(n + 1) / sim.sample_rate_hz
    u = np.concatenate([[sim.next_input_torque_nm], u_next])
    b = sim.backlash_mm
    sigma = sim.backlash_sigma_rel / b if b > 0 else 0.0
    T_L = sim.load_torque_nm
    crack = sim.crack

    def rhs(t: float, x: FloatArray) -> FloatArray:
        th, om = x[:p.n_dof], x[p.n_dof:]
        d = G.T @ th
        cycles = sim.mesh_cycles_at(t)
        kk = k * crack.mesh_factors(t, p, cycles)[0] if crack is not None else k
        if sim.mesh_stiffness_variation > 0:
            kk = kk * sim.mesh_variation_factors(cycles)[0]
        f = backlash_function(d, b, sigma) if sim.backlash_enabled else d
        F = np.zeros(p.n_dof)
        F[0], F[-1] = np.interp(t, ts, u), -T_L
        return np.concatenate([om, Minv @ (F - C @ om - G @ (kk * f))])

    th0, om0 = sim.next_state()
    r = solve_ivp(rhs, (ts[0], ts[-1]), np.concatenate([th0, om0]), method=method,
                  t_eval=ts[:-1], rtol=rtol, atol=atol, max_step=1 / sim.sample_rate_hz)
    if not r.success:
        raise RuntimeError(f'solve_ivp failed: {r.message}')
    th = r.y[:p.n_dof].T
    phi0 = modal_analysis(p).shapes[:, 0]
    return th - np.outer(th @ M @ phi0, phi0), r.nfev
