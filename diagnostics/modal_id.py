"""Automatic modal identification, with no manual picking.

LSCF on measured FRFs, covariance-driven SSI on output-only correlations, a
stabilisation diagram and automatic stable-pole selection.

Poles are continuous-time, λ = −ζω₀ + iω₀√(1−ζ²); f = |λ|/2π, ζ = −Re λ/|λ|.

* LSCF (least-squares complex frequency domain, common denominator; Guillaume
  et al. 2003, Peeters et al. 2004): H_o(ω) ≈ B_o(Ω)/A(Ω), Ω = exp(iωΔt),
  Δt = 1/(2 f_hi), real coefficients. Eliminating each B_o gives the reduced
  normal equations  M α = 0,  M = Σ_o (T_o − S_oᵀ R_o⁻¹ S_o), with α_n = 1;
  the roots z of A give λ = ln(z)/Δt. Mode shapes from least-squares
  frequency-domain residues (LSFD) with the selected poles.
* SSI-cov (Peeters & De Roeck 1999): block Hankel of output correlations
  H = [R_{a+b+1}] = O Γ, SVD H = U S Vᵀ, O_n = U_n S_n^½, C = first block row,
  A = O_n↑⁺ O_n↓ (shift invariance); λ = ln(eig A)/Δt_lag, shapes C ψ.
* Stabilisation: a pole is stable when the next lower order has one within
  ``tol_freq`` (relative), ``tol_damping`` (relative) and, where shapes exist,
  MAC ≥ ``tol_mac``. Stable poles are clustered in frequency; clusters found
  in at least ``min_fraction`` of the orders are modes (median f and ζ).
"""
import collections
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass, field
from statistics import median
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike

from diagnostics.robust import robust_sigma

if TYPE_CHECKING:
    from diagnostics.frf import CrossSpectra

Band = tuple[float, float]
# a stable pole of a stabilisation diagram: (f Hz, ζ, order index, shape or None)
PoleRow = tuple[float, float, int, Any]   # the shape: ndarray (l,) or None
# a sub-band fit's mode worth keeping: (own, centrality, mode, fit)
Candidate = tuple[bool, float, 'Mode', float]


@dataclass
class Mode:
    """An identified mode: frequency (Hz), damping ratio, complex shape over the channels.

    ``subspace`` (channels × multiplicity) spans the shapes when a repeated
    root (``multiplicity`` > 1) was found; ``support`` counts its stable poles.
    ``freq_std_hz`` and ``damping_std`` (select_modes): the scatter of its stable poles
    over the model orders; NaN where a method set none.
    """

    freq_hz: float
    damping_ratio: float
    shape: np.ndarray
    multiplicity: int = 1
    support: int = 0
    subspace: np.ndarray | None = field(default=None, repr=False)
    dominance: float = float('nan')   # FRF fits: share of the FRF at resonance it explains
    channels: np.ndarray | None = field(default=None, repr=False)   # shape entries measured (None:
    #                                   all; sensor health left the others out, zero there)
    # not fields: set after construction, kept when the FRF fit re-initialises a mode
    freq_std_hz = float('nan')
    damping_std = float('nan')

    def __post_init__(self) -> None:
        """Normalise the shape to unit length; the subspace defaults to the shape."""
        s = np.asarray(self.shape, dtype=complex)
        n = np.linalg.norm(s)
        self.shape = s / n if n > 0 else s
        if self.subspace is None:
            self.subspace = self.shape[:, None]


@dataclass
class StabilisationDiagram:
    """Poles per model order: orders, then per order freqs_hz, damping, shapes or None, stable flags."""

    orders: list[int]
    freqs_hz: list[np.ndarray]
    damping: list[np.ndarray]
    shapes: list[np.ndarray | None]
    stable: list[np.ndarray]


def mac(a: ArrayLike, b: ArrayLike) -> float:
    """Return the modal assurance criterion |aᴴb|² / (aᴴa · bᴴb) of two complex vectors, in [0, 1]."""
    a, b = np.asarray(a), np.asarray(b)
    den = np.vdot(a, a).real * np.vdot(b, b).real
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def subspace_mac(basis: ArrayLike, v: ArrayLike) -> float:
    """Return cos² of the angle between vector ``v`` and the span of ``basis`` columns.

    The MAC for a repeated root: 1 when v lies in the pair's plane, whatever the
    combination.
    """
    q, _ = np.linalg.qr(np.asarray(basis, dtype=complex))
    v = np.asarray(v, dtype=complex)
    nv = np.vdot(v, v).real
    return float(np.sum(np.abs(q.conj().T @ v) ** 2) / nv) if nv > 0 else 0.0


def poles_to_modal(lam: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Return (freq_hz, damping_ratio) arrays, shape of ``lam``, of continuous-time poles λ (rad/s)."""
    lam = np.asarray(lam)
    w = np.abs(lam)
    with np.errstate(invalid='ignore', divide='ignore'):
        return w / (2 * np.pi), np.where(w > 0, -lam.real / w, np.nan)


# LSCF's per-call constants, which repeat from window to window (the monitor fits the same
# sub-bands on the same lines at the same orders): the z-domain basis per frequency grid,
# the Toeplitz lag indices and the padded systems' masks per order set. Bounded (a basis
# at 421 lines and order 20 holds 140 kB; the short window's band follows the tracked
# modes, so its grids rarely repeat): a cleared cache only costs recomputation
_LSCF_CACHE_SIZE = 32
_LscfLayout = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
_lscf_basis_cache: dict[tuple[bytes, float, int], np.ndarray] = {}
_lscf_layout_cache: dict[tuple[tuple[int, ...], int], _LscfLayout] = {}


def _lscf_basis(freqs_hz: np.ndarray, dt: float, nmax: int) -> np.ndarray:
    """Return Ω^r = exp(iωΔt)^r, r = 0..nmax, shape (n_freq, nmax + 1), read-only."""
    key = (freqs_hz.tobytes(), float(dt), int(nmax))
    hit = _lscf_basis_cache.get(key)
    if hit is None:
        e1 = np.exp(1j * 2 * np.pi * freqs_hz * dt)
        om = np.cumprod(np.concatenate([np.ones((len(e1), 1)), np.repeat(e1[:, None], nmax, 1)],
                                       axis=1), axis=1)
        om.setflags(write=False)
        hit = om
        if len(_lscf_basis_cache) >= _LSCF_CACHE_SIZE:
            _lscf_basis_cache.clear()
        _lscf_basis_cache[key] = hit
    return hit


def _lscf_layout(orders: Sequence[int], nmax: int) -> _LscfLayout:
    """Return the index arrays of lscf_poles for model ``orders`` up to ``nmax``.

    They are |s − r| and s − r + nmax of the (nmax + 1)² Toeplitz blocks, the mask of each
    order's n × n system in the padded (len(orders), nmax, nmax) batch and of its
    right-hand side, the coefficient index of each companion first-row entry, and the
    companions' ones.
    """
    key = (tuple(orders), int(nmax))
    hit = _lscf_layout_cache.get(key)
    if hit is None:
        d = np.arange(nmax + 1)
        lag = d[None, :] - d[:, None]                                # s − r
        n = np.asarray(orders)[:, None]
        k = np.arange(nmax)[None, :]
        rows = k < n                                                 # (orders, nmax)
        system = rows[:, :, None] & rows[:, None, :]
        first = np.where(rows, n - 1 - k, 0)                         # a reversed
        ones = np.zeros((len(orders), nmax, nmax))
        for b, m in enumerate(orders):
            ones[b, np.arange(1, m), np.arange(m - 1)] = 1.0
        hit = (np.abs(lag), lag + nmax, system, rows, first, ones)
        if len(_lscf_layout_cache) >= _LSCF_CACHE_SIZE:
            _lscf_layout_cache.clear()
        _lscf_layout_cache[key] = hit
    return hit


def lscf_poles(freqs_hz: ArrayLike, H: ArrayLike, weights: ArrayLike, orders: Iterable[int],
               f_max_hz: float) -> list[np.ndarray]:
    """Return the poles of common-denominator LSCF fits of H for each model order.

    Parameters
    ----------
    freqs_hz : array_like, shape (n_freq,)
        Spectral lines (Hz).
    H : array_like, shape (n_freq, n_out)
        FRFs to fit.
    weights : array_like, shape (n_freq, n_out)
        Weights of the equation error (e.g. coherence / scale).
    orders : iterable of int
        Model orders.
    f_max_hz : float
        Top of the band (Hz): the time step is 1/(2·f_max_hz).

    Returns
    -------
    list of ndarray
        Continuous-time poles (rad/s, upper half plane), one array per order.
    """
    dt = 1.0 / (2.0 * f_max_hz)
    orders = list(orders)
    nmax = max(orders)
    Om = _lscf_basis(np.ascontiguousarray(freqs_hz, dtype=float), dt, nmax)
    abs_lag, lag_at, system, rows, first, ones = _lscf_layout(orders, nmax)
    # Leading blocks of the order-nmax matrices are the lower-order ones, and so are
    # the leading blocks of a Cholesky factor: with R_o = L Lᵀ and Z_o = L⁻¹ S_o,
    # S_kᵀ R_k⁻¹ S_k = Z[:k,:k]ᵀ Z[:k,:k] for every order at once.
    # Every block is Toeplitz (Ω^r conj Ω^s = Ω^(s−r) on the unit circle), so only the
    # 2K−1 lag sums are formed, O(n_out·n_freq·K) instead of the K×K products:
    #   R_o[r,s] = Σ_f w² cos((s−r)θ),  S_o[r,s] = −Re Σ_f w² H Ω^(s−r),
    #   T[r,s] = Σ_o Σ_f w²|H|² cos((s−r)θ)           (θ = ωΔt, w the weights)
    w2 = np.asarray(weights, float).T ** 2                           # (n_out, n_freq)
    Ht = np.asarray(H).T
    w2h = w2 * Ht
    pos = w2h @ Om                                                   # d = s − r ≥ 0
    neg = w2h @ Om.conj()                                            # d = s − r ≤ 0
    c = (w2 @ Om).real                                               # (n_out, K)
    t = np.sum((w2 * np.abs(Ht) ** 2) @ Om, axis=0).real
    R = c[:, abs_lag]
    # S's lags −nmax..nmax side by side (neg's reversed, then pos's), gathered at once
    S = -np.concatenate([neg.real[:, :0:-1], pos.real], axis=1)[:, lag_at]
    T_sum = t[abs_lag]
    R += 1e-12 * np.trace(R, axis1=1, axis2=2)[:, None, None] / R.shape[1] * np.eye(R.shape[1])
    L = np.linalg.cholesky(R)
    Zs = np.linalg.solve(L, S)                                       # (n_out, K, K)
    # M_k = T_k − Σ_o Z_o[:k,:k]ᵀ Z_o[:k,:k]: the row sums accumulate with k
    P = np.cumsum(np.einsum('ojr,ojs->jrs', Zs, Zs), axis=0)          # P[j]: rows ≤ j
    # all orders in one batched solve and one batched eigenvalue problem: order n's
    # system (the leading n × n block of its M) padded with the identity, its companion
    # matrix padded with zeros (whose zero eigenvalues the |z| > 0 test drops)
    n_ord = len(orders)
    M = T_sum[None] - P[orders]                                      # (orders, K, K)
    A = np.where(system, M[:, :nmax, :nmax], np.eye(nmax))
    rhs = np.where(rows, -M[np.arange(n_ord), :nmax, orders], 0.0)   # −M[:n, n]
    try:
        coef = np.linalg.solve(A, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        coef = np.full_like(rhs, np.nan)
        for b, n in enumerate(orders):
            try:
                coef[b, :n] = np.linalg.solve(A[b, :n, :n], rhs[b, :n])
            except np.linalg.LinAlgError:
                pass
    # companion of z^n + a_{n−1} z^(n−1) + … + a_0 (a = coef[:n]): first row −a reversed
    good = np.all(np.isfinite(coef), axis=1)
    C = ones.copy()
    C[:, 0, :] = np.where(rows, -coef[np.arange(n_ord)[:, None], first], 0.0)
    zs = np.linalg.eigvals(np.where(good[:, None, None], C, 0.0))
    absz = np.abs(zs)
    keep = (absz < 1) & (absz > 1e-12) & (zs.imag > 0) & good[:, None]
    lam = np.log(np.where(keep, zs, 1.0)) / dt
    return [lam[b][keep[b]] for b in range(n_ord)]


def lsfd_residues(freqs_hz: ArrayLike, H: np.ndarray, lam: ArrayLike) -> np.ndarray:
    """Return the residues r of H(ω) ≈ Σ r/(iω−λ) + r̃/(iω−λ*) + upper + lower residual.

    Parameters
    ----------
    freqs_hz : array_like, shape (n_freq,)
        Spectral lines (Hz).
    H : ndarray, shape (n_freq, n_out)
        FRFs.
    lam : array_like, shape (n_modes,)
        Continuous-time poles (rad/s).

    Returns
    -------
    ndarray, shape (n_modes, n_out)
        Complex residues, in the unit of H times rad/s.
    """
    jw = 1j * 2 * np.pi * np.asarray(freqs_hz)[:, None]
    lam = np.asarray(lam)[None, :]
    P = np.hstack([1 / (jw - lam), 1 / (jw - lam.conj()), np.ones_like(jw), 1 / jw ** 2])
    c, *_ = np.linalg.lstsq(P, H, rcond=None)
    r: np.ndarray = c[:lam.shape[1]]
    return r


def ssi_cov_poles(R: np.ndarray, dt_s: float, block_rows: int,
                  orders: Iterable[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return the SSI-cov poles and shapes per order from correlations R.

    Parameters
    ----------
    R : ndarray, shape (n_lags, l, l)
        Output correlations at lags m·dt_s; n_lags ≥ 2·block_rows.
    dt_s : float
        Lag step (s).
    block_rows : int
        Block rows i of the Hankel matrix.
    orders : iterable of int
        Model orders, ascending; those above (i−1)·l are left out.

    Returns
    -------
    list of (ndarray, ndarray)
        Per order: poles (rad/s, upper half plane), shape (n_poles,), and shapes,
        shape (l, n_poles).
    """
    i, l = int(block_rows), R.shape[1]
    if R.shape[0] < 2 * i:
        raise ValueError(f'{R.shape[0]} lags < 2 x {i} block rows')
    a = np.arange(i)
    Hk = R[a[:, None] + a[None, :] + 1]                     # (i, i, l, l)
    Hk = Hk.transpose(0, 2, 1, 3).reshape(i * l, i * l)
    # Left singular vectors from the symmetric eigenproblem H Hᵀ (cheaper than an SVD).
    ev, U = np.linalg.eigh(Hk @ Hk.T)
    ev, U = ev[::-1], U[:, ::-1]
    sq = np.sqrt(np.sqrt(np.clip(ev, 0, None)))          # s^½, s = √eig
    nmax = min(max(orders), (i - 1) * l)     # O↑ has (i−1)·l rows: orders beyond are rank-deficient
    O = U[:, :nmax] * sq[:nmax]
    # Nested orders from one QR: O↑[:, :n] = Q[:, :n] R[:n, :n], so A_n = R_n⁻¹ (Qᵀ O↓)[:n, :n].
    Q, Rq = np.linalg.qr(O[:-l])
    QtOd = Q.T @ O[l:]
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for n in orders:
        if n > nmax:
            break
        try:
            A = np.linalg.solve(Rq[:n, :n], QtOd[:n, :n])
            mu, psi = np.linalg.eig(A)
        except np.linalg.LinAlgError:
            # rank-deficient observability (a dead channel, fewer independent responses
            # than the order): no poles at this order
            out.append((np.zeros(0, complex), np.zeros((l, 0), complex)))
            continue
        keep = (mu.imag > 0) & (np.abs(mu) > 0)
        lam = np.log(mu[keep]) / dt_s
        out.append((lam, O[:l, :n] @ psi[:, keep]))
    return out


def stabilise(orders: Sequence[int], poles: Sequence[np.ndarray],
              shapes: Sequence[np.ndarray] | None = None, tol_freq: float = 0.005,
              tol_damping: float = 0.3, tol_mac: float = 0.9,
              band_hz: Band = (0.0, np.inf), max_damping: float = 0.2,
              bandwidth_fraction: float = 0.5) -> StabilisationDiagram:
    """Build the stabilisation diagram: mark each pole stable against the next lower order.

    The frequency tolerance is max(``tol_freq``, ``bandwidth_fraction``·ζ) relative: a
    mode's estimate scatters in proportion to its half-power bandwidth 2ζf, so a fixed
    tolerance that suits a lightly damped mode rejects a more damped one.

    Parameters
    ----------
    orders : sequence of int
        Model order of each entry of ``poles``.
    poles : sequence of ndarray
        Continuous-time poles (rad/s) per order.
    shapes : sequence of ndarray, shape (l, n_poles) each, optional
        Pole shapes per order (compared by MAC ≥ ``tol_mac``).
    band_hz : (float, float)
        Poles outside this band (Hz) are never stable.

    Returns
    -------
    StabilisationDiagram
    """
    # every order's poles at once: f, ζ and the band test elementwise, and the pairs of
    # each pole with the next lower order's in one comparison (a few hundred poles)
    sizes = [len(lam) for lam in poles]
    edges = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    lam_all = np.concatenate([np.asarray(lam, complex) for lam in poles]) if poles \
        else np.zeros(0, complex)
    f_all, z_all = poles_to_modal(lam_all)
    ok = (f_all >= band_hz[0]) & (f_all <= band_hz[1]) & (z_all > 0) & (z_all < max_damping)
    k = np.flatnonzero(ok)
    q_k = np.repeat(np.arange(len(poles)), sizes)[k]
    f, z = f_all[k], z_all[k]
    # Stable if ANY pole of the lower order agrees in f, ζ (and shape): with a repeated
    # root two poles sit at one frequency, and the nearest in frequency may be the
    # partner with the other shape.
    tol = np.maximum(tol_freq, bandwidth_fraction * z)
    good = (q_k[None, :] == q_k[:, None] - 1) & \
        (np.abs(f[None, :] - f[:, None]) <= (tol * f)[:, None]) & \
        (np.abs(z[None, :] - z[:, None]) <= tol_damping * z[:, None])
    for q in range(1, len(poles) if shapes is not None else 0):
        rows, cols = np.flatnonzero(q_k == q), np.flatnonzero(q_k == q - 1)
        if not (len(rows) and len(cols)):
            continue
        assert shapes is not None   # the loop runs only with shapes
        a, ps = shapes[q][:, k[rows] - edges[q]], shapes[q - 1][:, k[cols] - edges[q - 1]]
        pair = good[np.ix_(rows, cols)]
        num = np.abs(a.conj().T @ ps) ** 2
        den = np.outer(np.sum(np.abs(a) ** 2, axis=0), np.sum(np.abs(ps) ** 2, axis=0))
        near = pair.copy()
        pair &= num >= tol_mac * den
        # A repeated root's shapes are any basis of its plane, different at each
        # order: compare with the plane of the lower order's poles there instead.
        for r in np.flatnonzero((near.sum(axis=1) >= 2) & ~pair.any(axis=1)):
            if subspace_mac(ps[:, near[r]], a[:, r]) >= tol_mac:
                pair[r, np.flatnonzero(near[r])[0]] = True
        good[np.ix_(rows, cols)] = pair
    stable = np.zeros(len(f_all), bool)
    stable[k[good.any(axis=1)]] = True
    spans = [slice(a, b) for a, b in zip(edges[:-1].tolist(), edges[1:].tolist())]
    return StabilisationDiagram(list(orders[:len(poles)]), [f_all[s] for s in spans],
                                [z_all[s] for s in spans],
                                [None] * len(poles) if shapes is None else list(shapes[:len(poles)]),
                                [stable[s] for s in spans])


def select_modes(diagram: StabilisationDiagram, min_fraction: float = 0.4,
                 cluster_tol: float = 0.005, min_count: int = 3, max_spread: float = 0.002,
                 bandwidth_fraction: float = 0.5, distinct_mac: float = 0.9) -> list[Mode]:
    """Select the modes: cluster stable poles by frequency (_density_clusters).

    A cluster seen in at least ``min_fraction`` of the orders is a mode (median frequency and damping; shape from the
    highest-order member nearest the median; subspace over members for repeated roots).
    A physical pole barely moves with the order; a cluster whose interquartile frequency
    range exceeds ``max_spread`` (relative) is a noise pole wandering with it, and dropped.
    Both tolerances grow with the damping as in ``stabilise`` (cluster gap
    ``bandwidth_fraction``·ζ, spread half that): a more damped mode's poles scatter more.
    Each mode carries ``freq_std_hz`` and ``damping_std``: the scatter of its stable poles
    over the model orders (1.4826 × median absolute deviation), an uncertainty of the
    estimate within this window.
    """
    rows: list[PoleRow] = []
    for q, (f, z, s, st) in enumerate(zip(diagram.freqs_hz, diagram.damping,
                                          diagram.shapes, diagram.stable)):
        fl, zl = f.tolist(), z.tolist()
        for k, stable in enumerate(st.tolist()):
            if stable:
                rows.append((fl[k], zl[k], q, None if s is None else s[:, k]))
    if not rows:
        return []
    n_orders = max(1, len(diagram.orders) - 1)
    need = max(min_count, int(np.ceil(min_fraction * n_orders)))
    groups = _density_clusters(rows, need, cluster_tol, bandwidth_fraction)
    modes: list[Mode] = []
    for g in groups:
        m = _cluster_mode(g, need, max_spread, bandwidth_fraction)
        if m is None:
            # too wide for one pole: two close modes whose poles one neighbourhood
            # took together (1.2 % apart at 1.5 % damping) are two modes if the halves
            # are each narrow and see different shapes (the channels tell them apart)
            parts = _close_pair(g, need)
            found = [_cluster_mode(p, need, max_spread, bandwidth_fraction) for p in parts]
            pair = [p for p in found if isinstance(p, Mode)]
            if len(found) == 2 and len(pair) == 2 and \
                    mac(pair[0].shape, pair[1].shape) < distinct_mac:
                modes += pair
        elif m:
            modes.append(m)
    return modes


def _close_pair(group: list[PoleRow], need: int) -> list[list[PoleRow]]:
    """Split a cluster's poles (f, ζ, order, shape) in two by frequency, the best way.

    Least within-part variance (1-D 2-means), as two lists each with poles of ``need``
    orders; [] when none (no shapes, too few poles).
    """
    g = sorted(group, key=lambda r: r[0])
    if len(g) < 2 * need or g[0][3] is None:
        return []
    f = np.array([r[0] for r in g])
    c1, c2 = np.cumsum(f), np.cumsum(f * f)
    k = np.arange(1, len(f))
    n2 = len(f) - k
    cost = (c2[k - 1] - c1[k - 1] ** 2 / k) + (c2[-1] - c2[k - 1] - (c1[-1] - c1[k - 1]) ** 2 / n2)
    cut = int(k[np.argmin(cost)])
    parts = [g[:cut], g[cut:]]
    return parts if all(len({r[2] for r in p}) >= need for p in parts) else []


def _cluster_mode(g: list[PoleRow], need: int, max_spread: float,
                  bandwidth_fraction: float) -> Mode | Literal[False] | None:
    """Return the mode of one cluster of stable poles (select_modes).

    None when its frequencies spread too far for one pole, False when too few orders
    hold it.
    """
    # medians and quartiles of a few dozen poles in plain Python (statistics.median,
    # _quartile: the values numpy's median and linear percentile give, at a tenth of
    # their call cost)
    orders_in = [r[2] for r in g]
    n_distinct = len(set(orders_in))
    if n_distinct < need:
        return False
    f = sorted(r[0] for r in g)
    fm, zm = median(f), median([r[1] for r in g])
    q75, q25 = _quartile(f, 0.75), _quartile(f, 0.25)
    if q75 - q25 > max(max_spread, 0.5 * bandwidth_fraction * min(zm, 0.05)) * fm:
        return None
    top = max(orders_in)
    best = min((r for r in g if r[2] == top), key=lambda r: abs(r[0] - fm))
    shape = best[3] if best[3] is not None else np.zeros(0)
    mult = 1
    sub: np.ndarray | None = None
    per_order = median(collections.Counter(orders_in).values())
    if shape.size and per_order >= 2:
        # Repeated root: two (or more) poles per order; span their shapes.
        S = np.array([r[3] / np.linalg.norm(r[3]) for r in g if r[2] >= top - 4]).T
        u, sv, _ = np.linalg.svd(S, full_matrices=False)
        mult = int(max(1, min(np.sum(sv > 0.3 * sv[0]), int(per_order))))
        if mult > 1:
            sub = u[:, :mult]
    m = Mode(fm, zm, shape, multiplicity=mult, support=n_distinct, subspace=sub)
    m.freq_std_hz = robust_sigma(f, fm)
    m.damping_std = robust_sigma([r[1] for r in g], zm)
    return m


def _quartile(values: Sequence[float], p: float) -> float:
    """Return numpy.percentile(values, 100·p) of a sorted non-empty list, linear method.

    Between positions ⌊p(n−1)⌋ and the next, interpolated from the nearer end as numpy
    does.
    """
    pos = p * (len(values) - 1)
    k = int(pos)
    t = pos - k
    a, b = values[k], values[min(k + 1, len(values) - 1)]
    return float(b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t)


def _density_clusters(rows: list[PoleRow], need: int, cluster_tol: float,
                      bandwidth_fraction: float) -> list[list[PoleRow]]:
    """Cluster stable poles (rows of (f, ζ, order index, shape)) by density, not by chaining.

    The frequency whose ±tol neighbourhood (tol = max(cluster_tol,
    bandwidth_fraction·ζ) relative) holds poles of the most distinct orders seeds a
    cluster, re-centred once on its median; its poles are removed and the next densest
    is taken, while one holds poles of at least ``need`` orders. A stray pole between two
    modes cannot chain them into one cluster, nor drag a cluster's spread.
    """
    f = np.array([r[0] for r in rows])
    z = np.clip(np.array([r[1] for r in rows]), 0.0, 0.05)
    q = np.array([r[2] for r in rows])
    # distinct orders of a neighbourhood: popcount of the OR of its poles' order bits
    bits = np.left_shift(np.int64(1), q) if q.max() < 63 else None
    free = np.ones(len(rows), bool)
    groups: list[list[PoleRow]] = []
    while free.sum() >= need:
        idx = np.flatnonzero(free)
        fi = f[idx]
        tol = np.maximum(cluster_tol, bandwidth_fraction * z[idx]) * fi
        near = np.abs(fi[None, :] - fi[:, None]) <= tol[:, None]
        if bits is not None:
            counts = np.bitwise_count(np.bitwise_or.reduce(
                np.where(near, bits[idx][None, :], 0), axis=1))
        else:
            counts = np.array([len(set(q[idx[row]])) for row in near])
        best = int(np.argmax(counts))
        if counts[best] < need:
            break
        members = idx[near[best]]
        centre = median(f[members].tolist())
        width = max(cluster_tol, bandwidth_fraction * median(z[members].tolist())) * centre
        members = idx[np.abs(fi - centre) <= width]
        if len(set(q[members].tolist())) < need:
            members = idx[near[best]]
        free[members] = False
        groups.append([rows[k] for k in members])
    groups.sort(key=lambda g: median([r[0] for r in g]))
    return groups


def split_band(freqs_hz: ArrayLike, band_hz: Band, max_lines: int = 600, min_lines: int = 60,
               ratio: float = 4.0, overlap: float = 0.2
               ) -> list[tuple[float, float, float, float]]:
    """Return the sub-bands of ``band_hz`` (Hz): list of (fit_lo, fit_hi, core_lo, core_hi) (Hz).

    Core edges grow geometrically (top/bottom ≤ ``ratio``: LSCF's z-domain basis
    Ω = exp(iωΔt), Δt = 1/(2·top), resolves poles near the bottom of a band only when the
    band is not many octaves wide), each core holding between ``min_lines`` (enough
    equations for the model order) and ``max_lines`` spectral lines. Neighbouring fits
    overlap by ``overlap`` of a core's width, so a mode on a core edge is fitted inside a
    band; each mode is kept from the band whose core holds it.
    """
    f = np.asarray(freqs_hz)
    df = float(f[1] - f[0]) if len(f) > 1 else 1.0
    lo, hi = float(band_hz[0]), float(band_hz[1])
    edges = [lo]
    while edges[-1] < hi:
        e = edges[-1]
        nxt = min(max(e * ratio, e + min_lines * df), e + max_lines * df)
        if hi - nxt < min_lines * df:
            nxt = hi                     # no sliver of a band at the top
        edges.append(min(nxt, hi))
    out: list[tuple[float, float, float, float]] = []
    for a, b in zip(edges[:-1], edges[1:]):
        w = b - a
        out.append((max(lo, a - overlap * w), min(hi, b + overlap * w), a, b))
    return out


def identify_frf(spectra: 'CrossSpectra', inp: int | Sequence[int], outs: Sequence[int],
                 band_hz: Band, max_order: int = 20, min_order: int = 4, freq_stride: int = 2,
                 max_lines: int = 600, min_coherence: float = 0.5, min_dominance: float = 0.1,
                 skip: Collection[Band] = (), band_counts: dict[Band, int] | None = None,
                 **select_kw: Any) -> tuple[list[Mode], StabilisationDiagram]:
    """Identify the modes from the H1 FRFs input(s)→responses of a CrossSpectra window.

    LSCF + LSFD. ``inp`` is one input channel index or a list of them (several measured inputs: the
    FRF matrix H = G_yx G_xx⁻¹, CrossSpectra.frf, every input→response column fitted
    with one common denominator; the coherence is each response's multiple coherence).

    ``band_hz`` = (f_lo, f_hi) is the fitted band; every ``freq_stride``-th line is fitted
    (neighbouring lines of a Hann-windowed spectrum are strongly correlated, so this
    halves the work at little loss). A band of more than ``max_lines`` lines is fitted in
    overlapping sub-bands (split_band), each with its own LSCF time step 1/(2·top): one
    low-order common-denominator fit over a wide, mostly empty band spends its poles on
    noise. A sub-band in which no line reaches coherence ``min_coherence`` on any
    response (averaged over 5 lines) is skipped: there the response is not driven by the measured input above the
    noise, so it holds no mode LSCF could identify. A mode whose own term explains less
    than ``min_dominance`` of the FRF's energy at its resonance (modal_dominance) is a
    numerical pole of the fit, dropped. Sub-bands whose core
    (core_lo, core_hi) is in ``skip`` are not fitted; ``band_counts`` (a dict), if given,
    receives the number of modes kept per fitted core. Returns (modes, diagram of the
    sub-band with the most modes).
    """
    found: list[Candidate] = []
    best = (-1, StabilisationDiagram([], [], [], [], []))
    inps: list[Any] = [inp] if np.ndim(inp) == 0 else list(cast(Sequence[int], inp))
    f_all = spectra.freqs_hz
    inb = np.flatnonzero((f_all >= band_hz[0]) & (f_all <= band_hz[1]))
    if len(inb) < 2:
        return [], best[1]
    # FRFs and coherences once for the lines of the sub-bands fitted (every sub-band cuts
    # its lines from them; a skipped one's lines are left at zero, never read)
    f = f_all[inb]
    bands = split_band(f, band_hz, max_lines)
    need = np.zeros(len(f), bool)
    for lo, hi, core_lo, core_hi in bands:
        if (core_lo, core_hi) not in skip:
            need |= (f >= lo) & (f <= hi)
    H = np.zeros((len(f), len(outs), len(inps)), complex)
    coh = np.zeros((len(f), len(outs)))
    if need.any():
        H[need], coh[need] = spectra.frf(inps, outs, inb[need])
    # smoothed over 5 lines: a mode's coherent peak spans its bandwidth, a chance
    # high value of a few-average estimate is one line ('full' cut to the band's lines:
    # 'same' returns 5 values for a band of fewer than 5 lines, as a short window's band
    # around one low mode can be)
    coh_max = np.convolve(np.max(coh, axis=1), np.ones(5) / 5, 'full')[2:2 + len(f)]
    for lo, hi, core_lo, core_hi in bands:
        if (core_lo, core_hi) in skip:
            continue
        if not np.any(coh_max[(f >= core_lo) & (f <= core_hi)] >= min_coherence):
            if band_counts is not None:
                band_counts[(core_lo, core_hi)] = 0
            continue
        modes, diagram = _identify_frf_band(f, H, coh, (lo, hi), max_order, min_order,
                                            freq_stride, **select_kw)
        last = core_hi >= band_hz[1]
        n_kept = 0
        for cand in _band_candidates(modes, lo, hi, core_lo, core_hi, last, fit=lo):
            # on the gearbox's lowest sub-band (the rigid-body mass line, no structural mode)
            # numerical poles came and went with a dominance below 0.003, the structural
            # modes above 0.95
            if not cand[2].dominance < min_dominance:
                found.append(cand)
                n_kept += 1
        if band_counts is not None:
            band_counts[(core_lo, core_hi)] = n_kept
        if n_kept > best[0]:
            best = (n_kept, diagram)
    merged = _merge_band_modes(found)
    return sorted(merged, key=lambda m: m.freq_hz), best[1]


def _identify_frf_band(f_all: np.ndarray, H_all: np.ndarray, coh_all: np.ndarray,
                       band_hz: Band, max_order: int, min_order: int, freq_stride: int,
                       **select_kw: Any) -> tuple[list[Mode], StabilisationDiagram]:
    """Fit LSCF + LSFD on the lines of ``band_hz``.

    H_all (n_freq, n_out, n_in), coh_all (n_freq, n_out) multiple coherences. Every input→response FRF is one column of the
    common-denominator fit (all share the poles); a mode's shape over the responses is
    the dominant left singular vector of its residue matrix (n_out × n_in), the column
    itself with one input.
    """
    inb = (f_all >= band_hz[0]) & (f_all <= band_hz[1])
    sel = np.flatnonzero(inb)[::max(1, int(freq_stride))]
    if len(sel) < 2 * max_order:
        sel = np.flatnonzero(inb)
    if len(sel) <= max_order + 1:
        return [], StabilisationDiagram([], [], [], [], [])
    n_out, n_in = H_all.shape[1], H_all.shape[2]
    f = f_all[sel]
    H = H_all[sel].reshape(len(sel), n_out * n_in)          # columns (response, input)
    coh = np.repeat(coh_all[sel], n_in, axis=1)
    scale = np.sqrt(np.mean(np.abs(H) ** 2, axis=0))
    scale[scale == 0] = 1.0
    W = coh / scale
    orders = list(range(min_order, max_order + 1, 2))
    poles = lscf_poles(f, H, W, orders, band_hz[1])
    diagram = stabilise(orders, poles, None, band_hz=band_hz)
    modes = select_modes(diagram, **select_kw)
    if modes:
        # Pole per mode: the stable pole nearest the cluster median at the highest order.
        lam = np.array([_pole_near(diagram, poles, m) for m in modes])
        res = lsfd_residues(f, H, lam)
        for m, r, p in zip(modes, res, lam):
            shape = r if n_in == 1 else \
                np.linalg.svd(r.reshape(n_out, n_in), full_matrices=False)[0][:, 0]
            Mode.__init__(m, m.freq_hz, m.damping_ratio, shape, m.multiplicity, m.support)
            m.dominance = modal_dominance(f, H, p, r)
    return modes, diagram


def _pole_near(diagram: StabilisationDiagram, poles: Sequence[np.ndarray], mode: Mode) -> Any:
    """Return the stable pole nearest the mode's frequency, from the highest order down."""
    best, err = None, np.inf
    for q in range(len(poles) - 1, -1, -1):
        f, st = diagram.freqs_hz[q], diagram.stable[q]
        for k in np.flatnonzero(st):
            e = abs(f[k] - mode.freq_hz)
            if e < err:
                best, err = poles[q][k], e
        if best is not None and err <= 0.002 * mode.freq_hz:
            break
    return best


def modal_dominance(freqs_hz: ArrayLike, H: np.ndarray, lam: complex, residues: ArrayLike) -> float:
    """Return how much of the measured FRF the mode's own term explains at its resonance.

    Σ_o |r_o/(iω−λ) + r_o*/(iω−λ*)|² / Σ_o |H_o(iω)|² over the lines within its half-power
    band ω₀(1 ± ζ) (at least the nearest line). A structural mode dominates the FRF at its
    own resonance (≈ 1, less with a close strong neighbour); a pole that only helps the
    rational fit follow a smooth curve (a mass line, a band edge) explains little of it.

    Parameters
    ----------
    freqs_hz : array_like, shape (n_freq,)
        Spectral lines (Hz).
    H : ndarray, shape (n_freq, n_out)
        Measured FRFs.
    lam : complex
        The mode's continuous-time pole (rad/s).
    residues : array_like, shape (n_out,)
        Its residues (lsfd_residues).

    Returns
    -------
    float
        The energy ratio, ≈ 1 for a structural mode, 0 when H is zero there.
    """
    f = np.asarray(freqs_hz)
    f0s, zs = poles_to_modal(np.array([lam]))
    f0, z = float(f0s[0]), float(np.clip(zs[0], 1e-3, 0.2))
    k = np.flatnonzero(np.abs(f - f0) <= z * f0)
    if not len(k):
        k = np.array([int(np.argmin(np.abs(f - f0)))])
    jw = 1j * 2 * np.pi * f[k][:, None]
    r = np.asarray(residues)[None, :]
    term = r / (jw - lam) + r.conj() / (jw - np.conj(lam))
    den = float(np.sum(np.abs(H[k]) ** 2))
    return float(np.sum(np.abs(term) ** 2) / den) if den > 0 else 0.0


def _band_candidates(modes: list[Mode], lo: float, hi: float, core_lo: float, core_hi: float,
                     last: bool, fit: float) -> list[Candidate]:
    """Return (own, centrality, mode, fit) of a sub-band fit's modes worth keeping.

    Those are the modes in its core (own) and those well inside its fit (half the overlap from its edges: a mode just
    below a core edge that the core's own fit missed is seen there by the neighbour).
    Centrality is the distance to the nearer fit edge, as a fraction of the fit's width in
    log frequency: a pole near a fit edge is the least reliable. ``fit`` names the fit.
    """
    inner = (lo + 0.5 * (core_lo - lo), hi - 0.5 * (hi - core_hi))
    width = np.log(hi / lo) if lo > 0 else 1.0
    out: list[Candidate] = []
    for m in modes:
        f = m.freq_hz
        own = core_lo <= f < core_hi or (last and f == core_hi)
        if own or inner[0] <= f <= inner[1]:
            c = min(np.log(f / lo) if lo > 0 else width, np.log(hi / f)) / width
            out.append((own, float(c), m, fit))
    return out


def _merge_band_modes(cands: list[Candidate], distinct_mac: float = 0.9) -> list[Mode]:
    """Keep one estimate per mode from overlapping sub-band fits.

    Two estimates within a
    half-power bandwidth (2ζ of the more damped, at least 1 %) are one mode, unless one
    fit found both with shapes that differ (MAC < ``distinct_mac``): its clustering had
    already told two close modes apart (two 2 %-damped modes 2 % apart share most of their
    bandwidth), and only the fits' overlap makes two estimates of one mode. The estimate
    kept is the one stable over the most model orders (a physical pole persists with the
    order; a pole distorted by a fit's edge does less), then the one in its own core,
    then the most central. Sorted by frequency.
    """
    def zeta(m: Mode) -> float:
        return min(max(m.damping_ratio, 0.0), 0.05) if np.isfinite(m.damping_ratio) else 0.0

    def one_mode(m: Mode, fit: float, k: Mode, kfit: float) -> bool:
        if abs(m.freq_hz - k.freq_hz) > max(0.01, 2.0 * max(zeta(m), zeta(k))) * k.freq_hz:
            return False
        told_apart = (fit == kfit and m.shape.size and m.shape.size == k.shape.size
                      and mac(m.shape, k.shape) < distinct_mac)
        return not told_apart
    kept: list[tuple[Mode, float]] = []
    for own, c, m, fit in sorted(cands, key=lambda x: (-x[2].support, not x[0], -x[1])):
        if not any(one_mode(m, fit, k, kfit) for k, kfit in kept):
            kept.append((m, fit))
    return sorted((m for m, _ in kept), key=lambda m: m.freq_hz)


def choose_decimation(nperseg: int, sample_rate_hz: float, f_hi_hz: float,
                      margin: float = 1.25) -> int:
    """Return the largest integer D with nperseg % (2D) == 0 and fs/(2D) ≥ margin·f_hi."""
    best = 1
    for d in range(1, nperseg // 2 + 1):
        if nperseg % (2 * d) == 0 and sample_rate_hz / (2 * d) >= margin * f_hi_hz:
            best = d
    return best


def ssi_bands(band_hz: Band, sample_rate_hz: float, nfft: int, max_lag: int, block_rows: int,
              ratio: float = 4.0, overlap: float = 0.5, min_rows: int = 8
              ) -> list[tuple[float, float, float, float, int, int]]:
    """Return the sub-bands for multi-rate SSI-cov: (fit_lo, fit_hi, core_lo, core_hi, D, rows).

    Frequencies in Hz, D the decimation, rows the block rows.

    Cores are walked down from the top of ``band_hz``, each at most ``ratio`` wide
    (top/bottom); each fit reaches ``overlap`` of the core beyond its edges. A core is
    analysed at the largest decimation D whose Nyquist fs/(2D) is above the fit with
    choose_decimation's margin, so a low mode spans many lag steps (its discrete pole
    exp(λ·D/fs) sits away from z = 1, where the shift-invariance estimate is poorly
    conditioned) and the modes above the fit are filtered out; the block rows are cut to
    keep every lag 2·rows·D within ``max_lag`` samples (the correlation estimate's
    reliable lags), D is lowered when that would leave fewer than ``min_rows``.
    """
    lo, hi = float(band_hz[0]), float(band_hz[1])
    out: list[tuple[float, float, float, float, int, int]] = []
    core_hi = hi
    while True:
        core_lo = max(lo, core_hi / ratio)
        if core_hi / core_lo < 1.5 and core_lo > lo:   # no sliver at the bottom
            core_lo = lo
        fit_lo, fit_hi = max(lo, core_lo / (1 + overlap)), min(hi, core_hi * (1 + overlap))
        d = choose_decimation(nfft, sample_rate_hz, fit_hi)
        while d > 1 and max_lag // (2 * d) < min_rows:
            d = max(k for k in range(1, d) if nfft % (2 * k) == 0)
        rows = int(max(min_rows, min(block_rows, max_lag // (2 * d))))
        out.append((fit_lo, fit_hi, core_lo, core_hi, d, rows))
        if core_lo <= lo:
            return out
        core_hi = core_lo


def identify_ssi(spectra: 'CrossSpectra', outs: Iterable[int], band_hz: Band,
                 block_rows: int = 24, max_order: int = 40, min_order: int = 4,
                 ratio: float = 16.0, min_fraction: float = 0.6,
                 **select_kw: Any) -> tuple[list[Mode], StabilisationDiagram]:
    """Identify output-only modes from a CrossSpectra window by SSI-cov.

    SSI-cov runs on correlations decimated to just above each sub-band (ssi_bands; an ideal low-pass in the spectrum), one estimate
    per mode from the overlapping fits (_merge_band_modes). A mode must be stable in
    ``min_fraction`` of the orders (select_modes): the orders run to 40 whatever the
    channel count, far above twice the modes of a sub-band, where noise poles stay stable
    over part of them. Returns (modes, diagram of the sub-band with the most modes).
    """
    outs = list(outs)
    # reliable lags: where the data window's lag taper is still >= 1/2 (boxcar segments:
    # half the segment), at most the stored spectrum's resolution allows
    max_lag = int(np.count_nonzero(spectra.lag_window >= 0.5))
    found: list[Candidate] = []
    best = (-1, StabilisationDiagram([], [], [], [], []))
    bands = ssi_bands(band_hz, spectra.sample_rate_hz, spectra.nfft, max_lag, block_rows,
                      ratio)
    for k, (lo, hi, core_lo, core_hi, d, rows) in enumerate(bands):
        if spectra.nfft // (2 * d) >= len(spectra.freqs_hz):
            d = 1          # too few stored bins for this decimation (cannot happen when the
            #                accumulator keeps the band's top as the monitor sets it)
        R, dt = spectra.correlation(outs, 2 * rows + 1, d)
        orders = list(range(min_order, max_order + 1, 2))
        res = ssi_cov_poles(R, dt, rows, orders)
        diagram = stabilise(orders[:len(res)], [r[0] for r in res], [r[1] for r in res],
                            band_hz=(lo, hi))
        # min_fraction 0.6: noise poles stable over 40-60 % of the orders came and went beside
        # the modes of scipy chains at 100 Hz and 1 kHz (false WARNs as splits of a baseline
        # mode); those chains' and pyOMA2's example's modes stay stable over more than 60 %
        cands = _band_candidates(select_modes(diagram, min_fraction=min_fraction, **select_kw),
                                 lo, hi, core_lo, core_hi, k == 0, fit=k)
        found += cands
        if len(cands) > best[0]:
            best = (len(cands), diagram)
    return _merge_band_modes(found), best[1]
