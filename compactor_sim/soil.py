"""Cellular soil model (seed paper 2, Mirosław et al. 2019, §2-3, Figs. 2-4; ARCHITECTURE §7).

The ground is a 2-D grid of cells, rows = depth (row 0 at the surface, z
positive downwards), columns = along travel. Each cell is a lumped mass
``m = ρ0·dx·dz·W`` (W = drum width, plane-strain slice) with two degrees of
freedom (horizontal x, vertical z). Neighbouring cells are joined by
spring-damper links (the paper's Fig. 3b/4: a cell receives the neighbours'
deformation speeds VIx, VIy and resistance forces FIx, FIy and passes its own
on). Every link carries a normal force (along the link) and a shear force
(across it):

    horizontal link (cell j -> j+1):  normal k = E_x·dz·W/dx,  shear k = G·dz·W/dx
    vertical link   (row i -> i+1):   normal k = E_z·dx·W/dz,  shear k = G·dx·W/dz

with half-cell springs in series between cells of different stiffness. Forces
are integrated incrementally, ``T += k·Δv·dt``, plus a damper ``c = β·k``.

Phases of a cell (paper Fig. 2 and §3, our reading in ARCHITECTURE §7):

1. **Elastic**: links store force and give it back; below the elastic limit
   and below the critical pressure, unloading restores shape and density.
2. **Plastic flow at constant volume**: the shear force of a link is capped
   by a Mohr-Coulomb elastic limit ``τ_y = c(ρ) + σ_n·tan φ`` (Pa) times the
   link's interface area; past it the link slides and a load cycle draws a
   hysteresis loop. Where the cell's deviator exceeds ``2·τ_y`` the cell
   itself flows ("the ground flows in cell changing its basic dimension",
   §3): its rest shape gets shorter and wider at constant area, so the dent
   stays after unloading while the density does not change
   (``SoilGrid.compaction_update``).
3. **Compaction**: when the cell's compaction pressure ``p`` (Pa: overburden
   plus the larger compressive normal stress of the cell, "the cell shrinks in
   the direction of the bigger force", §3) exceeds the critical pressure
   ``p_c(ρ)``, the density relaxes with first-order inertia (paper Fig. 2b,
   "time constant") towards the equilibrium density of that pressure,
   ``dρ/dt = (ρ_eq(p) − ρ)/τ(ρ)``. ``p_c`` rises with ρ (the paper's
   F_kp1 < F_kp2 < ..., Fig. 2a), so a short pulse compacts less than a long
   one and repeated passes saturate below ρ_max.
4. **Crushing** (paper §3: "if it overcomes the limit value the ground can be
   broken"): the grain structure breaks and the cell loosens, a few percent
   below the densest it reached at most, at a bounded rate and giving back no more
   than part of the elastic energy it holds (``crush_drop_kg_m3``), by peak stress
   or by input energy. Peak stress:
   above the crushing limit ``p_cr(ρ)`` once the overload has accumulated
   (``crush_onset_s``). Input energy (Lade, Yamamuro & Bopp 1996: particle
   breakage follows the total input energy per unit volume): each cell sums
   the loading work of its compaction pressure, ``W = Σ p·dp/M`` over the
   rises of p (unloading gives it back), remembered for ``crush_memory_s``
   (about one passage of the drum, so passes do not add up), in units of the
   strain energy at the crushing limit, ``e = W/(p_cr²/(2M))``; the
   skeleton breaks where ``e ≥ n_cr(ρ) = crush_energy_ratio·f^(1−s)``
   (``f = crush_energy_loose_factor``: a loose skeleton spends the energy on
   rearranging, i.e. compaction; a dense one, which cannot, breaks). That makes
   slow heavy passes at high frequency (many load cycles per cell at moderate
   pressure) over-compact as heavy passes at 30 Hz (high peak stress) do.

Mass is conserved: a cell that densifies gets shorter, ``h = m/(ρ·dx·W)``;
the vertical links around it relax by that shortening, so the cells above
move down and the surface settles. Every parameter may differ per cell
(layers, soft zones) and stiffness per axis (``anisotropy_x``). The last
column may be a wall's foundation, which does not compact and moves with the
ground (the wall PPV is read there); the last row is a rigid base with a
viscous absorbing layer above it, and the first and last columns absorb too
(the ground goes on beyond the lane and under and past the wall).

Time stepping is explicit (symplectic Euler) at the stability limit of the
stiffest state (``SoilGrid.stable_dt``, about 0.35 ms for the defaults);
densities, link stiffness and limits update every ``substeps`` steps from the
stresses averaged over them. ``compactor_sim.reference`` is the same model
as a per-cell loop.
"""
import math
from dataclasses import dataclass, fields, replace

import numpy as np

from cm_base.arrays import FloatArray

ArrayOrFloat = FloatArray | float   # per-cell arrays or one cell's scalars (reference.py)

G_M_S2 = 9.81
# Contact of drum or plate with the ground, properties of the ground (not of the grid):
# a skin of this depth at the densest top modulus (k_s = E_dense/skin, Pa/m), through
# which the contact pressure spreads over CONTACT_SPREAD_M before it reaches the cells
# (the top layer carries the load out to a width comparable to the drum's rut; with it
# kB on 0.1 and 0.2 m cells agrees within 10 %, test_compactor_drum).
CONTACT_SKIN_M = 0.05
# Geometric spreading exponent that the 2-D slice adds (SoilGrid.set_source), which a
# plane-strain slice (a line source) lacks: 0.75, the decay exponent of BS 5228-2's roller
# formula, (x + L)^-0.75; with it the wall PPV of a standing drum lies within 0.56-2.1x of
# that formula's 50 % curve over 2-20 m and 0.4-2 mm (bench_compactor; 1.0 fell to 0.37x
# at 20 m; 0.5, the Rayleigh waves' r^-1/2, fit as well but left the smart controller's
# ground identification in the wall scene on the wrong class); 0 keeps the uniform α.
SPREADING_EXPONENT = 0.75
SPREADING_EXPONENT_POWER_LAW = SPREADING_EXPONENT
CONTACT_SPREAD_M = 0.3
# Time between compaction updates (s), a property of the model, not of the grid: an update
# answers the stresses of the last interval one interval late, and where in the load cycle
# that settling falls moves the secant kB reads, so tying it to dt (finer cells, smaller dt)
# made kB and CMV depend on the cell size. Every grid updates at this interval (dt made to
# divide it); 10 steps on the default 0.2 × 0.1 m grid, where the laws were calibrated.
COMPACTION_INTERVAL_S = 2.87e-3
# Precision of the ground state of the fast step (SoilGrid ``precision``): velocities, link
# forces, the quads' stress, the step's link constants and buffers; density, the
# compaction law, energies and the drum are double precision either way.
PRECISIONS = {'float32': np.float32, 'float64': np.float64}
DEFAULT_PRECISION = 'float32'
# The ground below the grid (SoilGrid ``half_space``): a viscous-spring boundary, the
# plane-strain form of Liu, Du, Du, Wang & Wu (2006, after Deeks & Randolph 1994) under the
# base of the grid: per unit area a spring α·G/R (α_N = 1 normal, α_T = 0.5 tangential in
# 2-D, R the distance from the source at the surface) in parallel with Lysmer &
# Kuhlemeyer's dashpots ρ·c_p (normal) and ρ·c_s (tangential), so the waves leave the
# domain instead of ringing between the surface and a rigid base.
HALF_SPACE_ALPHA_N = 1.0
HALF_SPACE_ALPHA_T = 0.5


@dataclass(frozen=True)
class SoilMaterial:
    """Density-dependent properties of one soil (SI units; laws in the methods).

    Defaults: a well-graded sandy gravel fill, Proctor maximum 2000 kg/m³,
    loose-tipped 1550 kg/m³ (77.5 % degree of compaction), Young's modulus
    12 MPa loose to 80 MPa at ρ_max (typical roller-integrated values,
    giving drum stiffness kB in the 30-150 MN/m range of Ammann ACE).

    Calibration of the energy breakage (``crush_energy_*``, measured as the
    largest e/f^(1−s) of a lift cell in a passage, dense fill 1800-1900
    kg/m³, 6 passes, f = 10): 50 Hz / 2 mm / 0.5 m/s reaches 10.3-11.7 in
    its first pass and 15.3-18.6 from its second; the safe settings stay below:
    30 Hz / 1.2 mm at 0.4 m/s (the soft ground's recipe) ≤ 11.2, at 1 m/s
    ≤ 6.6, 50 Hz / 1.8 mm / 1 m/s ≤ 10.6, 45 Hz / 1.5 mm / 0.6 m/s ≤ 10.7,
    40 Hz / 0.8 mm / 0.6 m/s ≤ 3.7, 30 Hz / 2 mm / 0.5 m/s ≤ 10.9 (it breaks
    by peak stress); threshold 13. In the wall scene of ``cm_sim compactor``
    no run reaches half of it (e/n_cr ≤ 0.47).
    """
    name: str = 'fill'
    rho_loose_kg_m3: float = 1550.0      # density at which p_c = p_c0
    rho_max_kg_m3: float = 2000.0        # Proctor maximum: compaction never reaches it
    e_loose_pa: float = 12e6             # Young's modulus at rho_loose (vertical axis)
    e_dense_pa: float = 70e6             # Young's modulus at rho_max
    poisson: float = 0.3                 # ν: Lamé λ and G of the plane-strain cell
    anisotropy_x: float = 1.0            # M_x / M_z, constrained moduli (paper §3: per axis)
    beta_loose_s: float = 1.2e-4         # stiffness-proportional damping c = β·k, loose
    beta_dense_s: float = 3e-5           # ... dense (denser soil damps less)
    cohesion_loose_pa: float = 10e3      # elastic (shear) limit: τ_y = c + σ_n tan φ
    cohesion_dense_pa: float = 40e3
    friction_deg: float = 35.0
    p_c0_pa: float = 15e3                # critical compaction pressure at rho_loose
    p_ref_pa: float = 55e3               # pressure scale of the compression curve
    tau_loose_s: float = 0.06            # compaction time constant at rho_loose
    tau_dense_s: float = 0.4             # ... at rho_max
    # crushing limit at rho_max (peak-stress breakage): heavy slow passes at 30 Hz / 2 mm /
    # 0.5 m/s load dense fill to 520-560 kPa, the nominal 30 Hz / 1.2 mm / 1 m/s to at most
    # ~370 kPa and its slow variant (0.4 m/s) ~385-410 kPa, which never reach it
    p_crush_pa: float = 480e3
    crush_loose_ratio: float = 0.8       # crushing limit at rho_loose / at rho_max
    # time constant of structure breakdown; its rate is bounded by 1/tau_crush_s
    tau_crush_s: float = 0.05
    # overload a grain skeleton takes before it starts to break (s of p/p_cr − 1 = 1,
    # accumulated over the load cycles: breakage grows with repeated loading)
    crush_onset_s: float = 0.003     # heavy slow passes break dense fill in pass 4-5
    rho_broken_kg_m3: float = 1650.0     # density a crushed structure never falls below
    # loosening of a crushed cell: at most this fraction of the densest it reached (field
    # over-compaction loosens the top few centimetres by 1-2 %)
    crush_loosening: float = 0.02
    # share of a crushing cell's stored elastic energy that the loosening of one update may
    # give back as work against its vertical stress (the rest covers the softer links)
    crush_release_ratio: float = 0.5
    # energy breakage (Lade, Yamamuro & Bopp 1996: particle breakage follows the input
    # energy per unit volume): the loading work of one passage, in units of the strain
    # energy p_cr²/(2M) at the crushing limit, that breaks the skeleton at rho_max
    crush_energy_ratio: float = 13.0
    crush_energy_loose_factor: float = 10.0   # that energy at rho_loose / at rho_max
    crush_memory_s: float = 2.0          # time over which input energy adds up (a passage)
    tau_flow_s: float = 0.05             # viscoplastic time of plastic flow

    def __post_init__(self):
        if not 0 < self.rho_loose_kg_m3 < self.rho_max_kg_m3:
            raise ValueError('need 0 < rho_loose < rho_max')
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != 'name' and not (np.isfinite(v) and v > 0):
                raise ValueError(f'{f.name} must be a positive number, got {v!r}')
        if self.poisson >= 0.5:
            raise ValueError('poisson must be < 0.5')
        if self.crush_loosening >= 1.0 or self.crush_release_ratio > 1.0:
            raise ValueError('need crush_loosening < 1 and crush_release_ratio <= 1')
        ratio = self.poisson / (1.0 - self.poisson)
        if self.anisotropy_x <= ratio:
            raise ValueError(f'anisotropy_x={self.anisotropy_x!r} must exceed ν/(1−ν) = '
                             f'{ratio:.3f}: the horizontal link stiffness (a·M − λ) stays positive')

    def with_(self, **kw):
        return replace(self, **kw)

    # -- constitutive laws (vectorised: ρ, p may be arrays) -----------------
    def _s(self, rho):
        """Normalised density s = (ρ − ρ_loose)/(ρ_max − ρ_loose), clipped to [-1, 1]."""
        return np.clip((rho - self.rho_loose_kg_m3) / (self.rho_max_kg_m3 - self.rho_loose_kg_m3),
                       -1.0, 1.0)

    @staticmethod
    def _loglin(lo, hi, s):
        return lo * (hi / lo) ** s

    def youngs_modulus_pa(self, rho):
        """E(ρ) = E_loose·(E_dense/E_loose)^s (Pa), log-linear in normalised density s."""
        return self._loglin(self.e_loose_pa, self.e_dense_pa, self._s(rho))

    def lame_pa(self, rho):
        """(λ, G) (Pa): Lamé constants of the plane-strain cell from E(ρ) and ν,
        λ = E·ν/((1+ν)(1−2ν)), G = E/(2(1+ν))."""
        E, nu = self.youngs_modulus_pa(rho), self.poisson
        return E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))

    def damping_beta_s(self, rho):
        """β(ρ) (s): link damper c = β·k."""
        return self._loglin(self.beta_loose_s, self.beta_dense_s, self._s(rho))

    def cohesion_pa(self, rho):
        """c(ρ) (Pa): cohesion of the elastic (shear) limit."""
        return self._loglin(self.cohesion_loose_pa, self.cohesion_dense_pa, self._s(rho))

    def critical_pressure_pa(self, rho):
        """p_c(ρ) = p_c0 + p_ref·ln((ρ_max − ρ_loose)/(ρ_max − ρ)) (Pa).

        The pressure a cell must exceed to densify beyond ρ (paper Fig. 2a,
        F_kp rising with density); infinite at ρ_max.
        """
        gap = np.maximum(self.rho_max_kg_m3 - np.asarray(rho, dtype=float), 1e-9)
        return self.p_c0_pa + self.p_ref_pa * np.log(
            (self.rho_max_kg_m3 - self.rho_loose_kg_m3) / gap)

    def equilibrium_density_kg_m3(self, p_pa):
        """ρ_eq(p) = ρ_max − (ρ_max − ρ_loose)·exp(−(p − p_c0)/p_ref) (kg/m³).

        The inverse of p_c: the density a cell reaches under a sustained
        pressure p (paper Fig. 2b, the level each step of curve tends to).
        """
        return self.rho_max_kg_m3 - (self.rho_max_kg_m3 - self.rho_loose_kg_m3) * np.exp(
            -(np.asarray(p_pa, dtype=float) - self.p_c0_pa) / self.p_ref_pa)

    def time_constant_s(self, rho):
        """τ(ρ) = τ_loose·(τ_dense/τ_loose)^s (s): inertia of compaction (paper Fig. 2b)."""
        return self._loglin(self.tau_loose_s, self.tau_dense_s, self._s(rho))

    def crushing_limit_pa(self, rho):
        """p_cr(ρ) = p_crush·r^(1−s) (Pa), r = crush_loose_ratio: a denser grain skeleton
        carries more before it breaks (paper §3: "the ground can be broken")."""
        return self.p_crush_pa * self.crush_loose_ratio ** (1.0 - self._s(rho))

    def crushing_energy(self, rho):
        """n_cr(ρ) = crush_energy_ratio·f^(1−s) (−), f = crush_energy_loose_factor: the input
        energy of one passage (in units of p_cr²/(2M)) that breaks the skeleton; a loose
        one spends it on rearranging (compaction), a dense one, which cannot, breaks."""
        return self.crush_energy_ratio * self.crush_energy_loose_factor ** (1.0 - self._s(rho))


def crush_drop_kg_m3(rho: ArrayOrFloat, peak: ArrayOrFloat, rho_broken: ArrayOrFloat,
                     loosening: ArrayOrFloat, release_ratio: ArrayOrFloat,
                     excess: ArrayOrFloat, tau_crush_s: ArrayOrFloat, dt_s: float,
                     sigma_z_pa: ArrayOrFloat, youngs_pa: ArrayOrFloat,
                     poisson: ArrayOrFloat) -> ArrayOrFloat:
    """Density a crushing cell loses in one update (kg/m³; numpy arrays or scalars, and
    compiled as it is in the kernel).

    Bounded three ways (paper §3, "the ground can be broken"; ARCHITECTURE §7):

    - size: towards ρ_floor = max(ρ_broken, ρ_peak·(1 − loosening)), ρ_peak the densest
      the cell reached, never below it;
    - rate: first-order, at the rate min(excess, 1)/τ_cr (1/s), excess the overload
      p/p_cr − 1 (peak stress) or the load p/p_cr (input energy);
    - energy: the cell grows taller by Δε = ρ/ρ_new − 1 against its vertical stress σ_z
      (compression +), which puts W = V·(σ_z·Δε + ½·M·Δε²) into the links around it;
      W may not exceed ``release_ratio`` of the elastic energy V·σ_z²/(2M) the cell holds,
      so Δε ≤ σ_z·(√(1 + release_ratio) − 1)/M, with M = E(1−ν)/((1+ν)(1−2ν)) the
      constrained modulus. An unloaded or stretched cell does not loosen.
    """
    floor = np.maximum(rho_broken, peak * (1.0 - loosening))
    by_rate = np.maximum(rho - floor, 0.0) * (1.0 - np.exp(-dt_s * np.minimum(excess, 1.0)
                                                           / tau_crush_s))
    modulus = youngs_pa * (1.0 - poisson) / ((1.0 + poisson) * (1.0 - 2.0 * poisson))
    strain = np.maximum(sigma_z_pa, 0.0) * (np.sqrt(1.0 + release_ratio) - 1.0) / modulus
    return np.minimum(by_rate, rho * strain / (1.0 + strain))


# Field names of SoilMaterial that become per-cell arrays.
_LAW_FIELDS = [f.name for f in fields(SoilMaterial) if f.name != 'name']


class CellParameters:
    """Per-cell copies of the material constants, so the laws run over the grid at once."""

    def __init__(self, materials, index):
        self.materials = list(materials)
        self.index = np.asarray(index, dtype=int)
        table = {n: np.array([getattr(m, n) for m in self.materials]) for n in _LAW_FIELDS}
        for n, col in table.items():
            setattr(self, n, col[self.index])

    # The laws of SoilMaterial evaluated with per-cell constants (same equations).
    def youngs_modulus_pa(self, rho):
        return SoilMaterial._loglin(self.e_loose_pa, self.e_dense_pa, self._s(rho))

    lame_pa = SoilMaterial.lame_pa

    def damping_beta_s(self, rho):
        return SoilMaterial._loglin(self.beta_loose_s, self.beta_dense_s, self._s(rho))

    def cohesion_pa(self, rho):
        return SoilMaterial._loglin(self.cohesion_loose_pa, self.cohesion_dense_pa, self._s(rho))

    _s = SoilMaterial._s
    _loglin = staticmethod(SoilMaterial._loglin)
    crushing_limit_pa = SoilMaterial.crushing_limit_pa
    crushing_energy = SoilMaterial.crushing_energy
    critical_pressure_pa = SoilMaterial.critical_pressure_pa
    equilibrium_density_kg_m3 = SoilMaterial.equilibrium_density_kg_m3
    time_constant_s = SoilMaterial.time_constant_s


def settled_density_kg_m3(materials, material_index, rho_kg_m3, dz_m, rounds=3):
    """Densities (kg/m³) of a ground that has settled under its own weight before rolling.

    Row by row from the surface: a cell whose overburden (the settled cells above and
    half of itself, Pa) exceeds its critical pressure p_c(ρ) takes the density that
    pressure holds, ρ_eq(p) (SoilMaterial.equilibrium_density_kg_m3); the others keep
    theirs. Without it the deep part of a thick loose lift compacted under its own
    weight during the first pass, and that gain, counted as the roller's, grew again
    towards the bottom of the lift.

    Parameters
    ----------
    materials : list of SoilMaterial
    material_index : int array (nz, nx), which material each cell is
    rho_kg_m3 : float array (nz, nx), density as placed (kg/m³)
    dz_m : cell height (m)
    rounds : fixed-point rounds per row (a cell's own half weight depends on its density)
    """
    p = CellParameters(materials, material_index)
    rho = np.array(rho_kg_m3, dtype=float)
    above = np.zeros(rho.shape[1])
    for i in range(rho.shape[0]):
        placed = rho[i].copy()
        for _ in range(rounds):
            press = above + 0.5 * rho[i] * G_M_S2 * dz_m
            # ρ_eq(p) of SoilMaterial with the constants of this row's cells (the exponent
            # capped: far below p_c0, e.g. a frozen material's, ρ_eq is far below ρ anyway)
            eq = p.rho_max_kg_m3[i] - (p.rho_max_kg_m3[i] - p.rho_loose_kg_m3[i]) * np.exp(
                np.minimum(-(press - p.p_c0_pa[i]) / p.p_ref_pa[i], 50.0))
            rho[i] = np.maximum(placed, eq)
        above += rho[i] * G_M_S2 * dz_m
    return rho


def _series(a, b):
    """Two half-cell springs in series (a, b are the full-cell stiffnesses)."""
    return 2.0 * a * b / np.maximum(a + b, 1e-30)


class SoilGrid:
    """State and vectorised time stepping of the cellular ground.

    Parameters
    ----------
    materials : list of SoilMaterial
    material_index : int array (nz, nx), which material each cell is
    rho0 : float array (nz, nx), initial density (kg/m³)
    dx_m, dz_m : cell size along travel and in depth (m)
    width_m : out-of-plane width of the slice (m), the drum width
    wall : if True the last column is a wall's foundation: it does not compact, moves
        with the ground (absorbing beyond it) and is where the wall PPV is read
    alpha_per_s : mass-proportional damping (1/s) of every cell; 60/s (ζ ≈ 16 % at 30 Hz)
        near the source
    spreading_exponent : n of the geometric spreading into the third dimension that a
        2-D slice lacks, once a source is set (``set_source``): beyond r1 = 2·n·c_s/α
        from it, α falls as 2·n·c_s/r (c_s shear wave speed), which makes the
        amplitude decay as r^-n rather than exponentially (A ∝ exp(−∫α/(2c) dr))
    absorbing : viscous absorbing boundaries at the bottom and at both ends
    half_space : with ``absorbing``, the ground below the grid is a half-space of the
        bottom row's material (a viscous-spring boundary, HALF_SPACE_ALPHA_N): the
        last row's links reach it through their upper half cell, the quads above the
        base row are dropped (the boundary spring stands for that half cell); False: a
        rigid base with a dashpot row above it
    substeps : fast steps per compaction update (the pressure is averaged over them);
        None: as many as fill ``compaction_interval_s``, dt shortened to divide it
    compaction_interval_s : time between compaction updates (s) when ``substeps`` is None
    precision : 'float32' or 'float64' (PRECISIONS, default DEFAULT_PRECISION), the
        floating-point type of the ground state the fast step reads and writes
        (``ground_dtype``): V, the link forces T and the quads' stress P, the step's link
        constants (k·dt, c, ±S, λ·dt, λβ), damping, forces and the sums over the substeps.
        Single precision holds twice the lanes per vector and halves the memory traffic of
        the step; the slow state (ρ, the compaction law, K, λ, p_geo, the surface, the
        energies) stays double. The two differ in the last digits of every step, and a
        chaotic drum makes the runs part (equal in statistics, test_compactor_precision).

    State: ``V`` velocities (m/s) flat ``[x-block | z-block]``, each block
    row-major (nz, nx); ``rho`` (nz, nx) density; ``Th``/``Tv`` elastic link
    forces (N, tension positive).
    """

    audit: FloatArray   # energy accumulators (J), only once an EnergyAudit attaches them

    def __init__(self, materials, material_index, rho0, dx_m=0.2, dz_m=0.1, width_m=2.0,
                 wall=True, alpha_per_s=60.0, absorbing=True, substeps=None, dt_s=None,
                 contact_modulus_pa_m=None, spreading_exponent=SPREADING_EXPONENT,
                 precision=None, compaction_interval_s=COMPACTION_INTERVAL_S,
                 half_space=False):
        precision = DEFAULT_PRECISION if precision is None else precision
        if precision not in PRECISIONS:
            raise ValueError(f'precision must be one of {sorted(PRECISIONS)}, not {precision!r}')
        self.precision = precision
        self.ground_dtype = gd = np.dtype(PRECISIONS[precision])
        rho0 = np.array(rho0, dtype=float)
        self.nz, self.nx = rho0.shape
        if self.nz < 3 or self.nx < 4:
            raise ValueError('grid must be at least 3 rows x 4 columns')
        if not (dx_m > 0 and dz_m > 0 and width_m > 0):
            raise ValueError('cell size and width must be positive')
        self.dx_m, self.dz_m, self.width_m = float(dx_m), float(dz_m), float(width_m)
        self.params = CellParameters(materials, material_index)
        self.wall = bool(wall)
        if not compaction_interval_s > 0:
            raise ValueError('compaction_interval_s must be positive')
        self.substeps = 10 if substeps is None else int(substeps)    # until dt is known
        self.half_space = bool(half_space and absorbing)
        self.restiffen_kg_m3 = 4.0   # re-derive link stiffness when a density moved this much
        nz, nx = self.nz, self.nx
        self.N = N = nz * nx
        self.n = n = 2 * N
        self.rho = rho0.copy()
        self.rho_initial = rho0.copy()
        self.mass_kg = rho0 * self.dx_m * self.dz_m * self.width_m
        self.height0_m = np.full((nz, nx), self.dz_m)
        # Cells that compact: not the rigid base row, not the wall column.
        self.active = np.ones((nz, nx), bool)
        self.active[-1, :] = False
        if self.wall:
            self.active[:, -1] = False
        self.V = np.zeros(n, gd)
        # All links in one buffer, so each step is a few long operations: slot 1+l holds
        # horizontal link l (cell l -> l+1), slot n+1+nx+l vertical link l (l -> l+nx);
        # the other slots stay zero and pad the force assembly
        # net = Fhp[1:] − Fhp[:-1] + Fvp[nx:] − Fvp[:-nx].
        L = 2 * n + nx + 1
        hs, vs = slice(1, n), slice(n + 1 + nx, 2 * n + 1)
        self._F, self._T, self._D = np.zeros(L, gd), np.zeros(L, gd), np.zeros(L, gd)
        self._Kdt, self._C, self._S, self._negS = (np.zeros(L, gd) for _ in range(4))
        self._tmpL = np.empty(L, gd)
        self._Fhp, self._Fvp = self._F[:n + 1], self._F[n + 1:]
        self.Th, self.Tv = self._T[hs], self._T[vs]          # elastic link forces (views)
        self._bh, self._bv = self._D[hs], self._D[vs]        # relative velocities (views)
        self._Kh_dt, self._Kv_dt = self._Kdt[hs], self._Kdt[vs]
        self._shear = slice(1 + N, n + 1 + N)   # horizontal shear, pads, vertical shear
        self._net = np.empty(n, gd)
        self._tmp = np.empty(n, gd)
        self.ext_force = np.zeros(n, gd)   # persistent external load (N), e.g. test pressure
        self._top_tmp = np.empty(nx)
        # fixed views into the state (slicing costs as much as a small operation)
        V, Th, Tv, Fhp, Fvp = self.V, self.Th, self.Tv, self._Fhp, self._Fvp
        self._views = {'V+h': V[1:], 'V-h': V[:-1], 'V+v': V[nx:], 'V-v': V[:-nx],
                       'T_s': self._T[self._shear], 'S_s': self._S[self._shear],
                       'negS_s': self._negS[self._shear],
                       'Fhp+': Fhp[1:], 'Fhp-': Fhp[:-1], 'Fvp+': Fvp[nx:], 'Fvp-': Fvp[:-nx],
                       'V_top': V[N:N + nx], 'Th_n': Th[:N - 1], 'Tv_n': Tv[N:n - nx]}
        self.use_ext = False
        # Valid links: horizontal not across a row end; vertical not across the block.
        j = np.arange(n - 1) % nx
        self._h_valid = (j != nx - 1).astype(float)
        row = (np.arange(n - nx) // nx) % nz
        self._v_valid = (row != nz - 1).astype(float)
        # Surface: vertical displacement of the top-row cell centres and the
        # offset of the surface above them (half the top cell's shortening).
        self.uz_top = np.zeros(nx)
        self.surface_offset = np.zeros(nx)
        self.top_load_acc = np.zeros(nx)   # contact force summed over the substeps
        self._acc_h = np.zeros(N - 1, gd)  # normal forces summed over the substeps
        self._acc_v = np.zeros(N - nx, gd)
        self._nacc = 0
        self.time_s = 0.0
        # the wall's foundation is the last column: it does not compact, moves with the
        # ground and is where the wall PPV is read; the drum stays left of the one before it
        self.wall_ppv_col = nx - 1
        self.last_free_col = nx - 2 if self.wall else nx - 1
        self._wall_mean = None
        self.crushed_kg_m3 = 0.0           # density lost to crushing so far (sum over cells)
        self.contact_modulus = contact_modulus_pa_m
        self.p_geo_pa = self._geostatic()
        self.last_pressure_pa = self.p_geo_pa.copy()
        self._p_crit = self.params.critical_pressure_pa(self.rho)
        self._p_crush = self.params.crushing_limit_pa(self.rho)
        # crushing state per cell: [0] the accumulated overload (/ crush_onset_s), [1] the
        # input energy of the last crush_memory_s (in units of p_cr²/(2M), see compaction_update)
        self.crush_damage = np.zeros((3, nz, nx))
        self.crush_damage[2] = self.rho     # [2] the densest each cell reached (when it crushes)
        self.plastic_strain = np.zeros((nz, nx))   # accumulated flow strain (+ = shorter, wider)
        self._relaxing = False
        self._flowing = False
        # quads (nz−1)·(nx−1): mean stress P (Pa, tension +) of the plane-strain coupling,
        # its sum over the substeps, the relaxation after compaction, λ·dt, work buffers
        Q = (nz - 1) * (nx - 1)
        self.P = np.zeros(Q, gd)
        self._acc_q = np.zeros(Q, gd)
        self._relax_q_step = np.zeros(Q, gd)
        self._lam_dt = np.zeros(Q, gd)
        self._q_rate = np.empty((nz - 1, nx - 1), gd)
        self._q_tmp = np.empty((nz - 1, nx - 1), gd)
        # 2-D views: the x-normal part of the horizontal links (rows × nx−1) and the
        # z-normal part of the vertical links ((nz−1) × columns), in _D (rates) and _F
        self._qv = {}
        for name, buf in (('D', self._D), ('F', self._F)):
            self._qv[name + 'h'] = buf[1:1 + N].reshape(nz, nx)[:, :nx - 1]
            self._qv[name + 'v'] = buf[n + 1 + nx + N:2 * n + 1].reshape(nz - 1, nx)
        self.base_links = self._half_space_links() if self.half_space else None
        self.update_parameters()
        self.dt_s = float(dt_s) if dt_s else self.stable_dt()
        if substeps is None:      # the update interval in time, whatever the cell size
            self.substeps = max(1, int(math.ceil(compaction_interval_s / self.dt_s - 1e-6)))
            if not dt_s:
                self.dt_s = compaction_interval_s / self.substeps
        # Damping and boundaries (keep = exp(−α·dt) per step, 0 on the rigid base):
        # mass-proportional α everywhere; viscous absorbing boundaries (Lysmer &
        # Kuhlemeyer 1969: dashpot ρ·c per unit area, α = c/cell size) on the row
        # above the rigid base and on the first and last columns (the ground goes on
        # beyond both ends, under and past the wall's foundation: a rigid last column
        # reflected the waves and held the ground next to it still, so the PPV read one
        # cell from it scaled with the cell width).
        c_p = np.sqrt(self.params.youngs_modulus_pa(self.rho) / self.rho)
        self.alpha_per_s = np.full((nz, nx), float(alpha_per_s))
        self._alpha_absorb = np.zeros((nz, nx))
        if self.half_space:       # the tangential dashpot ρ·c_s on the last row's cells
            self._alpha_absorb[-2, :] += self.base_links[3] * self.dx_m * self.width_m \
                / self.mass_kg[-2]
        elif absorbing:
            self._alpha_absorb[-2, :] += c_p[-2, :] / self.dz_m
        if absorbing:
            self._alpha_absorb[:, 0] += c_p[:, 0] / self.dx_m
            self._alpha_absorb[:, -1] += c_p[:, -1] / self.dx_m
        self._alpha0 = float(alpha_per_s)
        self.spreading_exponent = float(spreading_exponent)
        if self.spreading_exponent < 0:
            raise ValueError('spreading_exponent must be >= 0')
        c_s = np.sqrt(self.params.youngs_modulus_pa(self.rho)
                      / (2.0 * (1.0 + self.params.poisson) * self.rho))
        self._spread_alpha_m = 2.0 * self.spreading_exponent * c_s     # α·r (m/s)
        self._xc = (np.arange(nx) + 0.5) * self.dx_m
        self._zc = (np.arange(nz) + 0.5) * self.dz_m
        self.alpha_per_s = self.alpha_per_s + self._alpha_absorb
        self.source_x_m = None
        self._set_keep()

    # -- parameters ------------------------------------------------------------
    def update_parameters(self) -> None:
        """Link stiffness and dampers from the current densities, then the shear limits."""
        p, nx, N = self.params, self.nx, self.N
        E = p.youngs_modulus_pa(self.rho)
        lam, G = p.lame_pa(self.rho)
        M = lam + 2.0 * G                   # constrained (1-D) modulus, vertical
        beta = p.damping_beta_s(self.rho)
        dx, dz, W = self.dx_m, self.dz_m, self.width_m
        # full-cell stiffness per component and direction (N/m); the normal links carry
        # M − λ (M_x − λ across), the quads the shared λ·(ε_x + ε_z) (coupling below)
        kh_n, kh_s = ((p.anisotropy_x * M - lam) * dz * W / dx).ravel(), (G * dz * W / dx).ravel()
        kv_n, kv_s = ((M - lam) * dx * W / dz).ravel(), (G * dx * W / dz).ravel()
        base = self.base_links
        if base is not None:            # the half-space in place of the base row's cells
            kv_n[N - nx:], kv_s[N - nx:] = base[0], base[1]
        Kh = np.zeros(self.n - 1)
        Kh[:N - 1] = _series(kh_n[:-1], kh_n[1:])
        Kh[N:] = _series(kh_s[:-1], kh_s[1:])
        Kh *= self._h_valid
        Kv = np.zeros(self.n - nx)
        Kv[:N - nx] = _series(kv_s[:-nx], kv_s[nx:])
        Kv[N:] = _series(kv_n[:-nx], kv_n[nx:])
        Kv *= self._v_valid
        b = beta.ravel()
        bh, bv = 0.5 * (b[:-1] + b[1:]), 0.5 * (b[:-nx] + b[nx:])
        self.Kh, self.Kv = Kh, Kv
        self.Ch = self._ground(Kh * np.concatenate([bh, [0.0], bh]))
        Cv = Kv * np.concatenate([bv, np.zeros(nx), bv])
        lam_q = 0.25 * (lam[:-1, :-1] + lam[:-1, 1:] + lam[1:, :-1] + lam[1:, 1:])
        if base is not None:            # its normal dashpot; no quads reach into it
            Cv[N + N - 2 * nx:N + N - nx] += base[2]
            lam_q[-1] = 0.0
        self.Cv = self._ground(Cv)
        self.beta_max_s = float(beta.max())
        self.E_pa = E
        # plane-strain coupling (paper §3: the cell shrinks along the larger force and
        # expands across it): each quad of four cell centres holds a mean stress
        # P = λ·e, e = ε_x + ε_z its volumetric strain, λ the mean of its four cells
        self.lam_q = lam_q.ravel()
        self.lam_c = self._ground(self.lam_q * (0.25 * (beta[:-1, :-1] + beta[:-1, 1:]
                                                        + beta[1:, :-1] + beta[1:, 1:])).ravel())
        if getattr(self, 'dt_s', None):
            np.multiply(self.lam_q, self.dt_s, out=self._lam_dt)
        self._cohesion = p.cohesion_pa(self.rho)
        self._tan_phi = np.tan(np.radians(p.friction_deg))
        self._rho_at_params = self.rho.copy()
        n = self.n
        self._C[1:n], self._C[n + 1 + nx:2 * n + 1] = self.Ch, self.Cv
        if getattr(self, 'dt_s', None):
            self._Kh_dt[:], self._Kv_dt[:] = Kh * self.dt_s, Kv * self.dt_s
        self.update_limits()

    def _half_space_links(self) -> np.ndarray:
        """The half-space below the grid per column (HALF_SPACE_ALPHA_N, of the bottom row's
        material at its density): rows [0] and [1] its normal and tangential springs
        α·G/R·dx·W (N/m) as the full-cell stiffness of a base-row cell, i.e. halved (the
        links take two half cells in series, ``_series``), [2] the normal dashpot beyond
        the tangential one, ρ·(c_p − c_s)·dx·W (N·s/m, on the last normal links), [3] the
        tangential dashpot ρ·c_s (Pa·s/m, on the last row's cells in both axes).
        R = (nz − 1)·dz, the depth of the boundary below the surface."""
        p = self.params
        rho = self.rho[-1]
        lam, G = (a[-1] for a in p.lame_pa(self.rho))
        c_p, c_s = np.sqrt((lam + 2.0 * G) / rho), np.sqrt(G / rho)
        area = self.dx_m * self.width_m
        per_r = area / ((self.nz - 1) * self.dz_m)
        return np.array([0.5 * HALF_SPACE_ALPHA_N * G * per_r, 0.5 * HALF_SPACE_ALPHA_T * G * per_r,
                         rho * (c_p - c_s) * area, rho * c_s])

    def update_limits(self) -> None:
        """Shear (elastic) limits of the links, Mohr-Coulomb on the interface (N).

        τ_y = c(ρ) + σ_n·tan φ with σ_n = p_geo + K0·σ_dyn (K0 = 0.5, the
        confinement the load itself brings). Horizontal links shear across a
        vertical face dz·W, vertical links across a horizontal face dx·W.
        """
        p, nx, N = self.params, self.nx, self.N
        self._limits_due = 4
        sig = self.p_geo_pa + 0.5 * np.maximum(self.last_pressure_pa - self.p_geo_pa, 0.0)
        tau_y = (p.cohesion_pa(self.rho) + np.tan(np.radians(p.friction_deg)) * sig).ravel()
        self.Sh = self._ground(0.5 * (tau_y[:-1] + tau_y[1:]) * self.dz_m * self.width_m
                               * self._h_valid[N:])
        self.Sv = self._ground(0.5 * (tau_y[:-nx] + tau_y[nx:]) * self.dx_m * self.width_m
                               * self._v_valid[:N - nx])
        n = self.n
        self._S[1 + N:n] = self.Sh
        self._S[n + 1 + nx:n + 1 + N] = self.Sv
        np.negative(self._S, out=self._negS)

    def _ground(self, a):
        """``a`` in the ground state's type (the array itself when it has it)."""
        return np.asarray(a, dtype=self.ground_dtype)

    def _geostatic(self) -> np.ndarray:
        """Overburden pressure at each cell centre (Pa): Σ ρ·g·h of the cells above."""
        w = self.rho * G_M_S2 * self.heights_m()
        return np.cumsum(w, axis=0) - 0.5 * w

    def heights_m(self) -> np.ndarray:
        """Current cell heights (m): h = m/(ρ·dx·W), mass conserved."""
        return self.mass_kg / (self.rho * self.dx_m * self.width_m)

    def contact_modulus_pa_m(self) -> float:
        """Contact skin k_s (Pa per m of penetration) of the surface under a drum or plate:
        the densest top soil's modulus over a skin of CONTACT_SKIN_M, a property of the
        ground, not of the cell size (so contact does not change with the grid)."""
        if self.contact_modulus:
            return self.contact_modulus
        return float(np.max(self.params.e_dense_pa[0])) / CONTACT_SKIN_M

    def contact_stiffness(self):
        """Largest contact stiffness one top cell can see (N/m), k_s·dx·W: the stability
        bound of the explicit step."""
        return self.contact_modulus_pa_m() * self.dx_m * self.width_m

    def stable_dt(self, safety=0.9):
        """Largest stable step (s) of the explicit scheme at the stiffest density.

        Gershgorin bound of the lattice: ω_max² = max_i (2·Σ_links k + k_c)/m_i
        (exact for a uniform lattice), evaluated with every cell at ρ_max and
        the drum contact spring k_c on the top row; with damper ratio
        ζ = β·ω_max/2 the symplectic-Euler limit is dt < (2/ω)(√(1+ζ²) − ζ).
        """
        saved = self.rho
        self.rho = np.maximum(self.rho, self.params.rho_max_kg_m3 * 0.999)
        self.update_parameters()
        self.rho = saved
        nx = self.nx
        Kh_pad = np.concatenate([[0.0], self.Kh, [0.0]])
        Kv_pad = np.concatenate([np.zeros(nx), self.Kv, np.zeros(nx)])
        ksum = Kh_pad[1:] + Kh_pad[:-1] + Kv_pad[nx:] + Kv_pad[:-nx]
        w2 = 2.0 * ksum
        # quad coupling ½·λ·e²·A·W: Gershgorin row sum λ·W·(1 + dz/dx) (x) or (1 + dx/dz)
        # (z) per quad, a cell in at most four
        lam = 4.0 * self.width_m * float(self.lam_q.max())
        w2[:self.N] += lam * (1.0 + self.dz_m / self.dx_m)
        w2[self.N:] += lam * (1.0 + self.dx_m / self.dz_m)
        w2[self.N:self.N + nx] += self.contact_stiffness()   # to the heavy drum: counted once
        m = np.tile(self.mass_kg.ravel(), 2)
        w = float(np.sqrt(np.max(w2 / m)))
        zeta = self.beta_max_s * w / 2.0
        if self.base_links is not None:     # the half-space's normal dashpot on the last row
            zeta = max(zeta, float(np.max(self.base_links[2] / self.mass_kg[-2])) / (2.0 * w))
        dt = safety * (2.0 / w) * (np.sqrt(1.0 + zeta ** 2) - zeta)
        self.dt_s = None
        self.update_parameters()
        return float(dt)

    def set_source(self, x_m):
        """Put the vibration source (the drum) at x_m on the surface: damping follows the
        distance r from it, α = min(α0, 2·n·c_s/r) (see ``spreading_exponent``)."""
        self.source_x_m = float(x_m)
        if self.spreading_exponent <= 0:
            return
        r = np.hypot(self._xc[None, :] - self.source_x_m, self._zc[:, None])
        self.alpha_per_s = np.minimum(self._alpha0, self._spread_alpha_m / r) + self._alpha_absorb
        self._set_keep()

    def _set_keep(self):
        keep = np.exp(-self.alpha_per_s * self.dt_s)   # exact decay: stable for any α·dt
        keep[-1, :] = 0.0                  # rigid base
        if getattr(self, 'keep', None) is None:
            self.keep = np.empty(self.n, self.ground_dtype)
        self.keep[:self.N] = keep.ravel()  # in place: the step keeps a view of it
        self.keep[self.N:] = keep.ravel()
        self._dt_over_m = self._ground(self.dt_s / np.tile(self.mass_kg.ravel(), 2))
        self._Kh_dt[:], self._Kv_dt[:] = self.Kh * self.dt_s, self.Kv * self.dt_s
        np.multiply(self.lam_q, self.dt_s, out=self._lam_dt)

    # -- time stepping ---------------------------------------------------------
    def advance(self, j0=0, top_forces=None):
        """One explicit step of dt_s (symplectic Euler), vectorised over the grid.

        ``top_forces`` (N, downwards) act on the top-row cells j0, j0+1, ...
        (the drum contact). Link law: T += k·Δv·dt (elastic, tension +),
        shear T clipped to ±S_y (plastic flow), total force T + c·Δv.
        Every ``substeps`` steps the compaction update runs.
        """
        vw = self._views
        net, tmp, T = self._net, self._tmpL, self._T
        np.subtract(vw['V+h'], vw['V-h'], out=self._bh)
        np.subtract(vw['V+v'], vw['V-v'], out=self._bv)
        np.multiply(self._Kdt, self._D, out=tmp)
        T += tmp
        s = vw['T_s']                               # shear components: Mohr-Coulomb cap
        np.maximum(s, vw['negS_s'], out=s)
        np.minimum(s, vw['S_s'], out=s)
        np.multiply(self._C, self._D, out=self._F)
        self._F += T
        self._couple()
        np.subtract(vw['Fhp+'], vw['Fhp-'], out=net)
        np.subtract(vw['Fvp+'], vw['Fvp-'], out=self._tmp)
        net += self._tmp
        N, nx = self.N, self.nx
        if self.use_ext:
            net += self.ext_force
            self.top_load_acc += self.ext_force[N:N + nx]
        if top_forces is not None:
            acc = self.top_load_acc
            for k, f in enumerate(top_forces):     # two or three cells: scalars are cheaper
                net[N + j0 + k] += f
                acc[j0 + k] += f
        net *= self._dt_over_m
        V = self.V
        V += net
        V *= self.keep
        np.multiply(vw['V_top'], self.dt_s, out=self._top_tmp)
        self.uz_top += self._top_tmp
        if self._relaxing:
            vw['Tv_n'] += self._relax_step
            self.P += self._relax_q_step
            if self._flowing:
                vw['Th_n'] += self._relax_h_step
            self.surface_offset += self._offset_step
        self._acc_h += vw['Th_n']
        self._acc_v += vw['Tv_n']
        self._acc_q += self.P
        self._nacc += 1
        self.time_s += self.dt_s
        if self._nacc >= self.substeps:
            self.compaction_update()

    def _couple(self):
        """Plane-strain coupling of the axes (vectorised): each quad's volumetric strain
        rate ė = ½(ḋ_top + ḋ_bottom)/dx + ½(ḋ_left + ḋ_right)/dz from the relative
        velocities of its two horizontal and two vertical normal links, P += λ·ė·dt,
        and the quad's mean stress (P + λβ·ė) acts on each of those links with its half
        face: P·dz·W/2 on a horizontal, P·dx·W/2 on a vertical one (the gradient of
        ½·λ·e²·dx·dz·W). With the links' M − λ this gives σ_x = M_x·ε_x + λ·ε_z,
        σ_z = λ·ε_x + M·ε_z, so 1-D compression reads σ_x/σ_z = ν/(1−ν)."""
        qv, rate, tmp = self._qv, self._q_rate, self._q_tmp
        nz, nx = self.nz, self.nx
        dh, dv = qv['Dh'], qv['Dv']
        np.add(dh[:-1], dh[1:], out=rate)
        rate *= 0.5 / self.dx_m
        np.add(dv[:, :-1], dv[:, 1:], out=tmp)
        tmp *= 0.5 / self.dz_m
        rate += tmp
        r = rate.reshape(-1)
        P = self.P
        P += self._lam_dt * r
        np.multiply(self.lam_c, r, out=tmp.reshape(-1))
        tmp += P.reshape(nz - 1, nx - 1)
        fh, fv = qv['Fh'], qv['Fv']
        half = 0.5 * self.width_m
        tmp *= half * self.dz_m
        fh[:-1] += tmp
        fh[1:] += tmp
        tmp *= self.dx_m / self.dz_m
        fv[:, :-1] += tmp
        fv[:, 1:] += tmp

    def cell_stresses_pa(self):
        """Mean compressive normal stresses (σ_x, σ_z) (Pa) of each cell over the last substeps."""
        nz, nx, N, k = self.nz, self.nx, self.N, max(self._nacc, 1)
        dx, dz, W = self.dx_m, self.dz_m, self.width_m
        # the quads' mean stress on their links (see _couple), compression positive
        # the sums over the substeps in double precision (the slow state; see precision)
        acc_q, acc_h, acc_v = (np.asarray(a, dtype=float) for a in (self._acc_q, self._acc_h,
                                                                     self._acc_v))
        pq = acc_q.reshape(nz - 1, nx - 1) / k
        hq, vq = np.zeros((nz, nx)), np.zeros((nz, nx))
        hq[:-1, :-1] += pq
        hq[1:, :-1] += pq
        vq[:-1, :-1] += pq
        vq[:-1, 1:] += pq
        ch = np.zeros(N + 1)
        ch[1:N] = -acc_h / k - 0.5 * dz * W * hq.ravel()[:N - 1]   # per link
        ch[1:N] *= self._h_valid[:N - 1]
        sx = 0.5 * (ch[1:] + ch[:-1]) / (dz * W)   # mean of the cell's left and right links
        cv = np.zeros(N + nx)
        cv[nx:N] = -acc_v / k - 0.5 * dx * W * vq.ravel()[:N - nx]
        cv[:nx] = self.top_load_acc / k     # the surface load acts on the top row from above
        sz = 0.5 * (cv[nx:] + cv[:-nx]) / (dx * W)
        return sx.reshape(nz, nx), sz.reshape(nz, nx)

    def compaction_update(self):
        """Density change of every cell over the elapsed substeps (vectorised).

        Compaction pressure p = p_geo + max(σ_x, σ_z, 0) (Pa), stresses
        averaged over the substeps (paper §3: the cell shrinks in the direction
        of the bigger force). Where p > p_c(ρ):
            ρ ← ρ_eq(p) − (ρ_eq(p) − ρ)·exp(−Δt/τ(ρ))       (first-order inertia, Fig. 2b)
        where p > p_cr(ρ) the overload accumulates, D += Δt·(p/p_cr − 1)/t_onset,
        and once D ≥ 1 the structure breaks (crushing by peak stress); the input
        energy of every cell (crush_damage[1]) is
            e ← e·exp(−Δt/t_mem) + max(p − p', 0)·(p + p')/p_cr²
        (p' the pressure of the previous update: the loading work p·dp/M over
        p_cr²/(2M)); where e ≥ n_cr(ρ) the structure breaks under the whole load.
        A breaking cell loosens by ``crush_drop_kg_m3``: a few percent below the
        densest it reached (crush_damage[2]), at a bounded rate, and giving back no
        more than part of the elastic energy it holds.
        Heights follow from mass conservation and the vertical links relax by
        the shortening, so the surface settles.

        Plastic flow at constant volume (paper §3: "the ground flows in cell
        changing its basic dimension"): where the deviator q = σ_z − σ_x'
        exceeds q_y = 2·(c(ρ) + σ_m·tan φ) (Pa; σ_x' = max(σ_x, K0·σ_z) with
        K0 = 0.5, the confinement of the surrounding ground; σ_m = p_geo +
        (σ_x' + σ_z)/2), the cell's rest shape changes viscoplastically,
            Δε = sign(q)·(|q| − q_y)/E · min(1, Δt/τ_flow),
        shorter by Δε·h and wider by Δε·dx (area, hence density, unchanged).
        """
        dt = self._nacc * self.dt_s
        sx, sz = self.cell_stresses_pa()
        p = self.params
        press = self.p_geo_pa + np.maximum(np.maximum(sx, sz), 0.0)
        prev, self.last_pressure_pa = self.last_pressure_pa, press
        rho = self.rho
        over = (press > self._p_crush) & self.active & (rho > p.rho_broken_kg_m3)
        overload, energy = self.crush_damage[:2]
        if over.any():      # the skeleton breaks once the accumulated overload reaches 1
            overload[over] += dt * (press[over] / self._p_crush[over] - 1.0) \
                / p.crush_onset_s[over]
        peak = over & (overload >= 1.0)
        # input energy per volume: the loading work p·dp/M of the cell (its unloading gives
        # it back), over p_cr²/(2M), remembered for crush_memory_s (one passage)
        a = self.active
        gain = np.maximum(press - prev, 0.0) * (press + prev) / self._p_crush ** 2
        energy[a] = energy[a] * np.exp(-dt / p.crush_memory_s[a]) + gain[a]
        by_energy = a & (rho > p.rho_broken_kg_m3) & (energy >= p.crushing_energy(rho))
        crush = peak | by_energy
        # p_c(ρ) is cached per cell; a breaking structure does not compact
        grow = (press > self._p_crit) & self.active & ~crush
        self._acc_h[:] = 0.0
        self._acc_v[:] = 0.0
        self._acc_q[:] = 0.0
        self.top_load_acc[:] = 0.0
        self._nacc = 0
        changed = grow | crush
        self._relaxing = False
        h_old = self.heights_m()
        if changed.any():
            self.rho = self._densify(grow, crush, by_energy, press, sz, dt)
        # phase 2: plastic flow at constant volume
        sxc = np.maximum(sx, 0.5 * sz)
        q = sz - sxc
        sm = np.maximum(self.p_geo_pa + 0.5 * (sxc + sz), 0.0)
        over = np.abs(q) - 2.0 * (self._cohesion + self._tan_phi * sm)
        flow = (over > 0.0) & self.active
        eps = np.zeros_like(rho)
        if flow.any():
            eps[flow] = (np.sign(q[flow]) * over[flow] / self.E_pa[flow]
                         * np.minimum(1.0, dt / p.tau_flow_s[flow]))
            self.plastic_strain += eps
        if changed.any() or flow.any():
            self._relax(h_old, eps, changed)
            if changed.any() and np.max(np.abs(self.rho - self._rho_at_params)) > self.restiffen_kg_m3:
                self.update_parameters()
                return
        self._limits_due -= 1
        if self._limits_due <= 0:        # the shear limits follow the pressure every 4th update
            self.update_limits()

    def _densify(self, grow, crush, by_energy, press, sz, dt):
        """New densities of the compacting (grow) and crushing cells (see compaction_update)."""
        p = self.params
        new = self.rho.copy()
        nf, pf = new.reshape(-1), press.reshape(-1)
        if grow.any():
            i = np.flatnonzero(grow)          # flat indices: cheaper than boolean masks
            r, pg = nf[i], pf[i]
            rmax, rl = p.rho_max_kg_m3.flat[i], p.rho_loose_kg_m3.flat[i]
            # ρ_eq(p) and τ(ρ) of SoilMaterial, with the constants of these cells
            eq = rmax - (rmax - rl) * np.exp(-(pg - p.p_c0_pa.flat[i]) / p.p_ref_pa.flat[i])
            sn = np.clip((r - rl) / (rmax - rl), -1.0, 1.0)
            t_lo = p.tau_loose_s.flat[i]
            tau = t_lo * (p.tau_dense_s.flat[i] / t_lo) ** sn
            nf[i] = eq - (eq - r) * np.exp(-dt / tau)
        if crush.any():
            i = np.flatnonzero(crush)
            peak = self.crush_damage[2].reshape(-1)
            peak[i] = np.maximum(peak[i], nf[i])       # the densest each cell reached
            # the overload past p_cr, or (energy breakage) the whole load p/p_cr
            excess = pf[i] / self._p_crush.flat[i] - (1.0 - by_energy.flat[i])
            drop = crush_drop_kg_m3(nf[i], peak[i], p.rho_broken_kg_m3.flat[i],
                                    p.crush_loosening.flat[i], p.crush_release_ratio.flat[i],
                                    excess, p.tau_crush_s.flat[i], dt, sz.flat[i],
                                    self.E_pa.flat[i], p.poisson.flat[i])
            nf[i] -= drop
            self.crushed_kg_m3 += float(drop.sum())
        return new

    def _relax(self, h_old, eps, changed):
        """Spread the cells' change of rest shape over the next substeps (a step change
        would hit the ground like an impulse): vertical links relax by the shortening
        (densification + flow), horizontal links by the widening (flow), the surface
        drops by half the top cell's shortening."""
        p, nx, N = self.params, self.nx, self.N
        if changed.any():
            i = np.flatnonzero(changed)
            rmax, rl = p.rho_max_kg_m3.flat[i], p.rho_loose_kg_m3.flat[i]
            self._p_crit.flat[i] = p.p_c0_pa.flat[i] + p.p_ref_pa.flat[i] * np.log(
                (rmax - rl) / np.maximum(rmax - self.rho.flat[i], 1e-9))
            sn = np.clip((self.rho.flat[i] - rl) / (rmax - rl), -1.0, 1.0)
            self._p_crush.flat[i] = p.p_crush_pa.flat[i] * p.crush_loose_ratio.flat[i] ** (1.0 - sn)
            self.p_geo_pa = self._geostatic()
        dh = ((h_old - self.heights_m()) + eps * h_old).ravel()   # shortening (m)
        self._relax_step = self._ground(self.Kv[N:] * 0.5 * (dh[:-nx] + dh[nx:]) / self.substeps)
        self._flowing = bool(np.any(eps))
        if self._flowing:
            wide = (eps * self.dx_m).ravel()                         # widening (m)
            self._relax_h_step = self._ground(-self.Kh[:N - 1] * 0.5 * (wide[:-1] + wide[1:])
                                              / self.substeps)
        self._offset_step = 0.5 * dh[:nx] / self.substeps
        self._relax_q_step = self._ground(self.lam_q * self._quad_rest_strain(dh, eps)
                                          / self.substeps)
        self._relaxing = True

    def _quad_rest_strain(self, dh, eps):
        """Volumetric strain (−) by which each quad's rest shape shrank: the mean
        shortening of its two vertical links over dz minus the mean widening of its two
        horizontal links over dx (zero for flow at constant volume)."""
        nz, nx = self.nz, self.nx
        d = dh.reshape(nz, nx)
        dv = 0.5 * (d[:-1] + d[1:])                          # per vertical link (m)
        short = 0.5 * (dv[:, :-1] + dv[:, 1:]) / self.dz_m
        if not np.any(eps):
            return short.ravel()
        wide = eps * self.dx_m
        wh = 0.5 * (wide[:, :-1] + wide[:, 1:])              # per horizontal link (m)
        return (short - 0.5 * (wh[:-1] + wh[1:]) / self.dx_m).ravel()

    # -- measured fields -------------------------------------------------------
    def surface_displacement_m(self):
        """Downward displacement of the ground surface per column (m)."""
        return self.uz_top + self.surface_offset

    def settlement_m(self):
        """Permanent settlement per column (m) from mass conservation: Σ (h0 − h)."""
        return (self.height0_m - self.heights_m()).sum(axis=0)

    def degree_of_compaction(self) -> FloatArray:
        """Return ρ/ρ_max per cell (dimensionless), shape (nz, nx)."""
        return self.rho / self.params.rho_max_kg_m3

    def stored_energy_j(self):
        """Energy held by the ground now (J): kinetic ½·Σm·v² plus elastic Σ T²/(2k) of
        the links. What the drum delivered and is not stored has been dissipated."""
        m = self.mass_kg.ravel()
        kin = 0.5 * (np.dot(m, self.V[:self.N] ** 2) + np.dot(m, self.V[self.N:] ** 2))
        el = 0.0
        for T, K in ((self.Th, self.Kh), (self.Tv, self.Kv)):
            on = K > 0
            el += 0.5 * float(np.sum(T[on] ** 2 / K[on]))
        area = self.dx_m * self.dz_m * self.width_m       # the quads' λ term
        on = self.lam_q > 0                               # none above a half-space
        el += 0.5 * area * float(np.sum(self.P[on] ** 2 / self.lam_q[on]))
        return float(kin + el)

    def wall_velocity_m_s(self, dt_s=None):
        """Largest vibration velocity component of the wall's foundation (m/s), now.

        High-passed at 5 Hz (first order, the running mean taken out; called
        every ``dt_s``) like a vibration monitor's band (DIN 4150-3 measures
        1-80 Hz), so the slow settlement creep of the ground is not counted.
        0 without a wall (there is no structure to measure on).
        """
        if not self.wall:
            return 0.0
        c = self.wall_ppv_col
        v = self.V.reshape(2, self.nz, self.nx)[:, :, c]
        if dt_s is None:
            return float(np.abs(v).max())
        if self._wall_mean is None:
            self._wall_mean = np.zeros(v.shape)
        hp = v - self._wall_mean
        self._wall_mean += hp * min(1.0, dt_s * 2.0 * np.pi * 5.0)
        return float(np.abs(hp).max())

    def set_surface_pressure(self, pressure_pa):
        """Persistent vertical surface load (Pa, per column, downwards) for tests/scenes."""
        pr = np.broadcast_to(np.asarray(pressure_pa, dtype=float), (self.nx,))
        self.ext_force[self.N:self.N + self.nx] = pr * self.dx_m * self.width_m
        self.use_ext = bool(np.any(self.ext_force != 0.0))
