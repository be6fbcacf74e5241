"""Benchmark: simulated seconds per CPU second of the compactor model, and its fidelity checks.

The default scene, a 100 x 20 cell ground (20 m x 2 m) with a vibrating drum
at the time step the model needs (the explicit scheme's stability limit, see
SoilGrid.stable_dt), run three ways in the same process: the compiled loop
(compactor_sim.kernel.run_steps: drum, plane-strain ground and the compaction
updates in numba, the default of Simulation) with the ground state in float64 and
in float32 (SoilGrid precision; --repeats runs of each from the same start,
alternating, so each float32 run is compared with the float64 run just before it),
the vectorised numpy step (SoilGrid.advance, step by step, float64) and, on a short
span, the per-cell Python loop (compactor_sim.reference, float64).
Target: >= 20x real time per CPU second for the compiled loop at the default
precision, median of the runs (CPU time of this process: the wall-clock rate drops
when other jobs share the cores). Compilation is not timed. A split of the compiled
loop's time follows (best runs): the ground step alone
(kernel._soil repeated in compiled code), the compaction updates (the loop with and
without them), the windows' measures (CMV, kB, mode: Python, timed around
Simulation._close_window) and the rest (drum, loop, Python between stretches).
After the speed figures, the energy audit per pass (``--energy-passes``, a row each:
where the work of exciter, gravity and drive went, and the residual), then one line
per fidelity check of the model,
measured against expected (``--no-fidelity`` skips them, ~1 min). The packed
arithmetic of the ground step's hot loops is read from code compiled in this process
(float32: ymm ps, eight floats an instruction).

    .venv/bin/python benchmarks/bench_compactor.py [--seconds 3] [--repeats 3]
        [--loop-seconds 0.03] [--no-fidelity] [--energy-passes 5]
        [--grid-cells 0.2,0.1,0.05] [--no-bs5228] [--no-literature] [--half-space]
"""
import argparse
import functools
import os
import re
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')     # one core

import numpy as np  # noqa: E402

from compactor_sim import drum, kernel, measures, reference  # noqa: E402
from compactor_sim.drum import Settings  # noqa: E402
from compactor_sim.scene import (FILL, SUBGRADE, Layer, Scene, Simulation,  # noqa: E402
                                 largest_fall, standing_response)
from compactor_sim.soil import DEFAULT_PRECISION, SPREADING_EXPONENT, SoilGrid  # noqa: E402


def ground_step_us(sim, steps=2000):
    """CPU time (us) of one ground step alone (kernel._soil called from compiled code, as
    the loop calls it), from the state ``sim`` reached (which it changes: call it last)."""
    from numba import njit

    @njit
    def repeat(reps, args_a, j0, top, args_b):
        for _ in range(reps):
            kernel._soil(*args_a, j0, top, *args_b)

    g = sim.grid
    a, b, top = kernel._grid_args(g), kernel._grid_tail(g), np.zeros(0)
    repeat(1, a, 0, top, b)
    best = float('inf')
    for _ in range(3):
        c0 = time.process_time()
        repeat(steps, a, 0, top, b)
        best = min(best, (time.process_time() - c0) / steps * 1e6)
    return best


def vector_bits():
    """Width (bits) of the vectors numba's loops get in this process: a small loop compiled
    now (not from the cache) and its machine code read."""
    from numba import njit

    @njit(fastmath=True)
    def axpy(a, b):
        for i in range(a.size):
            a[i] += 2.0 * b[i]
    axpy(np.ones(64), np.ones(64))
    asm = next(iter(axpy.inspect_asm().values()))
    return 512 if 'zmm' in asm else 256 if 'ymm' in asm else 128


_ARITH = re.compile(r'\bv(?:add|sub|mul|div|min|max|f[n]?m(?:add|sub)\d+)p([sd])\s[^\n]*%([xyz])mm')


def packed_ops():
    """The ground step's hot loops compiled now in float32 and float64 (numba cannot
    show the machine code of cached functions) and their packed arithmetic counted:
    {loop: {dtype: 'ymm ps 12, ...'}}. ps on ymm: 8 floats per instruction. '_soil' is
    the whole step (its quads' loop, the helpers as inlined, and the double-precision
    surface sums: the ymm pd of float32)."""
    from numba import njit
    out = {}
    for fn, arrays, extra in ((kernel._links_acc, 8, (True,)), (kernel._capped_links, 7, ()),
                              (kernel._newton, 12, ()), (kernel._addq, 3, (0.5,)),
                              (kernel._relax_acc, 3, (True,))):
        fresh = njit(fastmath=True, error_model='numpy')(fn.py_func)
        out[fn.__name__] = {}
        for dt in (np.float32, np.float64):
            args = [np.ones(64, dt) for _ in range(arrays)]
            fresh(*args, *(dt(x) if isinstance(x, float) else x for x in extra))
            sig = [s for s in fresh.signatures if str(s[0].dtype) == np.dtype(dt).name][0]
            found = _ARITH.findall(fresh.inspect_asm(sig))
            out[fn.__name__][np.dtype(dt).name] = _kinds(found)
    fresh = njit(fastmath=True, error_model='numpy')(kernel._soil.py_func)
    out['_soil (quads)'] = {}                      # the whole step: its quads' loop and
    for p in ('float32', 'float64'):               # the double surface sums besides
        g = Scene(nx=12, nz=5, precision=p).build()
        fresh(*kernel._grid_args(g), 0, np.zeros(0), *kernel._grid_tail(g))
        sig = [s for s in fresh.signatures if str(s[0].dtype) == p][0]
        out['_soil (quads)'][p] = _kinds(_ARITH.findall(fresh.inspect_asm(sig)))
    return out


def _kinds(found):
    """'ymm ps 9, xmm ps 2' from the (type, register) pairs of packed instructions."""
    kinds = sorted(set(found), key=lambda k: (k[1], k[0]), reverse=True)
    return ', '.join(f'{w}mm p{t} {found.count((t, w))}' for t, w in kinds) or 'none'


def rate(sim, seconds):
    """Simulated seconds per wall second and per CPU second of this process over ``seconds``
    of simulated time (CPU time is what one core gives when other jobs share the machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run_for(seconds)
    return seconds / (time.perf_counter() - t0), seconds / (time.process_time() - c0)


def compiled_run(scene, settings, seconds):
    """One timed run of the compiled loop from the scene's start (0.2 s run-up untimed):
    (per wall second, per CPU second, CPU s of the windows' measures, the Simulation)."""
    sim = Simulation(scene, settings=settings)
    sim.run_for(0.2)                               # compile (or load the cache), run-up
    window_cpu = [0.0]
    close = sim._close_window

    def timed_close():                             # CPU time of the windows' measures
        c0 = time.process_time()
        w = close()
        window_cpu[0] += time.process_time() - c0
        return w
    sim._close_window = timed_close
    wall, cpu = rate(sim, seconds)
    return wall, cpu, window_cpu[0], sim


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=3.0, help='simulated span, compiled/numpy')
    ap.add_argument('--loop-seconds', type=float, default=0.03, help='simulated span, loop')
    ap.add_argument('--nx', type=int, default=100)
    ap.add_argument('--nz', type=int, default=20)
    ap.add_argument('--repeats', type=int, default=3,
                    help='timed runs of each precision, alternating')
    ap.add_argument('--no-fidelity', action='store_true', help='speed figures only')
    ap.add_argument('--energy-passes', type=int, default=5,
                    help='passes of the energy audit table (0: none)')
    ap.add_argument('--grid-cells', default='0.2,0.1,0.05',
                    help='cell widths (m) of the grid-convergence table ("": none)')
    ap.add_argument('--no-bs5228', action='store_true', help='skip the wall PPV table')
    ap.add_argument('--no-literature', action='store_true',
                    help='skip the table against the intelligent-compaction literature')
    ap.add_argument('--half-space', action='store_true',
                    help='the literature table over a half-space below the grid (Scene '
                         'half_space), not the rigid base')
    a = ap.parse_args()
    if a.repeats < 1 or a.seconds <= 0 or a.loop_seconds <= 0:
        ap.error('--repeats, --seconds and --loop-seconds must be positive')
    drum.use_wide_vectors()      # before anything compiles (the compactor node does the same)
    settings = Settings(30.0, 1.2, 1.0)
    precisions = ('float64', 'float32')
    scenes = {p: Scene(nx=a.nx, nz=a.nz, precision=p) for p in precisions}
    for p in precisions:                           # compile both before timing
        Simulation(scenes[p], settings=settings).run_for(0.01)
    runs = {p: [] for p in precisions}
    for _ in range(a.repeats):                     # alternating, from the same start
        for p in precisions:
            runs[p].append(compiled_run(scenes[p], settings, a.seconds))
    dt = runs['float64'][0][3].dt_s
    ground_us = {p: ground_step_us(runs[p][-1][3]) for p in precisions}
    bare_cpu = {p: 0.0 for p in precisions}
    for _ in range(a.repeats):                     # the same loop without compaction updates
        for p in precisions:
            bare = Simulation(scenes[p], settings=settings)
            bare.run_for(0.2)
            bare.grid.substeps = 10 ** 9
            bare_cpu[p] = max(bare_cpu[p], rate(bare, min(a.seconds, 1.0))[1])
    scene = scenes['float64']
    vec_sim = Simulation(scene, settings=settings, soil_step=None)
    vec_sim.soil_step, vec_sim._compiled = vec_sim.grid.advance, False    # numpy, step by step
    vec_sim.run_for(0.2)
    vec, vec_cpu = rate(vec_sim, a.seconds)
    slow = Simulation(scene, settings=settings, soil_step=None)
    slow.soil_step, slow._compiled = (lambda j, f: reference.advance_loop(slow.grid, j, f)), False
    slow.run_for(0.01)
    loop, loop_cpu = rate(slow, a.loop_seconds)
    print(f'grid {a.nx} x {a.nz} cells ({a.nx * scene.dx_m:.0f} m x {a.nz * scene.dz_m:.1f} m), '
          f'dt = {dt * 1e6:.0f} us ({1 / dt:.0f} steps per simulated second), '
          f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs')
    cpu = {p: np.array([r[1] for r in runs[p]]) for p in precisions}
    for p in precisions:
        c = cpu[p]
        best = int(np.argmax(c))
        print(f'compiled {p:<8}: {runs[p][best][0]:8.3f} x real time per wall second, '
              f'{c[best]:7.3f} x per CPU second ({dt / c[best] * 1e6:7.1f} us CPU per step; '
              f'best of {a.repeats} runs of {a.seconds:g} s, all '
              f'{"/".join(f"{x:.1f}" for x in c)}, median {np.median(c):.1f})')
    for name, w, c, span in (('vectorised numpy', vec, vec_cpu, a.seconds),
                             ('per-cell loop', loop, loop_cpu, a.loop_seconds)):
        print(f'{name:<17}: {w:8.3f} x real time per wall second, {c:7.3f} x per CPU second '
              f'({dt / c * 1e6:7.1f} us CPU per step, {span:g} s simulated, float64)')
    ratio = cpu['float32'] / cpu['float64']        # each pair run back to back
    print(f'float32 / float64: {ratio.max():.2f} x best, {np.median(ratio):.2f} x median, '
          f'{ratio.min():.2f}-{ratio.max():.2f} over {a.repeats} pairs run back to back (CPU time)')
    default = DEFAULT_PRECISION
    comp_cpu = float(np.median(cpu[default]))
    print(f'compiled ({default}) / numpy : {comp_cpu / vec_cpu:8.2f} x (CPU time); '
          f'compiled / per-cell: {comp_cpu / loop_cpu:6.0f} x; numpy / per-cell: '
          f'{vec_cpu / loop_cpu:6.0f} x')
    for p in precisions:
        best = int(np.argmax(cpu[p]))               # best runs: the least disturbed
        total_us, bare_us = dt / cpu[p][best] * 1e6, dt / bare_cpu[p] * 1e6
        win_us = runs[p][best][2] / (a.seconds / dt) * 1e6
        g_us = ground_us[p]
        print(f'compiled {p}, where the time goes (us CPU per step, best runs): '
              f'ground step {g_us:.1f}, '
              f'compaction updates {total_us - bare_us:.1f}, windows\' measures (Python, '
              f'measures.py) {win_us:.1f}, drum + loop + the rest {bare_us - g_us - win_us:.1f} '
              f'(of {total_us:.1f}); the ground step alone allows {1e6 / (g_us / dt):.1f}x')
    print(f'numba loops {vector_bits()} bits wide (512 asked for by drum.use_wide_vectors: '
          f'{drum.WIDE_VECTORS}); one scheme (no other time stepping, no update skipped): '
          f'in float64 the compiled loop equals the numpy step to 1e-9 (test_compactor_soil), '
          f'float32 equals it in statistics (test_compactor_precision)')
    for name, ops in packed_ops().items():
        print(f'packed arithmetic of {name:<13}: float32 {ops["float32"]:<31} '
              f'float64 {ops["float64"]}')
    print(f'target >= 20x real time on one core (CPU time), compiled ({default}, median of '
          f'{a.repeats}): {"met" if comp_cpu >= 20 else "NOT met"} ({comp_cpu:.1f}x)')
    if a.energy_passes > 0:
        energy_table(a.energy_passes)
    if a.grid_cells:
        grid_convergence(sorted((float(c) for c in a.grid_cells.split(',')), reverse=True))
    if not a.no_bs5228:
        wall_ppv_table()
    if not a.no_literature:
        literature_table(half_space=a.half_space)
    if not a.no_fidelity:
        fidelity()


def energy_table(passes):
    """The energy audit (compactor_sim.energy) per pass, one row each, on 0.4 m of loose
    fill at 30 Hz / 2 mm / 0.5 m/s under the 3 t drum (the setting whose crushing once made
    energy): work in = dissipated + change of stored and kinetic, to the residual."""
    sim = Simulation(Scene(wall=False), settings=Settings(30.0, 2.0, 0.5), audit=True)
    print('energy audit, 0.4 m loose fill (1560 kg/m3), 30 Hz / 2 mm / 0.5 m/s, 3 t drum, '
          'kJ per pass: in = exciter + gravity + drive; dissipated = dampers + absorbed '
          '+ slip + rest shape (compaction, flow, crushing) + stiffness updates')
    print(f'{"pass":>4} {"exciter":>8} {"gravity":>8} {"drive":>7} {"dampers":>8} '
          f'{"absorbed":>8} {"slip":>7} {"rest":>7} {"stiff":>6} {"scheme":>7} {"d_stored":>8} '
          f'{"d_kin":>6} {"residual":>9} {"closure":>8} {"DoC":>6} {"crushed":>8} {"rise mm":>7}')
    rise = 0.0
    while sim.drum.passes < passes:
        done = sim.drum.passes
        sim.advance()
        rise = max(rise, float(sim.grid.surface_displacement_m().min() - sim.drum.z_m))
        if sim.drum.passes == done:
            continue
        r, g = sim.energy_audit.passes[-1], sim.grid
        doc = measures.track_degree_of_compaction(g, *sim.scene.lane(), sim.scene.lift_depth_m)
        print(f'{r.pass_index:>4} ' + ' '.join(
            f'{x * 1e-3:{w}.1f}' for x, w in (
                (r.exciter_j, 8), (r.gravity_j, 8), (r.drive_j, 7), (r.dampers_j, 8),
                (r.absorbed_j, 8), (r.slip_j, 7), (r.rest_shape_j, 7), (r.stiffness_j, 6),
                (r.scheme_j, 7), (r.elastic_change_j, 8), (r.kinetic_change_j, 6)))
              + f' {r.residual_j * 1e-3:9.2e} {r.closure:8.1e} {doc:6.3f} '
              f'{g.crushed_kg_m3:8.1f} {rise * 1e3:7.1f}')


def grid_convergence(cell_sizes_m, passes=3):
    """The default scene (20 m x 2 m, a wall at the far end, 30 Hz / 1.2 mm / 1 m/s) on cells
    of each width (dz = 0.1 m): the travelling measures per grid, then each grid's deviation
    from the finest. Targets: the two finest within 10 %, the default (0.2 m) within 15 % of
    the finest."""
    rows = {}
    for dx in cell_sizes_m:
        sc = Scene(nx=int(round(20.0 / dx)), nz=20, dx_m=dx)
        sim = Simulation(sc, settings=Settings(30.0, 1.2, 1.0))
        c0 = time.process_time()
        sim.run(max_passes=passes)
        cpu = time.process_time() - c0
        ws = [w for w in sim.windows if w.steady]

        def of(k, attr):
            return [getattr(w, attr) for w in ws if w.passes == k]
        rows[dx] = {'kB pass 1': float(np.nanmedian(of(0, 'kb_mn_m'))),
                    f'kB pass {passes}': float(np.nanmedian(of(passes - 1, 'kb_mn_m'))),
                    f'CMV pass {passes}': float(np.nanmedian(of(passes - 1, 'cmv'))),
                    'wall PPV': sim.wall_ppv_peak_mm_s, 'DoC': sim.summary()['doc_mean'],
                    'cpu': cpu}
    names = [k for k in rows[cell_sizes_m[0]] if k != 'cpu']
    print(f'grid convergence, default scene 20 m x 2 m with a wall, 30 Hz / 1.2 mm / 1 m/s, '
          f'{passes} passes (kB MN/m and CMV: medians of the steady windows; wall PPV mm/s: '
          f'peak of the run; deviation from the finest grid in brackets)')
    print(f'{"cell m":>7} ' + ' '.join(f'{n:>17}' for n in names) + f' {"CPU s":>6}')
    finest = rows[min(cell_sizes_m)]
    for dx, r in rows.items():
        print(f'{dx:7.3f} ' + ' '.join(
            f'{r[n]:9.3f} ({r[n] / finest[n] - 1:+5.1%})' if n == 'DoC' else
            f'{r[n]:9.1f} ({r[n] / finest[n] - 1:+5.1%})' for n in names) + f' {r["cpu"]:6.1f}')


def wall_ppv_table(distances_m=(2.0, 5.0, 10.0, 20.0), amplitudes_mm=(0.4, 0.6, 1.2, 2.0)):
    """Wall PPV of a drum vibrating in place (30 Hz, 0.1 m/s over 0.1 m) on frozen dense fill
    over subgrade, 2 m deep on 0.2 m cells, against BS 5228-2's roller formula: within its
    scatter when between half its 50 % curve and its 5 % curve; the dominant frequency of
    the foundation's vertical velocity (spectrum of the last 0.5 s) with the share of the
    velocity's energy at the excitation frequency and its first two harmonics."""
    frozen = FILL.with_(p_c0_pa=1e9, p_crush_pa=1e9)
    sub = SUBGRADE.with_(p_c0_pa=1e9, p_crush_pa=1e9)
    print('wall PPV against BS 5228-2 (steady vibratory roller, 1 drum 2 m wide), 30 Hz, '
          'standing drum on frozen dense fill; mm/s')
    print(f'{"dist m":>6} {"A mm":>5} {"model":>7} {"BS 50%":>7} {"BS 5%":>7} {"ratio50":>7} '
          f'{"f_dom Hz":>8} {"f,2f,3f":>7} verdict')
    for d in distances_m:
        for a in amplitudes_mm:
            sc = Scene(nx=int(round((d + 4.0) / 0.2)), nz=20, dx_m=0.2,
                       layers=[Layer(0.4, frozen, 1900.0), Layer(10.0, sub, 1900.0)])
            x = sc.wall_x_m() - d
            sim = Simulation(sc, settings=Settings(30.0, a, 0.1), lane=(x - 0.05, x + 0.05))
            sim.run_for(0.5)
            g, dt, vz = sim.grid, sim.dt_s, []
            for _ in range(int(0.5 / dt)):          # step by step: the foundation's record
                sim.step()
                vz.append(float(g.V[g.N + g.wall_ppv_col]))
            ppv = max(w.wall_ppv_mm_s for w in sim.windows if w.time_s > 0.4)
            v = np.asarray(vz) - np.mean(vz)
            spec = np.abs(np.fft.rfft(v * np.hanning(v.size))) ** 2
            f = np.fft.rfftfreq(v.size, dt)
            near = np.zeros(f.size, bool)
            for k in (1, 2, 3):
                near |= np.abs(f - 30.0 * k) <= 4.0
            mid = measures.bs5228_roller_ppv_mm_s(a, d)
            lo, hi = 0.5 * mid, measures.bs5228_roller_ppv_mm_s(a, d, k_s=276.0)
            print(f'{d:6.1f} {a:5.1f} {ppv:7.2f} {mid:7.2f} {hi:7.2f} {ppv / mid:7.2f} '
                  f'{f[np.argmax(spec)]:8.1f} {spec[near].sum() / spec.sum():7.0%} '
                  f'{"within" if lo <= ppv <= hi else "below" if ppv < lo else "above"}')


def literature_table(frequencies_hz=(25.0, 30.0, 35.0, 40.0, 45.0),
                     degrees=(0.85, 0.90, 0.95, 0.99), half_space=False):
    """Each anchor of the intelligent-compaction literature beside the model's value and a
    verdict: kB against frequency in contact mode (nearly independent, <= 15 % over 25-45
    Hz) and its range on dense fill (20-200 MN/m, the upper range on dense granular fill
    over a stiff subgrade), CMV against ground stiffness in contact mode (monotonic, 10-100
    on granular soils), the operating-mode map (Adam & Kopf: contact -> partial uplift ->
    double jump -> rocking -> chaos with rising amplitude, jumping favoured by stiff
    ground) and the depth profile of one pass (gain decaying with depth, influence depth).
    Standing drum on frozen ground (scene.standing_response) except the depth profile;
    ``half_space``: a half-space below the grid (Scene half_space), not a rigid base."""
    print('against the intelligent-compaction literature (standing drum on frozen fill over '
          f'subgrade, 0.2 m cells, 1.2 m deep over {"a half-space" if half_space else "a rigid base"}; '
          'kB MN/m):')
    standing = functools.partial(standing_response, half_space=half_space)

    def row(anchor, model, expected, ok):
        print(f'  {anchor:<44} model {model:<40} literature {expected:<22} '
              f'{"ok" if ok else "NOT met"}')
    for doc in (0.80, 0.97):
        rs = [standing(FILL, doc, Settings(f, 0.6, 0.1), duration_s=1.5)
              for f in frequencies_hz]
        kb = np.array([r['kb_mn_m'] for r in rs])
        contact = [r['mode'] == measures.CONTACT for r in rs]
        sel = kb[np.array(contact)]
        spread = float(sel.max() / sel.min() - 1.0) if sel.size >= 2 else float('nan')
        row(f'kB vs frequency, contact, degree {doc:.2f}',
            '/'.join(f'{k:.0f}' for k in kb) + f' ({spread:+.0%} in contact)',
            '<= 15 % over 25-45 Hz', bool(sel.size >= 2 and spread <= 0.15))
    rs = [standing(FILL, d, Settings(30.0, 0.6, 0.1), duration_s=1.5) for d in degrees]
    kb = np.array([r['kb_mn_m'] for r in rs])
    cmv = np.array([r['cmv'] for r in rs])
    contact = np.array([r['mode'] == measures.CONTACT for r in rs])
    row('kB on dense fill (30 Hz / 0.6 mm, 0.85-0.99)', '/'.join(f'{k:.0f}' for k in kb),
        '20-200, upper range', bool(kb.max() >= 100.0 and kb.min() >= 20.0))
    c = cmv[contact]
    row('CMV vs stiffness, contact (0.85-0.99)',
        '/'.join(f'{x:.1f}' if m else f'({x:.0f})' for x, m in zip(cmv, contact)),
        'rising, 10-100', bool(c.size >= 2 and np.all(np.diff(c) > 0)
                               and 10.0 <= c.min() and c.max() <= 100.0))
    print('  operating modes (Adam & Kopf: contact < partial uplift < double jump < chaos with '
          'amplitude; stiff ground jumps first):')
    amps, soils = (0.4, 0.8, 1.2, 2.0), (0.80, 0.97)
    ok = True
    for f in (25.0, 35.0, 45.0):
        grid = np.array([[standing(FILL, d, Settings(f, a, 0.1), duration_s=1.2)['mode']
                          for a in amps] for d in soils])
        # in order with amplitude, stiff ground no lower, and no jump or chaos before lift-off
        ok &= bool(np.all(np.diff(grid, axis=1) >= 0) and np.all(grid[1] >= grid[0])
                   and all(measures.LIFTOFF in g[:int(np.argmax(g >= measures.DOUBLE_JUMP))]
                           for g in grid if np.any(g >= measures.DOUBLE_JUMP)))
        print(f'    {f:4.0f} Hz, amplitude {"/".join(f"{a:g}" for a in amps)} mm: ' + '; '.join(
            f'degree {d:.2f} ' + ', '.join(measures.MODES[m] for m in g) for d, g in zip(soils, grid)))
    row('mode map ordered by amplitude and stiffness', 'see above', 'Adam & Kopf sequence', ok)
    gain, dz = depth_gain(half_space=half_space)
    below = np.flatnonzero(gain < 0.1 * gain[0])
    depth = (below[0] + 0.5) * dz if below.size else float('nan')
    row('depth profile, 1.6 m loose lift, 1 pass 1.2 mm',
        f'gain {gain[0]:.3f} top, {gain[7]:.3f} at 0.75 m, {gain[15]:.3f} at 1.55 m',
        'decays with depth', bool(np.all(np.diff(gain) <= 1e-3)))
    print(f'  influence depth (gain below 10 % of the top cell\'s): {depth:.2f} m')


def depth_gain(settings=Settings(30.0, 1.2, 1.0), half_space=False):
    """(gain of degree of compaction per row of a 1.6 m loose lift after one pass, under the
    middle of the track, from the top row down; dz m): the lift has settled under its own
    weight first (Scene.settled), so the gain is the roller's."""
    sc = Scene(nx=26, nz=20, layers=[Layer(1.6, FILL, 1560.0), Layer(10.0, SUBGRADE, 1900.0)],
               wall=False, lane_margin_m=0.8, lift_depth_m=1.6, half_space=half_space)
    sim = Simulation(sc, settings=settings)
    g = sim.grid
    cols = measures._track_columns(g, 1.6, 3.6)
    before = g.degree_of_compaction()[:16, cols].mean(axis=1)
    sim.run(max_passes=1)
    return g.degree_of_compaction()[:16, cols].mean(axis=1) - before, g.dz_m


def line(name, measured, expected, ok):
    print(f'{name:<46} measured {measured:<26} expected {expected:<18} {"ok" if ok else "NOT met"}')


def fidelity():
    """One line per fidelity check, measured against expected."""
    print('fidelity checks:')
    dt = 3.5e-4
    t = np.arange(int(0.2 / dt)) * dt
    worst = max(measures.cmv(np.sin(2 * np.pi * f * t + 1.0), 2 * np.pi * f * t + 1.0)
                for f in (32.0, 37.5, 47.5))
    line('CMV of a pure sine, 32/37.5/47.5 Hz, 0.2 s', f'{worst:.2g}', '< 0.5', worst < 0.5)
    nu = FILL.poisson
    g = SoilGrid([FILL], np.zeros((8, 40), int), np.full((8, 40), 1560.0), wall=True)
    g.set_surface_pressure(4e3)
    for _ in range(int(0.6 / g.dt_s) + 3):
        g.advance()
    sx, sz = g.cell_stresses_pa()
    ratio = float(np.median(sx[1:6, 10:30] / sz[1:6, 10:30]))
    line('1-D compression sigma_x/sigma_z', f'{ratio:.3f}', f'{nu / (1 - nu):.3f} +- 10 %',
         abs(ratio / (nu / (1 - nu)) - 1) <= 0.1)
    weak = FILL.with_(cohesion_loose_pa=200.0, cohesion_dense_pa=200.0, friction_deg=5.0)
    g = SoilGrid([weak], np.zeros((8, 40), int), np.full((8, 40), 1560.0), wall=False)
    p = np.zeros(40)
    p[17:23] = 6e3
    g.set_surface_pressure(p)
    ux = np.zeros(40)
    for _ in range(int(0.5 / g.dt_s)):
        g.advance()
        ux += g.V[g.nx:2 * g.nx] * g.dt_s          # row 1, horizontal
    s = g.surface_displacement_m()
    line('strip load: dent / heave beside / push out', f'{s[17:23].mean() * 1e3:.2f}/'
         f'{-s[[16, 23]].mean() * 1e3:.2f}/{0.5 * (ux[23:28].mean() - ux[12:17].mean()) * 1e3:.2f} mm',
         'dent, heave > 0, out > 0', bool(s[[16, 23]].max() < 0 < ux[23:28].min() and ux[12:17].max() < 0))
    kb = {a: standing_response(FILL.with_(anisotropy_x=a), 0.90, Settings(30.0, 1.2, 0.1),
                               subgrade=SUBGRADE.with_(anisotropy_x=a), duration_s=1.5)['kb_mn_m']
          for a in (0.5, 1.0, 3.0)}
    line('kB at anisotropy_x 0.5 / 1 / 3 (0.90)', '/'.join(f'{k:.1f}' for k in kb.values()) + ' MN/m',
         '>= 5 % apart', abs(kb[0.5] / kb[1.0] - 1) >= 0.05)
    kb = [standing_response(FILL, 0.95, Settings(30.0, 1.2, 0.1), duration_s=1.5, dx_m=dx)['kb_mn_m']
          for dx in (0.1, 0.2)]
    dev = abs(kb[0] / kb[1] - 1.0)
    line('kB on 0.1 vs 0.2 m cells (frozen, 0.95)', f'{kb[0]:.1f}/{kb[1]:.1f} MN/m ({dev:.0%})',
         'within 10 %', dev <= 0.10)
    fr = [standing_response(FILL, d, Settings(30.0, 1.2, 0.1), duration_s=3.0)
          for d in (0.90, 0.93, 0.95, 0.97, 0.99)]
    kbs, cmvs = [x['kb_mn_m'] for x in fr], [x['cmv'] for x in fr]
    line('kB frozen ground, degree 0.90-0.99', '/'.join(f'{k:.0f}' for k in kbs) + ' MN/m',
         'rising', bool(np.all(np.diff(kbs) > 0)))
    flagged = all(hi['cmv'] > lo['cmv'] - 0.5 or hi['mode'] >= measures.DOUBLE_JUMP
                  for lo, hi in zip(fr[:-1], fr[1:]))
    line('CMV frozen ground, degree 0.90-0.99', '/'.join(f'{c:.0f}' for c in cmvs) + ' (' +
         ','.join(measures.MODES[x['mode']][:6] for x in fr) + ')', 'rising or flagged', flagged)
    for st in (Settings(30.0, 2.0, 0.5), Settings(50.0, 2.0, 0.5)):
        # threshold-driven: which pass breaks the fill moves with rounding, so over four
        # starts 1e-6 kg/m3 apart and seven passes (as test_compactor_soil judges it)
        falls = []
        for start_k in range(4):
            sc = Scene(nx=26, nz=12, layers=[Layer(0.4, FILL, 1800.0 + 1e-6 * start_k),
                                             Layer(10.0, SUBGRADE, 1900.0)],
                       wall=False, lane_margin_m=0.8)
            sim = Simulation(sc, settings=st)
            start = measures.track_degree_of_compaction(sim.grid, 1.6, 3.6, 0.4)
            docs = np.concatenate([[start], sim.degree_by_pass(7, 1.6, 3.6)])   # passes 0-7
            k, drop = largest_fall(docs)
            falls.append((bool(sim.grid.crushed_kg_m3 > 0 and k > 0 and drop > 0.02), drop,
                          docs[k], k))
        _, drop, peak, k = max(falls, key=lambda f: f[1])
        # 30 Hz breaks by peak stress, 50 Hz (far above resonance) by input energy
        line(f'{st.frequency_hz:g} Hz/2 mm/0.5 m/s crushes (1800 kg/m3): degree',
             f'{sum(f[0] for f in falls)}/4 starts (peak {peak:.3f}, pass {k}, then '
             f'{peak - drop:.3f})', 'peak, falls > 0.02, >= 3/4', sum(f[0] for f in falls) >= 3)
    ppv = []
    for d in (1.0, 2.0, 4.0, 8.0):
        frozen = FILL.with_(p_c0_pa=1e9)
        sc = Scene(nx=60, nz=10, layers=[Layer(0.4, frozen, 1900.0),
                                         Layer(10.0, SUBGRADE.with_(p_c0_pa=1e9), 1900.0)])
        x = sc.wall_x_m() - d
        s = Simulation(sc, settings=Settings(30.0, 1.0, 0.1), lane=(x - 0.05, x + 0.05))
        s.run_for(0.8)
        ppv.append(max(w.wall_ppv_mm_s for w in s.windows[2:]))
    n = -np.polyfit(np.log([1.0, 2.0, 4.0, 8.0]), np.log(ppv), 1)[0]
    line(f'wall PPV decay exponent 1-8 m (default n={SPREADING_EXPONENT:g})', f'{n:.2f}',
         '0.7-1.5', 0.7 <= n <= 1.5)
    sc = Scene(nx=20, nz=8, wall=False, lane_margin_m=0.6)
    s = Simulation(sc, settings=Settings(30.0, 1.0, 1.5))
    s.run(max_passes=1)
    s.set_settings(Settings(30.0, 0.0, 1.5))
    s.run(max_passes=2)
    diss = np.array([w.dissipated_j for w in s.windows])
    line('no wall: wall PPV', f'{s.wall_ppv_peak_mm_s:g} mm/s', '0', s.wall_ppv_peak_mm_s == 0.0)
    line('dissipated energy over a static pass', f'min step {np.diff(diss).min():+.3g} J',
         'never falls', bool(np.diff(diss).min() > -1e-6 * diss[-1]))


if __name__ == '__main__':
    main()
