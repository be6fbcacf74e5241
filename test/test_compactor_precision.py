"""Single- against double-precision ground state of the compiled compactor loop
(SoilGrid precision, ARCHITECTURE §7).

float32 rounds every step of the ground differently from float64, and the drum's
bouncing is chaotic (partial lift-off, double jump): two runs part after a few
passes, as two float64 runs from starts 1e-6 kg/m³ apart do. So the equivalence is
stated in statistics, over several starts and settings, three passes each.
Tolerances (pooled over the starts of one setting, float32 against float64):
lift-mean degree of compaction after every pass and its 10th percentile over the
columns within 0.003, mean CMV and mean kB of the steady windows within 3 %, mean
wall PPV of the windows within 5 %, the operating mode of the windows equal in
>= 70 % of them and no less often than between two float64 starts (less 0.1).
Over the first steps, before the runs part, the two agree to 1e-4 of the largest
velocity; a long static load in float32 settles where float64 does and stays there.
"""
import numpy as np
import pytest

from compactor_sim import kernel
from compactor_sim.drum import Settings
from compactor_sim.scene import FILL, SUBGRADE, Layer, Scene, Simulation
from compactor_sim.soil import DEFAULT_PRECISION, SoilGrid

PASSES, STARTS = 3, 4


def _scene(precision, start, nx=40, nz=10):
    """A lift over subgrade with a wall; ``start`` moves the lift's density by 1e-6 kg/m³."""
    return Scene(nx=nx, nz=nz, lane_margin_m=1.0, precision=precision,
                 layers=[Layer(0.4, FILL, 1560.0 + 1e-6 * start), Layer(10.0, SUBGRADE, 1900.0)])


def _passes(precision, settings, start):
    sc = _scene(precision, start)
    sim = Simulation(sc, settings=settings)
    x0, x1 = sc.lane()
    degree = sim.degree_by_pass(PASSES, x0, x1)
    columns = sim.grid.degree_of_compaction()[:4, 5:-5].mean(axis=0)   # the lift, lane
    steady = [w for w in sim.windows if w.steady]
    assert sim.grid.V.dtype == np.dtype(precision)
    return dict(degree=degree, p10=np.percentile(columns, 10),
                cmv=np.array([w.cmv for w in steady]), kb=np.array([w.kb_mn_m for w in steady]),
                ppv=np.array([w.wall_ppv_mm_s for w in steady]),
                mode=np.array([w.mode for w in steady]))


def _agree(a, b):
    n = min(a.size, b.size)
    return float(np.mean(a[:n] == b[:n]))


def test_default_precision_and_bad_precision_refused():
    assert DEFAULT_PRECISION == 'float32'
    g = Scene(nx=12, nz=5).build()
    assert g.V.dtype == g.Th.dtype == g.P.dtype == g.keep.dtype == np.float32
    assert g.rho.dtype == g.Kv.dtype == g.uz_top.dtype == np.float64      # the slow state
    with pytest.raises(ValueError, match='precision'):
        SoilGrid([FILL], np.zeros((5, 12), int), np.full((5, 12), 1560.0), precision='half')


@pytest.mark.parametrize('settings', [Settings(30.0, 1.2, 1.0), Settings(30.0, 1.6, 0.8),
                                      Settings(40.0, 0.8, 0.6)], ids=str)
def test_float32_equals_float64_in_statistics(settings):
    runs = {p: [_passes(p, settings, k) for k in range(STARTS)] for p in ('float64', 'float32')}
    d64, d32 = runs['float64'], runs['float32']
    assert d64[0]['degree'][-1] > d64[0]['degree'][0] > 0.85         # the lift compacted
    mean = {p: np.mean([r['degree'] for r in runs[p]], axis=0) for p in runs}
    assert np.abs(mean['float32'] - mean['float64']).max() <= 0.003, mean
    p10 = {p: np.mean([r['p10'] for r in runs[p]]) for p in runs}
    assert abs(p10['float32'] - p10['float64']) <= 0.003, p10
    for key, tol in (('cmv', 0.03), ('kb', 0.03), ('ppv', 0.05)):
        a = np.nanmean(np.concatenate([r[key] for r in d64]))
        b = np.nanmean(np.concatenate([r[key] for r in d32]))
        assert a > 0 and abs(b / a - 1.0) <= tol, (key, a, b)
    same = np.mean([_agree(x['mode'], y['mode']) for x, y in zip(d64, d32)])
    between64 = np.mean([_agree(d64[0]['mode'], y['mode']) for y in d64[1:]])
    assert same >= 0.7 and same >= between64 - 0.1, (same, between64)


def test_float32_follows_float64_until_the_runs_part():
    """The same equations: over the first 300 steps of a drum run with compaction the
    single-precision loop stays within 1e-4 of the largest velocity of the double one
    (rounding, not a different scheme: a wrong term would be off by its whole size)."""
    sims = [Simulation(_scene(p, 0, nx=20, nz=8), settings=Settings(30.0, 1.2, 1.5))
            for p in ('float64', 'float32')]
    for s in sims:
        s.run_for(300 * s.dt_s)
    a, b = (s.grid for s in sims)
    assert a.rho.max() > 1600                            # compaction on the way
    assert np.allclose(a.V, b.V, rtol=0, atol=1e-4 * np.abs(a.V).max())
    assert np.allclose(a.P, b.P, rtol=0, atol=1e-4 * np.abs(a.P).max())
    assert np.allclose(a.rho, b.rho, rtol=1e-6)
    assert sims[0].drum.z_m == pytest.approx(sims[1].drum.z_m, rel=1e-4)


def test_numpy_step_in_float32_follows_the_compiled_one():
    """SoilGrid.advance (numpy) on a float32 grid: the same arrays in the same type, so
    over 300 steps with compaction it stays within 1e-4 of the largest velocity of the
    compiled float32 step (their operations round in another order) and keeps its
    arrays float32 (no silent promotion to double)."""
    sims = [Simulation(_scene('float32', 0, nx=20, nz=8), settings=Settings(30.0, 1.2, 1.5))
            for _ in range(2)]
    sims[1].soil_step, sims[1]._compiled = sims[1].grid.advance, False
    for _ in range(300):
        for s in sims:
            s.step()
    a, b = (s.grid for s in sims)
    assert a.rho.max() > 1600
    assert np.allclose(a.V, b.V, rtol=0, atol=1e-4 * np.abs(a.V).max())
    assert np.allclose(a.rho, b.rho, rtol=1e-6)
    for name in ('V', 'Th', 'Tv', 'P', 'Ch', 'Sh', 'lam_c', 'keep', '_relax_step', '_acc_q'):
        assert getattr(b, name).dtype == np.float32, name


def test_long_static_load_in_float32_settles_and_does_not_drift():
    """The lattice steps near its stability bound: round-off must not grow. A surface
    load held for 60 s (about 200 000 steps, below the compaction pressure) settles in
    float32 where it does in float64 and stays there: between 30 and 60 s the stored
    energy does not grow and the velocities stay at round-off (~4e-10 m/s). Measured:
    float32 5e-5 of the dent from float64; its dent moves 3e-5 of itself from 30 to 60
    s (the links' rounding, 6e-8 a step, walks as the root of the steps; it does not
    grow with itself). Tolerance 1e-3 of the dent for both."""
    out = {}
    for p in ('float64', 'float32'):
        g = SoilGrid([FILL], np.zeros((6, 16), int), np.full((6, 16), 1560.0), wall=False,
                     precision=p)
        pr = np.zeros(g.nx)
        pr[6:10] = 5e3
        g.set_surface_pressure(pr)
        half = int(round(30.0 / g.dt_s))
        for _ in range(half):
            kernel.advance_compiled(g)
        mid = g.surface_displacement_m().copy(), g.stored_energy_j()
        for _ in range(half):
            kernel.advance_compiled(g)
        out[p] = mid, (g.surface_displacement_m().copy(), g.stored_energy_j()), g
    _, (s64_end, e64_end), g64 = out['float64']
    (s32, e32), (s32_end, e32_end), g32 = out['float32']
    assert np.array_equal(g32.rho, g32.rho_initial)            # no compaction, elastic
    dent = s64_end[6:10].mean()
    assert dent > 5e-5
    assert np.allclose(s32_end, s64_end, rtol=0, atol=1e-3 * dent)      # where float64 is
    assert np.allclose(s32_end, s32, rtol=0, atol=1e-3 * dent)          # no drift
    assert e32_end == pytest.approx(e64_end, rel=1e-5)
    assert e32_end <= e32 * (1 + 1e-6)                         # the stored energy does not grow
    assert np.abs(g32.V).max() < 1e-8                          # m/s: at rest
