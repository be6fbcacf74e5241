"""Compiled (numba) fast step of the cellular ground: the same link law and update
as ``SoilGrid.advance`` (vectorised) and ``reference.advance_loop`` (per cell), one
pass over links and cells without temporaries. The compaction update that follows
every ``substeps`` steps stays in numpy (``SoilGrid.compaction_update``).
"""
import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is missing
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

_EMPTY = np.zeros(1)


@njit(cache=True)
def quad_rate(V, c, N, nx, dx, dz):
    """Volumetric strain rate (1/s) of the quad whose top-left cell is c: the mean
    x-velocity difference of its two horizontal links over dx plus the mean
    z-velocity difference of its two vertical links over dz (SoilGrid._couple)."""
    ex = 0.5 * ((V[c + 1] - V[c]) + (V[c + nx + 1] - V[c + nx])) / dx
    ez = 0.5 * ((V[N + c + nx] - V[N + c]) + (V[N + c + nx + 1] - V[N + c + 1])) / dz
    return ex + ez


@njit(cache=True)
def _step(V, Th, Tv, Kh_dt, Kv_dt, Ch, Cv, Sh, Sv, keep, dt_over_m, ext, use_ext, j0, top,
          uz_top, top_load_acc, dt, relaxing, relax_step, flowing, relax_h_step,
          surface_offset, offset_step, acc_h, acc_v, N, nx, net,
          P, lam_dt, lam_c, relax_q_step, acc_q, dx, dz, W):
    n = V.size
    nz = N // nx
    for i in range(n):
        net[i] = 0.0
    for l in range(n - 1):                   # horizontal links: cell l -> l+1
        dv = V[l + 1] - V[l]
        t = Th[l] + Kh_dt[l] * dv
        if l >= N:                           # shear: Mohr-Coulomb cap
            s = Sh[l - N]
            t = min(max(t, -s), s)
        Th[l] = t
        f = Ch[l] * dv + t
        net[l + 1] -= f
        net[l] += f
    for l in range(n - nx):                  # vertical links: cell l -> l+nx
        dv = V[l + nx] - V[l]
        t = Tv[l] + Kv_dt[l] * dv
        if l < N - nx:
            s = Sv[l]
            t = min(max(t, -s), s)
        Tv[l] = t
        f = Cv[l] * dv + t
        net[l + nx] -= f
        net[l] += f
    hf, vf = 0.5 * W * dz, dx / dz
    for i in range(nz - 1):                  # quads: plane-strain coupling λ·e
        for j in range(nx - 1):
            q, c = i * (nx - 1) + j, i * nx + j
            rate = quad_rate(V, c, N, nx, dx, dz)
            P[q] += lam_dt[q] * rate
            f = (lam_c[q] * rate + P[q]) * hf
            net[c + 1] -= f                  # its two horizontal links
            net[c] += f
            net[c + nx + 1] -= f
            net[c + nx] += f
            f *= vf
            net[N + c + nx] -= f             # and its two vertical ones
            net[N + c] += f
            net[N + c + nx + 1] -= f
            net[N + c + 1] += f
    if use_ext:
        for i in range(n):
            net[i] += ext[i]
        for j in range(nx):
            top_load_acc[j] += ext[N + j]
    for k in range(top.size):
        net[N + j0 + k] += top[k]
        top_load_acc[j0 + k] += top[k]
    for i in range(n):
        V[i] = (V[i] + net[i] * dt_over_m[i]) * keep[i]
    for j in range(nx):
        uz_top[j] += V[N + j] * dt
    if relaxing:
        for l in range(N, n - nx):
            Tv[l] += relax_step[l - N]
        for q in range(P.size):
            P[q] += relax_q_step[q]
        if flowing:
            for l in range(N - 1):
                Th[l] += relax_h_step[l]
        for j in range(nx):
            surface_offset[j] += offset_step[j]
    for l in range(N - 1):
        acc_h[l] += Th[l]
    for l in range(N - nx):
        acc_v[l] += Tv[N + l]
    for q in range(P.size):
        acc_q[q] += P[q]


def advance_compiled(g, j0=0, top_forces=None):
    """One step of SoilGrid ``g`` by the compiled kernel (same contract as g.advance)."""
    top = _EMPTY[:0] if top_forces is None else np.asarray(top_forces, dtype=float)
    relaxing, flowing = g._relaxing, g._relaxing and g._flowing
    _step(g.V, g.Th, g.Tv, g._Kh_dt, g._Kv_dt, g.Ch, g.Cv, g.Sh, g.Sv, g.keep, g._dt_over_m,
          g.ext_force, g.use_ext, int(j0), top, g.uz_top, g.top_load_acc, g.dt_s, relaxing,
          g._relax_step if relaxing else _EMPTY, flowing,
          g._relax_h_step if flowing else _EMPTY, g.surface_offset,
          g._offset_step if relaxing else _EMPTY, g._acc_h, g._acc_v, g.N, g.nx, g._net,
          g.P, g._lam_dt, g.lam_c, g._relax_q_step, g._acc_q, g.dx_m, g.dz_m, g.width_m)
    g._nacc += 1
    g.time_s += g.dt_s
    if g._nacc >= g.substeps:
        g.compaction_update()
