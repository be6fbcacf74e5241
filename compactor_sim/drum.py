"""Vibratory drum (or plate) and its unilateral contact with the cellular ground.

A plate (``Compactor.plate_length_m`` > 0) has a flat base: every top cell
under it is a contact spring of its own, sharing k_c by overlap.

Vertical drum dynamics (frame as a static load through soft rubber mounts,
dynamically decoupled above a few Hz, the usual lumped roller model; ARCHITECTURE §7):

    m_d·z̈ = (m_d + m_f)·g + m_d·A0·ω²·sin φ − F_c,      φ̇ = ω = 2π f

z (m) is downwards, A0 = m_e·r/m_d the nominal amplitude (m; eccentric
moment m_e·r in kg·m), F_c (N) the contact force. Contact is unilateral
(the drum may lift off, and at high amplitude on stiff ground jump every
other cycle: double jump):

    F_c = W·∫ k_s·max(z − (x − x_d)²/(2R) − s(x), 0) dx

over the footprint: the drum of radius R (parabolic near its lowest point)
against the ground surface s(x), linear between the top cells' centres. The
footprint follows the geometry: its half-width b = √(2R·δ) grows with the
penetration δ, and so the contact is stiffening like a line contact
(F ∝ δ^1.5 for a flat surface). k_s (Pa/m) is the contact skin of the
ground (SoilGrid.contact_modulus_pa_m, a property of the soil, not of the
grid); the drum meets the surface as seen through that skin and hands its
pressure to the cells with the same weights (a symmetric contact), so the result
does not depend on the cell size (kB within 10 % between 0.1 and 0.2 m cells). The eccentric's amplitude and frequency
follow their set values with a first-order lag (``slew_s``), as a variable
eccentric and a hydraulic motor do. The drum travels at
``speed_m_s`` between the lane ends and turns round: one pass per run.
"""
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from compactor_sim.soil import CONTACT_SPREAD_M

if TYPE_CHECKING:
    from compactor_sim.soil import SoilGrid



def use_wide_vectors() -> bool:
    """Let LLVM vectorise numba's loops 512 bits wide where the CPU has AVX-512: it keeps
    to 256 bits there by default (the 'prefer-256-bit' tuning). The LLVM of numba 0.68
    keeps 256-bit code with this setting (bench_compactor prints the width it gets), and
    512-bit code forced through another CPU model ran the ground step
    (compactor_sim.kernel._soil, bound by the L2 traffic of ~20 grid-sized arrays) in the
    same time. Sets numba's
    CPU_FEATURES (the host's features, less that tuning; numba's cache keeps such code
    apart) in this process only, not in the environment, so processes it starts are not
    affected; it applies if numba has not compiled anything yet in this process and
    changes how many lanes run, no operation. Nothing is done if NUMBA_CPU_FEATURES is
    set. Returns True when set.

    Called by the processes that run only the compactor (the compactor_sim node's main,
    bench_compactor), never at import: in a shared process it would change how every
    later numba function compiles (the gearbox integrators too)."""
    global WIDE_VECTORS
    import llvmlite.binding as llvm
    from numba.core import config
    # numba's config sets its attributes at run time (from the environment)
    if config.CPU_FEATURES is not None:  # type: ignore[attr-defined]
        return False
    features = llvm.get_host_cpu_features()
    if not features.get('avx512f'):
        return False
    config.CPU_FEATURES = features.flatten() + ',-prefer-256-bit'  # type: ignore[attr-defined]
    WIDE_VECTORS = True
    return True


try:  # compiled contact integral (one call per step); pure Python without numba
    from numba import njit as njit   # re-exported: the kernel takes it from here
    WIDE_VECTORS = False      # use_wide_vectors() sets it
except ImportError:  # pragma: no cover - exercised only where numba is missing
    WIDE_VECTORS = False

    def njit(*args: Any, **kwargs: Any) -> Any:  # type: ignore[no-redef]  # numba's stand-in
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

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

    def validate(self) -> 'Settings':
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

    def __post_init__(self) -> None:
        for k in ('drum_mass_kg', 'radius_m', 'width_m'):
            if not getattr(self, k) > 0:
                raise ValueError(f'{k} must be positive')
        if self.frame_mass_kg < 0:
            raise ValueError('frame_mass_kg must be >= 0')

    def static_load_n(self) -> float:
        return (self.drum_mass_kg + self.frame_mass_kg) * G_M_S2

    def eccentric_moment_kg_m(self, settings: Settings) -> float:
        """m_e·r = m_d·A0 (kg·m), the eccentric moment that gives the nominal amplitude."""
        return self.drum_mass_kg * settings.amplitude_mm * 1e-3

    def eccentric_force_amplitude_n(self, settings: Settings) -> float:
        """F0 = m_d·A0·ω² (N), the centrifugal force of the eccentric."""
        w = 2.0 * math.pi * settings.frequency_hz
        return self.drum_mass_kg * settings.amplitude_mm * 1e-3 * w * w


FOOTPRINT_POINTS = 48       # quadrature points over the footprint


@njit(cache=True)
def _hat(x_m: float, per_dx: float, nx: int) -> tuple[int, float]:
    """(j, t): position x between the centres of top cells j and j+1, t in [0, 1] the
    linear (hat) weight of cell j+1; clamped at the grid ends (per_dx = 1/dx, 1/m)."""
    u = x_m * per_dx - 0.5
    j = int(math.floor(u))
    if j < 0:
        return 0, 0.0
    if j > nx - 2:
        return nx - 2, 1.0
    return j, u - j


@njit(cache=True)
def spread_points(spread_m: float, dx_m: float) -> int:
    """Sub-points of the contact skin's spread over ``spread_m`` (m): at least four, and at
    least two per cell width ``dx_m`` (m), so the spread load is a smooth box on any grid
    (four, 0.075 m apart, are a comb that 0.05 m cells resolve)."""
    return max(4, int(math.ceil(2.0 * spread_m / dx_m - 1e-9)))


@njit(cache=True)
def footprint_forces(z_m: float, x_m: float, radius_m: float, surface_m: np.ndarray, dx_m: float,
                     ks_w_n_m2: float, spread_m: float, out: np.ndarray) -> tuple[float, int, int]:
    """Contact of a drum (lowest point at depth z_m under axle position x_m) with the
    surface (downward displacement per cell centre): writes the force on each top cell
    into ``out`` (zeroed over the touched range) and returns (F_c N, first, last cell).

    Midpoint rule over the footprint [x − b, x + b], b = √(2R·(z − min s)) the
    widest the drum can reach; pressure k_s·δ(x), δ against the surface as seen
    through the contact skin (SoilGrid.contact_modulus_pa_m): the mean over
    ``spread_points`` sub-points at the midpoints of ``spread_m``
    (soil.CONTACT_SPREAD_M), each sampled with the linear (hat) weights of the
    two neighbouring cell centres; the point's load goes back to the cells by the
    same weights, in equal shares.
    """
    nx = surface_m.size
    reach = 0.0
    j_lo = max(0, int((x_m - 1.0) / dx_m))
    j_hi = min(nx - 1, int((x_m + 1.0) / dx_m) + 1)
    s_min = surface_m[j_lo]
    for j in range(j_lo, j_hi + 1):
        if surface_m[j] < s_min:
            s_min = surface_m[j]
    if z_m > s_min:
        reach = math.sqrt(2.0 * radius_m * (z_m - s_min))
    first = max(0, int((x_m - reach - 0.5 * spread_m) / dx_m - 0.5))
    last = min(nx - 1, int((x_m + reach + 0.5 * spread_m) / dx_m + 0.5) + 1)
    for j in range(first, last + 1):
        out[j] = 0.0
    if reach <= 0.0:
        return 0.0, first, last
    h = 2.0 * reach / FOOTPRINT_POINTS
    per_dx, per_2r = 1.0 / dx_m, 0.5 / radius_m    # one division per call, not per point
    n_sub = spread_points(spread_m, dx_m)
    share, gap = 1.0 / n_sub, spread_m / n_sub
    total = 0.0
    for k in range(FOOTPRINT_POINTS):
        x = x_m - reach + (k + 0.5) * h
        # the drum meets the surface as the skin spreads it, the same weights that hand
        # the load on: the contact is then a symmetric stiffness (variational), where a
        # point sampled against a spread load pushed the troughs of a wave of ~0.8 of
        # the spread harder than its crests, and on 0.05 m cells the drum dug such a
        # washboard (0.23-0.27 m, ±5-9 mm) into loose fill in one pass
        seen = 0.0
        for m in range(n_sub):
            jm, tm = _hat(x + (m - 0.5 * (n_sub - 1)) * gap, per_dx, nx)
            seen += (1.0 - tm) * surface_m[jm] + tm * surface_m[jm + 1]
        pen = z_m - (x - x_m) ** 2 * per_2r - share * seen
        if pen > 0.0:
            q = ks_w_n_m2 * pen * h
            total += q
            # through the contact skin the load spreads over spread_m (midpoint rule)
            for m in range(n_sub):
                jm, tm = _hat(x + (m - 0.5 * (n_sub - 1)) * gap, per_dx, nx)
                out[jm] += share * (1.0 - tm) * q
                out[jm + 1] += share * tm * q
    return total, first, last


class Drum:
    """State and one time step of the drum on a SoilGrid (scalar Python: one body)."""

    def __init__(self, compactor: Compactor, grid: 'SoilGrid', x_start_m: float, x_end_m: float,
                 settings: Settings) -> None:
        self.c = compactor
        self.grid = grid
        self.x_start_m, self.x_end_m = float(x_start_m), float(x_end_m)
        lo, hi = 1.0 * grid.dx_m, (grid.last_free_col - 0.5) * grid.dx_m
        if not (lo <= self.x_start_m < self.x_end_m <= hi):
            raise ValueError(f'lane [{x_start_m}, {x_end_m}] m must lie within [{lo:.2f}, {hi:.2f}] m')
        self.settings = settings.validate()
        self.x_m = self.x_start_m
        self.direction = 1
        self.passes = 0                   # completed passes
        self.phase_rad = 0.0
        self.ks_w = grid.contact_modulus_pa_m() * grid.width_m     # k_s·W (N/m²)
        self._m, self._static_n = compactor.drum_mass_kg, compactor.static_load_n()
        self._cell_forces = np.zeros(grid.nx)
        self._surface = np.zeros(grid.nx)
        # start at static equilibrium on the contact skin alone (the ground follows):
        # line contact on a flat surface, F = W·(4/3)·k_s·√(2R)·δ^1.5
        if compactor.plate_length_m > 0:
            self.z_m = self._static_n / (self.ks_w * compactor.plate_length_m)
        else:
            self.z_m = (self._static_n / (4.0 / 3.0 * self.ks_w * math.sqrt(2.0 * compactor.radius_m))
                        ) ** (2.0 / 3.0)
        self.v_m_s = 0.0
        self.a_m_s2 = 0.0
        self.force_n = 0.0
        self.exciter_n = 0.0
        self.turn_m = 0.4                 # deceleration distance before a lane end
        self.slew_s = 0.15                # lag of amplitude and frequency behind the set values
        self.amplitude_mm = 0.0           # actual eccentric amplitude (runs up from rest)
        self.frequency_hz = settings.frequency_hz

    def contact(self) -> tuple[int, np.ndarray | tuple[float, ...], float]:
        """(j, forces on the top cells j, j+1, ..., F_c): the drum's footprint on the ground
        (see footprint_forces), or the plate's."""
        if self.c.plate_length_m > 0:
            return self._plate_contact()
        g = self.grid
        np.add(g.uz_top, g.surface_offset, out=self._surface)
        f, j0, j1 = footprint_forces(self.z_m, self.x_m, self.c.radius_m, self._surface,
                                     g.dx_m, self.ks_w, CONTACT_SPREAD_M,
                                     self._cell_forces)
        return j0, self._cell_forces[j0:j1 + 1], f

    def _plate_contact(self) -> tuple[int, tuple[float, ...], float]:
        """Plate: every top cell under [x − L/2, x + L/2] pushes k_s·W·overlap·max(z − s_j, 0)
        (N), overlap (m) the part of the cell under the plate. Returns (j, forces, F_c)
        like contact()."""
        g, half = self.grid, 0.5 * self.c.plate_length_m
        lo, hi = (self.x_m - half) / g.dx_m, (self.x_m + half) / g.dx_m
        j0, j1 = max(0, int(lo)), min(g.last_free_col, int(math.ceil(hi)))
        overlap_m = [g.dx_m * max(0.0, min(hi, j + 1) - max(lo, j)) for j in range(j0, j1)]
        forces = tuple(self.ks_w * w * max(0.0, self.z_m - g.uz_top[j] - g.surface_offset[j])
                       for j, w in zip(range(j0, j1), overlap_m))
        return j0, forces, sum(forces)

    def step(self, dt: float) -> tuple[int, np.ndarray | tuple[float, ...]]:
        """Advance the drum by dt (s); return (j, forces on the top cells j, j+1, ...) for
        the ground step."""
        st = self.settings
        lag = dt / (self.slew_s + dt)
        self.amplitude_mm += (st.amplitude_mm - self.amplitude_mm) * lag
        self.frequency_hz += (st.frequency_hz - self.frequency_hz) * lag
        w = 2.0 * math.pi * self.frequency_hz
        self.phase_rad += w * dt
        m = self._m
        self.exciter_n = m * self.amplitude_mm * 1e-3 * w * w * math.sin(self.phase_rad)
        j, forces, f = self.contact()
        self.force_n = f
        self.a_m_s2 = (self._static_n + self.exciter_n - f) / m
        self.v_m_s += self.a_m_s2 * dt
        self.z_m += self.v_m_s * dt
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
        return j, forces
