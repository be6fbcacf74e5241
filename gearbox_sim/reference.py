"""Reference solution of the gearbox equations with ``scipy.integrate.solve_ivp`` (no ROS import).

A deliberately independent, slow path for validation (tests) and as the
baseline of benchmarks/bench_gearbox.py: eq 10 / eq 21 in *physical*
coordinates Θ (all N+2 bodies, rigid mode included) with M, C, K, the mesh
vectors and eq 24 from :mod:`gearbox_sim.model` / :mod:`gearbox_sim.faults`,
the same first-order-hold input, and the rigid rotation projected out
afterwards (mass-weighted projection on φ0).
"""
import numpy as np
from scipy.integrate import solve_ivp

from gearbox_sim.faults import backlash_function
from gearbox_sim.model import damping_matrix, mass_matrix, mesh_vectors, modal_analysis


def reference_run(sim, input_torque_nm, method='DOP853', rtol=1e-10, atol=1e-14):
    """Integrate what ``sim.step(len(input_torque_nm), input_torque_nm)`` would, from its current state.

    Uses the simulator's current model (static mesh factors, crack schedule at
    its input speed, backlash) but none of its integrators. ``max_step`` is one
    sample so the piecewise-linear input is resolved. Returns (theta, nfev):
    theta (L, N+2) body angles (rad) at the L samples starting at ``sim.sim_time_s``,
    rigid rotation removed. Does not advance ``sim``.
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

    def rhs(t, x):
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
