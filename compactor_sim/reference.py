"""The same cellular model written as a straightforward per-cell Python loop.

Reference for the vectorised ``SoilGrid.advance`` / ``compaction_update``:
the test suite checks both give the same numbers, and the benchmark times
them against each other. Slow on purpose; do not use it to simulate.
"""
import math

import numpy as np


def advance_loop(g, j0=0, top_forces=None):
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
        if g._flowing:
            for l in range(N - 1):
                Th[l] += g._relax_h_step[l]
        for j in range(nx):
            g.surface_offset[j] += g._offset_step[j]
    for l in range(N - 1):
        g._acc_h[l] += Th[l]
    for l in range(N - nx):
        g._acc_v[l] += Tv[N + l]
    g._nacc += 1
    g.time_s += g.dt_s
    if g._nacc >= g.substeps:
        compaction_update_loop(g)


def compaction_update_loop(g):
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
    for i in range(nz):
        for j in range(nx):
            c = i * nx + j
            left = -g._acc_h[c - 1] / k if j > 0 else 0.0
            right = -g._acc_h[c] / k if j < nx - 1 else 0.0
            sx = 0.5 * (left + right) / (dz * W)
            above = -g._acc_v[c - nx] / k if i > 0 else g.top_load_acc[j] / k
            below = -g._acc_v[c] / k if i < nz - 1 else 0.0
            sz = 0.5 * (above + below) / (dx * W)
            p = g.p_geo_pa[i, j] + max(sx, sz, 0.0)
            press[i, j] = p
            if not g.active[i, j]:
                continue
            m = mats[index[i, j]]
            r = g.rho[i, j]
            pcr = g._p_crush[i, j]
            if p > pcr and r > m.rho_broken_kg_m3:
                rate = (p / pcr - 1.0) / m.tau_crush_s
                drop = (r - m.rho_broken_kg_m3) * (1.0 - math.exp(-dt * rate))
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
            over = abs(q) - 2.0 * (float(m.cohesion_pa(r)) + math.tan(math.radians(m.friction_deg)) * sm)
            if over > 0.0:
                eps[i, j] = math.copysign(1.0, q) * over / g.E_pa[i, j] * min(1.0, dt / m.tau_flow_s)
                flowed = True
    g.last_pressure_pa = press
    g._acc_h[:] = 0.0
    g._acc_v[:] = 0.0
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
        g._relax_step, g._relax_h_step = relax, relax_h
        g._flowing = flowed
        g._offset_step = 0.5 * dh[:nx] / g.substeps
        g._relaxing = True
        if changed.any() and np.max(np.abs(g.rho - g._rho_at_params)) > g.restiffen_kg_m3:
            g.update_parameters()
            return
    g._limits_due -= 1
    if g._limits_due <= 0:
        g.update_limits()
