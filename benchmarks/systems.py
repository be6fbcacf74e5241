"""Test systems built independently of the project's gearbox simulator (no ROS).

Each builder returns a ``ModalSystem``: the structure's natural frequencies, damping
and mode shapes at the sensors (from its own mass and stiffness matrices, a closed
form, or an openseespy finite-element model), how it is excited, and metadata.
``ModalSystem.stream(seed)`` gives a ``Stream`` whose ``step(n)`` returns the next n
samples (columns: measured inputs, then sensors) and whose ``set_stiffness_factor``
scales every stiffness from the next sample on (all frequencies x sqrt(factor), the
shapes unchanged: a uniform loss keeps the eigenvectors of K φ = ω² M φ).

Responses are modal superposition: each mode's transfer function (displacement,
velocity or acceleration per unit modal force) discretised exactly under a zero-order
hold (scipy.signal.cont2discrete) and run with lfilter, its initial state rebuilt
from the last two samples (lfiltic), so blocks join without a seam and a stiffness
change continues the same motion.

openseespy (Python >= 3.11 here) supplies the frame and bridge models; without it
those builders raise ``OpenSeesUnavailable`` and ``build_systems`` skips them.
"""
import copy
import ctypes
import importlib.util
import os
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal


class OpenSeesUnavailable(RuntimeError):
    """openseespy cannot be imported (not installed for this Python)."""


# --------------------------------------------------------------------- modal core
def modal_damping_filters(f_hz, zeta, fs, output):
    """(b, a) per mode: ZOH discretisation of s^p / (s² + 2ζωs + ω²), p = 0, 1, 2 for
    'disp', 'vel', 'accel' (response per unit modal force)."""
    num = {'disp': [1.0], 'vel': [1.0, 0.0], 'accel': [1.0, 0.0, 0.0]}[output]
    out = []
    for f, z in zip(f_hz, zeta):
        w = 2 * np.pi * f
        b, a, _ = signal.cont2discrete((num, [1.0, 2 * z * w, w * w]), 1 / fs, method='zoh')
        out.append((np.ravel(b), np.ravel(a)))
    return out


@dataclass
class ModalSystem:
    """A linear structure with known modes and its excitation (units in the names).

    ``true_hz``/``zeta``: the modes the monitor should account for (healthy);
    ``shapes`` (sensors, modes) and ``force_shapes`` (forces, modes): mode shapes at the
    sensors and at the points the excitation's forces act on (mass-normalised);
    ``excitation``: an object called as excitation(rng, t_s) -> forces (n, n_forces),
    copied per stream (it may hold state); ``measured``: indices of forces recorded as
    input columns; ``output``: 'disp', 'vel' or 'accel'; ``noise_rel``: sensor noise std
    over each channel's response std at the excitation's starting level;
    ``harmonics_hz``: lines of periodic forcing (not modes); ``window_s``: the window a
    user would set; ``held_out``: never used to tune the monitor; ``meta``: the rest
    (kind, source, matrices for validation, healthy durations)."""
    name: str
    sample_rate_hz: float
    true_hz: np.ndarray
    zeta: np.ndarray
    shapes: np.ndarray
    force_shapes: np.ndarray
    excitation: object
    noise_rel: float
    output: str = 'accel'
    measured: tuple = ()
    harmonics_hz: tuple = ()
    window_s: float = 10.0
    held_out: bool = False
    meta: dict = field(default_factory=dict)

    @property
    def n_sensors(self) -> int:
        return self.shapes.shape[0]

    def stream(self, seed: int) -> 'Stream':
        """A new stream of this system (independent random excitation per seed)."""
        return Stream(self, seed)


class Stream:
    """Samples of one ModalSystem, block after block (module docstring)."""

    def __init__(self, system: ModalSystem, seed: int, calibrate: bool = True):
        self.system = system
        # the excitation's and the sensors' random numbers apart: a block's forces do
        # not depend on how the stream was cut into blocks
        self.rng, self.noise_rng = np.random.default_rng(seed).spawn(2)
        self.excitation = copy.deepcopy(system.excitation)
        self.n_done = 0
        n_modes = len(system.true_hz)
        self._x = np.zeros((n_modes, 2))      # last two modal forces (newest first)
        self._y = np.zeros((n_modes, 2))      # last two modal responses
        self.set_stiffness_factor(1.0)
        self.noise_std = np.zeros(system.n_sensors)
        if calibrate and system.noise_rel > 0:
            # sensor noise fixed in absolute terms: a share of the response at the
            # starting level (a louder excitation later is a better SNR, as on site)
            probe = Stream(system, seed + 7919, calibrate=False)
            f1 = float(np.min(system.true_hz))
            y = probe.step(int(max(30.0, 40.0 / f1) * system.sample_rate_hz))
            self.noise_std = system.noise_rel * y[:, len(system.measured):].std(axis=0)

    @property
    def time_s(self) -> float:
        return self.n_done / self.system.sample_rate_hz

    def set_stiffness_factor(self, factor: float) -> None:
        """Every stiffness x ``factor`` from the next sample (frequencies x sqrt)."""
        s = self.system
        self.factor = float(factor)
        self._filters = modal_damping_filters(np.asarray(s.true_hz) * np.sqrt(factor),
                                              s.zeta, s.sample_rate_hz, s.output)

    def true_hz(self) -> np.ndarray:
        """The natural frequencies now (after any stiffness change)."""
        return np.asarray(self.system.true_hz) * np.sqrt(self.factor)

    def step(self, n: int) -> np.ndarray:
        """The next ``n`` samples: (n, measured inputs + sensors)."""
        s = self.system
        t = (self.n_done + np.arange(n)) / s.sample_rate_hz
        forces = self.excitation(self.rng, t)
        p = forces @ s.force_shapes                 # modal forces (n, modes)
        q = np.empty_like(p)
        for r, (b, a) in enumerate(self._filters):
            zi = signal.lfiltic(b, a, self._y[r], self._x[r])
            q[:, r], _ = signal.lfilter(b, a, p[:, r], zi=zi)
            if n >= 2:
                self._x[r] = p[-1:-3:-1, r]
                self._y[r] = q[-1:-3:-1, r]
            elif n == 1:
                self._x[r] = [p[0, r], self._x[r, 0]]
                self._y[r] = [q[0, r], self._y[r, 0]]
        y = q @ s.shapes.T
        y += self.noise_std * self.noise_rng.normal(size=y.shape)
        self.n_done += n
        return np.column_stack([forces[:, list(s.measured)], y]) if s.measured else y


# --------------------------------------------------------------------- excitations
@dataclass
class RandomForces:
    """White forces (unit std) on ``n_forces`` points x a level envelope, plus
    sinusoids: (force index, frequency Hz, amplitude in units of the white std).
    ``level_decades`` > 0: the level rises from 1 to 10**level_decades and back over
    ``level_period_s`` (a raised cosine in log level); ``silent``: forces with no white
    part (a pure imbalance)."""
    n_forces: int
    sines: tuple = ()
    level_decades: float = 0.0
    level_period_s: float = 600.0
    silent: tuple = ()

    def level(self, t_s):
        if not self.level_decades:
            return np.ones_like(t_s)
        return 10.0 ** (0.5 * self.level_decades * (1 - np.cos(2 * np.pi * t_s
                                                                 / self.level_period_s)))

    def __call__(self, rng, t_s):
        f = rng.normal(size=(len(t_s), self.n_forces)) * self.level(t_s)[:, None]
        f[:, list(self.silent)] = 0.0
        for i, f_hz, amp in self.sines:
            f[:, i] += amp * np.sin(2 * np.pi * f_hz * t_s + 0.3 * i)
        return f


@dataclass
class MovingLoads:
    """Vehicles crossing a deck (nodes at ``node_x_m``): Poisson arrivals (mean gap
    ``mean_gap_s``), speeds 15-30 m/s, masses lognormal around ``mass_kg``; each one's
    weight is modulated by road roughness (AR(1) noise, coloured below
    ``roughness_hz``, 10 % std) and shared between the two nodes around it (linear
    interpolation); plus white ambient forces on every node (``ambient_n`` std)."""
    node_x_m: np.ndarray
    mean_gap_s: float = 6.0
    mass_kg: float = 2.0e4
    roughness_hz: float = 4.0
    ambient_n: float = 2.0e3
    fs: float = 200.0
    vehicles: list = field(default_factory=list)   # [t_enter_s, speed, mass, ar state]
    next_arrival_s: float = 0.0

    def __call__(self, rng, t_s):
        x_nodes = np.asarray(self.node_x_m)
        length = x_nodes[-1]
        f = self.ambient_n * rng.normal(size=(len(t_s), len(x_nodes)))
        t_end = t_s[-1]
        while self.next_arrival_s <= t_end:
            self.vehicles.append([self.next_arrival_s, rng.uniform(15.0, 30.0),
                                  self.mass_kg * rng.lognormal(0.0, 0.4), 0.0])
            self.next_arrival_s += rng.exponential(self.mean_gap_s)
        rho = np.exp(-2 * np.pi * self.roughness_hz / self.fs)
        dx = np.diff(x_nodes).mean()
        keep = []
        for v in self.vehicles:
            t0, speed, mass, state = v
            x = (t_s - t0) * speed
            on = (x >= 0) & (x < length)
            if not on.any():
                if x[0] < length:
                    keep.append(v)
                continue
            e = rng.normal(size=int(on.sum())) * np.sqrt(1 - rho * rho)
            ar, _ = signal.lfilter([1.0], [1.0, -rho], e, zi=[rho * state])
            v[3] = ar[-1]
            weight = mass * 9.81 * (1.0 + 0.1 * ar)
            i = np.minimum((x[on] / dx).astype(int), len(x_nodes) - 2)
            xi = x[on] / dx - i
            rows = np.nonzero(on)[0]
            np.add.at(f, (rows, i), -weight * (1 - xi))
            np.add.at(f, (rows, i + 1), -weight * xi)
            if x[-1] < length:
                keep.append(v)
        self.vehicles = keep
        return f


# --------------------------------------------------------------------- matrices
def chain_stiffness(springs_n_m) -> np.ndarray:
    """Stiffness matrix (N/m) of a fixed-free chain: spring i joins mass i to mass i-1
    (spring 0 to the ground)."""
    k = np.asarray(springs_n_m, dtype=float)
    n = len(k)
    K = np.diag(k + np.append(k[1:], 0.0))
    i = np.arange(n - 1)
    K[i, i + 1] = K[i + 1, i] = -k[1:]
    return K


def modes_of(M, K):
    """Natural frequencies (Hz, ascending) and mass-normalised shapes of (M, K)
    (scipy.linalg.eigh, the generalised symmetric problem)."""
    w2, phi = linalg.eigh(K, M)
    return np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi), phi


def condense(M, K):
    """Static (Guyan) condensation onto the dofs with mass: exact for the modes when the
    others are massless. Returns (M_m, K_m, kept dof indices)."""
    m = np.nonzero(np.diag(M) > 0)[0]
    s = np.nonzero(np.diag(M) <= 0)[0]
    Kc = K[np.ix_(m, m)]
    if len(s):
        Kc = Kc - K[np.ix_(m, s)] @ np.linalg.solve(K[np.ix_(s, s)], K[np.ix_(s, m)])
    return M[np.ix_(m, m)], 0.5 * (Kc + Kc.T), m


def rayleigh_zeta(f_hz, zeta, f_a_hz, f_b_hz):
    """Damping ratios of Rayleigh damping C = a0 M + a1 K set to ``zeta`` at f_a, f_b."""
    wa, wb = 2 * np.pi * f_a_hz, 2 * np.pi * f_b_hz
    a0, a1 = 2 * zeta * wa * wb / (wa + wb), 2 * zeta / (wa + wb)
    w = 2 * np.pi * np.asarray(f_hz)
    return a0 / (2 * w) + a1 * w / 2


def plate_modes(a_m, b_m, h_m, e_pa, nu, rho_kg_m3, points_xy, max_index=8):
    """Simply supported rectangular Kirchhoff plate (Navier): frequencies (Hz,
    ascending) of modes (m, n) up to ``max_index`` and their mass-normalised shapes at
    ``points_xy`` (points, modes); also the (m, n) pairs."""
    d = e_pa * h_m ** 3 / (12 * (1 - nu ** 2))
    mn = [(m, n) for m in range(1, max_index + 1) for n in range(1, max_index + 1)]
    w = np.array([np.pi ** 2 * ((m / a_m) ** 2 + (n / b_m) ** 2) for m, n in mn]) \
        * np.sqrt(d / (rho_kg_m3 * h_m))
    order = np.argsort(w)
    p = np.asarray(points_xy, dtype=float)
    norm = 2.0 / np.sqrt(rho_kg_m3 * h_m * a_m * b_m)
    shapes = np.array([[norm * np.sin(m * np.pi * x / a_m) * np.sin(n * np.pi * y / b_m)
                        for m, n in (mn[k] for k in order)] for x, y in p])
    return w[order] / (2 * np.pi), shapes, [mn[k] for k in order]


# --------------------------------------------------------------------- openseespy
def import_opensees():
    """openseespy.opensees, or OpenSeesUnavailable. Its wheel's bundled liblapack does
    not find the bundled libblas, so that one is loaded first, globally."""
    spec = importlib.util.find_spec('openseespylinux')
    if spec is None:
        raise OpenSeesUnavailable('openseespy is not installed (Python >= 3.11 only)')
    blas = os.path.join(os.path.dirname(spec.origin), 'lib', 'libblas.so.3')
    if os.path.exists(blas):
        ctypes.CDLL(blas, mode=ctypes.RTLD_GLOBAL)
    try:
        import openseespy.opensees as ops
    except ImportError as exc:
        raise OpenSeesUnavailable(f'openseespy cannot be imported: {exc}') from exc
    return ops


def _ops_mk(ops, nodes):
    """Assembled (M, K) of the current openseespy model (FullGeneral system,
    GimmeMCK integrator, printA), indexed by equation number, and the equation numbers
    of each of ``nodes``' dofs (-1: fixed)."""
    ops.wipeAnalysis()
    ops.system('FullGeneral')
    ops.numberer('Plain')
    ops.constraints('Plain')
    ops.algorithm('Linear')
    out = []
    for coeffs in ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)):
        ops.integrator('GimmeMCK', *coeffs)
        ops.analysis('Transient')
        ops.analyze(1, 0.0)      # fails on a singular M, but the matrix is formed
        n = ops.systemSize()
        out.append(np.array(ops.printA('-ret')).reshape(n, n))
    out.append({t: ops.nodeDOFs(t) for t in nodes})
    ops.wipeAnalysis()
    return out


def _quiet(fn):
    """Run ``fn`` with the C library's stdout/stderr (OpenSees' chatter) to /dev/null."""
    null = os.open(os.devnull, os.O_WRONLY)
    saved = [os.dup(1), os.dup(2)]
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        return fn()
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [null]:
            os.close(fd)


def opensees_frames(n_storeys, n_frames=1, storey_m=3.0, bay_m=6.0, floor_kg=2.0e4,
                    mass_factors=(1.0,), link_area_m2=0.0, column_i_m4=8.0e-5,
                    n_eigen=None):
    """2-D steel frames (elasticBeamColumn columns and beams, fixed bases), one bay each,
    floor masses (horizontal, half at each floor node), frame j's masses x
    mass_factors[j]; frames side by side joined at every floor by a truss of
    ``link_area_m2`` (0: none). Returns dict: M, K (condensed onto the horizontal
    floor dofs), floor_dofs (per frame, per floor: index into M), eigen_hz (openseespy's
    own eigen solution, for validation)."""
    ops = import_opensees()
    e = 2.0e11
    ops.wipe()
    ops.model('basic', '-ndm', 2, '-ndf', 3)
    tag = {}
    gap = bay_m
    for j in range(n_frames):
        x0 = j * (bay_m + gap)
        for s in range(n_storeys + 1):
            for c in range(2):
                t = 1000 * j + 10 * s + c + 1
                tag[(j, s, c)] = t
                ops.node(t, x0 + c * bay_m, s * storey_m)
                if s == 0:
                    ops.fix(t, 1, 1, 1)
                else:
                    ops.mass(t, 0.5 * floor_kg * mass_factors[j], 0.0, 0.0)
    ops.geomTransf('Linear', 1)
    ops.uniaxialMaterial('Elastic', 1, e)
    el = 1
    for j in range(n_frames):
        for s in range(1, n_storeys + 1):
            for c in range(2):
                ops.element('elasticBeamColumn', el, tag[(j, s - 1, c)], tag[(j, s, c)],
                            1.0e-2, e, column_i_m4, 1)
                el += 1
            ops.element('elasticBeamColumn', el, tag[(j, s, 0)], tag[(j, s, 1)],
                        1.0e-2, e, 4 * column_i_m4, 1)
            el += 1
            if link_area_m2 > 0 and j + 1 < n_frames:
                ops.element('Truss', el, tag[(j, s, 1)], tag[(j + 1, s, 0)], link_area_m2, 1)
                el += 1
    n_eigen = n_eigen or n_storeys * n_frames
    lam = _quiet(lambda: ops.eigen('-fullGenLapack', n_eigen))
    eigen_hz = np.sqrt(np.asarray(lam)) / (2 * np.pi)
    M, K, eqs = _quiet(lambda: _ops_mk(ops, list(tag.values())))
    Mm, Km, kept = condense(M, K)
    where = {eq: i for i, eq in enumerate(kept)}
    floor_dofs = [[where[eqs[tag[(j, s, 0)]][0]] for s in range(1, n_storeys + 1)]
                  for j in range(n_frames)]
    ops.wipe()
    return dict(M=Mm, K=Km, floor_dofs=floor_dofs, eigen_hz=eigen_hz)


def opensees_deck(span_m=30.0, n_spans=2, elements_per_span=12, e_pa=3.5e10, area_m2=4.0,
                  i_m4=0.8, mass_kg_m=1.2e4, n_eigen=8):
    """Continuous deck of ``n_spans`` equal spans (elasticBeamColumn, pinned at the
    first support, on rollers at the others), vertical lumped masses. Returns dict:
    M, K (condensed onto the vertical dofs with mass), node_x_m (every deck node),
    node_dof (index into M of each node's vertical dof, -1 at supports), eigen_hz."""
    ops = import_opensees()
    ops.wipe()
    ops.model('basic', '-ndm', 2, '-ndf', 3)
    n_el = n_spans * elements_per_span
    dx = span_m / elements_per_span
    for i in range(n_el + 1):
        ops.node(i + 1, i * dx, 0.0)
        if i % elements_per_span == 0:
            ops.fix(i + 1, 1 if i == 0 else 0, 1, 0)
        else:
            ops.mass(i + 1, 0.0, mass_kg_m * dx, 0.0)
    ops.geomTransf('Linear', 1)
    for i in range(n_el):
        ops.element('elasticBeamColumn', i + 1, i + 1, i + 2, area_m2, e_pa, i_m4, 1)
    lam = _quiet(lambda: ops.eigen('-fullGenLapack', n_eigen))
    eigen_hz = np.sqrt(np.asarray(lam)) / (2 * np.pi)
    M, K, eqs = _quiet(lambda: _ops_mk(ops, list(range(1, n_el + 2))))
    Mm, Km, kept = condense(M, K)
    where = {eq: i for i, eq in enumerate(kept)}
    node_dof = [where.get(eqs[i + 1][1], -1) for i in range(n_el + 1)]
    ops.wipe()
    return dict(M=Mm, K=Km, node_x_m=np.arange(n_el + 1) * dx, node_dof=np.array(node_dof),
                eigen_hz=eigen_hz)


# --------------------------------------------------------------------- systems
def _in_band(f_hz, fs, cap_hz=None):
    top = 0.4 * fs if cap_hz is None else min(cap_hz, 0.4 * fs)
    return np.nonzero(np.asarray(f_hz) <= top)[0]


def chain_system(name, n_masses, f1_hz, fs, zeta, noise_rel, output='disp', measured=False,
                 imbalance=None, level_decades=0.0, held_out=False, window_s=10.0,
                 healthy_s=600.0, cap_hz=None):
    """Fixed-free chain of unit masses and equal springs scaled so that its fundamental
    is ``f1_hz``: white forces on every mass (output-only) or, ``measured``, one recorded
    white force on the last mass; ``imbalance`` (mass, Hz, amplitude in units of that
    force's std): an unmeasured sinusoidal force as well."""
    M = np.eye(n_masses)
    K0 = chain_stiffness(np.ones(n_masses))
    K = K0 * (f1_hz / modes_of(M, K0)[0][0]) ** 2
    f_hz, phi = modes_of(M, K)
    keep = _in_band(f_hz, fs, cap_hz)
    at = [n_masses - 1] if measured else list(range(n_masses))
    exc, harm = RandomForces(len(at), level_decades=level_decades), ()
    if imbalance is not None:
        at.append(imbalance[0])
        exc = RandomForces(len(at), sines=((len(at) - 1, imbalance[1], imbalance[2]),),
                           silent=(len(at) - 1,))
        harm = (float(imbalance[1]),)
    return ModalSystem(name, fs, f_hz[keep], np.full(len(keep), zeta), phi[:, keep],
                       phi[at][:, keep], exc, noise_rel, output, (0,) if measured else (),
                       harm, window_s, held_out,
                       dict(kind='scipy chain', M=M, K=K, healthy_s=healthy_s,
                            excitation=('measured force at the last mass' if measured
                                        else 'white forces on every mass')
                            + (', unmeasured imbalance' if imbalance else '')
                            + (f', level x{10 ** level_decades:g} cycle'
                               if level_decades else '')))


def plate_system(name, fs, zeta, noise_rel, a_m, b_m, h_m, e_pa, nu, rho, cap_hz, sines=(),
                 held_out=False, window_s=10.0, healthy_s=600.0):
    """Simply supported plate (plate_modes), accelerations on a 3 x 3 grid, white
    forces at 4 points (output-only); ``sines`` as RandomForces takes them."""
    sensors = [(a_m * x, b_m * y) for x in (0.21, 0.47, 0.73) for y in (0.17, 0.44, 0.68)]
    forces = [(0.13 * a_m, 0.29 * b_m), (0.62 * a_m, 0.81 * b_m),
              (0.86 * a_m, 0.37 * b_m), (0.38 * a_m, 0.58 * b_m)]
    f_all, shp, mn = plate_modes(a_m, b_m, h_m, e_pa, nu, rho, sensors + forces)
    keep = _in_band(f_all, fs, cap_hz)
    exc = RandomForces(len(forces), sines=sines)
    return ModalSystem(name, fs, f_all[keep], np.full(len(keep), zeta), shp[:9][:, keep],
                       shp[9:][:, keep], exc, noise_rel, 'accel', (), tuple(s[1] for s in sines),
                       window_s, held_out,
                       dict(kind='plate (Navier modal superposition)', healthy_s=healthy_s,
                            mn=[mn[k] for k in keep],
                            plate=dict(a_m=a_m, b_m=b_m, h_m=h_m, e_pa=e_pa, nu=nu, rho=rho),
                            excitation='white forces at 4 points'))


def frame_system(name, n_storeys, fs, zeta, noise_rel, n_frames=1, mass_factors=(1.0,),
                 link_area_m2=0.0, held_out=False, window_s=30.0, healthy_s=3600.0,
                 cap_hz=None):
    """openseespy frames (opensees_frames) under white ground acceleration (effective
    forces -M r a_g), Rayleigh damping ``zeta`` at the first and the last mode kept,
    horizontal accelerations (relative) at every floor."""
    fr = opensees_frames(n_storeys, n_frames, mass_factors=mass_factors,
                         link_area_m2=link_area_m2)
    M, K = fr['M'], fr['K']
    f_hz, phi = modes_of(M, K)
    keep = _in_band(f_hz, fs, cap_hz)
    z = rayleigh_zeta(f_hz[keep], zeta, f_hz[keep][0], f_hz[keep][-1])
    sensors = [d for dofs in fr['floor_dofs'] for d in dofs]
    gamma = -(np.ones(len(M)) @ M @ phi[:, keep])[None, :]   # -rᵀMφ, r = 1 (all horizontal)
    return ModalSystem(name, fs, f_hz[keep], z, phi[sensors][:, keep], gamma,
                       RandomForces(1), noise_rel, 'accel', (), (), window_s, held_out,
                       dict(kind='openseespy frame (M, K extracted, scipy modal)', M=M, K=K,
                            eigen_hz=fr['eigen_hz'], healthy_s=healthy_s,
                            excitation='white ground acceleration'))


def coupled_frames_system(name, fs, f1_hz, zeta, noise_rel, n_storeys=4,
                          coupling=(0.010, 0.012, 0.014, 0.016), held_out=False,
                          window_s=60.0, healthy_s=1800.0):
    """Two identical shear frames of ``n_storeys`` unit floor masses and equal storey
    springs, joined storey by storey by links whose stiffness is ``coupling`` (a fraction
    of a storey spring, per storey): every mode of one frame becomes a pair, in phase
    and in opposition (shapes orthogonal, MAC 0), about coupling apart. White ground
    acceleration on both frames plus white forces on each floor (the opposed member
    needs them), horizontal accelerations at the 8 floors; scipy only."""
    n = int(n_storeys)
    K1 = chain_stiffness(np.ones(n))
    Kc = chain_stiffness(np.resize(np.asarray(coupling, float), n))
    K = np.block([[K1 + Kc, -Kc], [-Kc, K1 + Kc]])
    M = np.eye(2 * n)
    K = K * (f1_hz / modes_of(M, K)[0][0]) ** 2
    f_hz, phi = modes_of(M, K)
    keep = _in_band(f_hz, fs)
    gamma = -(np.ones(2 * n) @ M @ phi[:, keep])[None, :]     # ground acceleration
    shapes = phi[:, keep]
    return ModalSystem(name, fs, f_hz[keep], np.full(len(keep), zeta), shapes,
                       np.vstack([gamma, phi[:, keep]]), RandomForces(1 + 2 * n),
                       noise_rel, 'accel', (), (), window_s, held_out,
                       dict(kind='scipy coupled shear frames', M=M, K=K, healthy_s=healthy_s,
                            excitation='white ground acceleration + floor forces'))


def bridge_system(name, fs, zeta, noise_rel, cap_hz, held_out=True, window_s=20.0,
                  healthy_s=3600.0):
    """Two-span openseespy deck (opensees_deck) under moving vehicles with road
    roughness and light ambient forces; vertical accelerations at 8 deck nodes."""
    dk = opensees_deck()
    M, K = dk['M'], dk['K']
    f_hz, phi = modes_of(M, K)
    keep = _in_band(f_hz, fs, cap_hz)
    dof = dk['node_dof']
    # force shapes at every deck node (zero at the supports)
    fshape = np.zeros((len(dof), len(keep)))
    free = dof >= 0
    fshape[free] = phi[dof[free]][:, keep]
    sensor_nodes = [3, 5, 8, 10, 15, 17, 20, 22]
    return ModalSystem(name, fs, f_hz[keep], np.full(len(keep), zeta),
                       phi[dof[sensor_nodes]][:, keep], fshape,
                       MovingLoads(dk['node_x_m'], fs=fs), noise_rel, 'accel', (), (),
                       window_s, held_out,
                       dict(kind='openseespy two-span deck (M, K extracted, scipy modal)',
                            M=M, K=K, eigen_hz=dk['eigen_hz'], healthy_s=healthy_s,
                            excitation='moving vehicles + roughness + ambient'))


def build_systems(skip_opensees: bool = False):
    """The benchmark's systems (the table's rows) and the lines saying what was
    skipped. ``healthy_s`` in each meta: the full run's healthy stream (s); together
    over 10 h."""
    out, skipped = [], []
    out.append(chain_system('8-mass chain, 30 min', 8, 2.94, 200.0, 0.02, 0.05,
                            healthy_s=1800.0))
    out.append(chain_system('3-mass chain, measured force', 3, 14.0, 1000.0, 0.02, 0.05,
                            measured=True, healthy_s=650.0))
    out.append(chain_system('5-mass tower 0.5 Hz', 5, 0.5, 100.0, 0.01, 0.10,
                            output='accel', window_s=60.0, healthy_s=10800.0))
    out.append(chain_system('3-mass housing 500 Hz', 3, 500.0, 10000.0, 0.005, 0.01,
                            output='accel', healthy_s=650.0))
    out.append(chain_system('6-mass chain, level x10', 6, 4.0, 500.0, 0.03, 0.30,
                            output='vel', level_decades=1.0, healthy_s=1300.0,
                            window_s=20.0))
    # measured force, 5 % damping, an unmeasured rotating imbalance between modes 1, 2
    f_c4 = modes_of(np.eye(4), chain_stiffness(np.ones(4)))[0]
    between = 10.0 * (f_c4[0] + f_c4[1]) / f_c4[0]
    out.append(chain_system('4-mass chain 5 %, input + harmonic', 4, 20.0, 1000.0, 0.05, 0.05,
                            measured=True, imbalance=(1, between, 3.0),
                            healthy_s=650.0))
    # four mode pairs 1.2-1.3 % apart, inside one half-power bandwidth (3 %), shapes MAC 0
    out.append(coupled_frames_system('two coupled 4-storey frames', 100.0, 4.0, 0.015, 0.05,
                                     window_s=60.0, healthy_s=1800.0))
    alu = dict(a_m=1.0, b_m=0.8, h_m=0.01, e_pa=7.0e10, nu=0.33, rho=2700.0)
    out.append(plate_system('aluminium plate, 9 sensors', 2000.0, 0.01, 0.10, cap_hz=400.0,
                            healthy_s=650.0, **alu))
    steel = dict(a_m=0.9, b_m=0.7, h_m=0.006, e_pa=2.1e11, nu=0.3, rho=7850.0)
    fp, _, _ = plate_modes(steel['a_m'], steel['b_m'], steel['h_m'], steel['e_pa'],
                           steel['nu'], steel['rho'], [(0.1, 0.1)])
    sines = ((0, 0.5 * (fp[0] + fp[1]), 4.0), (1, 0.985 * fp[2], 4.0))
    out.append(plate_system('steel plate + 2 motor lines', 1000.0, 0.015, 0.05, cap_hz=250.0,
                            sines=sines, held_out=True, healthy_s=650.0, **steel))
    if skip_opensees:
        skipped.append('openseespy systems skipped (--no-opensees)')
        return out, skipped
    try:
        out.append(frame_system('4-storey frame (OpenSees)', 4, 100.0, 0.02, 0.05,
                                window_s=30.0, healthy_s=8400.0))
        out.append(frame_system('two coupled frames (OpenSees)', 3, 100.0, 0.015, 0.05,
                                n_frames=2, mass_factors=(1.0, 1.01), link_area_m2=2.0e-7,
                                held_out=True, window_s=120.0, healthy_s=10800.0))
        out.append(bridge_system('two-span deck, traffic (OpenSees)', 200.0, 0.015, 0.05,
                                 cap_hz=25.0, healthy_s=3600.0))
    except OpenSeesUnavailable as exc:
        skipped.append(f'openseespy systems skipped: {exc}')
    return out, skipped
