"""Drum, measured values and passes (ARCHITECTURE §7)."""
import numpy as np
import pytest

from compactor_sim import measures
from compactor_sim.drum import Settings
from compactor_sim.scene import (FILL, SUBGRADE, Layer, Scene, Simulation, calibrate_ground,
                                 standing_response)


def test_cmv_of_a_known_signal():
    ph = np.linspace(0, 40 * 2 * np.pi, 4000, endpoint=False)
    a = 10.0 * np.sin(ph) + 1.0 * np.sin(2 * ph + 0.3) + 0.5
    assert measures.cmv(a, ph) == pytest.approx(30.0, rel=1e-6)     # 300·1/10
    assert measures.subharmonic_ratio(a, ph) < 1e-3


@pytest.mark.parametrize('dt_s', [3.5e-4, 1e-4])
@pytest.mark.parametrize('f_hz', [32.0, 37.5, 47.5])
def test_pure_sine_reads_no_harmonics(f_hz, dt_s):
    """A window that is not a whole number of cycles must not leak: the measures crop to
    whole cycles (an even number for f/2) and weight them in phase."""
    for start_rad in (0.0, 1.3, 4.0):
        t = np.arange(int(0.2 / dt_s)) * dt_s
        ph = start_rad + 2 * np.pi * f_hz * t
        a = 7.0 * np.sin(ph + 0.4)
        assert measures.cmv(a, ph) < 0.5
        assert measures.subharmonic_ratio(a, ph) < 0.01
        short = t < 0.1                     # standing_response's old window: 3-4 cycles
        assert measures.subharmonic_ratio(a[short], ph[short]) < 0.01
    assert np.isnan(measures.cmv(a[:5], ph[:5]))          # less than a cycle: no value


def test_kb_recovers_a_spring_dashpot():
    fs = 20000.0
    t = np.arange(int(0.2 * fs)) / fs
    ph = 2 * np.pi * 30 * t
    z = 1e-3 * np.sin(ph) + 0.01
    v = np.gradient(z, t)
    f = 60e6 * z + 2e5 * v - 4.5e5         # kB = 60 MN/m, c = 0.2 MN·s/m: read where ż = 0
    assert measures.drum_stiffness_mn_m(z, f, ph) == pytest.approx(60.0, rel=0.01)
    assert measures.operating_mode(z, f, ph) == measures.CONTACT
    f_clip = np.maximum(60e6 * (z - 0.0097), 0.0)     # lift-off: secant from touch-down
    assert measures.liftoff_fraction(f_clip) > 0
    assert measures.drum_stiffness_mn_m(z, f_clip, ph) == pytest.approx(60.0, rel=0.01)
    assert measures.operating_mode(z, f_clip, ph) == measures.LIFTOFF
    assert np.isnan(measures.drum_stiffness_mn_m(z[:4], f[:4], ph[:4]))


def lumped_drum(k_n_m, a_mm, f_hz=30.0, c_ns_m=0.2e6, seconds=1.6, fs=10000.0):
    """The textbook lumped roller (drum mass on a unilateral Kelvin-Voigt ground), built
    independently of compactor_sim with scipy's ODE solver: samples after 0.6 s."""
    from scipy.integrate import solve_ivp
    m, w = 3000.0, 2 * np.pi * f_hz
    f0, load = m * a_mm * 1e-3 * w * w, 5500.0 * 9.81

    def rhs(t, y):
        fc = max(k_n_m * y[0] + c_ns_m * y[1], 0.0) if y[0] > 0 else 0.0
        return [y[1], (load + f0 * np.sin(w * t) - fc) / m]
    t = np.arange(int(seconds * fs)) / fs
    z, v = solve_ivp(rhs, (0, t[-1]), [load / k_n_m, 0.0], t_eval=t, max_step=0.5 / fs,
                     rtol=1e-8, atol=1e-12).y
    fc = np.where(z > 0, np.maximum(k_n_m * z + c_ns_m * v, 0.0), 0.0)
    keep = t >= 0.6
    return z[keep], fc[keep], ((load + f0 * np.sin(w * t) - fc) / m)[keep], (w * t)[keep]


@pytest.mark.parametrize('k_mn_m, a_mm, mode', [(30.0, 0.3, measures.CONTACT),
                                                (30.0, 1.2, measures.LIFTOFF),
                                                (60.0, 1.2, measures.DOUBLE_JUMP),
                                                (120.0, 1.6, measures.CHAOTIC)])
def test_measures_on_an_independent_lumped_drum(k_mn_m, a_mm, mode):
    """kB reads the ground's spring in every mode (the dashpot and the lift-off do not
    bias it), the mode is recognised in most 0.2 s windows, and CMV is nil in contact."""
    z, f, a, ph = lumped_drum(k_mn_m * 1e6, a_mm)
    n = 2000
    wins = [slice(i, i + n) for i in range(0, z.size - n + 1, n)]
    kb = [measures.drum_stiffness_mn_m(z[s], f[s], ph[s]) for s in wins]
    modes = [measures.operating_mode(z[s], f[s], ph[s]) for s in wins]
    assert np.allclose(kb, k_mn_m, rtol=0.04), kb
    assert modes.count(mode) > len(modes) / 2, modes
    cmv = np.median([measures.cmv(a[s], ph[s]) for s in wins])
    assert (cmv < 0.5) if mode == measures.CONTACT else (cmv > 5.0), cmv


@pytest.mark.parametrize('rho0', [1560.0, 1600.0])
def test_repeated_passes_diminishing_returns_below_rho_max(rho0):
    """Properties of the whole pass sequence, not of one pass: pass-to-pass kB and
    degree scatter by a few per cent between CPUs/library versions (threshold-driven
    compaction), so neighbouring passes are never compared with each other."""
    cal = calibrate_ground(FILL, rho0)       # 6 passes on a uniform strip
    doc = np.array(cal.doc_by_pass)
    gains = np.diff(np.concatenate([[rho0 / FILL.rho_max_kg_m3], doc]))
    assert np.all(gains > 0), gains
    # returns diminish: the first pass gains most, the last three together less than the second
    assert gains[0] > 1.5 * gains[1:].max(), gains
    assert gains[3:].mean() < 0.7 * gains[1:3].mean(), gains
    assert gains[-1] < 0.25 * gains[0], gains
    assert doc[-1] < 0.99                    # saturates below ρ_max
    # kB follows the compaction (first pass excepted: the drum is still sinking in):
    # the first pass reads lowest by far, the last three passes well above the second
    kb = np.array(cal.kb_by_pass)
    assert kb[1:].min() > 1.2 * kb[0], kb
    assert np.median(kb[3:]) > 1.1 * kb[1], kb


@pytest.mark.parametrize('setting', [Settings(30.0, 1.2, 0.1), Settings(30.0, 0.6, 0.1),
                                     Settings(40.0, 0.8, 0.1)], ids=str)
def test_frozen_ground_kb_monotone_cmv_monotone_or_flagged(setting):
    """Steady state on frozen ground (3 s in place per degree): kB rises with the degree
    of compaction; CMV rises too (to half a display unit) unless the drum has left the
    regular modes (double jump or chaos), which the window then flags."""
    degrees = (0.90, 0.93, 0.95, 0.97, 0.99)
    r = [standing_response(FILL, d, setting, duration_s=3.0) for d in degrees]
    kb = [x['kb_mn_m'] for x in r]
    assert np.all(np.diff(kb) > 0), kb
    assert 10 < kb[0] and kb[-1] < 150                 # the ACE range, MN/m
    for lo, hi in zip(r[:-1], r[1:]):
        assert hi['cmv'] > lo['cmv'] - 0.5 or hi['mode'] >= measures.DOUBLE_JUMP, r
    assert all(x['windows'] >= 10 for x in r)


def test_windows_hold_whole_cycles_and_the_first_is_not_steady():
    sc = Scene(nx=14, nz=8, wall=False, lane_margin_m=0.6)
    for f_hz in (32.0, 37.5):
        sim = Simulation(sc, settings=Settings(f_hz, 1.0, 2.0))
        sim.run_for(2.0)
        ws = sim.windows
        assert not ws[0].steady and any(w.steady for w in ws)
        assert all(w.cycles % 2 == 0 and w.cycles >= 2 for w in ws)
        # ends on a cycle boundary: f·(window length) is the whole number of cycles
        lengths = np.diff([w.time_s for w in ws])
        assert np.allclose(lengths * f_hz, [w.cycles for w in ws[1:]], atol=0.05)
        # the window in which the drum turned round is not steady
        turned = [w for a, w in zip(ws[:-1], ws[1:]) if w.passes != a.passes]
        assert turned and not any(w.steady for w in turned)


def test_liftoff_at_high_amplitude_on_stiff_ground():
    soft_small = standing_response(FILL, 0.80, Settings(30.0, 0.3, 0.1))
    stiff_big = standing_response(FILL, 0.98, Settings(30.0, 1.8, 0.1))
    assert soft_small['liftoff'] < 0.01
    assert stiff_big['liftoff'] > 0.3


def _standing_wall_ppv(distance_m, wall=True, nx=60):
    from compactor_sim.soil import SPREADING_EXPONENT_POWER_LAW
    frozen = FILL.with_(p_c0_pa=1e9)
    sc = Scene(nx=nx, nz=10, wall=wall, layers=[Layer(0.4, frozen, 1900.0),
                                                Layer(10.0, SUBGRADE.with_(p_c0_pa=1e9), 1900.0)])
    x = (nx - 1) * sc.dx_m - distance_m
    sim = Simulation(sc, settings=Settings(30.0, 1.0, 0.1), lane=(x - 0.05, x + 0.05),
                     grid=sc.build(spreading_exponent=SPREADING_EXPONENT_POWER_LAW))
    sim.run_for(0.8)
    return max(w.wall_ppv_mm_s for w in sim.windows[2:]), sim


def test_wall_ppv_decays_as_a_power_law():
    """Geometric spreading (not an exponential from uniform damping): PPV ∝ d^-n with n
    in 0.7-1.5 over 1-8 m, the range of published roller vibration data (BS 5228-2's
    (d + L)^-0.75 is d^-0.4 here), and no steepening far out (uniform α gave d^-3 at
    4-8 m)."""
    d = np.array([1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0])
    ppv = np.array([_standing_wall_ppv(x)[0] for x in d])
    assert np.all(np.diff(ppv) < 0), ppv
    n = -np.polyfit(np.log(d), np.log(ppv), 1)[0]
    assert 0.7 <= n <= 1.5, (n, ppv)
    far = -np.log(ppv[-1] / ppv[-3]) / np.log(d[-1] / d[-3])
    assert far < 2.2, (far, ppv)


def _wall_ppv_on(dx_m, distance_m, amplitude_mm):
    """Peak wall PPV (mm/s) of a drum vibrating in place ``distance_m`` from the wall, on
    frozen dense ground 2 m deep, cells ``dx_m`` wide."""
    frozen = FILL.with_(p_c0_pa=1e9, p_crush_pa=1e9)
    sc = Scene(nx=int(round((distance_m + 4.0) / dx_m)), nz=20, dx_m=dx_m,
               layers=[Layer(0.4, frozen, 1900.0),
                       Layer(10.0, SUBGRADE.with_(p_c0_pa=1e9, p_crush_pa=1e9), 1900.0)])
    x = sc.wall_x_m() - distance_m
    sim = Simulation(sc, settings=Settings(30.0, amplitude_mm, 0.1), lane=(x - 0.05, x + 0.05))
    sim.run_for(0.8)
    return max(w.wall_ppv_mm_s for w in sim.windows if w.time_s > 0.4)


def test_wall_ppv_does_not_depend_on_the_cell_size():
    """The wall's foundation moves with the ground (the ground absorbs beyond it): PPV read
    there converges with the grid (read next to a rigid wall it scaled with the cell
    width: 110 / 70 / 39 mm/s on 0.4 / 0.2 / 0.1 m cells)."""
    coarse, fine = _wall_ppv_on(0.2, 3.0, 1.0), _wall_ppv_on(0.1, 3.0, 1.0)
    assert fine == pytest.approx(coarse, rel=0.15), (coarse, fine)


@pytest.mark.parametrize('amplitude_mm', [0.6, 1.2])
def test_wall_ppv_within_the_scatter_of_bs5228(amplitude_mm):
    """Against the empirical roller formula of BS 5228-2: between half its 50 % curve and
    its 5 % curve near and far."""
    for d in (2.0, 8.0):
        ppv = _wall_ppv_on(0.2, d, amplitude_mm)
        lo = 0.5 * measures.bs5228_roller_ppv_mm_s(amplitude_mm, d)
        hi = measures.bs5228_roller_ppv_mm_s(amplitude_mm, d, k_s=276.0)
        assert lo < ppv < hi, (d, ppv, lo, hi)


def test_no_wall_no_wall_ppv():
    ppv, sim = _standing_wall_ppv(3.0, wall=False)
    assert ppv == 0.0 and sim.wall_ppv_peak_mm_s == 0.0


def test_passes_back_and_forth_and_energy():
    """Energy delivered to the ground and, of it, dissipated: the dissipated part never
    falls (also over a static pass that follows a vibrating one, where the ground gives
    stored energy back) and stays below what was delivered."""
    sc = Scene(nx=20, nz=8, wall=False, lane_margin_m=0.6)
    sim = Simulation(sc, settings=Settings(30.0, 1.0, 1.5))
    xs = []
    while sim.drum.passes < 2:
        w = sim.step()
        if w:
            xs.append(w.x_m)
    assert max(xs) == pytest.approx(sim.drum.x_end_m, abs=0.05)
    assert min(xs[len(xs) // 2:]) < sim.drum.x_start_m + 0.3      # came back
    s = sim.summary()
    assert s['passes'] == 2 and s['settlement_mm'] > 0 and 0.75 < s['doc_mean'] < 1.0
    sim.set_settings(Settings(30.0, 0.0, 1.5))                     # a static pass
    while sim.drum.passes < 3:
        sim.step()
    diss = np.array([w.dissipated_j for w in sim.windows])
    deliv = np.array([w.energy_j for w in sim.windows])
    assert diss[-1] > 0 and np.all(np.diff(diss) > -1e-6 * diss[-1]), diss
    assert np.all(diss <= deliv + 1e-9) and np.all(deliv - diss < 0.2 * deliv[-1])
    assert sim.summary()['dissipated_kj'] == pytest.approx(sim.dissipated_j() * 1e-3)


def test_lane_outside_grid_refused():
    with pytest.raises(ValueError, match='lane'):
        Simulation(Scene(nx=20, nz=8), lane=(0.0, 50.0))


def test_plate_compactor_compacts_and_can_lift_off():
    from compactor_sim.drum import Compactor
    plate = Compactor(drum_mass_kg=400.0, frame_mass_kg=100.0, plate_length_m=0.6)
    sc = Scene(nx=24, nz=8, wall=False, lane_margin_m=1.0)
    sim = Simulation(sc, compactor=plate, settings=Settings(45.0, 1.5, 0.3))
    sim.run_for(2.0)
    assert sim.grid.rho[:2].max() > 1650 and sim.summary()['settlement_mm'] > 1   # from 1560
    assert max(w.liftoff for w in sim.windows) > 0.2   # a light plate jumps
    assert plate.eccentric_moment_kg_m(Settings(45.0, 1.5, 0.3)) == pytest.approx(0.6)


def _strip_run(dx_m, settings, passes):
    """Degree of compaction after each pass and median kB on a uniform strip of 0.1 x dx m cells."""
    sc = Scene(nx=int(round(5.2 / dx_m)), nz=12, dx_m=dx_m, wall=False, lane_margin_m=0.8)
    sim = Simulation(sc, settings=settings)
    docs = sim.degree_by_pass(passes, 2.0, 3.2)
    kb = [w.kb_mn_m for w in sim.windows if w.steady and 2.0 < w.x_m < 3.2]
    return docs, float(np.median(kb))


def test_contact_footprint_does_not_depend_on_the_cell_size():
    """The drum's footprint follows its radius and penetration, not the grid: cells of
    0.1 and 0.2 m along travel give the same kB (10 %) and degree of compaction (0.01).
    kB is compared in continuous contact (30 Hz / 0.6 mm, 4-6 % apart), where one
    window's kB is one number; at 1.2 mm the drum jumps, partly chaotically, and the
    two grids read 8-9 % apart (bench_compactor prints it)."""
    for degree in (0.90, 0.95):
        r = [standing_response(FILL, degree, Settings(30.0, 0.6, 0.1), duration_s=1.5, dx_m=dx)
             for dx in (0.1, 0.2)]
        assert all(x['mode'] == measures.CONTACT for x in r), r
        assert r[0]['kb_mn_m'] == pytest.approx(r[1]['kb_mn_m'], rel=0.10), (degree, r)
    (doc_fine, kb_fine), (doc_coarse, kb_coarse) = (_strip_run(dx, Settings(30.0, 1.2, 1.0), 3)
                                                    for dx in (0.1, 0.2))
    assert np.all(np.abs(doc_fine - doc_coarse) < 0.01), (doc_fine, doc_coarse)
    assert kb_fine == pytest.approx(kb_coarse, rel=0.10)


def test_footprint_widens_with_penetration():
    """Line contact of a cylinder: b = √(2Rδ), so the force grows like δ^1.5 on a flat
    surface (quadrature against the closed form W·(4/3)·k_s·√(2R)·δ^1.5)."""
    from compactor_sim.drum import footprint_forces
    surface, out = np.zeros(60), np.zeros(60)
    ks_w, radius = 7e8 * 2.0, 0.75
    for delta in (2e-4, 1e-3, 4e-3):
        f, j0, j1 = footprint_forces(delta, 3.0, radius, surface, 0.1, ks_w, 0.0, out)
        assert f == pytest.approx(4 / 3 * ks_w * np.sqrt(2 * radius) * delta ** 1.5, rel=2e-3)
        assert out.sum() == pytest.approx(f, rel=1e-12)        # every newton reaches a cell
        assert (j1 - j0) * 0.1 >= 2 * np.sqrt(2 * radius * delta) - 0.2
    f_spread, *_ = footprint_forces(1e-3, 3.0, radius, surface, 0.1, ks_w, 0.2, out)
    assert out.sum() == pytest.approx(f_spread, rel=1e-12) and np.count_nonzero(out) >= 4


def test_kb_in_contact_barely_depends_on_frequency_over_a_half_space():
    """Issue 27 item 4: kB in contact mode at degree 0.80 over 25/35/45 Hz (0.6 mm, standing
    drum, 1.2 m of ground). Over a rigid base at the grid's depth the ground rang (its
    resonances lie in the band) and kB fell by 40 % (+67 % spread); over the viscous-spring
    half-space (SoilGrid half_space) the waves leave the domain: measured +16 %, against
    the roller's nearly frequency-independent <= 15 %, not yet met. Bound 25 %: a rigid
    base fails it by far."""
    rs = [standing_response(FILL, 0.80, Settings(f, 0.6, 0.1), duration_s=1.5, half_space=True)
          for f in (25.0, 35.0, 45.0)]
    assert all(r['mode'] == measures.CONTACT for r in rs), [r['mode'] for r in rs]
    kb = np.array([r['kb_mn_m'] for r in rs])
    assert kb.max() / kb.min() - 1.0 <= 0.25, kb
