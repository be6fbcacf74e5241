"""Physics of the cellular soil model (seed paper 2, Fig. 2; ARCHITECTURE §7)."""
import numpy as np
import pytest

from compactor_sim import reference
from compactor_sim.drum import Settings
from compactor_sim.scene import FILL, SUBGRADE, Layer, Scene, Simulation, largest_fall
from compactor_sim.soil import SoilGrid, SoilMaterial


# The equality tests of the three ground steps (compiled, numpy, per cell) run in double
# precision, where they agree to the last digits; single precision (the default of the
# compiled loop) against double is stated in statistics (test_compactor_precision).
EXACT = 'float64'


def uniform_grid(rho=1560.0, material=FILL, nx=16, nz=6, wall=False, **kw):
    """Shallow uniform lift (overburden stays below p_c0), no wall by default."""
    return SoilGrid([material], np.zeros((nz, nx), int), np.full((nz, nx), rho), wall=wall, **kw)


def load(grid, pressure_pa, seconds, cols=slice(6, 10)):
    """Hold a surface pressure on some columns for a while (no ramp)."""
    p = np.zeros(grid.nx)
    p[cols] = pressure_pa
    grid.set_surface_pressure(p)
    for _ in range(int(round(seconds / grid.dt_s))):
        grid.advance()


def unload_and_settle(grid, seconds=0.4):
    grid.set_surface_pressure(0.0)
    for _ in range(int(round(seconds / grid.dt_s))):
        grid.advance()


def test_laws_are_consistent_and_monotone():
    m = FILL
    rho = np.linspace(1560, 1990, 30)
    pc = m.critical_pressure_pa(rho)
    assert np.all(np.diff(pc) > 0), 'p_c must rise with density (paper Fig. 2a)'
    assert np.allclose(m.equilibrium_density_kg_m3(pc), rho)       # ρ_eq is the inverse of p_c
    assert np.all(np.diff(m.youngs_modulus_pa(rho)) > 0)
    assert np.all(np.diff(m.time_constant_s(rho)) > 0)
    assert m.equilibrium_density_kg_m3(1e7) <= m.rho_max_kg_m3
    assert m.critical_pressure_pa(m.rho_loose_kg_m3) == pytest.approx(m.p_c0_pa)
    assert np.all(np.diff(m.crushing_limit_pa(rho)) > 0)
    assert m.crushing_limit_pa(m.rho_max_kg_m3) == pytest.approx(m.p_crush_pa)


def test_bad_material_refused():
    with pytest.raises(ValueError, match='rho_loose'):
        SoilMaterial(rho_loose_kg_m3=2100.0)
    with pytest.raises(ValueError, match='e_dense_pa'):
        SoilMaterial(e_dense_pa=-1.0)
    with pytest.raises(ValueError):
        Settings(60.0, 1.0, 1.0).validate()


def test_below_critical_pressure_recovers_elastically():
    g = uniform_grid()
    rho0 = g.rho.copy()
    load(g, 4e3, 0.3)                      # 4 kPa + overburden < p_c0 = 15 kPa
    loaded = g.surface_displacement_m()[6:10].mean()
    assert loaded > 1e-5                   # it did deform
    unload_and_settle(g)
    assert np.array_equal(g.rho, rho0), 'density must not change below p_c'
    assert abs(g.surface_displacement_m()[6:10].mean()) < 0.02 * loaded
    assert np.all(g.settlement_m() == 0.0)


def test_above_critical_pressure_compacts_permanently():
    g = uniform_grid()
    rho0 = g.rho.copy()
    load(g, 80e3, 0.5)
    unload_and_settle(g)
    gain = g.rho - rho0
    assert gain[0, 6:10].min() > 20.0, 'loaded cells densify'
    assert np.all(gain >= -1e-9)
    assert gain[:, :2].max() < 1.0, 'far cells stay as they were'
    settle = g.settlement_m()
    assert settle[6:10].min() > 1e-3
    # mass conservation: settlement = Σ h0 (1 − ρ0/ρ)
    expect = (g.height0_m * (1 - rho0 / g.rho)).sum(axis=0)
    assert np.allclose(settle, expect)
    assert g.surface_displacement_m()[6:10].mean() > 0.5 * settle[6:10].mean()   # it stays down


def test_longer_pulse_compacts_more():
    gains = {}
    for pulse_s in (0.01, 0.1):
        g = uniform_grid()
        rho0 = g.rho[0, 6:10].mean()
        load(g, 80e3, pulse_s)
        unload_and_settle(g, 0.3)
        gains[pulse_s] = g.rho[0, 6:10].mean() - rho0
    assert gains[0.01] > 0
    assert gains[0.1] > 2.0 * gains[0.01], gains


def test_overload_crushes_and_lowers_density():
    m = FILL.with_(p_crush_pa=400e3)
    g = uniform_grid(rho=1900.0, material=m)
    rho0 = g.rho.copy()
    load(g, 900e3, 0.2)
    unload_and_settle(g, 0.2)
    assert g.crushed_kg_m3 > 0
    assert g.rho[0, 6:10].mean() < rho0[0, 6:10].mean() - 20.0


def test_per_axis_stiffness_differs():
    """anisotropy_x scales the horizontal constrained modulus: the horizontal normal
    links carry a·M − λ, the vertical ones M − λ (λ, M of the plane-strain cell)."""
    iso = uniform_grid()
    aniso = uniform_grid(material=FILL.with_(anisotropy_x=2.0))
    N = iso.N
    lam, G = FILL.lame_pa(iso.rho)
    M = (lam + 2 * G).ravel()[:N - 1]
    ratio = (2.0 * M - lam.ravel()[:N - 1]) / (M - lam.ravel()[:N - 1])
    on = iso.Kh[:N - 1] > 0
    assert np.allclose(aniso.Kh[:N - 1][on], ratio[on] * iso.Kh[:N - 1][on])
    assert np.allclose(aniso.Kv[N:], iso.Kv[N:])                      # vertical unchanged
    with pytest.raises(ValueError, match='anisotropy_x'):
        FILL.with_(anisotropy_x=0.4)                                  # a·M − λ would be < 0


@pytest.mark.parametrize('nu', [0.2, 0.3, 0.4])
def test_one_dimensional_compression_gives_the_poisson_ratio(nu):
    """A uniform surface load on a wide lift over a rigid base (no lateral strain in the
    middle): σ_x/σ_z = ν/(1−ν) (plane strain, K0 of elasticity) within 10 %. Without the
    coupling of the axes it read 0. The rigid base holds the lift laterally (over the
    half-space's soft tangential spring the free-ended lift spreads: 0.20 for 0.25)."""
    g = uniform_grid(material=FILL.with_(poisson=nu), nx=40, nz=8, wall=True, half_space=False)
    g.set_surface_pressure(4e3)            # elastic: overburden + load stay near p_c0
    for _ in range(int(0.6 / g.dt_s) + 3):  # not on a compaction update: stresses summed
        g.advance()
    assert g._nacc > 0
    sx, sz = g.cell_stresses_pa()
    ratio = np.median(sx[1:6, 10:30] / sz[1:6, 10:30])
    assert ratio == pytest.approx(nu / (1 - nu), rel=0.10), (ratio, nu / (1 - nu))


def _strip_load(material, pressure_pa, seconds=0.5):
    # over a rigid base: on the half-space's springs the whole lift settles with the strip
    g = uniform_grid(material=material, nx=40, nz=8, half_space=False)
    p = np.zeros(g.nx)
    p[17:23] = pressure_pa                 # a 1.2 m strip in the middle
    g.set_surface_pressure(p)
    ux = np.zeros((g.nz, g.nx))
    for _ in range(int(round(seconds / g.dt_s))):
        g.advance()
        ux += g.V[:g.N].reshape(g.nz, g.nx) * g.dt_s
    return g, ux


@pytest.mark.parametrize('weak', [False, True], ids=['elastic', 'plastic flow'])
def test_strip_load_pushes_soil_outward_and_heaves_beside_it(weak):
    """Paper §3: a cell shrinks along the larger force and expands across it. Under a
    strip load the soil beside the strip moves away from it on both sides; where the
    ground flows plastically at constant volume the surface next to the strip rises
    (heave), by a good share of the dent."""
    m = FILL.with_(cohesion_loose_pa=200.0, cohesion_dense_pa=200.0, friction_deg=5.0) \
        if weak else FILL
    g, ux = _strip_load(m, 6e3)
    left, right = ux[1, 12:17], ux[1, 23:28]          # the row below the top, beside the strip
    dent = g.surface_displacement_m()[17:23].mean()
    assert dent > 0
    assert np.all(left < 0) and np.all(right > 0), (left, right)
    assert min(-left.min(), right.max()) > 0.05 * dent
    beside = g.surface_displacement_m()[[15, 16, 23, 24]]   # negative = up
    if weak:
        assert g.plastic_strain[:, 17:23].max() > 0
        assert np.all(beside < -0.1 * dent), (beside, dent)


def test_anisotropy_changes_kb():
    """The horizontal stiffness now matters for the vertical response: a laterally softer
    ground (anisotropy_x 0.5) gives a drum stiffness kB at least 5 % lower, a stiffer one
    (3) a higher kB (measured +1.7 % with absorbing lane ends and spreading exponent 0.75,
    over 2 % with a reflecting far end and 1.0; it changed kB by 0.8 % with uncoupled axes;
    +0.8 % once the drum meets the surface as the contact skin spreads it, which smooths
    the lateral detail under it)."""
    from compactor_sim.scene import standing_response
    kb = {}
    for a in (0.5, 1.0, 3.0):
        kb[a] = standing_response(FILL.with_(anisotropy_x=a), 0.90, Settings(30.0, 1.2, 0.1),
                                  subgrade=SUBGRADE.with_(anisotropy_x=a),
                                  duration_s=1.5)['kb_mn_m']
    assert kb[0.5] < 0.95 * kb[1.0], kb
    assert kb[3.0] > kb[1.0], kb


def test_wall_foundation_moves_and_absorbs_base_is_rigid():
    """The wall's foundation (last column) moves with the ground and does not compact; both
    ends absorb (Lysmer-Kuhlemeyer dashpots), the base stays still."""
    g = SoilGrid([FILL, SUBGRADE], np.zeros((6, 12), int), np.full((6, 12), 1600.0), wall=True)
    load(g, 30e3, 0.05, cols=slice(3, 5))
    v = g.V.reshape(2, g.nz, g.nx)
    assert np.all(v[:, -1, :] == 0.0) and np.abs(v[:, :-1, -1]).max() > 0.0
    assert not g.active[:, -1].any() and not g.active[-1].any()
    inner = g.alpha_per_s[:-2, 1:-1].max()
    assert g.alpha_per_s[:-2, 0].min() > 5 * inner and g.alpha_per_s[:-2, -1].min() > 5 * inner


def test_vectorised_step_equals_per_cell_loop():
    sc = Scene(nx=16, nz=6, lane_margin_m=0.6, precision=EXACT,
               layers=[Layer(0.3, FILL, 1560.0), Layer(10.0, SUBGRADE, 1900.0)])
    a = Simulation(sc, settings=Settings(30.0, 1.2, 1.0))
    a.soil_step = a.grid.advance                         # the vectorised numpy step
    b = Simulation(sc, settings=Settings(30.0, 1.2, 1.0))
    b.soil_step = lambda j, f: reference.advance_loop(b.grid, j, f)
    for _ in range(300):
        a.step()
        b.step()
    assert a.grid.rho.max() > 1600                       # compaction happened on the way
    assert np.allclose(a.grid.V, b.grid.V, rtol=0, atol=1e-9 * np.abs(a.grid.V).max())
    assert np.allclose(a.grid.rho, b.grid.rho, rtol=1e-12)
    assert a.drum.z_m == pytest.approx(b.drum.z_m, rel=1e-9)


def test_plastic_flow_past_elastic_limit_keeps_density():
    """Past the shear (elastic) limit the ground flows at constant volume: a permanent
    dent without any density change, and a load cycle that does not close (hysteresis)."""
    weak = FILL.with_(cohesion_loose_pa=200.0, cohesion_dense_pa=200.0, friction_deg=5.0)
    g = uniform_grid(material=weak)
    rho0 = g.rho.copy()
    load(g, 6e3, 0.3)                      # below p_c: no compaction
    loaded = g.surface_displacement_m()[6:10].mean()
    unload_and_settle(g)
    assert np.array_equal(g.rho, rho0)
    residual = g.surface_displacement_m()[6:10].mean()
    assert residual > 0.1 * loaded > 0, (residual, loaded)
    assert g.plastic_strain[:, 6:10].max() > 0


@pytest.mark.parametrize('step', ['loop', 'compiled'])
def test_loop_equals_vectorised_in_plastic_flow(step):
    from compactor_sim import kernel
    other = reference.advance_loop if step == 'loop' else kernel.advance_compiled
    weak = FILL.with_(cohesion_loose_pa=200.0, cohesion_dense_pa=200.0, friction_deg=5.0)
    a, b = (uniform_grid(material=weak, precision=EXACT) for _ in range(2))
    for g in (a, b):
        p = np.zeros(g.nx)
        p[6:10] = 30e3
        g.set_surface_pressure(p)
    for _ in range(200):
        a.advance()
        other(b)
    assert a.plastic_strain.max() > 0 and a.rho.max() > 1560
    assert np.allclose(a.plastic_strain, b.plastic_strain, rtol=1e-9, atol=1e-15)
    assert np.allclose(a.V, b.V, rtol=0, atol=1e-9 * np.abs(a.V).max())


def _passes_over_dense_fill(rho_kg_m3, settings, passes=6, grid=False):
    """Lift-mean degree after each pass over dense fill, the density crushed (and the
    grid when asked)."""
    sc = Scene(nx=26, nz=12, layers=[Layer(0.4, FILL, rho_kg_m3), Layer(10.0, SUBGRADE, 1900.0)],
               wall=False, lane_margin_m=0.8)
    sim = Simulation(sc, settings=settings)
    docs = sim.degree_by_pass(passes, 1.6, 3.6)
    return (docs, sim.grid.crushed_kg_m3) + ((sim.grid,) if grid else ())


def _bounded_loosening(rho_kg_m3, settings, passes):
    """Passes over dense fill: the density crushed and the largest loosening of a lift
    cell below the densest it reached (kg/m³), asserted within crush_loosening of it."""
    _, crushed, g = _passes_over_dense_fill(rho_kg_m3, settings, passes, grid=True)
    loss, bound = _loosening(g)
    assert loss <= bound + 1e-9, (loss, bound)
    return crushed, loss


def _loosening(grid):
    """Largest loss of density below the densest a lift cell reached (kg/m³), and its
    bound: crush_loosening of that density (crushing, ARCHITECTURE §7)."""
    lift = slice(0, 4)
    loss = (grid.crush_damage[2] - grid.rho)[lift]
    return float(loss.max()), float((FILL.crush_loosening * grid.crush_damage[2][lift]).max())


@pytest.mark.parametrize('rho0', [1800.0, 1900.0])
def test_heavy_slow_passes_crush_a_little_and_the_nominal_setting_does_not(rho0):
    """Heavy slow passes (30 Hz / 2 mm / 0.5 m/s) break dense fill's structure by peak
    stress: it crushes, loosening no cell by more than crush_loosening of the densest it
    reached (field over-compaction loosens by 1-2 %, not the 16 % the law once gave,
    which made energy); the nominal setting on the same ground keeps gaining and crushes
    nothing. Threshold-driven, so over four starts 1e-6 kg/m³ apart."""
    crushed_runs = sum(_bounded_loosening(rho0 + 1e-6 * k, Settings(30.0, 2.0, 0.5), 7)[0] > 0
                       for k in range(4))
    assert crushed_runs >= 3, crushed_runs
    nominal, crushed = _passes_over_dense_fill(rho0, Settings(30.0, 1.2, 1.0), passes=3)
    assert crushed == 0.0 and np.all(np.diff(nominal) > 0), nominal


def test_slow_heavy_passes_at_50_hz_break_dense_fill_by_input_energy():
    """50 Hz / 2 mm / 0.5 m/s over 1900 kg/m³ fill: far above the drum-ground resonance
    the cells see ~270 kPa, half the crushing limit, but ~28 load cycles a passage; the
    input energy breaks the structure once the fill is dense: cells loosen, by more than
    1 kg/m³ and at most crush_loosening of the densest they reached. Threshold-driven and
    started where the drum turns, so over six starts 1e-6 kg/m³ apart (measured: the
    largest loosening 39 kg/m³, 2 % of 1970)."""
    loosened = []
    for k in range(6):
        crushed, loss = _bounded_loosening(1900.0 + 1e-6 * k, Settings(50.0, 2.0, 0.5), 6)
        loosened.append(bool(crushed > 0 and loss > 1.0))
    assert sum(loosened) >= 4, loosened


@pytest.mark.parametrize('setting', [(30.0, 1.2, 1.0), (30.0, 1.2, 0.4)],
                         ids=['nominal', 'slow nominal (soft recipe)'])
def test_settings_short_of_heavy_do_not_crush_dense_fill(setting):
    """The nominal setting and its slow variant (the soft ground's recipe, the most input
    energy of the safe settings: at most 11.2 of the 13 units of p_cr²/(2M) that break dense
    fill, measured over 6 passes) compact dense fill towards 0.98-0.99 and crush nothing."""
    docs, crushed = _passes_over_dense_fill(1900.0, Settings(*setting))
    assert crushed == 0.0 and np.all(np.diff(docs) > 0) and docs[-1] > 0.975, docs


def test_largest_fall_of_a_degree_history():
    assert largest_fall([0.90, 0.95, 0.87, 0.96]) == (1, pytest.approx(0.08))
    assert largest_fall([0.90, 0.93, 0.95]) == (0, 0.0)


def test_energy_breakage_needs_a_dense_skeleton():
    """The input energy that breaks the skeleton falls with density (a loose one spends it
    on compaction) and is crush_energy_ratio at rho_max."""
    rho = np.linspace(1560, 1990, 30)
    n = FILL.crushing_energy(rho)
    assert np.all(np.diff(n) < 0)
    assert FILL.crushing_energy(FILL.rho_max_kg_m3) == pytest.approx(FILL.crush_energy_ratio)
    assert FILL.crushing_energy(FILL.rho_loose_kg_m3) == pytest.approx(
        FILL.crush_energy_ratio * FILL.crush_energy_loose_factor)


def test_compiled_step_equals_vectorised_and_per_cell():
    """The numba kernel against both references in a drum run with compaction (plastic
    flow: test_loop_equals_vectorised_in_plastic_flow). Not bit for bit: the kernel's
    fast-math flags (reordered sums, fused multiply-adds, reciprocals of loop-invariant
    divisors) change last bits, so velocities agree to 1e-9 of the largest and densities
    to 1e-12 relative after 300 steps."""
    from compactor_sim import kernel
    sc = Scene(nx=16, nz=6, lane_margin_m=0.6, precision=EXACT,
               layers=[Layer(0.3, FILL, 1560.0), Layer(10.0, SUBGRADE, 1900.0)])
    sims = [Simulation(sc, settings=Settings(30.0, 1.2, 1.0)) for _ in range(3)]
    sims[0].soil_step = sims[0].grid.advance
    sims[1].soil_step = lambda j, f: kernel.advance_compiled(sims[1].grid, j, f)
    sims[2].soil_step = lambda j, f: reference.advance_loop(sims[2].grid, j, f)
    for _ in range(300):
        for s in sims:
            s.step()
    vec, comp, loop = (s.grid for s in sims)
    assert vec.rho[:3].max() > 1570                      # the lift compacted on the way
    for other in (comp, loop):
        assert np.allclose(vec.V, other.V, rtol=0, atol=1e-9 * np.abs(vec.V).max())
        assert np.allclose(vec.rho, other.rho, rtol=1e-12)


@pytest.mark.parametrize('wall, half_space', [(False, False), (True, False), (True, True)],
                         ids=['no wall', 'wall, power-law damping', 'wall, half-space base'])
def test_compiled_loop_equals_step_by_step_numpy(wall, half_space):
    """Simulation.advance (drum and ground in one compiled loop, kernel.run_steps) against
    Simulation.step with the vectorised numpy ground: same windows, same state (a pass
    with compaction, turnaround, the damping following the drum, the wall PPV; the links
    to the half-space re-derived by kernel._links_of_cells as SoilGrid.update_parameters
    derives them)."""
    sc = Scene(nx=20, nz=8, lane_margin_m=0.6, wall=wall, precision=EXACT, half_space=half_space)
    fast = Simulation(sc, settings=Settings(30.0, 1.2, 1.5))
    slow = Simulation(sc, settings=Settings(30.0, 1.2, 1.5), soil_step=None)
    slow.soil_step, slow._compiled = slow.grid.advance, False
    assert fast._compiled
    fast.run(max_passes=1)
    slow.run(max_passes=1)
    assert fast.drum.passes == slow.drum.passes == 1
    assert len(fast.windows) == len(slow.windows) > 5
    assert fast.time_s == pytest.approx(slow.time_s, abs=1e-12)
    a, b = fast.grid, slow.grid
    assert a.rho.max() > 1600
    assert np.allclose(a.V, b.V, rtol=0, atol=1e-9 * np.abs(b.V).max())
    assert np.allclose(a.rho, b.rho, rtol=1e-12)
    assert np.allclose(a.P, b.P, rtol=0, atol=1e-9 * np.abs(b.P).max())
    # the compiled compaction update (kernel._compact) re-derived the links as numpy did
    assert not np.array_equal(a.Kv, sc.build().Kv)
    for x, y in ((a.Kh, b.Kh), (a.Kv, b.Kv), (a.Ch, b.Ch), (a.Sh, b.Sh), (a.Sv, b.Sv),
                 (a.lam_q, b.lam_q), (a.E_pa, b.E_pa), (a.p_geo_pa, b.p_geo_pa)):
        assert np.allclose(x, y, rtol=1e-9, atol=0)
    assert a.beta_max_s == pytest.approx(b.beta_max_s, rel=1e-12)
    # the damping followed the drum inside the compiled loop (kernel._set_source) as
    # SoilGrid.set_source did step by step
    assert a.source_x_m == pytest.approx(b.source_x_m, abs=1e-12) and a.source_x_m > sc.lane()[0] + 1.0
    assert np.allclose(a.alpha_per_s, b.alpha_per_s, rtol=1e-12, atol=0)
    assert np.allclose(a.keep, b.keep, rtol=1e-12, atol=0)
    assert np.allclose(a.plastic_strain, b.plastic_strain, rtol=1e-6, atol=1e-15)
    for wa, wb in zip(fast.windows, slow.windows):
        assert wa.cmv == pytest.approx(wb.cmv, rel=1e-6) and wa.kb_mn_m == pytest.approx(wb.kb_mn_m, rel=1e-6)
        assert wa.wall_ppv_mm_s == pytest.approx(wb.wall_ppv_mm_s, rel=1e-6, abs=1e-12)
        assert wa.energy_j == pytest.approx(wb.energy_j, rel=1e-9)
    if wall:
        assert max(w.wall_ppv_mm_s for w in fast.windows) > 1.0


@pytest.mark.parametrize('case', ['crushing', 'energy crushing', 'plastic flow'])
def test_compiled_compaction_update_equals_numpy(case):
    """kernel.compaction_compiled (every branch of the update compiled, in place) and the
    per-cell reference.advance_loop against SoilGrid.compaction_update step by step:
    overload that crushes after its onset, input energy that crushes below the crushing
    limit, or a weak soil that flows past its elastic limit, with the links re-derived."""
    from compactor_sim import kernel
    if case == 'crushing':
        mat = FILL.with_(p_crush_pa=60e3, crush_onset_s=0.02)
        rho, pressure = 1750.0, 150e3
    elif case == 'energy crushing':       # 150 kPa < p_cr ≈ 424 kPa: only the energy breaks
        mat = FILL.with_(crush_energy_ratio=0.005)
        rho, pressure = 1750.0, 150e3
    else:
        mat = FILL.with_(cohesion_loose_pa=200.0, cohesion_dense_pa=200.0, friction_deg=5.0)
        rho, pressure = 1560.0, 30e3
    a, b, c = (uniform_grid(rho, material=mat, precision=EXACT) for _ in range(3))
    for g in (a, b, c):
        p = np.zeros(g.nx)
        p[6:10] = pressure
        g.set_surface_pressure(p)
    restiffened, overload_at_first_crush = 0, None
    for _ in range(400):
        a.advance()                                   # numpy step and update
        if overload_at_first_crush is None and a.crushed_kg_m3 > 0:
            overload_at_first_crush = a.crush_damage[0].max()
        before = b.Kv[b.N:].copy()
        kernel.advance_compiled(b)                    # compiled step and update
        restiffened += not np.array_equal(before, b.Kv[b.N:])
        reference.advance_loop(c)                     # per-cell step and update
    assert restiffened > 0
    if case == 'plastic flow':
        assert a.plastic_strain.max() > 0
    else:
        assert a.rho.min() < rho - 5 and a.crushed_kg_m3 > 0
    if case == 'energy crushing':      # it broke below p_cr: no overload when it began
        assert overload_at_first_crush == 0.0 and a.crush_damage[1].max() > 0
    for other in (b, c):
        assert other.crushed_kg_m3 == pytest.approx(a.crushed_kg_m3, rel=1e-9, abs=1e-12)
        for name in ('rho', 'crush_damage', 'last_pressure_pa', 'p_geo_pa', '_p_crit',
                     '_p_crush', 'Kh', 'Kv', 'Sh', 'Sv', 'lam_q', 'E_pa'):
            x, y = getattr(a, name), getattr(other, name)
            assert np.allclose(x, y, rtol=1e-9, atol=1e-12 * np.abs(x).max()), name
        assert np.allclose(a.plastic_strain, other.plastic_strain, rtol=1e-6, atol=1e-15)
        assert np.allclose(a.V, other.V, rtol=0, atol=1e-8 * np.abs(a.V).max())
        assert (a._limits_due, a._relaxing, a._flowing) == \
            (other._limits_due, other._relaxing, other._flowing)


def test_compiled_relaxation_reaches_only_as_far_as_cells_changed():
    """The compiled update notes how far its relaxation steps reach (up to the last cell
    whose density or flow strain changed): every step beyond is zero, so the ground step
    relaxes only the links and quads before it (on this ground the lift, about half
    the links; adding zero to the others would change nothing). Steps that another
    path made (new arrays) are relaxed over their whole length."""
    from compactor_sim import kernel
    sim = Simulation(Scene(nx=30, nz=8, lane_margin_m=0.6), settings=Settings(30.0, 1.2, 1.5))
    sim.run_for(0.6)
    g = sim.grid
    for _ in range(20):          # to an update that changed cells (not every one does)
        if g._relaxing:
            break
        sim.run_for(0.003)
    v, h, q = kernel._relax_ends(g)
    assert g._relaxing and 0 < v < g._relax_step.size and 0 < q < g._relax_q_step.size
    assert not g._relax_step[v:].any() and not g._relax_q_step[q:].any()
    assert g._relax_step[:v].any() and g._relax_q_step[:q].any()
    if g._flowing:
        assert not g._relax_h_step[h:].any()
    g._relax_step = g._relax_step.copy()          # as the numpy update hands new arrays
    assert kernel._relax_ends(g) == (g._relax_step.size, g._relax_h_step.size,
                                     g._relax_q_step.size)


def test_compiled_links_rederived_by_columns_equal_a_full_derivation():
    """The compiled update re-derives only the links and quads around the columns whose
    cells' E or β changed (kernel._links_of_cells' column range): after a pass with
    compaction they equal every link derived from the cells' current laws."""
    from compactor_sim import kernel
    sim = Simulation(Scene(nx=30, nz=8, lane_margin_m=0.6), settings=Settings(30.0, 1.2, 1.5))
    sim.run(max_passes=1)
    g = sim.grid
    assert g.rho.max() > 1600
    kernel._prepare(g)
    cs = kernel._state_to(g)
    kernel._stale(cs, kernel._cell_laws(g.rho.reshape(-1), *g._law, g._lc, g.nx))
    lo, hi = int(cs[9]), int(cs[10])
    if hi >= lo:                 # bring the links of cells changed since the last update
        kernel._links_of_cells(g._law[1], g._law[2], g._cell_k, g.nx, g.dt_s, g.Kh, g.Kv,
                               g.Ch, g.Cv, g.lam_q, g.lam_c, g._lam_dt, g._Kdt, g._C,
                               g._work, lo, hi, kernel.base_links_of(g))
    held = [a.copy() for a in (g.Kh, g.Kv, g.Ch, g.Cv, g.lam_q, g.lam_c, g._lam_dt, g._Kdt,
                               g._C)]
    full = [a.copy() for a in held]
    kernel._links_of_cells(g._law[1], g._law[2], g._cell_k, g.nx, g.dt_s, *full, g._work.copy(),
                           0, g.nx - 1, kernel.base_links_of(g))
    for a, b in zip(held, full):
        assert np.array_equal(a, b)
    fresh = Scene(nx=30, nz=8, lane_margin_m=0.6).build()
    assert not np.array_equal(g.Kv, fresh.Kv)         # links did change on the way


def test_compiled_update_caches_follow_density_and_constants():
    """kernel._compaction caches per cell the input energy's decay exp(−dt/t_mem) and
    n_cr(ρ) (with the density it was evaluated at), and runs the laws only for the cells
    that crush, compact or flow: with the input energy changed at run time (crush_memory_s,
    crush_energy_ratio: the cache is dropped) and a shorter update (dt changes), it still
    equals SoilGrid.compaction_update step by step, and the energy breaks the ground
    only after the threshold was lowered."""
    from compactor_sim import kernel
    mat = FILL.with_(crush_energy_ratio=50.0)
    a, b = (uniform_grid(1750.0, material=mat, precision=EXACT) for _ in range(2))
    for g in (a, b):
        p = np.zeros(g.nx)
        p[6:10] = 150e3
        g.set_surface_pressure(p)
    for step in range(600):
        if step == 200:          # constants changed in place, as a node's parameter does
            for g in (a, b):
                g.params.crush_memory_s[:] = 0.5
                g.params.crush_energy_ratio[:] = 0.005
            assert a.crushed_kg_m3 == b.crushed_kg_m3 == 0.0
        if step == 400:          # a compaction update after fewer steps: another dt
            for g in (a, b):
                g.substeps = 7
        a.advance()
        kernel.advance_compiled(b)
    assert a.crushed_kg_m3 > 0 and b._cache[2][~np.isnan(b._cache[2])].size > 0
    assert b.crushed_kg_m3 == pytest.approx(a.crushed_kg_m3, rel=1e-9)
    for name in ('rho', 'crush_damage', 'last_pressure_pa', '_p_crush', 'E_pa'):
        x, y = getattr(a, name), getattr(b, name)
        assert np.allclose(x, y, rtol=1e-9, atol=1e-12 * np.abs(x).max()), name
    assert np.allclose(a.V, b.V, rtol=0, atol=1e-8 * np.abs(a.V).max())


def test_compaction_updates_at_a_fixed_time_whatever_the_cell_size():
    # the interval is a property of the model: finer cells (smaller dt) take more steps
    # per update, not more updates per second; dt divides the interval
    from compactor_sim.soil import COMPACTION_INTERVAL_S
    seen = set()
    for dx in (0.4, 0.2, 0.1, 0.05):
        g = Scene(nx=int(round(8.0 / dx)), nz=8, dx_m=dx).build()
        limit = Scene(nx=int(round(8.0 / dx)), nz=8, dx_m=dx).build(substeps=1).dt_s
        assert g.dt_s <= limit * (1.0 + 1e-12)
        assert g.substeps * g.dt_s == pytest.approx(COMPACTION_INTERVAL_S, rel=1e-12)
        seen.add(g.substeps)
    assert len(seen) >= 2                   # the grids do differ in dt
    g = Scene(nx=40, nz=8).build(compaction_interval_s=1.0e-3)
    assert g.substeps * g.dt_s == pytest.approx(1.0e-3, rel=1e-12)
    g = Scene(nx=40, nz=8).build(substeps=7)        # explicit: at the stability limit
    assert g.substeps == 7 and g.dt_s == Scene(nx=40, nz=8).build(substeps=1).dt_s
    with pytest.raises(ValueError, match='compaction_interval_s'):
        Scene(nx=40, nz=8).build(compaction_interval_s=0.0)


def test_kernel_cache_is_keyed_by_the_sources_it_compiles(tmp_path):
    # numba stamps a cache with its own file only; the kernel compiles drum.py's contact
    # and soil.py's crushing law into its loops, so its stamp covers those files too
    from compactor_sim import kernel
    stamp = kernel.dependency_stamp()
    assert kernel._run._cache._cache_file._source_stamp == stamp
    assert kernel._compact._cache._cache_file._source_stamp == stamp
    import os
    here = os.path.dirname(kernel.__file__)
    for name in kernel.DEPENDENCIES:
        (tmp_path / name).write_bytes(open(os.path.join(here, name), 'rb').read())
    assert kernel.dependency_stamp(str(tmp_path)) == stamp
    (tmp_path / 'drum.py').write_bytes((tmp_path / 'drum.py').read_bytes() + b'\n# edit\n')
    assert kernel.dependency_stamp(str(tmp_path)) != stamp
    assert {'drum.py', 'soil.py'} <= set(kernel.DEPENDENCIES)


def test_a_thick_lift_starts_settled_under_its_own_weight():
    # cells whose overburden exceeds p_c(ρ) as placed hold ρ_eq of it; shallow ones keep
    # their density (the default 0.4 m lift is unchanged)
    thick = Scene(nx=12, nz=20, layers=[Layer(1.6, FILL, 1560.0), Layer(10.0, SUBGRADE, 1900.0)],
                  wall=False)
    g, placed = thick.build(), Scene(**{**vars(thick), 'settled': False}).build()
    assert np.all(g.rho >= placed.rho)
    deep = g.rho[15, 5]                      # 1.55 m: overburden ~24 kPa > p_c0 = 15 kPa
    assert deep > 1560.0 + 20.0
    p_geo = g._geostatic()[15, 5]
    assert deep == pytest.approx(float(FILL.equilibrium_density_kg_m3(p_geo)), abs=0.5)
    assert np.all(g.rho[:9] == 1560.0)       # above ~0.95 m the overburden is below p_c0
    assert np.array_equal(Scene().build().rho, Scene(settled=False).build().rho)
