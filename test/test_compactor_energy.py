"""Energy of the compactor model: crushing gives back no more than the ground stored, and
the per-pass audit (compactor_sim.energy) closes on crushing passes."""
import numpy as np
import pytest

from compactor_sim.drum import Compactor, Settings
from compactor_sim.scene import FILL, SOFT_FILL, SUBGRADE, Layer, Scene, Simulation
from compactor_sim.soil import crush_drop_kg_m3


def test_crush_drop_is_bounded_in_size_rate_and_energy():
    """Over random cells: never below the floor max(ρ_broken, ρ_peak·(1 − loosening)); no
    faster than the rate bound; the work of the loosening against σ_z, V·(σ·Δε + ½·M·Δε²),
    within release_ratio of the stored V·σ²/(2M); nothing where the cell is not pressed."""
    rng = np.random.default_rng(7)
    n = 20000
    rho = rng.uniform(1700.0, 2000.0, n)
    peak = rho + rng.uniform(0.0, 60.0, n)
    rho_broken = np.full(n, 1650.0)
    loosening = rng.uniform(0.005, 0.05, n)
    release = rng.uniform(0.1, 1.0, n)
    excess = rng.uniform(0.0, 5.0, n)
    tau_s, dt_s = 0.05, 0.0029
    sigma = rng.uniform(-100e3, 800e3, n)
    youngs = rng.uniform(12e6, 80e6, n)
    nu = rng.uniform(0.1, 0.45, n)
    drop = crush_drop_kg_m3(rho, peak, rho_broken, loosening, release, excess, tau_s, dt_s,
                            sigma, youngs, nu)
    floor = np.maximum(rho_broken, peak * (1.0 - loosening))
    assert np.all(drop >= 0.0)
    assert np.all(rho - drop >= np.minimum(rho, floor) - 1e-9)
    assert np.all(drop <= np.maximum(rho - floor, 0.0) * dt_s * np.minimum(excess, 1.0) / tau_s
                  + 1e-12)
    modulus = youngs * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu))
    strain = rho / (rho - drop) - 1.0
    s = np.maximum(sigma, 0.0)
    work = s * strain + 0.5 * modulus * strain ** 2
    assert np.all(work <= release * s ** 2 / (2.0 * modulus) * (1.0 + 1e-9) + 1e-12)
    assert np.all(drop[sigma <= 0.0] == 0.0)
    # the bound is reached: where the rate allows more, the energy is what stops it
    energy_bound = (work >= 0.999 * release * s ** 2 / (2.0 * modulus)) & (sigma > 0)
    assert energy_bound.sum() > n // 10


def _crushing_run(material, drum_mass_kg, passes=3, frequency_hz=30.0, half_space=False):
    """Dense fill made easy to break (crushing limit 300 kPa) on a short lane, 2 mm at
    0.5 m/s, with the audit; returns the simulation, the drum's largest rise above the
    surface (m) and the density crushed in each pass (kg/m³, summed over the cells)."""
    weak = material.with_(p_crush_pa=300e3)
    sc = Scene(nx=26, nz=12, layers=[Layer(0.4, weak, 1900.0), Layer(10.0, SUBGRADE, 1900.0)],
               wall=False, lane_margin_m=0.8, half_space=half_space)
    sim = Simulation(sc, compactor=Compactor(drum_mass_kg=drum_mass_kg),
                     settings=Settings(frequency_hz, 2.0, 0.5), audit=True)
    rise, crushed = 0.0, []
    while sim.drum.passes < passes:
        before = sim.drum.passes
        sim.advance()
        # the drum's lowest point above the ground surface (z positive downwards)
        rise = max(rise, float(sim.grid.surface_displacement_m().min() - sim.drum.z_m))
        if sim.drum.passes != before:
            crushed.append(sim.grid.crushed_kg_m3)
    return sim, rise, np.diff(np.concatenate([[0.0], crushed]))


@pytest.mark.parametrize('drum_mass_kg', [1500.0, 3000.0])
@pytest.mark.parametrize('material', [FILL, SOFT_FILL], ids=['fill', 'soft fill'])
def test_energy_audit_closes_on_crushing_passes(material, drum_mass_kg):
    """Passes 2 and 3 crush (and pass 1 but on soft fill under the light drum); per pass the work of exciter, gravity and drive equals what the
    ground dissipated plus the change of stored and kinetic energy to 1 % (measured
    ≤ 3e-8 with the explicit step's own O(dt²) terms, which take out up to 5.4 % of the
    work in);
    every dissipation channel takes energy out (crushing put in none that compaction,
    slip and damping did not take out again); no cell loosened by more than
    crush_loosening; the drum stays within a few amplitudes of the ground (measured
    ≤ 9.8 mm above it at 2 mm; the earlier law sent it tens of metres up)."""
    sim, rise, crushed = _crushing_run(material, drum_mass_kg)
    assert np.all(crushed[1:] > 0), crushed
    rows = sim.energy_audit.passes
    assert [r.pass_index for r in rows] == [1, 2, 3]
    for r in rows:
        assert r.work_in_j > 50e3, r
        assert r.closure <= 0.01, r
        for name in ('dampers_j', 'absorbed_j', 'slip_j', 'rest_shape_j', 'stiffness_j'):
            assert getattr(r, name) >= 0.0, (name, r)
        assert abs(r.scheme_j) <= 0.1 * r.work_in_j, r
    g = sim.grid
    loss = g.crush_damage[2] - g.rho
    assert np.all(loss <= material.crush_loosening * g.crush_damage[2] + 1e-9), loss.max()
    assert rise <= 8 * 2.0e-3, rise


@pytest.mark.parametrize('frequency_hz', [20.0, 35.0, 50.0])
def test_drum_stays_near_the_ground_at_full_amplitude(frequency_hz):
    """At the eccentric's largest amplitude (2 mm) and the frequencies of jumping and of
    chaotic motion, over dense fill that crushes, the drum never rises above the surface by
    more than eight amplitudes (measured ≤ 1.6 mm)."""
    sim, rise, crushed = _crushing_run(FILL, 3000.0, passes=3, frequency_hz=frequency_hz)
    assert sim.grid.crushed_kg_m3 > 0
    assert rise <= 8 * 2.0e-3, rise
    assert all(r.closure <= 0.01 for r in sim.energy_audit.passes)


def test_energy_audit_closes_over_the_half_space():
    """Over the half-space base (Scene half_space) the audit still closes to 1 % on crushing
    passes: its normal dashpot is a link damper (dampers_j), its tangential one a
    mass-proportional absorber (absorbed_j), its springs hold elastic energy like links."""
    sim, rise, crushed = _crushing_run(FILL, 3000.0, passes=2, half_space=True)
    assert sim.grid.half_space and crushed.sum() > 0, crushed
    for r in sim.energy_audit.passes:
        assert r.work_in_j > 50e3, r
        assert r.closure <= 0.01, r
        assert min(r.dampers_j, r.absorbed_j) >= 0.0, r
    assert rise <= 8 * 2.0e-3, rise
