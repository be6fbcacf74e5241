"""Faults of the gearbox model: backlash (eq 24) and a tooth crack (time-varying stiffness).

No ROS import.
"""
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cm_base.arrays import FloatArray
from gearbox_sim.model import GearboxParams, mesh_names

# Sharpness σ of the tanh in eq 24, as a multiple of 1/b: the transition
# between contact and free flight is ~b/σ_rel wide (1 % of b by default).
DEFAULT_SIGMA_REL = 100.0


def backlash_function(x: ArrayLike, b: float | FloatArray,
                      sigma: float | FloatArray) -> FloatArray:
    """Return the mesh deflection with backlash, f(x, b) of eq 24 (x, b in mm, σ in 1/mm).

    f(x, b) = x + ½[tanh(σ(x−b)) − tanh(σ(x+b))]·x − (b/2)[tanh(σ(x−b)) + tanh(σ(x+b))]

    (the factor x of the middle term and tanh for the paper's "tan" are the
    corrections of ARCHITECTURE §5). Limits for σb ≫ 1: x − b for x > b (contact on
    one flank), 0 for |x| < b (free flight), x + b for x < −b (other flank).
    With b = 0 it is exactly x.
    """
    x = np.asarray(x, dtype=float)
    tm = np.tanh(sigma * (x - b))
    tp = np.tanh(sigma * (x + b))
    f: FloatArray = x + 0.5 * (tm - tp) * x - 0.5 * b * (tm + tp)
    return f


MESH_WAVES = ('rectangular', 'cosine')
# Width of the raised-cosine edges of the smoothed rectangular wave, in mesh
# periods: harmonic n is scaled by sinc(n·e)/(1 − (n·e)²) (0.998 at n = 1,
# 0.994 at n = 2), so the wave keeps the rectangular harmonics while the
# integrator sees no jump.
EDGE_PERIODS = 0.05
CONTACT_RATIO_RANGE = (1.0 + 2 * EDGE_PERIODS, 2.0 - 2 * EDGE_PERIODS)


def smooth_step(x: ArrayLike, width: float = EDGE_PERIODS) -> FloatArray:
    """Return a unit step smoothed by a Hann kernel of total ``width``.

    0 below −width/2, 1 above width/2 (x and width in mesh periods).
    """
    x = np.clip(np.asarray(x, dtype=float) / width, -0.5, 0.5)
    return x + 0.5 + np.sin(2 * np.pi * x) / (2 * np.pi)


def contact_window(u: ArrayLike, length: float, width: float = EDGE_PERIODS) -> FloatArray:
    """Return the smoothed indicator of 0 ≤ u < length (u in mesh periods).

    Its integral is exactly ``length``.
    """
    return smooth_step(u, width) - smooth_step(np.asarray(u, dtype=float) - length, width)


def mesh_phases(params: GearboxParams) -> FloatArray:
    """Return the phase (mesh periods) of every mesh's tooth engagement, shape (2N,).

    In the order of mesh_names.

    Equally spaced planets (Parker & Lin): Z_s (j−1)/N for sun–planet j,
    Z_r (j−1)/N for ring–planet j, plus the sun–ring phase of one planet,
    frac(Z_p/2), in the pitch-point approximation: the sun and ring contacts
    are diametrically opposite on the planet, so with an odd Z_p a tooth faces
    the ring half a mesh period after its neighbour faces the sun.
    """
    n = params.n_planets
    j = np.arange(n)
    return np.concatenate([np.mod(params.sun_teeth * j / n, 1.0),
                           np.mod(params.ring_teeth * j / n + params.planet_teeth / 2, 1.0)])


def tooth_wave(u: ArrayLike, wave: str = 'rectangular', contact_ratio: float = 1.6) -> FloatArray:
    """Return the zero-mean stiffness wave (peak-to-peak 2) u mesh periods after engagement.

    'rectangular': alternate double (a fraction ε−1 of the period, from u = 0)
    and single tooth contact, 2·(W − (ε−1)) with W the smoothed indicator of
    double contact; harmonic n has |c_n| ∝ |sin(π n (ε−1))|/n.
    'cosine': the fundamental only, cos(2π u) (the earlier model).
    """
    u = np.asarray(u, dtype=float)
    if wave == 'cosine':
        return np.cos(2 * np.pi * u)
    d = contact_ratio - 1.0
    # v in [−e/2, 1 − e/2): the rising edge at 0 is whole, the falling one at d
    v = np.mod(u + EDGE_PERIODS / 2, 1.0) - EDGE_PERIODS / 2
    return 2.0 * (contact_window(v, d) - d)


def check_wave(wave: str, contact_ratio: float) -> tuple[str, float]:
    """Return (wave, ε as float); ValueError unless ``wave`` is known and ε in CONTACT_RATIO_RANGE."""
    if wave not in MESH_WAVES:
        raise ValueError(f'mesh wave must be one of {MESH_WAVES}, got {wave!r}')
    lo, hi = CONTACT_RATIO_RANGE
    try:
        ok = lo <= float(contact_ratio) <= hi
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f'contact_ratio must be in [{lo:g}, {hi:g}] (between single and double '
                         f'contact, edges {EDGE_PERIODS:g} periods wide), got {contact_ratio!r}')
    return wave, float(contact_ratio)


def mesh_variation_factors(mesh_cycles: ArrayLike, params: GearboxParams, amplitude: float,
                           wave: str = 'rectangular', contact_ratio: float = 1.6) -> FloatArray:
    """Return the healthy time-varying mesh stiffness factors 1 + a·w(c − φ_m), shape (L, 2N).

    ``mesh_cycles`` c: mesh periods elapsed (c = f_m·t at constant speed; the
    simulator integrates it, so a speed change keeps the phase continuous).
    w is :func:`tooth_wave` (peak-to-peak 2, mean 0: the mean stiffness stays
    k, so the modes are those of eq 14), φ_m the phases of :func:`mesh_phases`.
    With a crack, the product of both gives the sidebands f_m ± k·f_fault.
    """
    c = np.atleast_1d(np.asarray(mesh_cycles, dtype=float))
    phase = mesh_phases(params)
    return 1.0 + amplitude * tooth_wave(c[:, None] - phase[None, :], wave, contact_ratio)


CRACK_GEARS = ('planet', 'sun', 'ring')


@dataclass(frozen=True)
class Crack:
    """A tooth crack: a loss of mesh stiffness while the cracked tooth is in contact.

    Parameters
    ----------
    mesh : mesh where the cracked tooth engages first ('sun_planet_j' or 'ring_planet_j').
    depth : relative stiffness loss of a mesh while the cracked tooth carries load
        (0 ≤ depth < 1), at onset.
    onset_s : simulated time at which the crack appears (s).
    growth_per_s : increase of depth per simulated second after onset (1/s); depth
        saturates at ``max_depth``.
    localized : True: the loss acts only while the cracked tooth is in contact
        (time-varying stiffness, impulses at the fault frequency); False: ``mesh``
        loses ``depth`` permanently (a uniformly weakened mesh).
    gear : gear carrying the cracked tooth. 'planet' (default): a tooth of planet j
        meets its sun mesh and its ring mesh once per planet revolution relative
        to the carrier (f_m/Z_p each), half a revolution (Z_p/2 mesh periods,
        rounded to that mesh's tooth engagement) apart, since the two contacts
        are on opposite sides of the planet. 'sun': a sun tooth meets every
        sun–planet mesh in turn (``mesh`` first), at N·f_m/Z_s in total.
        'ring': a ring tooth meets every ring–planet mesh in turn, at N·f_m/Z_r.
    contact_ratio : ε, number of mesh periods a tooth stays in contact (≈ 1.6 for spur gears).
    max_depth : cap on the depth reached by growth (< 1 keeps the mesh stiff).
    shape : 'rectangular' (default): the loss is the tooth's contact window, a
        rectangle of ε mesh periods with the smoothed edges of the healthy
        rectangular wave (:func:`contact_window`); 'cosine': a raised-cosine
        bump sin²(π u/ε) over the window (the earlier model). The window starts
        where the healthy wave of that mesh has a tooth engaging
        (:func:`mesh_phases`).
    """

    mesh: str = 'sun_planet_1'
    depth: float = 0.2
    onset_s: float = 0.0
    growth_per_s: float = 0.0
    localized: bool = True
    gear: str = 'planet'
    contact_ratio: float = 1.6
    max_depth: float = 0.95
    shape: str = 'rectangular'

    def validate(self, n_planets: int) -> 'Crack':
        """Raise ValueError('reason') if impossible for a gearbox with ``n_planets``."""
        names = mesh_names(n_planets)
        if self.mesh not in names:
            raise ValueError(f'crack mesh must be one of {names}, got {self.mesh!r}')
        if self.gear not in CRACK_GEARS:
            raise ValueError(f'crack gear must be one of {CRACK_GEARS}, got {self.gear!r}')
        if self.gear == 'sun' and not self.mesh.startswith('sun_planet'):
            raise ValueError('a sun-tooth crack engages sun_planet meshes; got mesh ' + self.mesh)
        if self.gear == 'ring' and not self.mesh.startswith('ring_planet'):
            raise ValueError('a ring-tooth crack engages ring_planet meshes; got mesh ' + self.mesh)
        if not 0 < self.max_depth < 1:
            raise ValueError(f'crack max_depth must be in (0, 1), got {self.max_depth!r}')
        if not (np.isfinite(self.depth) and 0 <= self.depth <= self.max_depth):
            raise ValueError(f'crack depth must be in [0, {self.max_depth}], got {self.depth!r}')
        if not (np.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ValueError(f'crack onset_s must be >= 0, got {self.onset_s!r}')
        if not (np.isfinite(self.growth_per_s) and self.growth_per_s >= 0):
            raise ValueError(f'crack growth_per_s must be >= 0, got {self.growth_per_s!r}')
        check_wave(self.shape, self.contact_ratio)
        return self

    def depth_at(self, t_s: ArrayLike) -> FloatArray:
        """Return the crack depth (relative stiffness loss) at simulated times ``t_s`` (s); 0 before onset."""
        t = np.asarray(t_s, dtype=float)
        d = self.depth + self.growth_per_s * (t - self.onset_s)
        return np.where(t >= self.onset_s, np.minimum(d, self.max_depth), 0.0)

    def _teeth(self, params: GearboxParams) -> int:
        return {'planet': params.planet_teeth, 'sun': params.sun_teeth,
                'ring': params.ring_teeth}[self.gear]

    def _engaged_meshes(self, params: GearboxParams) -> list[tuple[int, float]]:
        """(mesh index, start in mesh periods after the window on ``mesh``) it engages."""
        names = mesh_names(params.n_planets)
        m0 = names.index(self.mesh)
        n = params.n_planets
        if not self.localized:
            return [(m0, 0.0)]
        if self.gear == 'planet':
            m1 = m0 + n if m0 < n else m0 - n   # the same planet's other mesh
            phase = mesh_phases(params)
            rel = phase[m1] - phase[m0]
            # half a planet revolution later, on a tooth engagement of that mesh
            return [(m0, 0.0), (m1, rel + np.round(params.planet_teeth / 2 - rel))]
        first = 0 if self.gear == 'sun' else n
        j0 = m0 - first
        z = self._teeth(params)
        # equally spaced planets: the tooth reaches planet j a fraction (j−j0)/N of a turn later
        return [(first + j, z * ((j - j0) % n) / n) for j in range(n)]

    def mesh_factors(self, t_s: ArrayLike, params: GearboxParams,
                     mesh_cycles: ArrayLike) -> FloatArray:
        """Return the multiplicative stiffness factors, shape (len(t), 2N), at times ``t_s`` (s).

        ``mesh_cycles``: mesh periods elapsed at those times (f_m·t at constant
        speed); it places the cracked tooth, the time sets the depth.
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        out = np.ones((t.size, params.n_meshes))
        depth = self.depth_at(t)
        if not self.localized:
            out[:, _index(params, self.mesh)] -= depth
            return out
        z = self._teeth(params)
        eps = self.contact_ratio
        cycles = np.broadcast_to(np.asarray(mesh_cycles, dtype=float), t.shape)
        start = cycles - mesh_phases(params)[_index(params, self.mesh)]
        for m, offset in self._engaged_meshes(params):
            # mesh periods since the cracked tooth last engaged mesh m (one turn = Z periods)
            if self.shape == 'cosine':
                u = np.mod(start - offset, z)
                pulse = np.where(u < eps, np.sin(np.pi * u / eps) ** 2, 0.0)
            else:
                u = np.mod(start - offset + EDGE_PERIODS / 2, z) - EDGE_PERIODS / 2
                pulse = contact_window(u, eps)
            out[:, m] -= depth * pulse   # depth is 0 before onset
        return out

    def mean_mesh_factors(self, t_s: float, params: GearboxParams) -> FloatArray:
        """Return the time-averaged stiffness factors (2N,) at depth(t_s) (a modal estimate's).

        Over one revolution of the cracked gear (Z mesh periods) the loss
        averages to depth·ε/Z (window) or depth·ε/(2Z) (raised cosine).
        """
        out = np.ones(params.n_meshes)
        d = float(self.depth_at(t_s))
        if not self.localized:
            out[_index(params, self.mesh)] -= d
            return out
        share = self.contact_ratio / self._teeth(params)
        if self.shape == 'cosine':
            share /= 2
        for m, _ in self._engaged_meshes(params):
            out[m] -= d * share
        return out

    def fault_frequency_hz(self, params: GearboxParams, mesh_hz: float) -> float:
        """Return the repetition frequency of the stiffness pulses on one mesh pattern (Hz).

        Planet: f_m/Z_p (each of its two meshes once per planet revolution);
        sun, ring: N·f_m/Z_s, N·f_m/Z_r (the tooth meets the N meshes in turn).
        """
        if self.gear == 'planet' or not self.localized:
            return mesh_hz / self._teeth(params)
        return params.n_planets * mesh_hz / self._teeth(params)


def _index(params: GearboxParams, mesh: str) -> int:
    return mesh_names(params.n_planets).index(mesh)


# Hysteresis of the back-flank contact count, relative to b: a contact starts below
# −b(1 + h) and ends above −b, so the tanh transition of eq 24 (1 % of b) does not chatter.
CONTACT_HYSTERESIS = 0.02


def contact_statistics(deflection_mm: FloatArray, b_mm: float, sample_rate_hz: float,
                       drive_sign: FloatArray) -> dict[str, Any]:
    """Measure how the meshes use their backlash, from mesh deflections δ (L, 2N) in mm.

    ``drive_sign`` (2N) is the sign of each mesh's deflection under the mean drive
    torque: δ·sign > b is contact on the loaded (drive) flank, |δ| < b free
    flight in the gap, δ·sign < −b contact on the back flank (eq 24's x + b branch).

    Returns a dict: gap_fraction (share of samples × meshes in the gap),
    back_flank_fraction (share on the back flank), back_flank_impacts_per_s
    (new back-flank contacts per second, summed over the meshes).
    """
    d = np.asarray(deflection_mm, dtype=float) * np.asarray(drive_sign, dtype=float)[None, :]
    b = float(b_mm)
    if b <= 0 or d.shape[0] == 0:
        return {'gap_fraction': 0.0, 'back_flank_fraction': float(np.mean(d < 0)) if b <= 0 else 0.0,
                'back_flank_impacts_per_s': 0.0}
    on = d < -b * (1 + CONTACT_HYSTERESIS)
    off = d > -b
    # forward-fill the last decided state (1 = back-flank contact, 0 = not) between the thresholds
    idx = np.where(on | off, np.arange(d.shape[0])[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    state = np.take_along_axis(on, idx, axis=0) & (on | off)[idx, np.arange(d.shape[1])]
    impacts = np.count_nonzero(state[1:] & ~state[:-1])
    return {'gap_fraction': float(np.mean(np.abs(d) < b)),
            'back_flank_fraction': float(np.mean(d < -b)),
            'back_flank_impacts_per_s': impacts * sample_rate_hz / d.shape[0]}
