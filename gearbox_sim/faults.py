"""Faults of the gearbox model: backlash (eq 24) and a tooth crack (time-varying mesh stiffness).

No ROS import.
"""
from dataclasses import dataclass

import numpy as np

from gearbox_sim.model import mesh_names

# Sharpness σ of the tanh in eq 24, as a multiple of 1/b: the transition
# between contact and free flight is ~b/σ_rel wide (1 % of b by default).
DEFAULT_SIGMA_REL = 100.0


def backlash_function(x, b, sigma):
    """Mesh deflection with backlash, f(x, b) of eq 24 (x, b in mm, σ in 1/mm).

    f(x, b) = x + ½[tanh(σ(x−b)) − tanh(σ(x+b))]·x − (b/2)[tanh(σ(x−b)) + tanh(σ(x+b))]

    (the factor x of the middle term and tanh for the paper's "tan" are the
    corrections of DESIGN §5). Limits for σb ≫ 1: x − b for x > b (contact on
    one flank), 0 for |x| < b (free flight), x + b for x < −b (other flank).
    With b = 0 it is exactly x.
    """
    x = np.asarray(x, dtype=float)
    tm = np.tanh(sigma * (x - b))
    tp = np.tanh(sigma * (x + b))
    return x + 0.5 * (tm - tp) * x - 0.5 * b * (tm + tp)


def mesh_variation_factors(mesh_cycles, params, amplitude):
    """Healthy time-varying mesh stiffness: factors (len, 2N) = 1 + a·cos(2π(c − φ_m)).

    ``mesh_cycles`` c: mesh periods elapsed (c = f_m·t at constant speed; the
    simulator integrates it, so a speed change keeps the phase continuous).
    The alternation of single and double tooth contact, reduced to its
    fundamental at the mesh frequency, relative amplitude a. Mesh
    phases of equally spaced planets (Parker & Lin): φ = frac(Z_s (j−1)/N) for
    sun–planet j, frac(Z_r (j−1)/N) for ring–planet j. With a crack, the
    product of both gives the sidebands f_m ± k·f_fault.
    """
    c = np.atleast_1d(np.asarray(mesh_cycles, dtype=float))
    n = params.n_planets
    j = np.arange(n)
    phase = np.concatenate([np.mod(params.sun_teeth * j / n, 1.0),
                            np.mod(params.ring_teeth * j / n, 1.0)])
    return 1.0 + amplitude * np.cos(2 * np.pi * (c[:, None] - phase[None, :]))


CRACK_GEARS = ('planet', 'sun', 'ring')


@dataclass(frozen=True)
class Crack:
    """A tooth crack: a loss of mesh stiffness while the cracked tooth is in contact.

    Parameters
    ----------
    mesh : name of the mesh where the cracked tooth engages ('sun_planet_j' or 'ring_planet_j').
    depth : relative stiffness loss of that mesh while the cracked tooth carries load
        (0 ≤ depth < 1), at onset.
    onset_s : simulated time at which the crack appears (s).
    growth_per_s : increase of depth per simulated second after onset (1/s); depth
        saturates at ``max_depth``.
    localized : True: the loss acts only while the cracked tooth is in contact
        (time-varying stiffness, impulses at the fault frequency); False: the
        whole mesh loses ``depth`` permanently (a uniformly weakened mesh).
    gear : gear carrying the cracked tooth. 'planet' (default): a tooth of planet j
        meets ``mesh`` once per planet revolution relative to the carrier, i.e. at
        the planet fault frequency f_m/Z_p. 'sun': a sun tooth meets every
        sun–planet mesh in turn (``mesh`` first), at N·f_m/Z_s in total.
        'ring': a ring tooth meets every ring–planet mesh in turn, at N·f_m/Z_r.
    contact_ratio : ε, number of mesh periods a tooth stays in contact (≈ 1.6 for spur gears).
    max_depth : cap on the depth reached by growth (< 1 keeps the mesh stiff).

    The loss over one contact follows a raised cosine sin²(π u/ε), u the time in
    mesh periods since the tooth entered contact: a smooth pulse, so the
    integrator sees no discontinuity.
    """

    mesh: str = 'sun_planet_1'
    depth: float = 0.2
    onset_s: float = 0.0
    growth_per_s: float = 0.0
    localized: bool = True
    gear: str = 'planet'
    contact_ratio: float = 1.6
    max_depth: float = 0.95

    def validate(self, n_planets):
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
        if not (np.isfinite(self.contact_ratio) and 0 < self.contact_ratio):
            raise ValueError(f'crack contact_ratio must be positive, got {self.contact_ratio!r}')
        return self

    def depth_at(self, t_s):
        """Crack depth (relative stiffness loss) at simulated times ``t_s`` (s); 0 before onset."""
        t = np.asarray(t_s, dtype=float)
        d = self.depth + self.growth_per_s * (t - self.onset_s)
        return np.where(t >= self.onset_s, np.minimum(d, self.max_depth), 0.0)

    def _teeth(self, params):
        return {'planet': params.planet_teeth, 'sun': params.sun_teeth,
                'ring': params.ring_teeth}[self.gear]

    def _engaged_meshes(self, params):
        """(mesh index, phase offset as a fraction of the tooth's revolution) it engages."""
        names = mesh_names(params.n_planets)
        m0 = names.index(self.mesh)
        n = params.n_planets
        if self.gear == 'planet' or not self.localized:
            return [(m0, 0.0)]
        first = 0 if self.gear == 'sun' else n
        j0 = m0 - first
        # equally spaced planets: the tooth reaches planet j a fraction (j−j0)/N later
        return [(first + j, ((j - j0) % n) / n) for j in range(n)]

    def mesh_factors(self, t_s, params, mesh_cycles):
        """Multiplicative stiffness factors (len(t), 2N) at times ``t_s`` (s).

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
        # mesh periods folded into one revolution of the cracked gear (Z mesh periods)
        cycles = np.broadcast_to(np.asarray(mesh_cycles, dtype=float), t.shape)
        for m, phase in self._engaged_meshes(params):
            u = np.mod(cycles - phase * z, z)
            pulse = np.where(u < self.contact_ratio, np.sin(np.pi * u / self.contact_ratio) ** 2, 0.0)
            out[:, m] -= depth * pulse   # depth is 0 before onset
        return out

    def mean_mesh_factors(self, t_s, params):
        """Time-averaged stiffness factors (2N) at depth(t_s): what a modal estimate sees.

        A raised-cosine loss over ε of the Z mesh periods of one tooth revolution
        averages to depth·ε/(2Z).
        """
        out = np.ones(params.n_meshes)
        d = float(self.depth_at(t_s))
        if not self.localized:
            out[_index(params, self.mesh)] -= d
            return out
        for m, _ in self._engaged_meshes(params):
            out[m] -= d * self.contact_ratio / (2 * self._teeth(params))
        return out

    def fault_frequency_hz(self, params, mesh_hz):
        """Repetition frequency of the stiffness pulses (Hz): f_m/Z_p, N·f_m/Z_s or N·f_m/Z_r."""
        n_engaged = len(self._engaged_meshes(params))
        return n_engaged * mesh_hz / self._teeth(params)


def _index(params, mesh):
    return mesh_names(params.n_planets).index(mesh)
