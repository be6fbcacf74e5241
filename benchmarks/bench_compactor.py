"""Benchmark: simulated seconds per wall second of the compactor model.

The default scene, a 100 x 20 cell ground (20 m x 2 m) with a vibrating drum
at the time step the model needs (the explicit scheme's stability limit, see
SoilGrid.stable_dt), run by the vectorised core and, on a short span in the
same process, by the straightforward per-cell Python loop of the same model
(compactor_sim.reference). Target: >= 10x real time on one core, judged on
the process CPU time (the wall-clock rate is printed too; it drops when other jobs
share the cores).

    .venv/bin/python benchmarks/bench_compactor.py [--seconds 3] [--loop-seconds 0.03]
"""
import argparse
import os
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')     # one core

from compactor_sim import reference  # noqa: E402
from compactor_sim.drum import Settings  # noqa: E402
from compactor_sim.scene import Scene, Simulation  # noqa: E402


def rate(sim, seconds):
    """Simulated seconds per wall second and per CPU second of this process over ``seconds``
    of simulated time (CPU time is what one core gives when other jobs share the machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run_for(seconds)
    return seconds / (time.perf_counter() - t0), seconds / (time.process_time() - c0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=3.0, help='simulated span, vectorised')
    ap.add_argument('--loop-seconds', type=float, default=0.03, help='simulated span, loop')
    ap.add_argument('--nx', type=int, default=100)
    ap.add_argument('--nz', type=int, default=20)
    a = ap.parse_args()
    scene = Scene(nx=a.nx, nz=a.nz)
    settings = Settings(30.0, 1.2, 1.0)
    sim = Simulation(scene, settings=settings)
    dt = sim.dt_s
    sim.run_for(0.2)                               # run-up, not timed
    vec, vec_cpu = rate(sim, a.seconds)
    slow = Simulation(scene, settings=settings)
    slow.soil_step = lambda j, f: reference.advance_loop(slow.grid, j, f)
    slow.run_for(0.01)
    loop, loop_cpu = rate(slow, a.loop_seconds)
    print(f'grid {a.nx} x {a.nz} cells ({a.nx * scene.dx_m:.0f} m x {a.nz * scene.dz_m:.1f} m), '
          f'dt = {dt * 1e6:.0f} us ({1 / dt:.0f} steps per simulated second)')
    print(f'vectorised numpy : {vec:8.2f} x real time per wall second, {vec_cpu:6.2f} x per CPU '
          f'second ({dt / vec_cpu * 1e6:6.1f} us CPU per step, {a.seconds:g} s simulated)')
    print(f'per-cell loop    : {loop:8.3f} x real time per wall second, {loop_cpu:6.3f} x per CPU '
          f'second ({dt / loop_cpu * 1e6:6.0f} us CPU per step, {a.loop_seconds:g} s simulated)')
    print(f'speed-up         : {vec_cpu / loop_cpu:8.0f} x (CPU time)')
    print(f'target >= 10x real time on one core (CPU time): '
          f'{"met" if vec_cpu >= 10 else "NOT met"}')


if __name__ == '__main__':
    main()
