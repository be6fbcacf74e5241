"""Gearbox model against the seed paper's numbers (eqs 12-14, 22-23, Table 2), Lin–Parker
structure, damping options, FRF (eqs 19-20), backlash function (eq 24) and `cm_sim modes`."""
import json
import subprocess
import warnings

import numpy as np
import pytest

from gearbox_sim.faults import (Crack, backlash_function, check_wave, mesh_variation_factors,
                                 tooth_wave)
from gearbox_sim.model import (GearboxParams, KinematicsWarning, damping_matrix,
                               fault_frequencies_hz, frf, kinematic_ratios, mass_matrix,
                               mesh_frequency_hz, mesh_vectors, modal_analysis, stiffness_matrix)

from conftest import executable

PAPER = GearboxParams()


def sig4(x, ref):
    """Agreement to four significant figures: |x − ref| ≤ 1e-4·|ref|.

    (The paper's 850.2 is 850.265 truncated, so a plain rounding compare would not do.)
    """
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    assert np.all(np.abs(x - ref) <= 1e-4 * np.abs(ref)), (x, ref)


def test_eq22_eigenvalues():
    lam = modal_analysis(PAPER).eigenvalues
    assert lam[0] == 0.0
    sig4(lam[1:] / 1e6, [0.9037, 0.9037, 1.1069, 2.4653])


def test_eq23_natural_frequencies():
    sig4(modal_analysis(PAPER).omega0_rad_s[1:], [950.6, 950.6, 1052.1, 1570.1])


def test_table2_cracked_stiffness():
    w = modal_analysis(PAPER, mesh_factors=0.8).omega0_rad_s
    sig4(w[[1, 3]], [850.2, 941.0])
    # a uniform factor scales every frequency by its square root
    np.testing.assert_allclose(w, np.sqrt(0.8) * modal_analysis(PAPER).omega0_rad_s, rtol=1e-12)


def test_mass_matrix_eq12():
    M = mass_matrix(PAPER)
    np.testing.assert_allclose(np.diag(M), [0.39, 0.61, 0.61, 0.61, 3.0 + 3 * 0.66 * 0.0925 ** 2])
    assert np.count_nonzero(M - np.diag(np.diag(M))) == 0


def paper_matrix(c, rs=40.5, rp=52.5, rk=92.5, alpha_deg=24.6):
    """The paper's eq 14 written out entry by entry (eq 13 is the same with c_d, r_c), N = 3."""
    ca = np.cos(np.radians(alpha_deg))
    return np.array([
        [3 * c * rs ** 2, -c * rp * rs, -c * rp * rs, -c * rp * rs, -3 * ca * c * rk * rs],
        [-c * rp * rs, 2 * c * rp ** 2, 0, 0, 0],
        [-c * rp * rs, 0, 2 * c * rp ** 2, 0, 0],
        [-c * rp * rs, 0, 0, 2 * c * rp ** 2, 0],
        [-3 * ca * c * rk * rs, 0, 0, 0, 6 * ca ** 2 * c * rk ** 2],
    ])


def test_stiffness_matrix_every_entry_of_eq14():
    np.testing.assert_allclose(stiffness_matrix(PAPER), paper_matrix(100.0), rtol=1e-13, atol=1e-9)
    # other geometry: the mesh-vector assembly still reproduces the formula
    p = GearboxParams(sun_radius_mm=30.0, planet_radius_mm=45.0, carrier_radius_mm=75.0,
                      pressure_angle_deg=20.0, mesh_stiffness=7.0)
    np.testing.assert_allclose(stiffness_matrix(p), paper_matrix(7.0, 30.0, 45.0, 75.0, 20.0),
                               rtol=1e-13, atol=1e-9)


def test_mesh_damping_option_is_eq13():
    p = GearboxParams(damping_model='mesh', mesh_damping=10.0)
    np.testing.assert_allclose(damping_matrix(p), paper_matrix(10.0), rtol=1e-13, atol=1e-9)
    # with equal meshes it is proportional to K, so modes still decouple; heavily overdamped
    g = modal_analysis(p).damping_per_s[1:]
    np.testing.assert_allclose(g, 0.5 * 0.1 * modal_analysis(p).eigenvalues[1:], rtol=1e-9)
    assert np.all(g > modal_analysis(p).omega0_rad_s[1:])


def test_modal_damping_default():
    m = modal_analysis(PAPER)
    C = damping_matrix(PAPER)
    M = mass_matrix(PAPER)
    np.testing.assert_allclose(m.shapes.T @ M @ m.shapes, np.eye(5), atol=1e-12)
    modal_c = m.shapes.T @ C @ m.shapes
    np.testing.assert_allclose(modal_c, np.diag([0, 20, 20, 20, 20]), atol=1e-9)
    # the same holds with cracked meshes: every mode keeps γ = 10 1/s
    f = [0.7, 1, 1, 0.9, 1, 1]
    m2 = modal_analysis(PAPER, f)
    np.testing.assert_allclose(m2.shapes.T @ damping_matrix(PAPER, f) @ m2.shapes,
                               np.diag([0, 20, 20, 20, 20]), atol=1e-9)


def test_mesh_vectors_orthogonal_to_rigid_mode():
    G, names = mesh_vectors(PAPER)
    assert G.shape == (6, 5)
    assert names == ['sun_planet_1', 'sun_planet_2', 'sun_planet_3',
                     'ring_planet_1', 'ring_planet_2', 'ring_planet_3']
    m = modal_analysis(PAPER)
    np.testing.assert_allclose(G @ m.shapes[:, 0], 0, atol=1e-12)


@pytest.mark.parametrize('n', [3, 4, 5])
def test_lin_parker_structure(n):
    p = GearboxParams(n_planets=n)
    m = modal_analysis(p)
    lam = m.eigenvalues
    assert np.sum(lam == 0) == 1 and np.all(lam[1:] > 1e3)
    lam_planet = 2 * p.mesh_stiffness * p.planet_radius_mm ** 2 / p.planet_inertia
    planet = np.isclose(lam, lam_planet, rtol=1e-9)
    assert planet.sum() == n - 1
    # sun and carrier at rest in the planet modes
    np.testing.assert_allclose(m.shapes[[0, -1]][:, planet], 0, atol=1e-9)
    # the remaining modes are rotational (sun moves) and distinct
    others = lam[~planet & ~m.rigid]
    assert others.size == 2 and abs(others[1] - others[0]) > 1e-3 * others[0]
    assert np.all(np.abs(m.shapes[0, ~planet & ~m.rigid]) > 1e-3)


@pytest.mark.parametrize('n', [3, 4, 5])
def test_weakened_planet_splits_the_planet_mode(n):
    p = GearboxParams(n_planets=n)
    f = np.ones(2 * n)
    f[[0, n]] = 0.8   # planet 1: its sun and ring meshes
    m = modal_analysis(p, f)
    lam_planet = 2 * p.mesh_stiffness * p.planet_radius_mm ** 2 / p.planet_inertia
    same = np.isclose(m.eigenvalues, lam_planet, rtol=1e-9)
    assert same.sum() == n - 2   # planets 2..N out of phase, planet 1 at rest: unchanged
    np.testing.assert_allclose(m.shapes[[0, 1, -1]][:, same], 0, atol=1e-9)
    # the split-off mode is new, lower, and now visible at the sun or the carrier
    new = ~same & ~m.rigid & (m.eigenvalues < lam_planet)
    assert new.sum() == 1
    assert 0.8 * lam_planet < m.eigenvalues[new][0] < lam_planet
    assert np.max(np.abs(m.shapes[[0, -1]][:, new])) > 1e-2


def test_frf_matches_direct_inverse_and_rigid_mode_removed():
    w = np.linspace(100, 3000, 57)
    for p in (PAPER, GearboxParams(damping_model='mesh', mesh_damping=0.05)):
        f = [0.8, 1, 1, 1, 0.9, 1]
        H = frf(p, w, f)
        M, K, C = mass_matrix(p), stiffness_matrix(p, f), damping_matrix(p, f)
        phi0 = modal_analysis(p, f).shapes[:, 0]
        for i, wi in enumerate(w):
            direct = np.linalg.inv(K - wi ** 2 * M + 1j * wi * C)
            np.testing.assert_allclose(H[i] - np.outer(phi0, phi0) / wi ** 2, direct,
                                       rtol=1e-7, atol=1e-9 * np.abs(direct).max())


def _peaks(x, y):
    i = np.nonzero((y[1:-1] > y[:-2]) & (y[1:-1] > y[2:]))[0] + 1
    return x[i]


def test_frf_peaks_at_natural_frequencies():
    w = np.linspace(500, 2000, 300001)
    H = frf(PAPER, w)
    w0 = modal_analysis(PAPER).omega0_rad_s
    # a planet's driving point sees all three distinct frequencies (paper Fig. 5); the
    # neighbouring modes' tails move a peak by a fraction of a percent at ζ ≈ 1 %
    np.testing.assert_allclose(_peaks(w, np.abs(H[:, 1, 1])), w0[[1, 3, 4]], rtol=5e-3)
    # the sun does not see the planet mode (sun at rest in it)
    np.testing.assert_allclose(_peaks(w, np.abs(H[:, 0, 0])), w0[[3, 4]], rtol=5e-3)
    # in modal coordinates each peak is at √(ω0² − 2γ²), within the grid step
    phi = modal_analysis(PAPER).shapes
    Hm = np.einsum('ki,wkl,lj->wij', phi.T @ mass_matrix(PAPER), H, mass_matrix(PAPER) @ phi)
    for i in (1, 3, 4):
        assert _peaks(w, np.abs(Hm[:, i, i]))[0] == pytest.approx(np.sqrt(w0[i] ** 2 - 200), abs=0.01)


def test_backlash_function_limits():
    b, sigma = 0.1, 1e4
    x = np.array([-0.5, -0.2, -0.11, -0.05, 0.0, 0.05, 0.11, 0.2, 0.5])
    expect = np.where(x > b, x - b, np.where(x < -b, x + b, 0.0))
    np.testing.assert_allclose(backlash_function(x, b, sigma), expect, atol=1e-12)
    # b = 0: exactly the linear deflection
    xs = np.linspace(-1, 1, 101)
    assert np.array_equal(backlash_function(xs, 0.0, sigma), xs)
    # odd; f(±b) = 0; inside the gap it only deviates from 0 by O(1/σ) near the flanks
    np.testing.assert_allclose(backlash_function(-xs, b, 50.0), -backlash_function(xs, b, 50.0))
    assert backlash_function(b, b, sigma) == pytest.approx(0.0, abs=1e-15)
    gap = np.linspace(-b, b, 20001)
    assert np.max(np.abs(backlash_function(gap, b, 1e3))) < 0.5 / 1e3


def test_params_validation():
    with pytest.raises(ValueError, match='sun_inertia'):
        GearboxParams(sun_inertia=0).validate()
    with pytest.raises(ValueError, match='mesh_stiffness'):
        GearboxParams(mesh_stiffness=-5).validate()
    with pytest.raises(ValueError, match='n_planets'):
        GearboxParams(n_planets=1).validate()
    with pytest.raises(ValueError, match='damping_model'):
        GearboxParams(damping_model='viscous').validate()
    with pytest.raises(ValueError, match='factors'):
        stiffness_matrix(PAPER, [1, 1, -1, 1, 1, 1])


def test_mesh_and_fault_frequencies():
    f = fault_frequencies_hz(PAPER, 1260.0)   # sun 21 Hz
    assert f['carrier_hz'] == pytest.approx(21 * 27 / 126)
    assert f['mesh_hz'] == pytest.approx(99 * 21 * 27 / 126) == mesh_frequency_hz(PAPER, 1260.0)
    # mesh frequency is also Z_s times the sun speed relative to the carrier
    assert f['mesh_hz'] == pytest.approx(27 * (21 - f['carrier_hz']))
    assert f['sun_fault_hz'] == pytest.approx(3 * f['mesh_hz'] / 27)
    assert f['planet_fault_hz'] == pytest.approx(f['mesh_hz'] / 35)


def test_crack_stiffness_schedule():
    f_m = 500.0
    c = Crack(mesh='ring_planet_2', depth=0.3, onset_s=0.1, growth_per_s=0.5).validate(3)
    t = np.arange(0, 0.5, 1e-5)
    k = c.mesh_factors(t, PAPER, f_m * t)
    others = np.delete(k, [1, 4], axis=1)
    assert np.all(others == 1)
    assert np.all(k[t < 0.1][:, [1, 4]] == 1)
    loss = 1 - k[:, 4]
    # pulses repeat at the planet fault frequency f_m/Z_p and last ε/f_m
    starts = t[1:][(loss[1:] > 0) & (loss[:-1] == 0)]
    np.testing.assert_allclose(np.diff(starts), 35 / f_m, atol=2e-5)
    five = (t >= 0.1) & (t < 0.1 + 5 * 35 / f_m)
    late = (t > 0.4) & (t < 0.4 + 35 / f_m)
    # the smoothed window holds the full depth over its middle and has area ε periods
    window = loss[late] / loss[late].max()
    assert np.mean(window) * 35 / f_m == pytest.approx(1.6 / f_m, rel=0.01)
    assert np.mean(loss[five] > 0) * 35 / f_m == pytest.approx((1.6 + 0.05) / f_m, rel=0.02)
    # depth grows 0.5 per second after onset
    peak = np.argmax(np.where(late, loss, 0))
    assert loss[peak] == pytest.approx(0.3 + 0.5 * (t[peak] - 0.1), abs=1e-3)
    assert c.fault_frequency_hz(PAPER, f_m) == pytest.approx(f_m / 35)
    # the planet's sun mesh: the same window, half a planet revolution (17.5 periods) away
    sun = 1 - k[:, 1]
    sun_starts = t[1:][(sun[1:] > 0) & (sun[:-1] == 0)]
    lag = np.mod(sun_starts[:, None] - starts[None, :], 35 / f_m).min(axis=1)
    np.testing.assert_allclose(lag, 17.5 / f_m, atol=2e-5)
    np.testing.assert_allclose(c.mean_mesh_factors(0.1, PAPER)[[1, 4]], 1 - 0.3 * 1.6 / 35)
    # the earlier raised-cosine bump: half the area
    bump = Crack(mesh='ring_planet_2', depth=0.3, shape='cosine')
    assert bump.mean_mesh_factors(0.0, PAPER)[4] == pytest.approx(1 - 0.3 * 0.8 / 35)
    sun = Crack(mesh='sun_planet_1', gear='sun', depth=0.2).validate(3)
    assert sun.fault_frequency_hz(PAPER, f_m) == pytest.approx(3 * f_m / 27)
    for bad in (dict(mesh='planet_9'), dict(depth=1.5), dict(depth=-0.1), dict(onset_s=-1),
                dict(gear='sun', mesh='ring_planet_1'), dict(gear='moon'), dict(contact_ratio=2.5),
                dict(shape='square')):
        with pytest.raises(ValueError):
            Crack(**bad).validate(3)


@pytest.mark.parametrize('eps', [1.25, 1.4, 1.6, 1.8])
def test_rectangular_tooth_wave_harmonics(eps):
    u = np.arange(8192) / 8192
    w = tooth_wave(u, 'rectangular', eps)
    c = np.fft.rfft(w) / u.size
    assert abs(w.mean()) < 1e-9 and np.ptp(w) == pytest.approx(2.0)
    # a rectangular pulse of width ε−1: |c2/c1| = |sin(2π(ε−1)) / (2 sin(π(ε−1)))|
    d = eps - 1
    expect = abs(np.sin(2 * np.pi * d) / (2 * np.sin(np.pi * d)))
    assert abs(c[2]) / abs(c[1]) == pytest.approx(expect, rel=0.02)
    assert abs(c[3]) / abs(c[1]) == pytest.approx(abs(np.sin(3 * np.pi * d) / (3 * np.sin(np.pi * d))),
                                                  rel=0.02)
    # double contact (the stiff part) first, for ε−1 of the period
    assert np.all(w[(u > 0.05) & (u < d - 0.05)] > 0) and np.all(w[(u > d + 0.05) & (u < 0.95)] < 0)
    # the cosine option is the fundamental alone
    cos = np.fft.rfft(tooth_wave(u, 'cosine', eps)) / u.size
    assert abs(cos[1]) == pytest.approx(0.5) and np.all(np.abs(cos[2:]) < 1e-12)


def test_mesh_variation_phases():
    f = mesh_variation_factors(np.arange(0, 2, 1e-3), PAPER, 0.1)
    # double contact 1 + 2a(2 − ε), single 1 − 2a(ε − 1): peak-to-peak 2a, mean 1
    assert f.shape == (2000, 6)
    np.testing.assert_allclose([f.min(), f.max()], [1 - 0.2 * 0.6, 1 + 0.2 * 0.4], atol=1e-12)
    np.testing.assert_allclose(f.mean(axis=0), 1.0, atol=1e-12)
    # Z_s/N and Z_r/N are integers for Table 1: the sun meshes are in phase, the ring meshes
    # too, half a period (Z_p = 35 odd) after them
    np.testing.assert_allclose(f[:, 1], f[:, 0])
    np.testing.assert_allclose(np.roll(f[:, 3], -500), f[:, 0], atol=1e-12)
    with pytest.raises(ValueError, match='contact_ratio'):
        check_wave('rectangular', 1.02)


BASE = GearboxParams(radii='base')


def test_base_radii_rigid_mode_is_twice_rc_over_rs():
    phi0 = modal_analysis(BASE).shapes[:, 0]
    ratio = 2 * BASE.carrier_radius_mm / BASE.sun_radius_mm        # 4.568
    assert phi0[0] / phi0[-1] == pytest.approx(ratio, rel=1e-9)
    assert kinematic_ratios(BASE)[0] == pytest.approx(ratio, rel=1e-12)
    # the paper's form: 2 r_c cos α / r_s = 4.153; the tooth counts 1 + Z_r/Z_s = 4.667
    phi0 = modal_analysis(PAPER).shapes[:, 0]
    assert phi0[0] / phi0[-1] == pytest.approx(2 * 92.5 * np.cos(np.radians(24.6)) / 40.5,
                                               rel=1e-9)
    assert kinematic_ratios(PAPER)[1] == pytest.approx(1 + 99 / 27)
    # every gear lever arm is a base radius: K = paper's matrix with r_s, r_p scaled by cos α
    ca = np.cos(np.radians(24.6))
    expect = paper_matrix(100.0, rs=40.5 * ca, rp=52.5 * ca, rk=92.5)
    np.testing.assert_allclose(stiffness_matrix(BASE), expect, rtol=1e-13, atol=1e-9)
    sig4(modal_analysis(BASE).omega0_rad_s[1:], [864.34, 864.34, 990.65, 1488.5])
    with pytest.raises(ValueError, match='radii'):
        GearboxParams(radii='pitch').validate()


def test_fault_frequencies_warn_when_kinematics_disagree():
    for p in (PAPER, BASE):
        with pytest.warns(KinematicsWarning, match='tooth counts'):
            fault_frequencies_hz(p, 1500.0)
    # consistent geometry (module 3: r_c = (r_s + r_r)/2, Z_r = Z_s + 2 Z_p) and base radii
    consistent = GearboxParams(radii='base', planet_teeth=36, planet_radius_mm=54.0,
                               carrier_radius_mm=94.5)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        f = fault_frequencies_hz(consistent, 1500.0)
    assert f['sun_hz'] / f['carrier_hz'] == pytest.approx(kinematic_ratios(consistent)[0])


def _cm_sim(*args):
    return subprocess.run([executable('cm_sim'), 'modes', *args], capture_output=True,
                          text=True, timeout=120)


def test_cli_modes_defaults_print_eq22_eq23():
    r = _cm_sim()
    assert r.returncode == 0, r.stderr
    for value in ('0.9037', '1.1069', '2.4653', '950.6', '1052.1', '1570.1'):
        assert value in r.stdout
    r = _cm_sim('--stiffness-factor', '0.8')
    assert r.returncode == 0 and '850.2' in r.stdout and '941.0' in r.stdout
    r = _cm_sim('--radii', 'base')
    assert r.returncode == 0 and all(v in r.stdout for v in ('864.34', '990.65', '1488.48'))


def test_cli_modes_json_and_errors():
    r = _cm_sim('--planets', '4', '--json')
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep['n_planets'] == 4 and len(rep['eigenvalues']) == 6
    np.testing.assert_allclose(rep['omega0_rad_s'],
                               modal_analysis(GearboxParams(n_planets=4)).omega0_rad_s)
    for bad in (['--planets', '1'], ['--stiffness-factor', '-0.5'], ['--stiffness-factor', 'nan']):
        r = _cm_sim(*bad)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('cm_sim modes: error:'), r.stderr
