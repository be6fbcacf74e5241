"""Compiled (numba) fast path of the compactor model (ARCHITECTURE §7).

``advance_compiled`` is one step of the cellular ground: the same link law,
plane-strain coupling and update as ``SoilGrid.advance`` (vectorised) and
``reference.advance_loop`` (per cell). ``run_steps`` runs drum and ground
together in one call, as ``Simulation.step`` does step by step: the drum
(drum.Drum.step, footprint contact), the ground, the delivered energy, the
window buffer, the wall PPV and, every ``substeps`` steps, the compaction
update in place (``_compact``: SoilGrid.compaction_update, then
update_parameters or update_limits when due, with the laws' powers evaluated
only for cells whose density changed and the links re-derived only around
their columns) and the damping that follows the drum (``_set_source``, as
SoilGrid.set_source). It returns to Python only when a window is full, a pass
ends or the end time is reached; nothing is allocated per step.

Loops run over contiguous slices with one index: numba does not vectorise loops
indexed with offsets (V[c + nx + 1]: the index could be negative), nor loops over
more than about eight arrays (LLVM gives up its run-time alias checks). So the
quads' stress reaches the links in one pass per block from a padded buffer
(_addq), not inside the link passes or Newton's law (measured slower), and
Newton's law takes both components in one pass (dt/m and keep read once). A
grid step is bound by the loads and stores of its ~20 grid-sized arrays (L2 cache
bandwidth): a row-by-row pipeline that keeps the link forces in row buffers made
it slower (per-row slices and short loops cost more than the traffic saved), and
512-bit vectors gain nothing measurable. The compaction update runs its per-cell
laws only for the cells that crush, compact or flow (branch-free passes give every
cell its pressure, input energy and flow excess first, and _due marks the cells
that have anything to do) and caches exp(−dt/t_mem) and n_cr(ρ) per cell; the same
operations give the same values as a loop over every cell (test_compactor_soil).
The update multiplies by 1/k and by 1/(face area) where it divided by them (a
division per value was most of its branch-free passes) and keeps numba's exact
semantics (no fastmath: it compares against NaN-initialised caches, and fastmath
helpers called from it gave results that differed between a fresh compilation and
the same code loaded from numba's cache, measured). That changes the last bit of a
value, no equation: the compiled loop equals the numpy step to 1e-9 of the largest
velocity and 1e-12 of the density (test_compactor_soil), in float64.

The ground step runs in the grid's ground_dtype (SoilGrid precision, float32 by
default: eight lanes to a 256-bit vector and half the bytes of float64); the same
functions compile for either type, and the compaction update computes in float64 from
the float32 sums it reads. float32 against float64: test_compactor_precision.
"""
import hashlib
import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from compactor_sim.drum import footprint_forces, njit
from compactor_sim.soil import crush_drop_kg_m3

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from compactor_sim.soil import SoilGrid

_EMPTY = np.zeros(1)
_NO_BASE = np.zeros((4, 0))          # SoilGrid.base_links of a rigid base
_crush_drop = njit(cache=True, error_model='numpy')(crush_drop_kg_m3)

# run_steps' reasons to return (Simulation.advance acts on them)
# (SOURCE_MOVED is no longer returned: the loop moves the damping itself, _set_source)
WINDOW, PASS_ENDED, SOURCE_MOVED, END_TIME = range(1, 5)
# layout of the energy audit's accumulators of run_steps (J, summed over the steps): the
# exciter's and gravity's work on the drum, the contact's on the drum and on the ground,
# the ground's dampers, its mass-proportional damping and absorbing boundaries, the shear
# links' slip, the change of rest shape (compaction, flow, crushing) and the stiffness
# updates (links re-derived at a new density, their forces kept), and the contact's work
# on the top cells' settlement by their change of shape (the surface offset); 'scheme': the
# explicit step's O(dt²) energy terms (_audit_ground)
AUDIT = ('exciter', 'gravity', 'drum_contact', 'ground_contact', 'dampers', 'absorbed',
         'slip', 'rest_shape', 'stiffness', 'surface', 'scheme')
# layout of the drum state and constants arrays of run_steps
DRUM_STATE = ('x', 'direction', 'passes', 'phase', 'z', 'v', 'a', 'force', 'exciter',
              'amplitude_mm', 'frequency_hz', 'delivered_j', 'time_s', 'ppv', 'k',
              'end_phase', 'source_x', 'grid_time_s')
DRUM_CONST = ('mass', 'static_n', 'slew_s', 'turn_m', 'x_start', 'x_end', 'radius', 'ks_w',
              'spread_m', 'set_f', 'set_a', 'set_v', 'source_tol_m', 't_end', 'hp_gain')


@njit(cache=True, fastmath=True, error_model='numpy')
def quad_rate(V, c, N, nx, dx, dz):
    """Volumetric strain rate (1/s) of the quad whose top-left cell is c: the mean
    x-velocity difference of its two horizontal links over dx plus the mean
    z-velocity difference of its two vertical links over dz (SoilGrid._couple)."""
    ex = 0.5 * ((V[c + 1] - V[c]) + (V[c + nx + 1] - V[c + nx])) / dx
    ez = 0.5 * ((V[N + c + nx] - V[N + c]) + (V[N + c + nx + 1] - V[N + c + 1])) / dz
    return ex + ez


@njit(cache=True, fastmath=True, error_model='numpy')
def _links_acc(V0, V1, T, K_dt, C, F, step, acc, relaxing):
    """Normal part of a run of links: T += k·dt·Δv, force C·Δv + T into F; then in the
    same pass the relaxation after compaction (T += step when relaxing: this step's
    force is taken before it) and the sum over the substeps (acc += T)."""
    if relaxing:
        for l in range(T.size):
            dv = V1[l] - V0[l]
            t = T[l] + K_dt[l] * dv
            F[l] = C[l] * dv + t
            t = t + step[l]
            T[l] = t
            acc[l] += t
    else:
        for l in range(T.size):
            dv = V1[l] - V0[l]
            t = T[l] + K_dt[l] * dv
            F[l] = C[l] * dv + t
            T[l] = t
            acc[l] += t


@njit(cache=True, fastmath=True, error_model='numpy')
def _links_part(V0, V1, T, K_dt, C, F, step, acc, relaxing, end):
    """_links_acc with the relaxation over the first ``end`` links only (the steps of the
    others are zero, see _soil)."""
    if relaxing and end > 0:
        _links_acc(V0[:end], V1[:end], T[:end], K_dt[:end], C[:end], F[:end], step[:end],
                   acc[:end], True)
        _links_acc(V0[end:], V1[end:], T[end:], K_dt[end:], C[end:], F[end:], step,
                   acc[end:], False)
    else:
        _links_acc(V0, V1, T, K_dt, C, F, step, acc, False)


@njit(cache=True, fastmath=True, error_model='numpy')
def _capped_links(V0, V1, T, K_dt, C, S, F):
    """Shear part of a run of links: T += k·dt·Δv capped to ±S (Mohr-Coulomb), force
    C·Δv + T into F."""
    for l in range(T.size):
        dv = V1[l] - V0[l]
        s = S[l]
        t = min(max(T[l] + K_dt[l] * dv, -s), s)
        T[l] = t
        F[l] = C[l] * dv + t


@njit(cache=True, fastmath=True, error_model='numpy')
def _newton(Vx, Vz, rx, lx, bx, ax, rz, lz, bz, az, dtm, keep):
    """Newton's law for both components of a run of cells in one pass: net force of
    the links (right − left + below − above), V = (V + f·dt/m)·keep. dt/m and keep are
    the same for both components (SoilGrid._set_keep): read once for both."""
    for i in range(Vx.size):
        fx = rx[i] - lx[i] + bx[i] - ax[i]
        fz = rz[i] - lz[i] + bz[i] - az[i]
        d, k = dtm[i], keep[i]
        Vx[i] = (Vx[i] + fx * d) * k
        Vz[i] = (Vz[i] + fz * d) * k


@njit(cache=True, fastmath=True, error_model='numpy')
def _addq(F, qa, qb, w):
    """The mean stress of the quads on either side of a run of normal links (qa, then
    qb, 0 where there is none) on their half face w: F += w·qa + w·qb (in the order
    SoilGrid._couple adds them)."""
    for l in range(F.size):
        F[l] = F[l] + w * qa[l] + w * qb[l]


@njit(cache=True, fastmath=True, error_model='numpy')
def _add(a, b):
    for i in range(a.size):
        a[i] += b[i]


@njit(cache=True, fastmath=True, error_model='numpy')
def _relax_acc(T, step, acc, relaxing):
    """End of a step: the relaxation after compaction (T += step when relaxing), then the
    sum over the substeps (acc += T), in one pass (two passes read T twice)."""
    if relaxing:
        for l in range(T.size):
            t = T[l] + step[l]
            T[l] = t
            acc[l] += t
    else:
        for l in range(T.size):
            acc[l] += T[l]


@njit(cache=True, fastmath=True, error_model='numpy')
def _soil(V, Th, Tv, Kh_dt, Kv_dt, Ch, Cv, Sh, Sv, keep, dt_over_m, ext, use_ext, j0, top,
          uz_top, top_load_acc, dt, relaxing, relax_step, flowing, relax_h_step,
          surface_offset, offset_step, acc_h, acc_v, N, nx, F,
          P, lam_dt, lam_c, relax_q_step, acc_q, gc, Q, v_end, h_end, q_end):
    """One step of the ground (SoilGrid.advance without the compaction update).

    Every grid array and the geometric constants ``gc`` (_ground_consts: ½/dx, ½/dz and
    the quads' half faces ½·W·dz, ½·W·dx) are of the grid's ground_dtype: in float32
    every loop runs in single precision, eight lanes to a 256-bit vector (a float64
    scalar in a loop would turn it to double). Only the surface (uz_top) and the
    contact's load sums are double.

    The relaxation after compaction runs over the first v_end vertical, h_end
    horizontal links and q_end quads only: the compiled update (_compact) found every
    step beyond them zero (no cell there changed), and adding 0 changes nothing; the
    whole arrays when another path made the steps (_relax_ends).

    Link forces go to the padded buffer F (SoilGrid._F: slot 1+l horizontal link l,
    n+1+nx+l vertical link l). The quads' mean stress goes to Q (_quad_buffer: row i+1
    of (nz+1)·nx holds quad row i, zero rows above and below, zero in the last column),
    so the normal links of a whole block take that of the quads on either side with
    their own index (horizontal link l: Q[l], Q[l + nx]; vertical link l: Q[nx + l],
    Q[nx + l − 1]) in one pass (_addq) instead of four per row. Every loop runs over
    contiguous slices (whole blocks or one grid row) with a single index: indexed with
    offsets (V[c + nx + 1]) numba does not vectorise them, and the step takes about
    twice as long. Loops over more than ~8 arrays do not vectorise either (LLVM's
    run-time alias checks): adding Q inside the link passes or Newton's law made the
    step slower (measured), so _addq stays a pass of its own."""
    n = V.size
    nz = N // nx
    nq = nx - 1
    fv0 = n + 1 + nx                         # F offset of vertical link 0
    hx, hz = gc[0], gc[1]
    for i in range(nz - 1):                  # quads: plane-strain mean stress (P + λβ·ė)
        c, q = i * nx, i * nq                # ė = ½(ḋ_top + ḋ_bottom)/dx + ½(ḋ_left + ḋ_right)/dz
        x0, x1 = V[c:c + nx], V[c + nx:c + 2 * nx]
        z0, z1 = V[N + c:N + c + nx], V[N + c + nx:N + c + 2 * nx]
        Pr, Lr, Cr, Qr = P[q:q + nq], lam_dt[q:q + nq], lam_c[q:q + nq], Q[nx + c:nx + c + nq]
        for j in range(nq):
            rate = (((x0[j + 1] - x0[j]) + (x1[j + 1] - x1[j])) * hx
                    + ((z1[j] - z0[j]) + (z1[j + 1] - z0[j + 1])) * hz)
            p = Pr[j] + Lr[j] * rate
            Pr[j] = p
            Qr[j] = Cr[j] * rate + p
    hf, vf = gc[2], gc[3]                    # a quad's half faces on its normal links
    # horizontal links: normal (x) part with the quads above and below, shear (z) part
    _links_part(V[:N - 1], V[1:N], Th[:N - 1], Kh_dt[:N - 1], Ch[:N - 1], F[1:N], relax_h_step,
                acc_h, flowing, h_end)
    _addq(F[1:N], Q[:N - 1], Q[nx:nx + N - 1], hf)
    F[N] = 0.0                               # no link across the two blocks
    _capped_links(V[N:n - 1], V[N + 1:n], Th[N:], Kh_dt[N:], Ch[N:], Sh, F[N + 1:n])
    # vertical links: shear (x) part (capped), normal (z) part with the quads left, right
    _capped_links(V[:N - nx], V[nx:N], Tv[:N - nx], Kv_dt[:N - nx], Cv[:N - nx], Sv,
                  F[fv0:fv0 + N - nx])
    for l in range(N - nx, N):
        F[fv0 + l] = 0.0
    _links_part(V[N:n - nx], V[N + nx:n], Tv[N:], Kv_dt[N:], Cv[N:], F[fv0 + N:fv0 + n - nx],
                relax_step, acc_v, relaxing, v_end)
    _addq(F[fv0 + N:fv0 + n - nx], Q[nx:N], Q[nx - 1:N - 1], vf)
    fvp = n + 1                              # F offset of the padded vertical forces
    right, left = F[1:n + 1], F[:n]
    below, above = F[fvp + nx:fvp + nx + n], F[fvp:fvp + n]
    if use_ext:
        for i in range(n):
            f = right[i] - left[i] + below[i] - above[i] + ext[i]
            V[i] = (V[i] + f * dt_over_m[i]) * keep[i]
        for j in range(nx):
            top_load_acc[j] += ext[N + j]
    else:
        _newton(V[:N], V[N:], right[:N], left[:N], below[:N], above[:N], right[N:], left[N:],
                below[N:], above[N:], dt_over_m[:N], keep[:N])
    for k in range(top.size):                # the drum's contact forces on the top cells
        i = N + j0 + k
        V[i] += top[k] * dt_over_m[i] * keep[i]
        top_load_acc[j0 + k] += top[k]
    for j in range(nx):
        uz_top[j] += V[N + j] * dt
    # relaxation after compaction and the sums over the substeps: one pass per array
    if relaxing and q_end > 0:
        _relax_acc(P[:q_end], relax_q_step[:q_end], acc_q[:q_end], True)
        _relax_acc(P[q_end:], relax_q_step, acc_q[q_end:], False)
    else:
        _relax_acc(P, relax_q_step, acc_q, False)
    if relaxing:
        _add(surface_offset, offset_step)


def _quad_buffer(g):
    """The quads' mean stress buffer of _soil ((nz+1)·nx, pads zero), made once per grid."""
    q = getattr(g, '_qz', None)
    if q is None:
        g._qz = q = np.zeros((g.nz + 1) * g.nx, g.ground_dtype)
    return q


def _ground_consts(g):
    """_soil's geometric constants in the ground's type (the same products as before in
    float64): ½/dx, ½/dz, ½·W·dz, ½·W·dx."""
    c = getattr(g, '_gc', None)
    if c is None:
        g._gc = c = np.array([0.5 / g.dx_m, 0.5 / g.dz_m, 0.5 * g.width_m * g.dz_m,
                              0.5 * g.width_m * g.dx_m]).astype(g.ground_dtype)
    return c


def _grid_args(g):
    return (g.V, g.Th, g.Tv, g._Kh_dt, g._Kv_dt, g.Ch, g.Cv, g.Sh, g.Sv, g.keep, g._dt_over_m,
            g.ext_force, g.use_ext)


def _grid_tail(g):
    relaxing, flowing = g._relaxing, g._relaxing and g._flowing
    return (g.uz_top, g.top_load_acc, g.dt_s, relaxing, g._relax_step if relaxing else _EMPTY,
            flowing, g._relax_h_step if flowing else _EMPTY, g.surface_offset,
            g._offset_step if relaxing else _EMPTY, g._acc_h, g._acc_v, g.N, g.nx, g._F,
            g.P, g._lam_dt, g.lam_c, g._relax_q_step if relaxing else _EMPTY, g._acc_q,
            _ground_consts(g), _quad_buffer(g), *_relax_ends(g))


def _relax_ends(g):
    """(v_end, h_end, q_end) of _soil: as the compiled update found them for the
    relaxation steps g holds now, else (another path made them) their whole lengths."""
    steps = tuple(getattr(g, k, _EMPTY[:0]) for k in ('_relax_step', '_relax_h_step',
                                                         '_relax_q_step'))
    known = getattr(g, '_relax_known', None)
    if known is not None and all(a is b for a, b in zip(known[0], steps)):
        return known[1]
    return tuple(a.size for a in steps)


def advance_compiled(g: 'SoilGrid', j0: int = 0, top_forces: 'ArrayLike | None' = None) -> None:
    """One step of SoilGrid ``g`` by the compiled kernel (same contract as g.advance)."""
    top = _EMPTY[:0] if top_forces is None else np.asarray(top_forces, dtype=float)
    # mypy cannot match tuples of unknown length to the Dispatcher's parameters (numba's stub)
    _soil(*_grid_args(g), int(j0), top, *_grid_tail(g))  # type: ignore[call-arg]
    g._nacc += 1
    g.time_s += g.dt_s
    if g._nacc >= g.substeps:
        compaction_compiled(g)


@njit(cache=True, error_model='numpy')
def elastic_energy_j(Th, Tv, P, Kh, Kv, lam_q, area_m3):
    """Elastic energy of the ground (J): Σ T²/(2k) over the links with k > 0, plus
    Σ V·P²/(2λ) over the quads (the energy of SoilGrid.stored_energy_j without the kinetic
    part; V = dx·dz·W)."""
    e = 0.0
    for T, K in ((Th, Kh), (Tv, Kv)):
        for l in range(T.size):
            if K[l] > 0.0:
                t = float(T[l])
                e += 0.5 * t * t / K[l]
    for q in range(P.size):
        if lam_q[q] > 0.0:                   # none above a half-space (SoilGrid half_space)
            p = float(P[q])
            e += 0.5 * area_m3 * p * p / lam_q[q]
    return e


@njit(cache=True, error_model='numpy')
def _audit_links(V0, T0, T, K, K_dt, C, offset, shear_from, shear_to, dt, au):
    """Energy of one run of links over a step: the dampers' C·Δv²·dt, and what left the
    elastic energy after the link law's update T_trial = T0 + k·dt·Δv (Δv of the
    velocities before the step): the relaxation of the rest shape, (T_trial² − T²)/(2k)
    (normal links), or the shear cap's slip δ = T_trial − T (links shear_from..shear_to),
    (T0 − δ/2)·δ/k, since the capped force is the one the step applied."""
    for l in range(T.size):
        k = K[l]
        if k <= 0.0:
            continue
        dv = float(V0[l + offset]) - float(V0[l])
        rise = float(K_dt[l]) * dv
        trial = float(T0[l]) + rise
        t = float(T[l])
        lost = 0.5 * (trial * trial - t * t) / k
        au[10] -= 0.5 * rise * rise / k
        if shear_from <= l < shear_to:       # the capped force T drove this step's cells,
            au[6] += lost - rise * (trial - t) / k    # so the slip took (T0 − δ/2)·δ/k
        else:                                # the relaxation comes after the step's force
            au[7] += lost
        au[4] += float(C[l]) * dv * dv * dt


@njit(cache=True, error_model='numpy')
def _audit_ground(V0, Th0, Tv0, P0, V, Th, Tv, P, Kh, Kv, Kh_dt, Kv_dt, Ch, Cv, lam_q,
                  lam_dt, lam_c, keep, mass, N, nx, dx, dz, W, dt, au):
    """Where one ground step put the energy (the velocities V0, forces Th0, Tv0 and quads'
    stress P0 before it, V, Th, Tv, P after; sums into au, AUDIT). Symplectic Euler
    (T from the old velocities, then V from the new forces) conserves
    ½·Σm·V² + E_el up to these channels and O(dt²) terms: links (_audit_links), quads
    (the same for P with λ·dt·ė and the damper λβ·ė²·V), and the mass-proportional
    damping V ← U·keep, ½·m·(U² − V²) with U = V/keep (cells with keep = 0 are rigid and
    hold no energy). The O(dt²) terms (au[10], 'scheme'), Σ ½·m·(U − V0)² −
    Σ (k·dt·Δv)²/(2k) − Σ V·(λ·dt·ė)²/(2λ), are what the explicit step adds beyond the
    work of the forces (they average out over a free cycle, not under impacts and
    damping); with them the balance is an identity of the scheme, term by term."""
    n = V.size
    _audit_links(V0, Th0, Th, Kh, Kh_dt, Ch, 1, N, n - 1, dt, au)
    _audit_links(V0, Tv0, Tv, Kv, Kv_dt, Cv, nx, 0, N - nx, dt, au)
    nq = nx - 1
    vol = dx * dz * W
    for q in range(P.size):
        if lam_q[q] <= 0.0:                  # none above a half-space: P stays 0
            continue
        c = (q // nq) * nx + q % nq
        rate = quad_rate(V0, c, N, nx, dx, dz)
        rise = float(lam_dt[q]) * rate
        trial = float(P0[q]) + rise
        p = float(P[q])
        au[7] += 0.5 * vol * (trial * trial - p * p) / lam_q[q]
        au[10] -= 0.5 * vol * rise * rise / lam_q[q]
        au[4] += float(lam_c[q]) * rate * rate * vol * dt
    for i in range(n):
        k = float(keep[i])
        if k > 0.0:
            v = float(V[i])
            u = v / k
            m = mass[i % N]
            au[5] += 0.5 * m * (u * u - v * v)
            kick = u - float(V0[i])
            au[10] += 0.5 * m * kick * kick


@njit(cache=True, error_model='numpy')
def _run(V, Th, Tv, Kh_dt, Kv_dt, Ch, Cv, Sh, Sv, keep, dt_over_m, ext, use_ext,
         uz_top, top_load_acc, dt, relax_step, relax_h_step,
         surface_offset, offset_step, acc_h, acc_v, N, nx, F,
         P, lam_dt, lam_c, relax_q_step, acc_q, dx, dz, W, gc, Q,
         ds, dc, buf, cell_forces, surface, wall_mean, wall, wall_col, cs, ca, src, aud):
    """Drum and ground stepped together, the compaction update (_compact, arguments
    ``ca`` after cs) every substeps (see the module docstring); returns (reason, steps
    done). ``ds`` (DRUM_STATE) and ``cs`` (CS) are updated in place. ``aud`` (_audit_args):
    the energy audit's accumulators (AUDIT; none: no audit) and its buffers."""
    au, V0, Th0, Tv0, P0, Kh, Kv, lam_q, mass = aud
    audit = au.size > 0
    area = dx * dz * W
    nz = N // nx
    n = V.size
    m, static, slew, turn = dc[0], dc[1], dc[2], dc[3]
    x0, x1, radius, ks_w, spread = dc[4], dc[5], dc[6], dc[7], dc[8]
    set_f, set_a, set_v, tol, t_end, hp_gain = dc[9], dc[10], dc[11], dc[12], dc[13], dc[14]
    x, direction, passes, phase, z, v = ds[0], ds[1], ds[2], ds[3], ds[4], ds[5]
    amp, freq, delivered, time_s, ppv = ds[9], ds[10], ds[11], ds[12], ds[13]
    k, end_phase, source_x, grid_time = int(ds[14]), ds[15], ds[16], ds[17]
    a, force, exciter = ds[6], ds[7], ds[8]
    substeps = int(cs[8])
    size = buf.shape[1]
    steps, reason = 0, END_TIME
    while True:
        if time_s >= t_end:
            reason = END_TIME
            break
        if tol > 0.0 and abs(x - source_x) > tol:     # the damping follows the drum
            source_x = x
            _set_source(x, *src)
        # drum (drum.Drum.step)
        lag = dt / (slew + dt)
        amp += (set_a - amp) * lag
        freq += (set_f - freq) * lag
        w = 2.0 * math.pi * freq
        phase += w * dt
        exciter = m * amp * 1e-3 * w * w * math.sin(phase)
        for j in range(nx):
            surface[j] = uz_top[j] + surface_offset[j]
        force, j0, j1 = footprint_forces(z, x, radius, surface, dx, ks_w, spread, cell_forces)
        a = (static + exciter - force) / m
        v_old = v
        v += a * dt
        z += v * dt
        if audit:                            # ½m(v'² − v²) = F·(v + v')/2·dt exactly
            step_m = 0.5 * (v_old + v) * dt
            au[0] += exciter * step_m
            au[1] += static * step_m
            au[2] += force * step_m
        to_end = (x1 - x) if direction > 0 else (x - x0)
        since = (x - x0) if direction > 0 else (x1 - x)
        speed = set_v * min(1.0, max(0.15, min(to_end, since) / turn))
        x += direction * speed * dt
        ended = False
        if x >= x1:
            x, direction, passes, ended = x1, -1.0, passes + 1.0, True
        elif x <= x0 and direction < 0:
            x, direction, passes, ended = x0, 1.0, passes + 1.0, True
        # ground
        top = cell_forces[j0:j1 + 1]
        relaxing = cs[1] > 0.0
        flowing = cs[2] > 0.0
        flowing = flowing and relaxing
        if audit:
            V0[:] = V
            Th0[:] = Th
            Tv0[:] = Tv
            P0[:] = P
        _soil(V, Th, Tv, Kh_dt, Kv_dt, Ch, Cv, Sh, Sv, keep, dt_over_m, ext, use_ext, j0, top,
              uz_top, top_load_acc, dt, relaxing, relax_step, flowing, relax_h_step, surface_offset, offset_step, acc_h, acc_v, N, nx, F,
              P, lam_dt, lam_c, relax_q_step, acc_q, gc, Q, int(cs[12]), int(cs[13]),
              int(cs[14]))
        cs[0] += 1.0
        grid_time += dt
        work = 0.0                           # the contact's work on the top cells
        for kk in range(top.size):
            if N + j0 + kk < n:
                work += top[kk] * V[N + j0 + kk]
        delivered += work * dt
        if audit:         # the contact's work at the velocities before the step (the
            for kk in range(top.size):     # scheme's: _audit_ground), and on the top
                i = N + j0 + kk            # cells' settlement by their change of shape
                if i < n:
                    au[3] += top[kk] * V0[i] * dt
                    if relaxing:
                        au[9] += top[kk] * offset_step[j0 + kk]
            if use_ext:
                for i in range(n):
                    au[3] += ext[i] * V0[i] * dt
            _audit_ground(V0, Th0, Tv0, P0, V, Th, Tv, P, Kh, Kv, Kh_dt, Kv_dt, Ch, Cv, lam_q,
                          lam_dt, lam_c, keep, mass, N, nx, dx, dz, W, dt, au)
        time_s += dt
        buf[0, k], buf[1, k], buf[2, k] = time_s, a, z
        buf[3, k], buf[4, k], buf[5, k] = v, force, phase
        if k % 4 == 0 and wall:              # wall PPV (SoilGrid.wall_velocity_m_s)
            for comp in range(2):
                for i in range(nz):
                    vel = V[comp * N + i * nx + wall_col]
                    hp = vel - wall_mean[comp, i]
                    wall_mean[comp, i] += hp * hp_gain
                    if abs(hp) > ppv:
                        ppv = abs(hp)
        k += 1
        steps += 1
        if cs[0] >= substeps:                # the compaction update, in place
            if audit:                        # new stiffness under the same forces
                au[8] += elastic_energy_j(Th, Tv, P, Kh, Kv, lam_q, area)
            _compact(cs, *ca)
            if audit:
                au[8] -= elastic_energy_j(Th, Tv, P, Kh, Kv, lam_q, area)
        if phase >= end_phase or k >= size:
            reason = WINDOW
            break
        if ended:
            reason = PASS_ENDED
            break
    ds[0], ds[1], ds[2], ds[3], ds[4], ds[5] = x, direction, passes, phase, z, v
    ds[6], ds[7], ds[8] = a, force, exciter
    ds[9], ds[10], ds[11], ds[12], ds[13] = amp, freq, delivered, time_s, ppv
    ds[14], ds[16], ds[17] = k, source_x, grid_time
    return reason, steps


@njit(cache=True, error_model='numpy')
def _set_source(x_m, xc, zc, alpha0, spread_alpha_m, alpha_absorb, alpha, keep, dt):
    """SoilGrid.set_source in place: α = min(α0, 2·n·c_s/r) + absorbing part at distance r
    from the drum at x_m, keep = exp(−α·dt), 0 on the rigid base (flat arrays)."""
    nz, nx = zc.size, xc.size
    N = nz * nx
    for i in range(nz):
        for j in range(nx):
            c = i * nx + j
            r = math.hypot(xc[j] - x_m, zc[i])
            a = min(alpha0, spread_alpha_m[c] / r) + alpha_absorb[c]
            alpha[c] = a
            k = 0.0 if i == nz - 1 else math.exp(-a * dt)
            keep[c] = k
            keep[N + c] = k


def _source_args(g):
    """Arguments of _set_source after x_m (g.alpha_per_s made an own contiguous array)."""
    if not (g.alpha_per_s.flags.c_contiguous and g.alpha_per_s.flags.owndata
            and g.alpha_per_s.dtype == float):
        g.alpha_per_s = np.array(g.alpha_per_s, dtype=float)
    return (g._xc, g._zc, g._alpha0, _cell_view(g, g._spread_alpha_m),
            _cell_view(g, g._alpha_absorb), _flat(g.alpha_per_s), g.keep, g.dt_s)


def _audit_args(g):
    """_run's ``aud``: SoilGrid ``g``'s audit accumulators ``g.audit`` (AUDIT, J; an empty
    array, no audit, when g has none) and the buffers of the state before a step."""
    au = getattr(g, 'audit', None)
    if au is None:
        return (_EMPTY[:0], g.V, g.Th, g.Tv, g.P, g.Kh, g.Kv, g.lam_q, _EMPTY)
    if getattr(g, '_audit_buf', None) is None:
        g._audit_buf = (g.V.copy(), g.Th.copy(), g.Tv.copy(), g.P.copy())
    return (au, *g._audit_buf, g.Kh, g.Kv, g.lam_q, _cell_view(g, g.mass_kg))


def run_steps(g: 'SoilGrid', ds: np.ndarray, dc: np.ndarray, buf: np.ndarray,
              cell_forces: np.ndarray, surface: np.ndarray, wall_mean: np.ndarray) -> tuple[Any, Any]:
    """Call the compiled drum + ground loop (with the compaction updates) on SoilGrid
    ``g``; returns (reason, steps)."""
    _prepare(g)
    reason, steps = _run(g.V, g.Th, g.Tv, g._Kh_dt, g._Kv_dt, g.Ch, g.Cv, g.Sh, g.Sv, g.keep,
                         g._dt_over_m, g.ext_force, g.use_ext, g.uz_top, g.top_load_acc,
                         g.dt_s, g._relax_step, g._relax_h_step, g.surface_offset,
                         g._offset_step, g._acc_h, g._acc_v, g.N, g.nx, g._F, g.P, g._lam_dt,
                         g.lam_c, g._relax_q_step, g._acc_q, g.dx_m, g.dz_m, g.width_m,
                         _ground_consts(g), _quad_buffer(g), ds, dc, buf, cell_forces, surface,
                         wall_mean,
                         g.wall, g.wall_ppv_col, _state_to(g), _compaction_args(g),
                         _source_args(g), _audit_args(g))
    _state_from(g)
    g.time_s = float(ds[17])
    if g.source_x_m is not None and g.spreading_exponent > 0:
        g.source_x_m = float(ds[16])
    return reason, steps


@njit(cache=True, error_model='numpy')
def _pressure(p_geo, sx, sz, out):
    """Compaction pressure p = p_geo + max(σ_x, σ_z, 0) (Pa) of every cell."""
    for c in range(out.size):
        out[c] = p_geo[c] + max(max(sx[c], sz[c]), 0.0)


@njit(cache=True, error_model='numpy')
def _input_energy(p, press, p_crush, energy, decay, active):
    """Input energy of the active cells, e ← e·exp(−dt/t_mem) + max(p − p', 0)·(p + p')/p_cr²
    (p' the pressure of the previous update, ``press``, which becomes p; ``decay`` the
    cached exp(−dt/t_mem))."""
    for c in range(p.size):
        prev, pc = press[c], p_crush[c]
        gain = max(p[c] - prev, 0.0) * (p[c] + prev) / (pc * pc)
        e = energy[c] * decay[c] + gain
        energy[c] = e if active[c] else energy[c]
        press[c] = p[c]


@njit(cache=True, error_model='numpy')
def _flow_excess(sx, sz, p_geo, cohesion, tan_phi, out):
    """Plastic flow's deviator beyond its limit, |q| − 2·(c + σ_m·tan φ) (Pa; q = σ_z − σ_x',
    σ_x' = max(σ_x, σ_z/2), σ_m = max(p_geo + (σ_x' + σ_z)/2, 0)): the cell flows where > 0."""
    for c in range(out.size):
        sxc = max(sx[c], 0.5 * sz[c])
        q = sz[c] - sxc
        sm = max(p_geo[c] + 0.5 * (sxc + sz[c]), 0.0)
        out[c] = abs(q) - 2.0 * (cohesion[c] + tan_phi[c] * sm)


@njit(cache=True, error_model='numpy')
def _due(active, p, over, rho, rho_broken, n_cr_rho, energy, n_cr, p_crush, p_crit, out):
    """1 where the per-cell laws of _compaction have something to do, else 0
    (branch-free, every cell): an active cell that may crush (denser than ρ_broken and
    its n_cr(ρ) not cached for its density, or its input energy or pressure beyond its
    limit), compacts (p > p_c) or flows (over > 0)."""
    for c in range(out.size):
        r = rho[c]
        brk = r > rho_broken[c]
        crush = brk & ((r != n_cr_rho[c]) | (energy[c] >= n_cr[c]) | (p[c] > p_crush[c]))
        out[c] = 1.0 if active[c] & (crush | (p[c] > p_crit[c]) | (over[c] > 0.0)) else 0.0


@njit(cache=True, error_model='numpy')
def _mean_over(a1, a0, w, out):
    """out = ½(a1 + a0)/w (a cell's stress from the forces of two links, over a face),
    as a product with 1/w (a division per value was most of this pass)."""
    per_w = 1.0 / w
    for c in range(out.size):
        out[c] = 0.5 * (a1[c] + a0[c]) * per_w


@njit(cache=True, error_model='numpy')
def _relax_short(K, d0, d1, substeps, out):
    """Relaxation step of a run of vertical links by their two cells' shortening (m),
    K·½(d0 + d1)/substeps."""
    for l in range(out.size):
        out[l] = K[l] * 0.5 * (d0[l] + d1[l]) / substeps


@njit(cache=True, error_model='numpy')
def _relax_wide(K, e0, e1, dx, substeps, out):
    """Relaxation step of a run of horizontal links by their two cells' widening by the
    flow strains e0, e1, −K·½(e0·dx + e1·dx)/substeps."""
    for l in range(out.size):
        out[l] = -K[l] * 0.5 * (e0[l] * dx + e1[l] * dx) / substeps


@njit(cache=True, error_model='numpy')
def _overburden_row(rho, mass, dxw, above, out):
    """One row of the overburden: w = ρ·g·h (h = m/(ρ·dx·W)), p_geo = Σ w above + w/2."""
    for j in range(out.size):
        w = rho[j] * 9.81 * (mass[j] / (rho[j] * dxw))
        out[j] = above[j] + 0.5 * w
        above[j] += w


@njit(cache=True, fastmath=True, error_model='numpy')
def _set_drift(new, rho, rho_at_params):
    """rho = new; returns the largest |new − rho_at_params| (finite values: fastmath
    lets the max vectorise, the same maximum)."""
    drift = 0.0
    for c in range(rho.size):
        rho[c] = new[c]
        drift = max(drift, abs(new[c] - rho_at_params[c]))
    return drift


@njit(cache=True, error_model='numpy')
def _compaction(acc_q, acc_h, acc_v, top_load_acc, k, dt, nx, dx, dz, W, substeps,
                p_geo, active, rho, mass, p_crit, p_crush, damage, plastic, cc, cohesion,
                tan_phi, E, Kv, Kh, press, lam_q, relax_v, relax_h, relax_q, offset, work,
                cache):
    """SoilGrid.compaction_update cell by cell (same equations and order per value; flat
    (nz·nx) arrays, damage 2·nz·nx: the overload, then the input energy of
    SoilGrid.crush_damage; cc the per-cell constants in the order of _CELL_CONST): stresses
    over the substeps, crushing (by peak stress or input energy), compaction, plastic flow,
    and when a cell changed the relaxation steps, p_c, p_cr and the overburden. work[0]
    gets the new densities. ``cache`` (_compact) holds per cell the input energy's decay
    over this update, exp(−dt/t_mem), and n_cr(ρ) with the density it was evaluated at:
    the same operations give the same values, and the powers were most of the update.
    The divisions run in branch-free loops over rows (vectorised), the laws per cell.
    Returns (changed, flowed, crushed kg/m³, the last cell (flat index) whose density or
    flow strain changed, −1 for none: the relaxation steps of the links and quads after
    it are zero)."""
    rho_max, rho_loose, rho_broken, p_c0, p_ref = cc[0], cc[1], cc[2], cc[3], cc[4]
    tau_loose, tau_dense, tau_crush, crush_onset = cc[5], cc[6], cc[7], cc[8]
    p_crush_max, crush_ratio, tau_flow = cc[9], cc[10], cc[11]
    crush_energy, crush_energy_loose = cc[12], cc[13]      # cc[14] t_mem: in cache[0]
    loosening, release, poisson = cc[15], cc[16], cc[17]
    new, eps, dh, ch, cv, pq, sx, sz, above = (work[0], work[1], work[2], work[6], work[7],
                                               work[8], work[9], work[10], work[11])
    N = rho.size
    nz = N // nx
    nq = nx - 1
    hdw, vdw = 0.5 * dz * W, 0.5 * dx * W
    per_k = 1.0 / k                      # (a product per value, not a division)
    for q in range(lam_q.size):          # the quads' mean stress over the substeps
        pq[q] = acc_q[q] * per_k
    # compressive force of each horizontal link (SoilGrid.cell_stresses_pa): its own
    # normal force and the mean stress of the quads above and below it
    for i in range(nz):
        c = i * nx
        a, b = pq[(i - 1) * nq:i * nq], pq[i * nq:(i + 1) * nq]
        ah, chr_ = acc_h[c:c + nq], ch[c:c + nq]
        if 0 < i < nz - 1:
            for j in range(nq):
                chr_[j] = -ah[j] * per_k - hdw * (b[j] + a[j])
        elif i == 0:
            for j in range(nq):
                chr_[j] = -ah[j] * per_k - hdw * b[j]
        else:
            for j in range(nq):
                chr_[j] = -ah[j] * per_k - hdw * a[j]
        ch[c + nq] = 0.0                 # no link across the row end
    for i in range(nz - 1):              # ... of each vertical link, quads left and right
        c, q = i * nx, i * nq
        cv[c] = -acc_v[c] * per_k - vdw * pq[q]
        cv[c + nq] = -acc_v[c + nq] * per_k - vdw * pq[q + nq - 1]
        av, cvr, a, b = acc_v[c + 1:c + nq], cv[c + 1:c + nq], pq[q:q + nq - 1], pq[q + 1:q + nq]
        for j in range(nq - 1):
            cvr[j] = -av[j] * per_k - vdw * (b[j] + a[j])
    for j in range(nx):                  # the bottom row: no link below
        cv[N - nx + j] = 0.0
    dzw, dxw = dz * W, dx * W
    for j in range(nx):                  # stresses of the top row: the surface load above
        sx[j] = 0.5 * (ch[j] + (ch[j - 1] if j > 0 else 0.0)) / dzw
        sz[j] = 0.5 * (cv[j] + top_load_acc[j] / k) / dxw
    _mean_over(ch[nx:N], ch[nx - 1:N - 1], dzw, sx[nx:N])     # mean of left and right link
    _mean_over(cv[nx:N], cv[:N - nx], dxw, sz[nx:N])          # ... of the links above, below
    # the whole grid in branch-free passes (vectorised): pressure, input energy (active
    # cells), plastic flow's excess over its limit; then the laws only for the cells
    # that crush, compact or flow (the others would do nothing: same values as a loop
    # over every cell, in the same order per cell)
    pn, ov = work[3], work[4]
    _pressure(p_geo, sx, sz, pn)
    _input_energy(pn, press, p_crush, damage[N:], cache[0], active)
    _flow_excess(sx, sz, p_geo, cohesion, tan_phi, ov)
    new[:] = rho
    eps[:] = 0.0
    changed, flowed, crushed = False, False, 0.0
    last = -1                                         # the last cell that changes shape
    due = work[12]
    _due(active, pn, ov, rho, rho_broken, cache[2], damage[N:], cache[1], p_crush, p_crit, due)
    for c in range(N):
        if due[c] == 0.0:
            continue
        p, r, over = pn[c], rho[c], ov[c]
        breakable = r > rho_broken[c]
        if breakable and r != cache[2, c]:    # n_cr(ρ) again only where ρ changed
            rmax, rl = rho_max[c], rho_loose[c]
            sn = min(max((r - rl) / (rmax - rl), -1.0), 1.0)
            cache[1, c] = crush_energy[c] * crush_energy_loose[c] ** (1.0 - sn)
            cache[2, c] = r
        # input energy of the last crush_memory_s over p_cr²/(2M) (damage[N + c])
        by_energy = breakable and damage[N + c] >= cache[1, c]
        overloaded = breakable and p > p_crush[c]
        if not (overloaded or by_energy or p > p_crit[c] or over > 0.0):
            continue
        crush = False
        if overloaded:                                # overload accumulates, then breaks
            damage[c] += dt * (p / p_crush[c] - 1.0) / crush_onset[c]
            crush = damage[c] >= 1.0
        if crush or by_energy:
            peak = max(damage[2 * N + c], r)          # the densest the cell reached
            damage[2 * N + c] = peak
            drop = _crush_drop(r, peak, rho_broken[c], loosening[c], release[c],
                               p / p_crush[c] - (0.0 if by_energy else 1.0), tau_crush[c],
                               dt, sz[c], E[c], poisson[c])
            new[c] = r - drop
            crushed += drop
            changed, last = True, c
        elif p > p_crit[c]:                           # first-order inertia to ρ_eq(p)
            rmax, rl = rho_max[c], rho_loose[c]
            eq = rmax - (rmax - rl) * math.exp(-(p - p_c0[c]) / p_ref[c])
            sn = min(max((r - rl) / (rmax - rl), -1.0), 1.0)
            tau = tau_loose[c] * (tau_dense[c] / tau_loose[c]) ** sn
            new[c] = eq - (eq - r) * math.exp(-dt / tau)
            changed, last = True, c
        if over > 0.0:                                # plastic flow at constant volume
            q = sz[c] - max(sx[c], 0.5 * sz[c])
            e = over / E[c] * min(1.0, dt / tau_flow[c])
            eps[c] = e if q > 0.0 else (-e if q < 0.0 else 0.0)
            plastic[c] += eps[c]
            flowed, last = True, c
    if not (changed or flowed):
        return changed, flowed, crushed, last
    # the cells after the last that changed keep their shape (dh = 0 exactly there), so
    # their relaxation steps are zero: written as such, not computed (a sixth of the
    # grid computed where only the lift compacts)
    end = last + 1
    for c in range(end):                              # shortening (m) of each cell
        h_old = mass[c] / (rho[c] * dxw)
        dh[c] = (h_old - mass[c] / (new[c] * dxw)) + eps[c] * h_old
    dh[end:] = 0.0
    if changed:
        for c in range(end):                          # p_c(ρ), p_cr(ρ) of the new density
            if new[c] != rho[c]:
                rmax, rl = rho_max[c], rho_loose[c]
                p_crit[c] = p_c0[c] + p_ref[c] * math.log((rmax - rl) / max(rmax - new[c], 1e-9))
                sn = min(max((new[c] - rl) / (rmax - rl), -1.0), 1.0)
                p_crush[c] = p_crush_max[c] * crush_ratio[c] ** (1.0 - sn)
    ve = min(end, N - nx)                             # vertical links l (cells l, l + nx)
    _relax_short(Kv[N:N + ve], dh[:ve], dh[nx:nx + ve], substeps, relax_v[:ve])
    relax_v[ve:] = 0.0
    if flowed:                                        # horizontal links by the widening
        he = min(end, N - 1)
        _relax_wide(Kh[:he], eps[:he], eps[1:he + 1], dx, substeps, relax_h[:he])
        relax_h[he:] = 0.0
    for j in range(nx):
        offset[j] = 0.5 * dh[j] / substeps
    rows = min(last // nx + 1, nz - 1)                # quad rows that hold a changed cell
    for i in range(rows):                             # quads: the rest strain they lost
        c, q = i * nx, i * nq
        d0, d1, e0, e1 = dh[c:c + nx], dh[c + nx:c + 2 * nx], eps[c:c + nx], eps[c + nx:c + 2 * nx]
        lq, rq = lam_q[q:q + nq], relax_q[q:q + nq]
        for j in range(nq):
            short = 0.5 * (0.5 * (d0[j] + d1[j]) + 0.5 * (d0[j + 1] + d1[j + 1])) / dz
            wide = 0.5 * (0.5 * (e0[j] * dx + e0[j + 1] * dx)
                          + 0.5 * (e1[j] * dx + e1[j + 1] * dx)) / dx
            rq[j] = lq[j] * (short - wide) / substeps
    relax_q[rows * nq:] = 0.0
    if changed:                                       # overburden Σ ρ·g·h above the centre
        for j in range(nx):
            above[j] = 0.0
        for i in range(nz):
            c = i * nx
            _overburden_row(new[c:c + nx], mass[c:c + nx], dxw, above, p_geo[c:c + nx])
    return changed, flowed, crushed, last


@njit(cache=True, error_model='numpy')
def _cell_laws(rho, law_rho, E, beta, coh, lc, nx):
    """E(ρ), β(ρ), c(ρ) (SoilMaterial's log-linear laws; lc the constants in the order of
    _LAW_CONST) of the cells whose density is not the one they were last evaluated at
    (law_rho): the others keep their values, which the same equation would give again
    (the powers are most of the cost of a parameter update). Returns the first and last
    column evaluated (nx, -1 when none)."""
    e_lo, e_hi, b_lo, b_hi, c_lo, c_hi, rl, rmax = lc[0], lc[1], lc[2], lc[3], lc[4], lc[5], \
        lc[6], lc[7]
    j_lo, j_hi = nx, -1
    for c in range(rho.size):
        r = rho[c]
        if r == law_rho[c]:
            continue
        s = min(max((r - rl[c]) / (rmax[c] - rl[c]), -1.0), 1.0)
        E[c] = e_lo[c] * (e_hi[c] / e_lo[c]) ** s
        beta[c] = b_lo[c] * (b_hi[c] / b_lo[c]) ** s
        coh[c] = c_lo[c] * (c_hi[c] / c_lo[c]) ** s
        law_rho[c] = r
        j = c % nx
        j_lo, j_hi = min(j_lo, j), max(j_hi, j)
    return j_lo, j_hi


@njit(cache=True, error_model='numpy')
def _links_of_cells(E, beta, cell_k, nx, dt, Kh, Kv, Ch, Cv, lam_q, lam_c, lam_dt, Kdt, C,
                    work, j_lo, j_hi, base):
    """SoilGrid.update_parameters from the cells' E and β: link stiffness (half-cell springs
    in series, 2ab/(a + b), soil._series), dampers K·(β_a + β_b)/2, the quads' λ and λβ,
    and the k·dt, λ·dt and C buffers of the step (work: rows 3, 6, 7, 9, 10 of the
    _compact work array). ``cell_k`` (_cell_factors) holds per cell λ, the horizontal
    normal and shear and the vertical normal and shear full-cell stiffness per unit E.

    Only the links and quads that touch columns j_lo..j_hi (those whose cells' E or β
    changed; 0..nx−1 for all): the others would get the values they hold again, by the
    same operations. The links across a row end and below the bottom row stay zero.
    ``base`` (SoilGrid.base_links; no columns for a rigid base): the half-space's springs
    in place of the base row's cells, its normal dashpot on the last links and no quads
    above it."""
    N = E.size
    n = 2 * N
    nz = N // nx
    c0, c1 = max(j_lo - 1, 0), min(j_hi + 1, nx - 1)     # cells whose springs are needed
    h1 = min(j_hi, nx - 2)                                # last horizontal link j -> j+1
    lam, khn, khs, kvn, kvs = work[3], work[6], work[7], work[9], work[10]
    for i in range(nz):                  # full-cell stiffness (N/m) and λ of the cells
        for c in range(i * nx + c0, i * nx + c1 + 1):
            e = E[c]
            lam[c] = e * cell_k[0, c]
            khn[c] = e * cell_k[1, c]
            khs[c] = e * cell_k[2, c]
            kvn[c] = e * cell_k[3, c]
            kvs[c] = e * cell_k[4, c]
    half_space = base.shape[1] > 0
    if half_space:
        for c in range(N - nx + c0, N - nx + c1 + 1):
            kvn[c], kvs[c] = base[0, c - N + nx], base[1, c - N + nx]
    fv = n + 1 + nx                      # offset of the vertical links in Kdt, C
    for i in range(nz):                  # horizontal links c -> c+1: normal, shear
        for c in range(i * nx + c0, i * nx + h1 + 1):
            b = 0.5 * (beta[c] + beta[c + 1])
            k = 2.0 * khn[c] * khn[c + 1] / max(khn[c] + khn[c + 1], 1e-30)
            Kh[c], Ch[c], Kdt[1 + c], C[1 + c] = k, k * b, k * dt, k * b
            k = 2.0 * khs[c] * khs[c + 1] / max(khs[c] + khs[c + 1], 1e-30)
            Kh[N + c], Ch[N + c], Kdt[1 + N + c], C[1 + N + c] = k, k * b, k * dt, k * b
    for i in range(nz - 1):              # vertical links c -> c+nx: shear, normal
        for c in range(i * nx + j_lo, i * nx + j_hi + 1):
            b = 0.5 * (beta[c] + beta[c + nx])
            k = 2.0 * kvs[c] * kvs[c + nx] / max(kvs[c] + kvs[c + nx], 1e-30)
            Kv[c], Cv[c], Kdt[fv + c], C[fv + c] = k, k * b, k * dt, k * b
            k = 2.0 * kvn[c] * kvn[c + nx] / max(kvn[c] + kvn[c + nx], 1e-30)
            d = k * b + (base[2, c - i * nx] if half_space and i == nz - 2 else 0.0)
            Kv[N + c], Cv[N + c], Kdt[fv + N + c], C[fv + N + c] = k, d, k * dt, d
    for i in range(nz - 1):              # quads: mean λ and λ·β of their four cells
        for j in range(c0, h1 + 1):
            c, q = i * nx + j, i * (nx - 1) + j
            if half_space and i == nz - 2:
                lam_q[q], lam_c[q], lam_dt[q] = 0.0, 0.0, 0.0
                continue
            lam_q[q] = 0.25 * (lam[c] + lam[c + 1] + lam[c + nx] + lam[c + nx + 1])
            lam_c[q] = lam_q[q] * (0.25 * (beta[c] + beta[c + 1] + beta[c + nx]
                                           + beta[c + nx + 1]))
            lam_dt[q] = lam_q[q] * dt


def _cell_factors(g):
    """Per-cell stiffness per unit Young's modulus (rows of _links_of_cells' cell_k):
    Lamé λ, the horizontal normal (a·M − λ) and shear G springs over dz·W/dx and the
    vertical normal (M − λ) and shear G springs over dx·W/dz (SoilGrid.update_parameters
    with E = 1; plane strain, M = λ + 2G)."""
    nu, anis = g._nu_anis
    lam = nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    G = 1.0 / (2.0 * (1.0 + nu))
    M = lam + 2.0 * G
    h, v = g.dz_m * g.width_m / g.dx_m, g.dx_m * g.width_m / g.dz_m
    return np.ascontiguousarray(np.vstack([lam, (anis * M - lam) * h, G * h, (M - lam) * v,
                                           G * v]))


@njit(cache=True, fastmath=True, error_model='numpy')
def _faces(t0, t1, area, out, S, negS):
    """Shear limits of a run of links: mean τ_y of the two cells times the face area,
    into ``out`` and the step's ±S buffers."""
    for l in range(out.size):
        s = 0.5 * (t0[l] + t1[l]) * area
        out[l] = s
        S[l] = s
        negS[l] = -s


@njit(cache=True, error_model='numpy')
def _limits(coh, tan_phi, p_geo, last_p, nx, dx, dz, W, Sh, Sv, S, negS, tau):
    """SoilGrid.update_limits: Mohr-Coulomb τ_y = c + σ_n·tan φ per cell, σ_n = p_geo +
    ½·max(p − p_geo, 0), on the links' interfaces (N); S and −S buffers of the step.
    Row by row over contiguous slices (vectorised)."""
    N = coh.size
    n = 2 * N
    nz = N // nx
    for c in range(N):
        tau[c] = coh[c] + tan_phi[c] * (p_geo[c] + 0.5 * max(last_p[c] - p_geo[c], 0.0))
    h0, v0 = 1 + N, n + 1 + nx           # offsets of the shear parts in S, negS
    for i in range(nz):                  # horizontal links, none across a row end
        c = i * nx
        _faces(tau[c:c + nx - 1], tau[c + 1:c + nx], dz * W, Sh[c:c + nx - 1],
               S[h0 + c:h0 + c + nx - 1], negS[h0 + c:h0 + c + nx - 1])
        if c + nx - 1 < N - 1:
            Sh[c + nx - 1], S[h0 + c + nx - 1], negS[h0 + c + nx - 1] = 0.0, 0.0, 0.0
    _faces(tau[:N - nx], tau[nx:], dx * W, Sv, S[v0:v0 + N - nx], negS[v0:v0 + N - nx])


# per-cell constants of _compaction / _cell_laws (SoilGrid._cc / _lc, views of its params)
_CELL_CONST = ('rho_max_kg_m3', 'rho_loose_kg_m3', 'rho_broken_kg_m3', 'p_c0_pa', 'p_ref_pa',
               'tau_loose_s', 'tau_dense_s', 'tau_crush_s', 'crush_onset_s', 'p_crush_pa',
               'crush_loose_ratio', 'tau_flow_s', 'crush_energy_ratio', 'crush_energy_loose_factor',
               'crush_memory_s', 'crush_loosening', 'crush_release_ratio', 'poisson')
_LAW_CONST = ('e_loose_pa', 'e_dense_pa', 'beta_loose_s', 'beta_dense_s', 'cohesion_loose_pa',
              'cohesion_dense_pa', 'rho_loose_kg_m3', 'rho_max_kg_m3')
# layout of the compaction state array (CS): flags and counters of SoilGrid
# and the columns whose cells' E, β changed since the links were derived (none: nx, -1)
CS = ('nacc', 'relaxing', 'flowing', 'limits_due', 'crushed_kg_m3', 'beta_max_s',
      'restiffen_kg_m3', 'dt_s', 'substeps', 'stale_from', 'stale_to', 'decay_dt_s',
      'relax_v_end', 'relax_h_end', 'relax_q_end')


@njit(cache=True, error_model='numpy')
def _stale(cs, cols):
    """Widen the range of columns whose links are stale (cs[9]..cs[10]) by ``cols``."""
    if cols[1] >= cols[0]:
        cs[9], cs[10] = min(cs[9], cols[0]), max(cs[10], cols[1])


@njit(cache=True, error_model='numpy')
def _compact(cs, acc_q, acc_h, acc_v, top_load_acc, nx, dx, dz, W, p_geo, active, rho, mass,
             p_crit, p_crush, damage, plastic, cc, cohesion, tan_phi, E, Kv, Kh, Ch, Cv,
             lam_q, lam_c, lam_dt, Kdt, C, Sh, Sv, S, negS, last_p, relax_v, relax_h,
             relax_q, offset, rho_at_params, law_rho, law_E, law_beta, law_coh, lc, cell_k,
             work, cache, base):
    """The whole compaction update in place (SoilGrid.compaction_update, then
    update_parameters or update_limits when due), state flags in ``cs`` (CS)."""
    dt_s, substeps = cs[7], cs[8]
    k = max(cs[0], 1.0)
    dt = cs[0] * dt_s
    new = work[0]
    if dt != cs[11]:                             # the input energy's decay over dt
        mem = cc[14]
        for c in range(rho.size):
            cache[0, c] = math.exp(-dt / mem[c])
        cs[11] = dt
    changed, flowed, crushed, last = _compaction(
        acc_q, acc_h, acc_v, top_load_acc, k, dt, nx, dx, dz, W, substeps, p_geo, active, rho,
        mass, p_crit, p_crush, damage, plastic, cc, cohesion, tan_phi, E, Kv, Kh, last_p,
        lam_q, relax_v, relax_h, relax_q, offset, work, cache)
    if changed or flowed:       # the links and quads that relax: none after the last cell
        cs[12] = min(last + 1, relax_v.size)      # vertical link l joins cells l, l + nx
        if flowed:
            cs[13] = min(last + 1, relax_h.size)  # horizontal link l joins l, l + 1
        cs[14] = min((last // nx + 1) * (nx - 1), relax_q.size)   # quad rows to last's
    acc_h[:] = 0.0
    acc_v[:] = 0.0
    acc_q[:] = 0.0
    top_load_acc[:] = 0.0
    cs[0], cs[1], cs[4] = 0.0, 0.0, cs[4] + crushed
    drift = _set_drift(new, rho, rho_at_params) if changed else 0.0
    if changed or flowed:
        cs[1], cs[2] = 1.0, 1.0 if flowed else 0.0
        if changed and drift > cs[6]:            # re-derive the link stiffness
            _stale(cs, _cell_laws(rho, law_rho, law_E, law_beta, law_coh, lc, nx))
            # of the links and quads around the columns whose cells' laws changed since
            # they were last derived (the others would get the same values again)
            if cs[10] >= cs[9]:
                _links_of_cells(law_E, law_beta, cell_k, nx, dt_s, Kh, Kv, Ch, Cv, lam_q,
                                lam_c, lam_dt, Kdt, C, work, int(cs[9]), int(cs[10]), base)
            cs[9], cs[10] = nx, -1.0
            E[:] = law_E
            cohesion[:] = law_coh
            cs[5] = law_beta.max()
            rho_at_params[:] = rho
            _limits(law_coh, tan_phi, p_geo, last_p, nx, dx, dz, W, Sh, Sv, S, negS, work[5])
            cs[3] = 4.0
            return
    cs[3] -= 1.0
    if cs[3] <= 0.0:                             # the shear limits follow the pressure
        _stale(cs, _cell_laws(rho, law_rho, law_E, law_beta, law_coh, lc, nx))
        _limits(law_coh, tan_phi, p_geo, last_p, nx, dx, dz, W, Sh, Sv, S, negS, work[5])
        cs[3] = 4.0


def _flat(a):
    """Flat view of a C-contiguous grid array (an error if it would be a copy)."""
    if not a.flags.c_contiguous:
        raise ValueError('grid array is not contiguous')
    return a.reshape(-1)


def _cell_view(g, a):
    """Flat per-cell view of ``a`` (a per-cell array of SoilGrid or its CellParameters):
    the array itself, so a constant changed at run time is seen; a copy only where it
    is not a contiguous float grid."""
    a = np.asarray(a)
    if a.shape == (g.nz, g.nx) and a.dtype == float and a.flags.c_contiguous:
        return a.reshape(-1)
    return np.ascontiguousarray(np.broadcast_to(a, (g.nz, g.nx)), dtype=float).reshape(-1)


def _prepare(g):
    """Buffers of the compiled compaction update, made once per grid; the relaxation
    buffers are (re)made when the numpy path replaced them; the laws' cache is dropped
    when their constants changed."""
    if not hasattr(g, '_work'):
        g._law = np.full(g.N, np.nan), np.empty(g.N), np.empty(g.N), np.empty(g.N)
        g._law_seen = None
        g._work = np.empty((13, g.N))
        g._cache = np.full((3, g.N), np.nan)     # _compaction's cache
        g._cs = np.zeros(len(CS))
    p = g.params
    g._cc = tuple(_cell_view(g, getattr(p, k)) for k in _CELL_CONST)
    g._lc = tuple(_cell_view(g, getattr(p, k)) for k in _LAW_CONST)
    g._nu_anis = _cell_view(g, p.poisson), _cell_view(g, p.anisotropy_x)
    seen = np.concatenate(g._lc + g._nu_anis + g._cc[12:15])
    if g._law_seen is None or not np.array_equal(seen, g._law_seen):
        g._law[0][:] = np.nan            # E, β, c to be evaluated again everywhere
        g._cache[2][:] = np.nan          # and n_cr(ρ), the input energy's decay
        g._decay_dt = np.nan
        g._law_seen = seen
        g._stale_cols = 0, g.nx - 1      # and every link derived again when next due
        g._cell_k = _cell_factors(g)
    N, nx = g.N, g.nx
    for name, size, dtype in (('_relax_step', N - nx, g.ground_dtype),
                              ('_relax_h_step', N - 1, g.ground_dtype),
                              ('_relax_q_step', g.P.size, g.ground_dtype),
                              ('_offset_step', nx, float)):
        a = getattr(g, name, None)
        if not (isinstance(a, np.ndarray) and a.shape == (size,) and a.flags.c_contiguous
                and a.flags.writeable and a.dtype == dtype):
            ok = isinstance(a, np.ndarray) and a.shape == (size,)
            setattr(g, name, np.array(a, dtype=dtype) if ok else np.zeros(size, dtype))
    for name in ('E_pa', '_cohesion', 'last_pressure_pa', 'p_geo_pa', 'rho', '_rho_at_params'):
        a = getattr(g, name)             # own contiguous arrays: updated in place
        if not (a.flags.c_contiguous and a.flags.writeable and a.flags.owndata):
            setattr(g, name, np.array(a, dtype=float))


def base_links_of(g):
    """_links_of_cells' ``base``: SoilGrid.base_links, no columns for a rigid base."""
    return _NO_BASE if g.base_links is None else g.base_links


def _compaction_args(g):
    """Arguments of _compact after cs (call _prepare first)."""
    return (g._acc_q, g._acc_h, g._acc_v, g.top_load_acc, g.nx, g.dx_m, g.dz_m, g.width_m,
            _flat(g.p_geo_pa), g.active.reshape(-1), _flat(g.rho), _cell_view(g, g.mass_kg),
            _flat(g._p_crit),
            _flat(g._p_crush), _flat(g.crush_damage), _flat(g.plastic_strain), g._cc,
            _flat(g._cohesion), _cell_view(g, g._tan_phi), _flat(g.E_pa), g.Kv, g.Kh, g.Ch, g.Cv,
            g.lam_q, g.lam_c, g._lam_dt, g._Kdt, g._C, g.Sh, g.Sv, g._S, g._negS,
            _flat(g.last_pressure_pa), g._relax_step, g._relax_h_step, g._relax_q_step,
            g._offset_step, _flat(g._rho_at_params), *g._law, g._lc, g._cell_k, g._work,
            g._cache, base_links_of(g))


def _state_to(g):
    cs = g._cs
    cs[:] = (g._nacc, g._relaxing, g._flowing, g._limits_due, g.crushed_kg_m3, g.beta_max_s,
             g.restiffen_kg_m3, g.dt_s, g.substeps, *g._stale_cols, g._decay_dt,
             *_relax_ends(g))
    return cs


def _state_from(g):
    cs = g._cs
    g._nacc, g._relaxing, g._flowing = int(cs[0]), bool(cs[1]), bool(cs[2])
    g._limits_due, g.crushed_kg_m3, g.beta_max_s = int(cs[3]), float(cs[4]), float(cs[5])
    g._stale_cols = int(cs[9]), int(cs[10])
    g._decay_dt = float(cs[11])
    g._relax_known = ((g._relax_step, g._relax_h_step, g._relax_q_step),
                      (int(cs[12]), int(cs[13]), int(cs[14])))


def compaction_compiled(g: 'SoilGrid') -> None:
    """SoilGrid.compaction_update of ``g`` (with update_parameters / update_limits when
    due) compiled, in place (_compact): the laws' powers only for cells whose density
    changed, the same equations otherwise."""
    _prepare(g)
    _compact(_state_to(g), *_compaction_args(g))
    _state_from(g)


# numba keys a function's cache by the stamp of its own file only, while these loops compile
# drum.py's contact and soil.py's crushing law into their machine code: an edit there left
# the old code in the cache. The kernel's functions are keyed by all three files instead.
DEPENDENCIES = ('kernel.py', 'drum.py', 'soil.py')


def dependency_stamp(folder: str = os.path.dirname(os.path.abspath(__file__)),
                     names: Sequence[str] = DEPENDENCIES) -> bytes:
    """SHA-256 digest (bytes) of the sources the kernel's compiled code depends on."""
    h = hashlib.sha256()
    for name in names:
        with open(os.path.join(folder, name), 'rb') as f:
            h.update(f.read())
    return h.digest()


def _stamp_caches(stamp):
    """Give every cached numba function defined in this module the ``stamp`` as the
    freshness of its cache (numba's index is then stale when a dependency changed);
    returns how many."""
    done = 0
    for obj in list(globals().values()):
        cache_file = getattr(getattr(obj, '_cache', None), '_cache_file', None)
        if cache_file is not None and getattr(obj, 'py_func', None) is not None \
                and obj.py_func.__module__ == __name__:
            cache_file._source_stamp = stamp
            done += 1
    return done


_stamp_caches(dependency_stamp())
