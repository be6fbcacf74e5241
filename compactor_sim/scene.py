"""Scenes (layered ground, soft zones, a wall) and the compaction run loop.

A Scene describes the ground; ``Simulation`` couples a SoilGrid, a Drum and
a controller and steps them together, collecting a measurement window
(CMV, kB, lift-off, wall PPV) every ``window_s``, which is what the
controller sees (roller-integrated measurement, paper §1).
"""
import functools
from dataclasses import dataclass, field

import numpy as np

from compactor_sim import kernel, measures
from compactor_sim.drum import Compactor, Drum, Settings
from compactor_sim.energy import EnergyAudit
from compactor_sim.soil import CONTACT_SPREAD_M, SoilGrid, SoilMaterial, settled_density_kg_m3

FILL = SoilMaterial()
# Softer, siltier fill: needs more pressure (p_ref) and time for the same density.
SOFT_FILL = SoilMaterial(name='soft_fill', e_loose_pa=8e6, e_dense_pa=60e6, p_c0_pa=20e3,
                         p_ref_pa=85e3, tau_loose_s=0.08, tau_dense_s=0.5,
                         cohesion_loose_pa=2e3, cohesion_dense_pa=10e3)
# Natural subgrade below the lift: already dense, stiff.
SUBGRADE = SoilMaterial(name='subgrade', rho_loose_kg_m3=1700.0, rho_max_kg_m3=2100.0,
                        e_loose_pa=40e6, e_dense_pa=70e6, p_c0_pa=120e3, p_ref_pa=120e3,
                        cohesion_loose_pa=15e3, cohesion_dense_pa=40e3)


@dataclass
class Layer:
    thickness_m: float
    material: SoilMaterial
    rho_kg_m3: float


@dataclass
class Zone:
    """A region of different ground inside the lift: x range (m), down to depth (m)."""
    x_from_m: float
    x_to_m: float
    depth_m: float
    material: SoilMaterial
    rho_kg_m3: float


@dataclass
class Scene:
    """Ground geometry: layers from the surface down, zones, an optional wall at the far end."""
    nx: int = 100
    nz: int = 20
    dx_m: float = 0.2
    dz_m: float = 0.1
    width_m: float = 2.0
    layers: list = field(default_factory=lambda: [Layer(0.4, FILL, 1560.0),
                                                  Layer(10.0, SUBGRADE, 1900.0)])
    zones: list = field(default_factory=list)
    wall: bool = True
    lift_depth_m: float = 0.4     # the layer being compacted (degree of compaction over it)
    lane_margin_m: float = 1.0    # distance of the turning points from the lane ends / wall
    precision: str | None = None        # the ground state's type, SoilGrid precision (None: default)
    settled: bool = True          # the ground has settled under its own weight before rolling
    half_space: bool = False      # a half-space below the grid, not a rigid base (SoilGrid)

    def build(self, **grid_kw):
        """SoilGrid for this scene."""
        nz, nx = self.nz, self.nx
        mats, idx = [], np.zeros((nz, nx), int)
        rho = np.zeros((nz, nx))
        zc = (np.arange(nz) + 0.5) * self.dz_m
        xc = (np.arange(nx) + 0.5) * self.dx_m

        def mat_id(m):
            if m not in mats:
                mats.append(m)
            return mats.index(m)

        top = 0.0
        for layer in self.layers:
            rows = (zc >= top) & (zc < top + layer.thickness_m)
            idx[rows, :] = mat_id(layer.material)
            rho[rows, :] = layer.rho_kg_m3
            top += layer.thickness_m
        if not np.all(rho > 0):
            raise ValueError('layers do not reach the bottom of the grid')
        for z in self.zones:
            sel = (zc[:, None] < z.depth_m) & (xc[None, :] >= z.x_from_m) & (xc[None, :] <= z.x_to_m)
            idx[sel] = mat_id(z.material)
            rho[sel] = z.rho_kg_m3
        if self.settled:
            rho = settled_density_kg_m3(mats, idx, rho, self.dz_m)
        grid_kw.setdefault('precision', self.precision)
        grid_kw.setdefault('half_space', self.half_space)
        return SoilGrid(mats, idx, rho, self.dx_m, self.dz_m, self.width_m, wall=self.wall, **grid_kw)

    def lane(self):
        """(x_start, x_end) of the drum axle (m)."""
        end = (self.nx - 1) * self.dx_m      # the wall face (or the last cell centre)
        return self.lane_margin_m, end - self.lane_margin_m

    def wall_x_m(self):
        """Position of the wall face (m), None without a wall."""
        return (self.nx - 1) * self.dx_m if self.wall else None


def wall_scene(nx=60, nz=12, soft_to_m=4.5, wall_gap_m=1.6):
    """Heterogeneous ground with a wall: a soft zone at the start of the lane, normal fill
    towards a wall at the far end (the case of paper §1 and Fig. 1); the drum turns
    ``wall_gap_m`` before the wall face."""
    return Scene(nx=nx, nz=nz, dx_m=0.2, dz_m=0.1,
                 layers=[Layer(0.4, FILL, 1560.0), Layer(10.0, SUBGRADE, 1900.0)],
                 zones=[Zone(0.0, soft_to_m, 0.4, SOFT_FILL, 1540.0)], wall=True,
                 lane_margin_m=wall_gap_m)


@dataclass
class Window:
    """What the machine measured over one window (SI; kB in MN/m)."""
    time_s: float
    x_m: float
    direction: int
    passes: int
    settings: Settings
    cmv: float
    kb_mn_m: float
    liftoff: float
    subharmonic: float
    wall_ppv_mm_s: float
    force_peak_n: float
    energy_j: float                # delivered to the ground so far, ∫Σ F_j·v_j dt (J)
    dissipated_j: float = 0.0      # of it, dissipated in the ground (delivered − stored, J)
    mode: int = measures.CONTACT   # operating mode, index into measures.MODES
    cycles: int = 0                # whole exciter cycles in the window
    steady: bool = True            # False: run-up, turnaround or first window (not published)


class Simulation:
    """Ground + drum + controller, stepped together.

    ``soil_step`` is the ground's step function of ``step()`` (the compiled
    ``kernel.advance_compiled`` by default; ``SoilGrid.advance`` is the vectorised
    one, ``reference.advance_loop`` the per-cell one). With the default and a drum,
    ``advance`` (and so ``run``, ``run_for``, ``degree_by_pass``) runs drum and ground
    in the compiled loop ``kernel.run_steps``, the same steps as ``step()``.
    """

    def __init__(self, scene=None, compactor=None, controller=None, settings=None,
                 window_s=0.2, grid=None, lane=None, soil_step=None, audit=False):
        self.scene = scene or Scene()
        self.grid = grid if grid is not None else self.scene.build()
        self.compactor = compactor or Compactor(width_m=self.grid.width_m)
        if abs(self.compactor.width_m - self.grid.width_m) > 1e-9:
            raise ValueError('drum width must equal the ground slice width')
        self.controller = controller
        if settings is None:
            settings = controller.initial_settings() if controller is not None else Settings()
        x0, x1 = lane or self.scene.lane()
        self.drum = Drum(self.compactor, self.grid, x0, x1, settings)
        self.dt_s = self.grid.dt_s
        # A window ends on an exciter cycle boundary after an even number of whole cycles
        # (about window_s long); the buffer holds the longest, at the lowest frequency.
        self.window_s = float(window_s)
        lo_hz = Settings.LIMITS['frequency_hz'][0]
        n = int((self.window_s + 2.0 / lo_hz) / self.dt_s) + 16
        self._buf = {k: np.zeros(n) for k in ('t', 'a', 'z', 'v', 'f', 'ph')}
        self._ds = None            # compiled loop's drum state (advance)
        self._k = 0
        self._open_window()
        self._ppv = 0.0
        self.wall_ppv_peak_mm_s = 0.0
        self.windows = []
        self.time_s = 0.0
        self.done = False
        self.soil_step = soil_step or functools.partial(kernel.advance_compiled, self.grid)
        self._compiled = soil_step is None and self.compactor.plate_length_m <= 0
        self._x0 = x0
        self.delivered_j = 0.0     # energy delivered to the ground (J)
        self._source_x = self.drum.x_m
        self.grid.set_source(self.drum.x_m)
        # energy balance per pass (energy.PassEnergy), summed in the compiled loop
        self.energy_audit = None
        if audit:
            if not self._compiled:
                raise ValueError('the energy audit runs in the compiled loop (default soil_step)')
            self.energy_audit = EnergyAudit(self.grid, self.drum)

    @property
    def settings(self):
        return self.drum.settings

    def set_settings(self, settings):
        self.drum.settings = settings.validate()

    def step(self):
        """One time step; returns a Window when one is complete, else None."""
        d, g, dt = self.drum, self.grid, self.dt_s
        self._follow_source()
        j, forces = d.step(dt)
        self.soil_step(j, forces)
        # work of the contact on the ground cells (their velocity after the step moves them)
        top = g.V[g.N + j:g.N + j + len(forces)]
        self.delivered_j += float(np.dot(forces[:top.size], top)) * dt
        self.time_s += dt
        b, k = self._buf, self._k
        b['t'][k] = self.time_s
        b['a'][k] = d.a_m_s2
        b['z'][k] = d.z_m
        b['v'][k] = d.v_m_s
        b['f'][k] = d.force_n
        b['ph'][k] = d.phase_rad
        if k % 4 == 0:      # wall PPV sampled at fs/4 (≥ 700 Hz, well above the 2nd harmonic)
            v = g.wall_velocity_m_s(4 * dt)
            if v > self._ppv:
                self._ppv = v
        self._k = k + 1
        if d.phase_rad >= self._end_phase or self._k >= b['t'].size:
            return self._close_window()
        return None

    def _follow_source(self):
        """The damping follows the drum (SoilGrid.set_source) once it moved 0.25 cell."""
        d, g = self.drum, self.grid
        if g.spreading_exponent > 0 and abs(d.x_m - self._source_x) > 0.25 * g.dx_m:
            self._source_x = d.x_m
            g.set_source(d.x_m)

    def advance(self, t_end_s=float('inf'), samples=None):
        """Step until a window closes (returned), a pass ends or ``time_s`` reaches
        ``t_end_s`` (then None). Compiled (kernel.run_steps) with the default ground
        step and a drum, else by step(). ``samples``: a list that gets an array
        (steps, 4) of ACCEL-like rows (time, acceleration, z, force) per stretch."""
        if not self._compiled:
            passes = self.drum.passes
            while self.time_s < t_end_s:
                w = self.step()
                if samples is not None:
                    d = self.drum
                    samples.append(np.array([[self.time_s, d.a_m_s2, d.z_m, d.force_n]]))
                if w is not None or self.drum.passes != passes:
                    return w
            return None
        d, g = self.drum, self.grid
        st = d.settings
        ds = self._ds
        if ds is None:
            self._ds = ds = np.zeros(len(kernel.DRUM_STATE))
            self._dc = np.zeros(len(kernel.DRUM_CONST))
            self._bufa = np.vstack([self._buf[k] for k in ('t', 'a', 'z', 'v', 'f', 'ph')])
            self._buf = dict(zip(('t', 'a', 'z', 'v', 'f', 'ph'), self._bufa))
            if g._wall_mean is None:
                g._wall_mean = np.zeros((2, g.nz))
        ds[:] = (d.x_m, d.direction, d.passes, d.phase_rad, d.z_m, d.v_m_s, d.a_m_s2,
                 d.force_n, d.exciter_n, d.amplitude_mm, d.frequency_hz, self.delivered_j,
                 self.time_s, self._ppv, self._k, self._end_phase, self._source_x, g.time_s)
        dc = self._dc
        dc[:] = (d._m, d._static_n, d.slew_s, d.turn_m, d.x_start_m, d.x_end_m,
                 d.c.radius_m, d.ks_w, CONTACT_SPREAD_M, st.frequency_hz, st.amplitude_mm,
                 st.speed_m_s, 0.25 * g.dx_m if g.spreading_exponent > 0 else 0.0,
                 t_end_s, min(1.0, 4.0 * self.dt_s * 2.0 * np.pi * 5.0))
        passes = d.passes
        while True:
            k0 = int(ds[14])
            reason, _ = kernel.run_steps(g, ds, dc, self._bufa, d._cell_forces, d._surface,
                                         g._wall_mean)
            if samples is not None and int(ds[14]) > k0:
                b = self._bufa
                samples.append(np.column_stack([b[0, k0:int(ds[14])], b[1, k0:int(ds[14])],
                                                b[2, k0:int(ds[14])], b[4, k0:int(ds[14])]]))
            (d.x_m, direction, passes_now, d.phase_rad, d.z_m, d.v_m_s, d.a_m_s2, d.force_n,
             d.exciter_n, d.amplitude_mm, d.frequency_hz, self.delivered_j, self.time_s,
             self._ppv, k, _, self._source_x, _) = ds.tolist()
            d.direction, d.passes, self._k = int(direction), int(passes_now), int(k)
            if reason == kernel.SOURCE_MOVED:
                self._follow_source()
                ds[16] = self._source_x
            if d.phase_rad >= self._end_phase or self._k >= self._bufa.shape[1]:
                return self._close_window()
            if d.passes != passes and self.energy_audit is not None:
                self.energy_audit.close_pass(d.passes)
            if d.passes != passes or reason == kernel.END_TIME:
                return None

    def _open_window(self):
        """Start a window at the current cycle boundary: note the drum's state (run-up?)
        and how many whole cycles (even, about window_s) it will hold."""
        d = self.drum
        st = d.settings
        k0 = int(np.floor(d.phase_rad / measures.TWO_PI + 1e-9))
        self._cycles = max(2, 2 * int(round(self.window_s * d.frequency_hz / 2.0)))
        self._end_phase = (k0 + self._cycles) * measures.TWO_PI
        # run-up: the eccentric is still far from its set amplitude or frequency
        self._run_up = (d.amplitude_mm < 0.8 * st.amplitude_mm
                        or abs(d.frequency_hz - st.frequency_hz) > 0.1 * st.frequency_hz)
        self._passes_at_open = d.passes

    def _close_window(self):
        b, d, k = self._buf, self.drum, self._k
        b = {key: col[:k] for key, col in b.items()}
        self._k = 0
        vib = d.settings.amplitude_mm > 0
        sub = measures.subharmonic_ratio(b['a'], b['ph']) if vib else 0.0
        # steady: not the first window, no run-up, no turnaround (a pass ended inside)
        steady = (vib and bool(self.windows) and not self._run_up
                  and d.passes == self._passes_at_open)
        w = Window(time_s=self.time_s, x_m=d.x_m, direction=d.direction, passes=d.passes,
                   settings=Settings(**vars(d.settings)),
                   cmv=measures.cmv(b['a'], b['ph']) if vib else float('nan'),
                   kb_mn_m=measures.drum_stiffness_mn_m(b['z'], b['f'], b['ph']) if vib else float('nan'),
                   liftoff=measures.liftoff_fraction(b['f']),
                   subharmonic=sub,
                   wall_ppv_mm_s=self._ppv * 1e3, force_peak_n=float(b['f'].max()),
                   energy_j=self.delivered_j, dissipated_j=self.dissipated_j(),
                   mode=measures.operating_mode(b['z'], b['f'], b['ph']) if vib else measures.CONTACT,
                   cycles=self._cycles, steady=steady)
        self._open_window()
        self.wall_ppv_peak_mm_s = max(self.wall_ppv_peak_mm_s, w.wall_ppv_mm_s)
        self._ppv = 0.0
        self.windows.append(w)
        if self.controller is not None:
            new = self.controller.update(w, self)
            if new is None:
                self.done = True
            else:
                self.set_settings(new)
        return w

    def run(self, max_passes=8, max_time_s=None):
        """Step until the controller stops, max_passes are done, or max_time_s passes."""
        end = float('inf') if max_time_s is None else max_time_s
        while not self.done and self.drum.passes < max_passes and self.time_s < end:
            self.advance(end)
        end_run = getattr(self.controller, 'end_run', None)
        if end_run is not None and not self.done:   # the last pass, judged (its status)
            end_run(self.drum.passes)
        return self.summary()

    def dissipated_j(self):
        """Energy dissipated in the ground so far (J): delivered minus what it stores now
        (kinetic + elastic): dampers, plastic slip and flow, compaction, crushing, the
        absorbing boundaries. Never falls, unlike the delivered energy, which the ground
        gives back in part when the drum rolls off or the vibration stops."""
        return self.delivered_j - self.grid.stored_energy_j()

    def degree_by_pass(self, passes, x_from_m, x_to_m):
        """Run ``passes`` more passes; the lift-mean degree of compaction over
        [x_from, x_to] (m) after each, as an array."""
        docs, end = [], self.drum.passes + passes
        while self.drum.passes < end:
            done = self.drum.passes
            self.advance()
            if self.drum.passes != done:
                docs.append(measures.track_degree_of_compaction(self.grid, x_from_m, x_to_m,
                                                                self.scene.lift_depth_m))
        return np.array(docs)

    def run_for(self, seconds):
        end = self.time_s + seconds
        while self.time_s < end - 1e-12:
            self.advance(end - 1e-12)

    def degree_of_compaction_track(self):
        x0, x1 = self.drum.x_start_m, self.drum.x_end_m
        return measures.track_degree_of_compaction(self.grid, x0, x1, self.scene.lift_depth_m)

    def column_doc_track(self):
        """Lift-mean degree of compaction for each column under the lane."""
        x0, x1 = self.drum.x_start_m, self.drum.x_end_m
        cols = measures._track_columns(self.grid, x0, x1)
        return measures.column_degree_of_compaction(self.grid, self.scene.lift_depth_m)[cols]

    def summary(self):
        """Outcome of the run: passes, time, energy delivered by the drum and dissipated in
        the ground, degree of compaction, peak wall PPV (0 without a wall)."""
        cols = self.column_doc_track()
        g = self.grid
        return {'passes': self.drum.passes, 'time_s': self.time_s,
                'energy_kj': self.delivered_j * 1e-3, 'dissipated_kj': self.dissipated_j() * 1e-3,
                'doc_mean': float(cols.mean()), 'doc_min': float(cols.min()),
                'doc_p10': float(np.percentile(cols, 10)),
                'wall_ppv_peak_mm_s': self.wall_ppv_peak_mm_s,
                'settlement_mm': float(g.settlement_m()[g.active[0]].mean() * 1e3),
                'crushed_kg_m3': g.crushed_kg_m3}


def largest_fall(degrees):
    """(k, drop) of a degree-of-compaction history (pass 0 first): the pass k after which
    the degree fell the most below it later on, and by how much (drop 0 if it never
    fell). Over-compaction: it rose first (k > 0), then fell; re-compaction may follow."""
    d = np.asarray(degrees, dtype=float)
    after = np.minimum.accumulate(d[::-1])[::-1]          # lowest value from k on
    drops = d[:-1] - after[1:]
    k = int(np.argmax(drops)) if drops.size else 0
    return (k, float(drops[k])) if drops.size and drops[k] > 0 else (0, 0.0)


def meets_target(summary, target, p10_tolerance=0.015):
    """Acceptance of a compacted lane, as a specification would put it: the lift-mean
    degree of compaction under the track reaches ``target`` on average, and on 90 % of
    the track within ``p10_tolerance`` of it (``summary`` from Simulation.summary)."""
    return summary['doc_mean'] >= target and summary['doc_p10'] >= target - p10_tolerance


@dataclass(frozen=True)
class GroundClass:
    """Calibration of one kind of ground: kB (MN/m) and true degree of compaction after each
    pass at the calibration setting (a calibration strip of roller-integrated compaction
    control, where density tests follow each pass)."""
    name: str
    kb_by_pass: tuple
    doc_by_pass: tuple
    settings: tuple = (30.0, 1.2, 1.0)   # the recipe of the strip: (Hz, mm, m/s)

    def degree_from_kb(self, kb_mn_m: float) -> float:
        """Degree of compaction read off this class's kB curve (clamped to its ends)."""
        kb = np.maximum.accumulate(np.asarray(self.kb_by_pass, dtype=float))
        return float(np.interp(kb_mn_m, kb, self.doc_by_pass))


@functools.lru_cache(maxsize=16)
def calibrate_ground(material, rho_kg_m3, settings_tuple=(30.0, 1.2, 1.0), passes=6,
                     subgrade=SUBGRADE, lift_depth_m=0.4, compactor=None):
    """Run a calibration strip: a uniform lift of ``material`` at ``rho_kg_m3``, ``passes``
    passes at the given (frequency Hz, amplitude mm, speed m/s); return its GroundClass."""
    sc = Scene(nx=26, nz=12, layers=[Layer(lift_depth_m, material, rho_kg_m3),
                                     Layer(10.0, subgrade, 1900.0)],
               wall=False, lift_depth_m=lift_depth_m, lane_margin_m=0.8)
    sim = Simulation(sc, compactor=compactor, settings=Settings(*settings_tuple))
    kbs, docs, cur, done = [], [], [], 0
    mid = 0.5 * (sim.drum.x_start_m + sim.drum.x_end_m)
    while done < passes:
        w = sim.advance()                # up to the next window or the end of a pass
        if w is not None and w.steady and abs(w.x_m - mid) < 0.6 and np.isfinite(w.kb_mn_m):
            cur.append(w.kb_mn_m)
        if sim.drum.passes != done:
            done = sim.drum.passes
            kbs.append(float(np.median(cur)) if cur else float('nan'))
            docs.append(measures.track_degree_of_compaction(sim.grid, mid - 0.6, mid + 0.6,
                                                            lift_depth_m))
            cur = []
    return GroundClass(material.name, tuple(kbs), tuple(docs), tuple(settings_tuple))


def standing_response(material, degree_of_compaction, settings, subgrade=SUBGRADE,
                      lift_depth_m=0.4, duration_s=0.8, compactor=None, dx_m=0.2,
                      half_space=False):
    """What the roller measures vibrating (almost) in place on a uniform lift at a given
    degree of compaction, with compaction frozen (p_c0 raised out of reach):
    median kB (MN/m), median CMV and f/2 ratio, mean lift-off share over the steady
    windows after 0.3 s, and the most frequent operating mode (measures.MODES index).
    ``half_space``: the ground below the grid (Scene.half_space) instead of a rigid base."""
    frozen = material.with_(p_c0_pa=1e9, p_crush_pa=1e9)
    sc = Scene(nx=int(round(4.8 / dx_m)), nz=12, dx_m=dx_m, layers=[Layer(lift_depth_m, frozen,
                                           degree_of_compaction * material.rho_max_kg_m3),
                                     Layer(10.0, subgrade.with_(p_c0_pa=1e9, p_crush_pa=1e9),
                                           1900.0)],
               wall=False, lift_depth_m=lift_depth_m, half_space=half_space)
    sim = Simulation(sc, compactor=compactor, window_s=0.2, lane=(2.2, 2.8),
                     settings=Settings(settings.frequency_hz, settings.amplitude_mm, 0.1))
    sim.run_for(duration_s)
    ws = [w for w in sim.windows if w.steady and w.time_s > 0.3]   # the drum has sat in
    modes = [w.mode for w in ws]
    return {'kb_mn_m': float(np.nanmedian([w.kb_mn_m for w in ws])),
            'cmv': float(np.nanmedian([w.cmv for w in ws])),
            'liftoff': float(np.mean([w.liftoff for w in ws])),
            'subharmonic': float(np.nanmedian([w.subharmonic for w in ws])),
            'mode': max(set(modes), key=modes.count), 'windows': len(ws)}
