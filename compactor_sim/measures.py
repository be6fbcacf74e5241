"""Measured values of roller-integrated compaction control (DESIGN §7).

All functions take plain arrays of one measurement window and return SI
numbers (kB in MN/m as the industry quotes it).
"""
import numpy as np


def harmonic_amplitudes(accel_m_s2, phase_rad, orders=(1.0, 2.0)):
    """Amplitudes (m/s²) of the drum acceleration at multiples of the exciter frequency.

    Synchronous demodulation with the exciter phase φ(t):
    A(k·f) = 2·|mean(a·exp(−i·k·φ))|, which stays exact when f changes
    within the window (over many cycles; cross terms average out).
    """
    a = np.asarray(accel_m_s2, dtype=float)
    a = a - a.mean()
    ph = np.asarray(phase_rad, dtype=float)
    return [2.0 * abs(np.mean(a * np.exp(-1j * k * ph))) for k in orders]


def cmv(accel_m_s2, phase_rad):
    """Compaction Meter Value CMV = 300·A(2f)/A(f) (Geodynamik), dimensionless.

    Rises as the ground stiffens and the drum starts to lift off: the contact
    force is clipped, which puts energy into the 2nd harmonic.
    """
    a1, a2 = harmonic_amplitudes(accel_m_s2, phase_rad, (1.0, 2.0))
    return 300.0 * a2 / a1 if a1 > 0 else float('nan')


def subharmonic_ratio(accel_m_s2, phase_rad):
    """A(f/2)/A(f): large when the drum jumps every other cycle (double jump)."""
    a_half, a1 = harmonic_amplitudes(accel_m_s2, phase_rad, (0.5, 1.0))
    return a_half / a1 if a1 > 0 else float('nan')


def drum_stiffness_mn_m(drum_z_m, contact_force_n, drum_v_m_s=None):
    """Drum-soil stiffness kB (MN/m) from the force-displacement loop (Ammann ACE idea).

    The ground under the drum as a spring-dashpot, F_c = k_B·z + c_B·ż + F_0 + b·t,
    fitted by least squares to the samples in contact (F_c > 0); the linear
    term in sample index t takes out the slow sinking of the drum into loose
    ground (rutting) within the window. Without velocities, no c_B term. NaN
    if fewer than 8 samples touch the ground or the drum hardly moves.
    """
    z = np.asarray(drum_z_m, dtype=float)
    f = np.asarray(contact_force_n, dtype=float)
    on = f > 0.0
    if on.sum() < 8 or np.ptp(z[on]) < 1e-7:
        return float('nan')
    t = np.nonzero(on)[0].astype(float)
    cols = [z[on] - z[on].mean(), np.ones(int(on.sum())), (t - t.mean()) / max(t.size, 1)]
    if drum_v_m_s is not None:
        v = np.asarray(drum_v_m_s, dtype=float)[on]
        cols.insert(1, v - v.mean())
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), f[on], rcond=None)
    return float(coef[0]) * 1e-6


def liftoff_fraction(contact_force_n):
    """Share of the window (0..1) during which the drum is off the ground."""
    f = np.asarray(contact_force_n, dtype=float)
    return float(np.mean(f <= 0.0)) if f.size else float('nan')


def track_degree_of_compaction(grid, x_from_m, x_to_m, depth_m):
    """Mean ρ/ρ_max of the cells under the track (columns in [x_from, x_to], rows above depth)."""
    cols = _track_columns(grid, x_from_m, x_to_m)
    rows = max(1, int(round(depth_m / grid.dz_m)))
    return float(grid.degree_of_compaction()[:rows, cols].mean())


def column_degree_of_compaction(grid, depth_m):
    """ρ/ρ_max averaged over the lift (rows above depth) for every column."""
    rows = max(1, int(round(depth_m / grid.dz_m)))
    return grid.degree_of_compaction()[:rows, :].mean(axis=0)


def _track_columns(grid, x_from_m, x_to_m):
    xc = (np.arange(grid.nx) + 0.5) * grid.dx_m
    cols = np.nonzero((xc >= x_from_m) & (xc <= x_to_m))[0]
    if cols.size == 0:
        raise ValueError(f'no cell centre in [{x_from_m}, {x_to_m}] m')
    return cols
