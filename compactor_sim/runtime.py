"""A compactor at work, run by a node or the CLI (plain Python, no ROS).

``CompactorRun`` owns a Simulation, switches between the fixed-setting
baseline and the smart controller at run time, and reports the state,
the drum-acceleration samples and the status the node publishes.
"""
import threading
from dataclasses import dataclass

import numpy as np

from compactor_sim.controller import FixedController, SmartController
from compactor_sim.drum import Compactor, Settings
from compactor_sim.measures import DOUBLE_JUMP, MODES
from compactor_sim.scene import FILL, SOFT_FILL, Simulation, calibrate_ground, wall_scene

# compactor/state labels (ARCHITECTURE §4) and their units: time s (ROS time), position m,
# frequency Hz, amplitude mm, force N (drum-ground contact), mean_density kg/m³ and
# degree_of_compaction (ρ/ρ_max, 0..1) over the lift under the track, cmv (-), kb MN/m,
# settlement mm (mean under the track), energy J (delivered to the ground; of it,
# energy_dissipated J is dissipated there, the rest stored), wall_ppv mm/s
# (peak of the last window), pass (completed passes), liftoff (0..1), smart_mode (0/1),
# drum_mode (operating mode: 0 contact, 1 partial lift-off, 2 double jump, 3 chaotic;
# measures.MODES). cmv, kb, liftoff and drum_mode come from the last steady window
# (whole cycles, no run-up or turnaround, never the first): NaN before there is one.
STATE_FIELDS = ('time', 'position', 'frequency', 'amplitude', 'force', 'mean_density',
                'degree_of_compaction', 'cmv', 'kb', 'settlement', 'energy', 'wall_ppv',
                'pass', 'liftoff', 'smart_mode', 'drum_mode', 'energy_dissipated')
ACCEL_COLUMNS = ('time', 'drum_acceleration', 'drum_displacement', 'contact_force')
# Soft ground's recipe: slower at the nominal amplitude (a longer load compacts more,
# the time constant of paper Fig. 2b); the wall caution cap never cuts it, so the
# calibration strip runs at the setting the controller actually uses.
SOFT_RECIPE = (30.0, 1.2, 0.4)
# Near a wall the amplitude is capped: a second calibration strip per kind of ground at the
# small amplitude the wall leaves, slowly (more load cycles per metre make up for it), so
# the estimate of a capped segment is read off a strip run as it is run.
WALL_RECIPE = (30.0, 0.5, 0.4)
# status() reports lift-off when most steady windows of this much simulated time (s) lifted
# off or jumped: the mode of a single 0.2 s window flips between partial lift-off and double
# jump near the limit, and the status flickered OK / WARN with it (seen in `cm_sim demo`)
LIFTOFF_HOLD_S = 1.0


def site_classes(fill_rho_kg_m3=1560.0, soft_rho_kg_m3=1540.0, compactor=None):
    """Ground classes of the wall scene's two kinds of ground, each calibrated at its
    recipe and at WALL_RECIPE (scene.calibrate_ground, cached)."""
    return [calibrate_ground(FILL, fill_rho_kg_m3, compactor=compactor),
            calibrate_ground(SOFT_FILL, soft_rho_kg_m3, SOFT_RECIPE, compactor=compactor),
            calibrate_ground(FILL, fill_rho_kg_m3, WALL_RECIPE, compactor=compactor),
            calibrate_ground(SOFT_FILL, soft_rho_kg_m3, WALL_RECIPE, compactor=compactor)]


@dataclass
class RunConfig:
    """Scene and machine of a run (fixed for its lifetime)."""
    nx: int = 60
    nz: int = 12
    soft_zone_to_m: float = 4.5
    wall_gap_m: float = 1.6
    fill_rho_kg_m3: float = 1560.0
    soft_rho_kg_m3: float = 1540.0
    drum_mass_kg: float = 3000.0
    frame_mass_kg: float = 2500.0
    # status() reports over-compaction while the ground crushed within this much simulated
    # time (s) before now: a property of the run, not of how often status() is called
    over_compaction_hold_s: float = 1.0

    def __post_init__(self):
        if not self.over_compaction_hold_s > 0:
            raise ValueError('over_compaction_hold_s must be > 0')


class CompactorRun:
    """Simulation + controller switching + measured state. Thread-safe setters."""

    def __init__(self, config=None, settings=None, smart=False, target=0.94,
                 ppv_limit_mm_s=40.0, liftoff_limit=0.6, calibrate_now=False):
        self.config = cfg = config or RunConfig()
        self.scene = wall_scene(nx=cfg.nx, nz=cfg.nz, soft_to_m=cfg.soft_zone_to_m,
                                wall_gap_m=cfg.wall_gap_m)
        self.scene.layers[0].rho_kg_m3 = cfg.fill_rho_kg_m3
        for z in self.scene.zones:
            z.rho_kg_m3 = cfg.soft_rho_kg_m3
        self.compactor = Compactor(drum_mass_kg=cfg.drum_mass_kg, frame_mass_kg=cfg.frame_mass_kg,
                                   width_m=self.scene.width_m)
        self.fixed = Settings(**vars(settings or Settings(30.0, 1.2, 1.0))).validate()
        self.sim = Simulation(self.scene, compactor=self.compactor,
                              controller=FixedController(self.fixed))
        self._target_s = self.sim.time_s   # sim time step() has been asked to reach
        self.target = float(target)
        self.ppv_limit_mm_s = float(ppv_limit_mm_s)
        self.liftoff_limit = float(liftoff_limit)
        self.smart_wanted = bool(smart)
        self.classes = None
        self._lock = threading.Lock()
        self._pending = []
        self._accel = []
        self._last_window = None          # the last steady window (what is published)
        self._recent = []                 # the steady windows of the last LIFTOFF_HOLD_S
        self._last_ppv_mm_s = 0.0         # wall PPV of the last window of any kind
        self._crushed_seen = 0.0
        self._crushed_at_s = None          # simulated time of the last crushing seen by step()
        self.calibrating = False
        if calibrate_now or smart:
            self.calibrate()
        if smart:
            self._use_smart()

    # -- configuration (any thread) -------------------------------------------
    def calibrate(self):
        """Calibration strips of the two kinds of ground of the scene (a few seconds, cached)."""
        self.calibrating = True
        try:
            self.classes = site_classes(self.config.fill_rho_kg_m3,
                                        self.config.soft_rho_kg_m3, self.compactor)
        finally:
            self.calibrating = False

    def request(self, **changes):
        """Queue setting changes (frequency_hz, amplitude_mm, speed_m_s, smart, target,
        ppv_limit_mm_s, liftoff_limit); applied at the start of the next step()."""
        with self._lock:
            self._pending.append(changes)

    def _apply(self):
        with self._lock:
            pending, self._pending = self._pending, []
        for ch in pending:
            fixed = dict(vars(self.fixed))
            fixed.update({k: ch[k] for k in ('frequency_hz', 'amplitude_mm', 'speed_m_s') if k in ch})
            self.fixed = Settings(**fixed).validate()
            if 'target' in ch:
                self.target = float(ch['target'])
            if 'ppv_limit_mm_s' in ch:
                self.ppv_limit_mm_s = float(ch['ppv_limit_mm_s'])
            if 'liftoff_limit' in ch:
                self.liftoff_limit = float(ch['liftoff_limit'])
            if 'smart' in ch:
                self.smart_wanted = bool(ch['smart'])
            if self.smart_wanted and self.classes is not None:
                if not isinstance(self.sim.controller, SmartController) or \
                        any(k in ch for k in ('target', 'ppv_limit_mm_s', 'smart')):
                    self._use_smart()
            else:
                self.sim.controller = FixedController(self.fixed)
                self.sim.set_settings(self.fixed)
            self.sim.done = False

    def _use_smart(self):
        ctrl = SmartController(self.sim.scene.lane(), self.classes, self.target,
                               ppv_limit_mm_s=self.ppv_limit_mm_s,
                               wall_x_m=self.scene.wall_x_m(), liftoff_max=self.liftoff_limit,
                               max_passes=10 ** 6)
        self.sim.controller = ctrl
        self.sim.set_settings(ctrl.initial_settings())

    @property
    def smart_active(self):
        return isinstance(self.sim.controller, SmartController)

    # -- stepping (one thread) -------------------------------------------------
    def step(self, seconds):
        """Advance by about ``seconds`` of simulated time, collecting drum samples."""
        self._apply()
        if self.smart_wanted and self.classes is not None and not self.smart_active:
            self._use_smart()
        sim, d = self.sim, self.sim.drum
        # aim at the running total, not time_s + seconds: whole steps of dt would
        # otherwise fall ~1 % short of the caller's clock on every call
        self._target_s += seconds
        end = self._target_s - 0.5 * sim.dt_s
        rows = []
        while sim.time_s < end:
            w = sim.advance(end, samples=rows)    # compiled, up to a window or pass end
            if w is not None:
                self._last_ppv_mm_s = w.wall_ppv_mm_s
                if w.steady:
                    self._last_window = w
                    self._recent = [r for r in self._recent
                                    if r.time_s > w.time_s - LIFTOFF_HOLD_S] + [w]
            crushed = sim.grid.crushed_kg_m3
            if crushed > self._crushed_seen + 1e-9:   # the structure broke in this stretch
                self._crushed_seen, self._crushed_at_s = crushed, sim.time_s
            if sim.done:                     # smart: every segment done → roll on statically
                sim.controller = FixedController(Settings(d.settings.frequency_hz, 0.0, 1.0))
                sim.set_settings(sim.controller.settings)
                sim.done = False
        self._accel.extend(rows)

    def take_accel(self):
        """Drum samples since the last call: array (rows, 4) in ACCEL_COLUMNS order."""
        rows, self._accel = self._accel, []
        if not rows:
            return np.zeros((0, len(ACCEL_COLUMNS)))
        return np.concatenate(rows).astype(float).reshape(-1, len(ACCEL_COLUMNS))

    # -- what is published -----------------------------------------------------
    def state(self):
        sim, d, g = self.sim, self.sim.drum, self.sim.grid
        w = self._last_window
        cols = sim.column_doc_track()
        x0, x1 = d.x_start_m, d.x_end_m
        xc = (np.arange(g.nx) + 0.5) * g.dx_m
        lift_rows = max(1, int(round(self.scene.lift_depth_m / g.dz_m)))
        track = (xc >= x0) & (xc <= x1)
        return {'time': sim.time_s, 'position': d.x_m, 'frequency': d.frequency_hz,
                'amplitude': d.amplitude_mm, 'force': d.force_n,
                'mean_density': float(g.rho[:lift_rows, track].mean()),
                'degree_of_compaction': float(cols.mean()),
                'cmv': w.cmv if w else float('nan'), 'kb': w.kb_mn_m if w else float('nan'),
                'settlement': float(g.settlement_m()[track].mean() * 1e3),
                'energy': sim.delivered_j,
                'wall_ppv': self._last_ppv_mm_s, 'pass': float(d.passes),
                'liftoff': w.liftoff if w else float('nan'), 'smart_mode': float(self.smart_active),
                'drum_mode': float(w.mode) if w else float('nan'),
                'energy_dissipated': sim.dissipated_j()}

    def density_field(self):
        """Density (kg/m³) per cell, rows = depth, as float32."""
        return self.sim.grid.rho.astype(np.float32)

    @property
    def over_compaction(self):
        """True while the ground crushed within ``RunConfig.over_compaction_hold_s`` of
        simulated time before now (set by step(); reading it changes nothing)."""
        return (self._crushed_at_s is not None
                and self.sim.time_s - self._crushed_at_s <= self.config.over_compaction_hold_s)

    def _lifting_off(self):
        """True when most steady windows of the last LIFTOFF_HOLD_S lifted off more than
        the limit or jumped (double jump or chaos): one such window among partial lift-off
        ones (the smart controller backs off after it) is no state to report."""
        recent = self._recent
        lifted = sum(w.liftoff > self.liftoff_limit or w.mode >= DOUBLE_JUMP for w in recent)
        return 2 * lifted > len(recent)

    def status(self):
        """(level, message, values) for /diagnostics: wall limit (ERROR) > over-compaction
        (WARN: the ground crushed within the hold time) > lift-off (WARN) > target reached >
        compacting. A pure read: calling it any number of times gives the same answer."""
        st = self.state()
        w = self._last_window
        doc = st['degree_of_compaction']
        if st['wall_ppv'] > self.ppv_limit_mm_s:
            level, msg = 'ERROR', 'wall limit'
        elif self.over_compaction:
            level, msg = 'WARN', 'over-compaction'
        elif self._lifting_off():
            level, msg = 'WARN', 'lift-off'
        elif doc >= self.target:
            level, msg = 'OK', 'target reached'
        else:
            level, msg = 'OK', 'compacting'
        ctrl = self.sim.controller
        values = {'mode': 'smart' if self.smart_active else
                  ('smart (calibrating)' if self.smart_wanted else 'fixed'),
                  'degree_of_compaction': doc, 'target': self.target, 'kb_mn_m': st['kb'],
                  'cmv': st['cmv'], 'wall_ppv_mm_s': st['wall_ppv'],
                  'wall_ppv_limit_mm_s': self.ppv_limit_mm_s, 'liftoff': st['liftoff'],
                  'passes': int(st['pass']), 'crushed_kg_m3': self.sim.grid.crushed_kg_m3,
                  'drum_mode': MODES[w.mode] if w is not None else 'none yet',
                  'controller': getattr(ctrl, 'status', '')}
        return level, msg, values
