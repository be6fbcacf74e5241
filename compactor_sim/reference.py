"""The same cellular model written as a straightforward per-cell Python loop.

Reference for the vectorised ``SoilGrid.advance`` / ``compaction_update``:
the test suite checks both give the same numbers, and the benchmark times
them against each other. Slow on purpose; do not use it to simulate.
"""
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from compactor_sim.kernel import quad_rate
from compactor_sim.soil import crush_drop_kg_m3

if TYPE_CHECKING:
    from compactor_sim.soil import SoilGrid


def advance_loop(g: 'SoilGrid', j0: int = 0, top_forces: Sequence[float] | None = None) -> None:
    """One time step of SoilGrid ``g``, link by link and cell by cell (see SoilGrid.advance)."""
    V, N, nx, n = g.V, g.N, g.nx, g.n
    Th, Tv, Fhp, Fvp = g.Th, g.Tv, g._Fhp, g._Fvp
    for l in range(n - 1):                       # horizontal links: cell l -> l+1
        dv = V[l + 1] - V[l]
        t = Th[l] + g._Kh_dt[l] * dv
        if l >= N:                               # shear component: Mohr-Coulomb cap
            s = g.Sh[l - N]
            t = min(max(t, -s), s)
        Th[l] = t
        Fhp[l + 1] = g.Ch[l] * dv + t
    for l in range(n - nx):                      # vertical links: cell l -> l+nx
        dv = V[l + nx] - V[l]
        t = Tv[l] + g._Kv_dt[l] * dv
        if l < N - nx:
            s = g.Sv[l]
            t = min(max(t, -s), s)
        Tv[l] = t
        Fvp[l + nx] = g.Cv[l] * dv + t
    nz, dx, dz, W = g.nz, g.dx_m, g.dz_m, g.width_m
    for i in range(nz - 1):                      # quads: plane-strain coupling λ·e
        for j in range(nx - 1):
            q, c = i * (nx - 1) + j, i * nx + j
            rate = quad_rate(V, c, N, nx, dx, dz)
            g.P[q] += g._lam_dt[q] * rate
            f = (g.lam_c[q] * rate + g.P[q]) * (0.5 * W * dz)
            Fhp[c + 1] += f                      # the quad's two horizontal links
            Fhp[c + nx + 1] += f
            f *= dx / dz
            Fvp[N + c + nx] += f                 # and its two vertical ones
            Fvp[N + c + 1 + nx] += f
    forces = {} if top_forces is None else {N + j0 + k: f for k, f in enumerate(top_forces)}
    for i in range(n):                           # cells: Newton's law, damping, boundaries
        f = (Fhp[i + 1] - Fhp[i]) + (Fvp[i + nx] - Fvp[i])
        if g.use_ext:
            f += g.ext_force[i]
        if i in forces:
            f += forces[i]
        f *= g._dt_over_m[i]
        V[i] = (V[i] + f) * g.keep[i]
    for j in range(nx):
        if g.use_ext:
            g.top_load_acc[j] += g.ext_force[N + j]
        g.uz_top[j] += g.dt_s * V[N + j]
    for k, f in enumerate(() if top_forces is None else top_forces):
        g.top_load_acc[j0 + k] += f
    if g._relaxing:
        for l in range(N, n - nx):
            Tv[l] += g._relax_step[l - N]
        for q in range(g.P.size):
            g.P[q] += g._relax_q_step[q]
        if g._flowing:
            for l in range(N - 1):
                Th[l] += g._relax_h_step[l]
        for j in range(nx):
            g.surface_offset[j] += g._offset_step[j]
    for l in range(N - 1):
        g._acc_h[l] += Th[l]
    for l in range(N - nx):
        g._acc_v[l] += Tv[N + l]
    for q in range(g.P.size):
        g._acc_q[q] += g.P[q]
    g._nacc += 1
    g.time_s += g.dt_s
    if g._nacc >= g.substeps:
        compaction_update_loop(g)


def compaction_update_loop(g: 'SoilGrid') -> None:
    """SoilGrid.compaction_update cell by cell with the scalar laws of each cell's material."""
    nz, nx, N = g.nz, g.nx, g.N
    k = max(g._nacc, 1)
    dx, dz, W = g.dx_m, g.dz_m, g.width_m
    dt = g._nacc * g.dt_s
    mats, index = g.params.materials, g.params.index
    press = np.zeros((nz, nx))
    new = g.rho.copy()
    eps = np.zeros((nz, nx))
    changed = np.zeros((nz, nx), bool)
    flowed = False
    h_old = g.heights_m()

    def quad(i: int, j: int) -> float:      # a quad's mean stress over the substeps (Pa), 0 outside the grid
        return g._acc_q[i * (nx - 1) + j] / k if 0 <= i < nz - 1 and 0 <= j < nx - 1 else 0.0

    def h_link(i: int, j: int) -> float:    # compressive force of horizontal link (i, j) -> (i, j+1) (N)
        return float(-g._acc_h[i * nx + j] / k - 0.5 * dz * W * (quad(i - 1, j) + quad(i, j)))

    def v_link(i: int, j: int) -> float:    # compressive force of vertical link (i, j) -> (i+1, j) (N)
        return float(-g._acc_v[i * nx + j] / k - 0.5 * dx * W * (quad(i, j - 1) + quad(i, j)))
    for i in range(nz):
        for j in range(nx):
            c = i * nx + j
            left = h_link(i, j - 1) if j > 0 else 0.0
            right = h_link(i, j) if j < nx - 1 else 0.0
            sx = 0.5 * (left + right) / (dz * W)
            above = v_link(i - 1, j) if i > 0 else g.top_load_acc[j] / k
            below = v_link(i, j) if i < nz - 1 else 0.0
            sz = 0.5 * (above + below) / (dx * W)
            p = g.p_geo_pa[i, j] + max(sx, sz, 0.0)
            press[i, j] = p
            if not g.active[i, j]:
                continue
            m = mats[index[i, j]]
            r = g.rho[i, j]
            pcr = g._p_crush[i, j]
            if p > pcr and r > m.rho_broken_kg_m3:
                g.crush_damage[0, i, j] += dt * (p / pcr - 1.0) / m.crush_onset_s
            peak = p > pcr and r > m.rho_broken_kg_m3 and g.crush_damage[0, i, j] >= 1.0
            # energy breakage: the loading work over p_cr²/(2M), remembered crush_memory_s
            prev = g.last_pressure_pa[i, j]
            gain = max(p - prev, 0.0) * (p + prev) / pcr ** 2
            e = g.crush_damage[1, i, j] * math.exp(-dt / m.crush_memory_s) + gain
            g.crush_damage[1, i, j] = e
            by_energy = r > m.rho_broken_kg_m3 and e >= float(m.crushing_energy(r))
            if peak or by_energy:
                densest = max(g.crush_damage[2, i, j], r)
                g.crush_damage[2, i, j] = densest
                drop = float(crush_drop_kg_m3(
                    r, densest, m.rho_broken_kg_m3, m.crush_loosening, m.crush_release_ratio,
                    p / pcr - (0.0 if by_energy else 1.0), m.tau_crush_s, dt, sz,
                    g.E_pa[i, j], m.poisson))
                new[i, j] = r - drop
                g.crushed_kg_m3 += drop
                changed[i, j] = True
            elif p > g._p_crit[i, j]:
                eq = float(m.equilibrium_density_kg_m3(p))
                new[i, j] = eq - (eq - r) * math.exp(-dt / float(m.time_constant_s(r)))
                changed[i, j] = True
            # plastic flow at constant volume (deviator past the elastic limit)
            sxc = max(sx, 0.5 * sz)
            q = sz - sxc
            sm = max(g.p_geo_pa[i, j] + 0.5 * (sxc + sz), 0.0)
            # the elastic limit of the density the links were last derived at (as the step)
            over = abs(q) - 2.0 * (g._cohesion[i, j] + math.tan(math.radians(m.friction_deg)) * sm)
            if over > 0.0:
                eps[i, j] = math.copysign(1.0, q) * over / g.E_pa[i, j] * min(1.0, dt / m.tau_flow_s)
                flowed = True
    g.last_pressure_pa = press
    g._acc_h[:] = 0.0
    g._acc_v[:] = 0.0
    g._acc_q[:] = 0.0
    g.top_load_acc[:] = 0.0
    g._nacc = 0
    g._relaxing = False
    if changed.any():
        g.rho = new
        for i in range(nz):
            for j in range(nx):
                if changed[i, j]:
                    g._p_crit[i, j] = float(mats[index[i, j]].critical_pressure_pa(new[i, j]))
                    g._p_crush[i, j] = float(mats[index[i, j]].crushing_limit_pa(new[i, j]))
        g.p_geo_pa = g._geostatic()
    if flowed:
        g.plastic_strain += eps
    if changed.any() or flowed:
        h_new = g.heights_m()
        dh = np.zeros(N)
        wide = np.zeros(N)
        for i in range(nz):
            for j in range(nx):
                dh[i * nx + j] = (h_old[i, j] - h_new[i, j]) + eps[i, j] * h_old[i, j]
                wide[i * nx + j] = eps[i, j] * dx
        relax = np.zeros(g.n - nx - N)
        for l in range(N - nx):
            relax[l] = g.Kv[N + l] * 0.5 * (dh[l] + dh[l + nx]) / g.substeps
        relax_h = np.zeros(N - 1)
        for l in range(N - 1):
            relax_h[l] = -g.Kh[l] * 0.5 * (wide[l] + wide[l + 1]) / g.substeps
        relax_q = np.zeros(g.P.size)
        for i in range(nz - 1):       # quads: the volumetric strain the rest shape lost
            for j in range(nx - 1):
                c = i * nx + j
                short = 0.25 * (dh[c] + dh[c + nx] + dh[c + 1] + dh[c + 1 + nx]) / dz
                wide_q = 0.25 * (wide[c] + wide[c + 1] + wide[c + nx] + wide[c + nx + 1]) / dx
                relax_q[i * (nx - 1) + j] = g.lam_q[i * (nx - 1) + j] * (short - wide_q) / g.substeps
        g._relax_step, g._relax_h_step = relax, relax_h
        g._relax_q_step = relax_q
        g._flowing = flowed
        g._offset_step = 0.5 * dh[:nx] / g.substeps
        g._relaxing = True
        if changed.any() and np.max(np.abs(g.rho - g._rho_at_params)) > g.restiffen_kg_m3:
            g.update_parameters()
            return
    g._limits_due -= 1
    if g._limits_due <= 0:
        g.update_limits()
