"""Vibratory drum (or plate) and its unilateral contact with the cellular ground.

A plate (``Compactor.plate_length_m`` > 0) has a flat base: every top cell
under it is a contact spring of its own, sharing k_c by overlap.

Vertical drum dynamics (frame as a static load through soft rubber mounts,
dynamically decoupled above a few Hz, the usual lumped roller model; DESIGN §7):

    m_d·z̈ = (m_d + m_f)·g + m_d·A0·ω²·sin φ − F_c,      φ̇ = ω = 2π f

z (m) is downwards, A0 = m_e·r/m_d the nominal amplitude (m; eccentric
moment m_e·r in kg·m), F_c (N) the contact force. Contact is unilateral
(the drum may lift off, and at high amplitude on stiff ground jump every
other cycle: double jump):

    F_c = k_c·max(z − s(x), 0)

s(x) is the ground surface under the drum axis, a quadratic B-spline of the
three nearest top cells (smooth, as the drum of radius R bridges the cell
grid); F_c is shared between them with the same weights (a drum contact
patch is narrower than a cell). The eccentric's amplitude and frequency
follow their set values with a first-order lag (``slew_s``), as a variable
eccentric and a hydraulic motor do. The drum travels at
``speed_m_s`` between the lane ends and turns round: one pass per run.
"""
import math
from dataclasses import dataclass

G_M_S2 = 9.81
AMPLITUDE_MIN_MM = 0.3     # the smallest setting of the variable eccentric (0 = off)


@dataclass
class Settings:
    """Operating point the controller sets: frequency (Hz), nominal amplitude (mm), speed (m/s).

    Amplitude 0 means vibration off (static rolling).
    """
    frequency_hz: float = 30.0
    amplitude_mm: float = 1.0
    speed_m_s: float = 1.0

    LIMITS = {'frequency_hz': (20.0, 50.0), 'amplitude_mm': (0.0, 2.0), 'speed_m_s': (0.1, 2.0)}

    def validate(self):
        """Raise ValueError naming the setting that is out of its range."""
        for name, (lo, hi) in self.LIMITS.items():
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f'{name}={v!r} outside [{lo}, {hi}]')
        if 0.0 < self.amplitude_mm < AMPLITUDE_MIN_MM:
            raise ValueError(f'amplitude_mm={self.amplitude_mm!r}: 0 (vibration off) or '
                             f'{AMPLITUDE_MIN_MM}-2.0 mm, the eccentric has no smaller setting')
        return self


@dataclass(frozen=True)
class Compactor:
    """Machine constants: a 7 t class single-drum roller by default (SI units).

    ``plate_length_m`` > 0 makes it a vibrating plate of that length (along
    travel) instead of a drum: flat base, each cell under it in unilateral
    contact of its own (it can lift off partly).
    """
    drum_mass_kg: float = 3000.0
    frame_mass_kg: float = 2500.0     # static load on the drum axle
    radius_m: float = 0.75
    width_m: float = 2.0
    plate_length_m: float = 0.0

    def __post_init__(self):
        for k in ('drum_mass_kg', 'radius_m', 'width_m'):
            if not getattr(self, k) > 0:
                raise ValueError(f'{k} must be positive')
        if self.frame_mass_kg < 0:
            raise ValueError('frame_mass_kg must be >= 0')

    def static_load_n(self):
        return (self.drum_mass_kg + self.frame_mass_kg) * G_M_S2

    def eccentric_moment_kg_m(self, settings):
        """m_e·r = m_d·A0 (kg·m), the eccentric moment that gives the nominal amplitude."""
        return self.drum_mass_kg * settings.amplitude_mm * 1e-3

    def eccentric_force_amplitude_n(self, settings):
        """F0 = m_d·A0·ω² (N), the centrifugal force of the eccentric."""
        w = 2.0 * math.pi * settings.frequency_hz
        return self.drum_mass_kg * settings.amplitude_mm * 1e-3 * w * w


class Drum:
    """State and one time step of the drum on a SoilGrid (scalar Python: one body)."""

    def __init__(self, compactor, grid, x_start_m, x_end_m, settings):
        self.c = compactor
        self.grid = grid
        self.x_start_m, self.x_end_m = float(x_start_m), float(x_end_m)
        lo, hi = 1.0 * grid.dx_m, (grid.wall_ppv_col - 0.5) * grid.dx_m
        if not (lo <= self.x_start_m < self.x_end_m <= hi):
            raise ValueError(f'lane [{x_start_m}, {x_end_m}] m must lie within [{lo:.2f}, {hi:.2f}] m')
        self.settings = settings.validate()
        self.x_m = self.x_start_m
        self.direction = 1
        self.passes = 0                   # completed passes
        self.phase_rad = 0.0
        self.kc = grid.contact_stiffness()
        self._m, self._static_n = compactor.drum_mass_kg, compactor.static_load_n()
        # start at static equilibrium on the contact spring alone (the ground follows)
        self.z_m = compactor.static_load_n() / self.kc
        self.v_m_s = 0.0
        self.a_m_s2 = 0.0
        self.force_n = 0.0
        self.exciter_n = 0.0
        self.energy_j = 0.0               # work of the drum on the ground, ∫F_c·ż dt
        self.turn_m = 0.4                 # deceleration distance before a lane end
        self.slew_s = 0.15                # lag of amplitude and frequency behind the set values
        self.amplitude_mm = 0.0           # actual eccentric amplitude (runs up from rest)
        self.frequency_hz = settings.frequency_hz

    def contact(self):
        """(j, (w0, w1, w2), F_c): the first of three top cells under the axle, their
        quadratic B-spline weights, and the contact force (N)."""
        if self.c.plate_length_m > 0:
            return self._plate_contact()
        g = self.grid
        u = self.x_m / g.dx_m - 0.5
        jc = int(u + 0.5)
        t = u - jc                        # in [-0.5, 0.5)
        w0, w1, w2 = 0.5 * (0.5 - t) ** 2, 0.75 - t * t, 0.5 * (0.5 + t) ** 2
        j = jc - 1
        uz, off = g.uz_top, g.surface_offset
        s = (w0 * (uz[j] + off[j]) + w1 * (uz[j + 1] + off[j + 1])
             + w2 * (uz[j + 2] + off[j + 2]))
        pen = self.z_m - s
        f = self.kc * pen if pen > 0.0 else 0.0
        return j, (w0, w1, w2), f

    def _plate_contact(self):
        """Plate: every top cell under [x − L/2, x + L/2] by its overlap share; each pushes
        k_c·share·max(z − s_j, 0) (N). Returns (j, shares, F_c) like contact()."""
        g, half = self.grid, 0.5 * self.c.plate_length_m
        lo, hi = (self.x_m - half) / g.dx_m, (self.x_m + half) / g.dx_m
        j0, j1 = max(0, int(lo)), min(g.wall_ppv_col, int(math.ceil(hi)))
        shares = tuple(max(0.0, min(hi, j + 1) - max(lo, j)) for j in range(j0, j1))
        total = sum(shares) or 1.0
        shares = tuple(x / total for x in shares)
        self._plate_forces = tuple(
            self.kc * w * max(0.0, self.z_m - g.uz_top[j] - g.surface_offset[j])
            for j, w in zip(range(j0, j1), shares))
        return j0, shares, sum(self._plate_forces)

    def step(self, dt):
        """Advance the drum by dt (s); return (j, forces on cells j..j+2) for the ground step."""
        st = self.settings
        lag = dt / (self.slew_s + dt)
        self.amplitude_mm += (st.amplitude_mm - self.amplitude_mm) * lag
        self.frequency_hz += (st.frequency_hz - self.frequency_hz) * lag
        w = 2.0 * math.pi * self.frequency_hz
        self.phase_rad += w * dt
        m = self._m
        self.exciter_n = m * self.amplitude_mm * 1e-3 * w * w * math.sin(self.phase_rad)
        j, weights, f = self.contact()
        self.force_n = f
        self.a_m_s2 = (self._static_n + self.exciter_n - f) / m
        self.v_m_s += self.a_m_s2 * dt
        self.z_m += self.v_m_s * dt
        self.energy_j += f * self.v_m_s * dt
        # travel, slowing down over turn_m before a lane end and speeding up again after it
        to_end = (self.x_end_m - self.x_m) if self.direction > 0 else (self.x_m - self.x_start_m)
        since = (self.x_m - self.x_start_m) if self.direction > 0 else (self.x_end_m - self.x_m)
        speed = st.speed_m_s * min(1.0, max(0.15, min(to_end, since) / self.turn_m))
        self.x_m += self.direction * speed * dt
        if self.x_m >= self.x_end_m:
            self.x_m, self.direction = self.x_end_m, -1
            self.passes += 1
        elif self.x_m <= self.x_start_m and self.direction < 0:
            self.x_m, self.direction = self.x_start_m, 1
            self.passes += 1
        if self.c.plate_length_m > 0:
            return j, self._plate_forces
        return j, tuple(w * f for w in weights)
