"""Measured values of roller-integrated compaction control (ARCHITECTURE §7).

All functions take plain arrays of one measurement window and return SI
numbers (kB in MN/m as the industry quotes it).
"""
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from cm_base.arrays import BoolArray, FloatArray, IntArray
from compactor_sim.soil import SoilGrid


TWO_PI = 2.0 * np.pi

# Operating modes of a vibratory drum (Adam & Kopf's classification of drum motion):
# 0 continuous contact, 1 partial lift-off (every cycle alike), 2 double jump (every
# other cycle, period 2/f), 3 chaotic (no period). As published in compactor/state.
MODES = ('contact', 'partial lift-off', 'double jump', 'chaotic')
CONTACT, LIFTOFF, DOUBLE_JUMP, CHAOTIC = range(4)


def whole_cycles(phase_rad: ArrayLike,
                 even: bool = False) -> tuple[BoolArray, float, float] | None:
    """Select the samples that cover whole exciter cycles, phase 2πk0 .. 2πk1.

    A roller's instrument analyses whole cycles of the eccentric; over a
    fraction of a cycle the harmonics leak into each other. ``even`` keeps an
    even number of cycles (the f/2 line falls on a bin then). None if the
    window holds fewer than one cycle (two with ``even``); else (mask, φ0, φ1).
    """
    ph = np.asarray(phase_rad, dtype=float)
    k0, k1 = int(np.ceil(ph[0] / TWO_PI - 1e-9)), int(np.floor(ph[-1] / TWO_PI + 1e-9))
    if even and (k1 - k0) % 2:
        k1 -= 1
    if k1 - k0 < (2 if even else 1):
        return None
    return (ph >= k0 * TWO_PI - 1e-9) & (ph < k1 * TWO_PI - 1e-9), k0 * TWO_PI, k1 * TWO_PI


def harmonic_amplitudes(accel_m_s2: ArrayLike, phase_rad: ArrayLike,
                        orders: Sequence[float] = (1.0, 2.0)) -> list[float]:
    """Return the amplitudes (m/s²) of the drum acceleration at multiples of the exciter frequency.

    Synchronous demodulation with the exciter phase φ(t) over the whole
    exciter cycles in the window (an even number when an order is not an
    integer), Hann-weighted in phase:
        A(k·f) = 2·|Σ w·a·exp(−i·k·φ)| / Σ w,   w = sin²(π·(φ − φ0)/(φ1 − φ0)).
    Every order then sits on a bin, and the Hann window's transform vanishes
    at whole bins two or more away, so one line does not leak into another
    (with fewer than 4 cycles, 2 for integer orders, the weights are uniform)
    (stays so when f drifts within the window: the weights follow φ). NaN
    if the window holds too few cycles.
    """
    even = any(k % 1.0 for k in orders)
    ph = np.asarray(phase_rad, dtype=float)
    span = whole_cycles(ph, even)
    if span is None:
        return [float('nan')] * len(orders)
    sel, ph0, ph1 = span
    a, ph = np.asarray(accel_m_s2, dtype=float)[sel], ph[sel]
    cycles = int(round((ph1 - ph0) / TWO_PI))
    if cycles >= (4 if even else 2):
        w = np.sin(np.pi * (ph - ph0) / (ph1 - ph0)) ** 2
    else:   # the Hann main lobe would reach the next line: plain whole cycles
        w = np.ones_like(ph)
    sw = w.sum()
    a = a - (w * a).sum() / sw
    return [2.0 * abs((w * a * np.exp(-1j * k * ph)).sum()) / sw for k in orders]


def cmv(accel_m_s2: ArrayLike, phase_rad: ArrayLike) -> float:
    """Return the Compaction Meter Value CMV = 300·A(2f)/A(f) (Geodynamik), dimensionless.

    Rises as the ground stiffens and the drum starts to lift off: the contact
    force is clipped, which puts energy into the 2nd harmonic. Whole cycles only.
    """
    a1, a2 = harmonic_amplitudes(accel_m_s2, phase_rad, (1.0, 2.0))
    return 300.0 * a2 / a1 if a1 > 0 else float('nan')


def subharmonic_ratio(accel_m_s2: ArrayLike, phase_rad: ArrayLike) -> float:
    """Return A(f/2)/A(f) over an even number of cycles.

    Large when the drum jumps every other cycle (double jump).
    """
    a_half, a1 = harmonic_amplitudes(accel_m_s2, phase_rad, (0.5, 1.0))
    return a_half / a1 if a1 > 0 else float('nan')


def impacts(drum_z_m: ArrayLike, contact_force_n: ArrayLike,
            phase_rad: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Find the drum's impacts in a window.

    One per deflection peak, as a roller's instrument reads kB at maximum deflection
    (Ammann ACE).

    Peaks are the local maxima of the drum deflection z at least half an
    exciter cycle apart (in double jump the drum strikes every other cycle;
    the cycles then hold one peak per two). For each peak the reference is
    the lowest deflection since the previous peak, or, if the drum lifted off
    there, its touch-down (the last sample off the ground before the peak).
    At both points the drum velocity is zero or the force is, so the dashpot
    drops out: kB = (F(z_max) − F_ref)/(z_max − z_ref), the secant of the
    loading branch. Returns arrays (kB MN/m, peak force N, spacing to the
    previous peak in exciter cycles, deflection z_max − z_ref in m); the
    first peak has no reference.
    """
    from scipy.signal import find_peaks
    z = np.asarray(drum_z_m, dtype=float)
    f = np.asarray(contact_force_n, dtype=float)
    ph = np.asarray(phase_rad, dtype=float)
    empty = (np.zeros(0),) * 4
    if z.size < 8 or ph[-1] <= ph[0]:
        return empty
    per_cycle = TWO_PI * (z.size - 1) / (ph[-1] - ph[0])
    peaks, _ = find_peaks(z, distance=max(1, int(0.5 * per_cycle)))
    kb: list[float] = []
    fpk: list[float] = []
    spacing: list[float] = []
    deflection: list[float] = []
    for p0, p1 in zip(peaks[:-1], peaks[1:]):
        lo = p0 + int(np.argmin(z[p0:p1 + 1]))
        air = np.flatnonzero(f[lo:p1] <= 0.0)
        ref = lo + int(air[-1]) if air.size else lo
        dz = z[p1] - z[ref]
        if dz <= 1e-7 or f[p1] <= 0.0:      # a peak in the air is no impact
            continue
        kb.append((f[p1] - max(f[ref], 0.0)) / dz * 1e-6)
        fpk.append(f[lo:p1 + 1].max())
        spacing.append((ph[p1] - ph[p0]) / TWO_PI)
        deflection.append(dz)
    return np.array(kb), np.array(fpk), np.array(spacing), np.array(deflection)


def operating_mode(drum_z_m: ArrayLike, contact_force_n: ArrayLike,
                   phase_rad: ArrayLike) -> int:
    """Classify the operating mode of the drum over a window (index into MODES).

    contact: the drum never leaves the ground. Otherwise, from the impacts:
    partial lift-off: one impact per exciter cycle, all alike (peak forces
    within 15 %); double jump: one impact per two cycles, or impacts
    alternating strong/weak by more than 20 % (period doubling, the f/2
    line); chaotic: neither period (spacing or peak forces scatter).
    """
    f = np.asarray(contact_force_n, dtype=float)
    if not np.any(f <= 0.0):
        return CONTACT
    _, pk, gap, _ = impacts(drum_z_m, f, phase_rad)
    if pk.size < 2:
        return CHAOTIC if pk.size == 0 else LIFTOFF
    mean = max(pk.mean(), 1e-9)
    scatter = pk.std() / mean
    gap_med = float(np.median(gap))
    regular = np.ptp(gap) < 0.3
    if regular and abs(gap_med - 1.0) < 0.25 and scatter < 0.15:
        return LIFTOFF
    if regular and abs(gap_med - 2.0) < 0.25 and scatter < 0.15:
        return DOUBLE_JUMP
    if pk.size >= 4 and abs(gap_med - 1.0) < 0.25:
        even, odd = pk[0::2], pk[1::2]
        spread = np.sqrt((even.var() * even.size + odd.var() * odd.size) / pk.size) / mean
        if abs(even.mean() - odd.mean()) / mean > 0.2 and spread < 0.15:
            return DOUBLE_JUMP
    return CHAOTIC


def drum_stiffness_mn_m(drum_z_m: ArrayLike, contact_force_n: ArrayLike,
                        phase_rad: ArrayLike) -> float:
    """Return kB (MN/m) of a window from its impacts (see ``impacts``).

    The least-squares secant through them, k = Σ ΔF·Δz / Σ Δz², so the deep impacts
    that carry the load count most and the glancing ones of double jump or chaos (small
    Δz, read off a ground still moving) barely. NaN if no impact gives a value.
    """
    kb, _, _, dz = impacts(drum_z_m, contact_force_n, phase_rad)
    if not kb.size:
        return float('nan')
    return float(np.sum(kb * dz * dz) / np.sum(dz * dz))


def bs5228_roller_ppv_mm_s(amplitude_mm: float | FloatArray, distance_m: float | FloatArray,
                           k_s: float = 75.0, drum_width_m: float = 2.0,
                           drums: int = 1) -> float | FloatArray:
    """Predict the resultant PPV (mm/s) of BS 5228-2 for a steady vibratory roller.

    After Hiller & Crabb 2000, TRL 429: k_s·√(n/(n+1))·√(A/(x + L)^1.5).

    Parameters
    ----------
    amplitude_mm : float or array_like
        Nominal drum amplitude A (mm).
    distance_m : float or array_like
        Distance x from the drum (m).
    k_s : float
        75 for the 50 % exceedance curve, 276 for 5 %.
    drum_width_m : float
        Drum width L (m).
    drums : int
        Number n of vibrating drums.

    Returns
    -------
    float or ndarray
        The PPV (mm/s), broadcast over the inputs.
    """
    ppv: float | FloatArray = k_s * np.sqrt(drums / (drums + 1.0)) * np.sqrt(
        amplitude_mm / (distance_m + drum_width_m) ** 1.5)
    return ppv


def liftoff_fraction(contact_force_n: ArrayLike) -> float:
    """Return the share of the window (0..1) during which the drum is off the ground."""
    f = np.asarray(contact_force_n, dtype=float)
    return float(np.mean(f <= 0.0)) if f.size else float('nan')


def track_degree_of_compaction(grid: SoilGrid, x_from_m: float, x_to_m: float,
                               depth_m: float) -> float:
    """Return the mean ρ/ρ_max of the cells under the track (columns in [x_from, x_to], rows above depth)."""
    cols = _track_columns(grid, x_from_m, x_to_m)
    rows = max(1, int(round(depth_m / grid.dz_m)))
    return float(grid.degree_of_compaction()[:rows, cols].mean())


def column_degree_of_compaction(grid: SoilGrid, depth_m: float) -> FloatArray:
    """Return ρ/ρ_max averaged over the lift (rows above depth) for every column."""
    rows = max(1, int(round(depth_m / grid.dz_m)))
    doc: FloatArray = grid.degree_of_compaction()[:rows, :].mean(axis=0)
    return doc


def _track_columns(grid: SoilGrid, x_from_m: float, x_to_m: float) -> IntArray:
    xc = (np.arange(grid.nx) + 0.5) * grid.dx_m
    cols = np.nonzero((xc >= x_from_m) & (xc <= x_to_m))[0]
    if cols.size == 0:
        raise ValueError(f'no cell centre in [{x_from_m}, {x_to_m}] m')
    return cols
